"""eval/svg: nice ticks, data to pixels, escaped text, and markup that parses as XML."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mmv.eval import report_figures, svg
from mmv.eval.report_data import MotionCheck

SVG = "{http://www.w3.org/2000/svg}"


def _tree(markup: str) -> ET.Element:
    """The figure's elements, with the SVG namespace each is in taken off their tags."""
    root = ET.fromstring(markup)
    for element in root.iter():
        assert element.tag.startswith(SVG), element.tag
        element.tag = element.tag.removeprefix(SVG)
    return root


@pytest.mark.parametrize(("lo", "hi"), [(0.0, 1.0), (-0.072, 0.116), (0.013, 0.178),
                                        (-7.8, 6.4), (575.0, 663.0), (1e-5, 3e-5),
                                        (-350.0, -90.0)])
def test_ticks_are_nice_numbers_covering_the_range(lo, hi):
    ticks = svg.nice_ticks(lo, hi)
    assert ticks[0] <= lo and ticks[-1] >= hi
    assert ticks[1] > lo and ticks[-2] < hi  # and no tick more than that needs
    step = ticks[1] - ticks[0]
    assert np.allclose(np.diff(ticks), step)
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert any(np.isclose(mantissa, m) for m in (1, 2, 2.5, 5))
    # On multiples of the step, and few: no more than twice the count asked for.
    assert np.allclose(ticks / step, np.round(ticks / step))
    assert 2 <= len(ticks) <= 11


def test_a_constant_gets_an_axis_around_it():
    for v in (3.0, 0.0, -2e-4):
        ticks = svg.nice_ticks(v, v)
        assert ticks[0] < v < ticks[-1] and len(ticks) >= 3


def test_ticks_of_a_non_finite_range_are_refused():
    with pytest.raises(ValueError, match="non-finite"):
        svg.nice_ticks(0.0, float("nan"))


def test_ticks_within_a_fixed_range_stay_inside_it():
    ticks = svg.ticks_within(-0.5, 719.5)
    assert list(ticks) == [0, 200, 400, 600]


def test_tick_labels_have_the_steps_decimals_and_no_minus_zero():
    assert [svg.tick_label(v, 0.05) for v in (-0.1, -1e-17, 0.05)] == ["-0.10", "0.00", "0.05"]
    assert svg.tick_label(2.5, 2.5) == "2.5" and svg.tick_label(200, 100) == "200"
    assert list(map(svg.log_label, svg.log_ticks(0.02, 3.0))) == ["0.01", "0.1", "1", "10"]


def test_a_data_point_lands_at_its_pixel():
    fig = svg.Figure(200, 100, "t")
    ax = fig.axes((20, 10, 160, 80), (0.0, 4.0), (-1.0, 1.0))
    assert ax.px(1.0) == pytest.approx(60.0)  # a quarter of the way across 160 px from 20
    assert ax.py(0.5) == pytest.approx(30.0)  # y up: three quarters of 80 px, from the top
    assert fig.axes((20, 10, 160, 80), (0, 4), (-1, 1), yflip=True).py(0.5) == \
        pytest.approx(70.0)
    assert fig.axes((0, 0, 100, 100), (0, 1), (0.1, 1000), ylog=True).py(10.0) == \
        pytest.approx(50.0)


def test_a_marker_is_drawn_where_the_axes_put_it():
    fig = svg.Figure(200, 100, "t")
    ax = fig.axes((20, 10, 160, 80), (0.0, 4.0), (-1.0, 1.0))
    fig.add(svg.marker(float(ax.px(3.0)), float(ax.py(-1.0)), "o", "#000"))
    circle = _tree(fig.svg()).find("circle")
    assert (float(circle.get("cx")), float(circle.get("cy"))) == (140.0, 90.0)


def test_text_is_escaped_and_the_figure_parses_as_xml():
    fig = svg.Figure(300, 200, 'a < b & "c"')
    ax = fig.axes((40, 20, 240, 150), (0, 1), (0, 1))
    ax.frame()
    ax.xticks([0, 0.5, 1], ["<g0>", "a&b", "x"], rotate=True)
    ax.yticks(svg.nice_ticks(0, 1), grid=True)
    ax.xlabel("u <px>")
    ax.legend([svg.LegendEntry("m & n", "#f00"), svg.LegendEntry("o", "#0f0", "o"),
               svg.LegendEntry("l", "#00f", "line", "3 2")])
    svg.colorbar(fig, (285, 20, 10, 150), 0.0, 3.0, svg.BLUES, "count <n>")
    markup = fig.svg()
    root = _tree(markup)
    assert root.tag == "svg" and root.get("aria-label") == 'a < b & "c"'
    texts = [t.text for t in root.iter("text")]
    assert {"<g0>", "a&b", "u <px>", "m & n", "count <n>"} <= set(texts)
    assert "<g0>" not in markup and "&lt;g0&gt;" in markup


def test_colours_run_along_the_map_and_clip():
    assert svg.colours([0, 1, 2, 5, -1], 0, 2, svg.BLUES) == \
        ["#f7fbff", "#6baed6", "#08306b", "#08306b", "#f7fbff"]


def test_a_placeholder_says_why_the_figure_is_empty():
    root = _tree(svg.placeholder(300, 200, "Residuals", "no finite <value>"))
    assert [t.text for t in root.iter("text")] == ["Residuals", "no finite <value>"]


@pytest.mark.parametrize("markup", [
    report_figures.plot_screening([MotionCheck(0, (0, 1), 10.0, 10.01, (9.9, 10.1))], 0.025),
    svg.placeholder(300, 200, "Residuals", "no finite value"),
], ids=["screening", "placeholder"])
def test_a_figure_is_an_svg_document_on_its_own(markup):
    # IPython.display.SVG in a notebook, or the markup saved as an .svg file, shows a figure
    # outside an HTML page, where only the root's xmlns makes its elements SVG.
    root = ET.fromstring(markup)
    assert root.tag == f"{SVG}svg" and root.get("viewBox")
    assert all(element.tag.startswith(SVG) for element in root.iter())
