"""The report's figures: inline SVG that parses, shows its data, and says when it has none."""

import xml.etree.ElementTree as ET
from types import SimpleNamespace

import numpy as np
import pytest

from mmv.eval import report_figures as figures
from mmv.eval.report_data import MotionCheck, StationResidual

IMAGE_SIZE = (720, 576)
SVG = "{http://www.w3.org/2000/svg}"


def _tree(markup: str) -> ET.Element:
    root = ET.fromstring(markup)
    assert root.tag == f"{SVG}svg" and root.get("viewBox")
    # Every element is in the SVG namespace; the checks below name them without it.
    for element in root.iter():
        element.tag = element.tag.removeprefix(SVG)
    return root


def _texts(root: ET.Element) -> list[str]:
    return [t.text or "" for t in root.iter("text")]


def _residuals(seed=0):
    rng = np.random.default_rng(seed)
    return [StationResidual(g, s, rng.uniform((0, 0), IMAGE_SIZE, (20, 2)),
                            rng.normal(0, 0.1, (20, 2)), 0.1 + 0.01 * s, 0.05, True)
            for g in range(2) for s in range(3)]


def _motions():
    nan = float("nan")
    return [MotionCheck(g, (k - 1, k), 10.0, b, (9.9, 10.1),
                        missing="board not found" if np.isnan(b) else "")
            for g, pair in enumerate([(10.01, 9.99), (10.2, 10.0), (nan, nan)])
            for k, b in enumerate(pair, 1)]


def test_every_residual_figure_has_its_axes_and_title():
    residuals = _residuals()
    for name, markup in figures.residual_figures(residuals, IMAGE_SIZE).items():
        texts = _texts(_tree(markup))
        assert any(t.startswith(("Reprojection", "Residual vectors", "Corner coverage"))
                   for t in texts), name
        assert ("RMS (px)" in texts) if name == "bars" else ({"u (px)", "v (px)"} <= set(texts))


def test_the_bars_are_as_tall_as_the_rms():
    residuals = _residuals()
    root = _tree(figures.plot_residual_bars(residuals))
    blue = [r for r in root.iter("rect") if r.get("fill") == figures.svg.CYCLE[0]]
    heights = np.array([float(r.get("height")) for r in blue[:len(residuals)]])
    # Heights are proportional to the RMS (0.10 .. 0.12 px), to the tenth of a pixel.
    rms = np.array([r.rms_px for r in residuals])
    assert heights / heights[0] == pytest.approx(rms / rms[0], abs=0.01)
    assert [t for t in _texts(root) if t.startswith("g")] == \
        [f"g{r.group}s{r.station}" for r in residuals]


def test_screening_marks_each_motion_inside_or_outside_the_band():
    root = _tree(figures.plot_screening(_motions(), 0.036))
    texts = _texts(root)
    assert [t for t in texts if t.startswith("g") and " m" in t] == \
        ["g0 m1", "g0 m2", "g1 m1", "g1 m2", "g2 m1", "g2 m2"]
    assert "+-2 delta = +-0.072 deg" in texts
    # Three motions inside (two of g0, the second of g1; the legend's disc too), one outside
    # (g1's first, 0.2 deg off; the legend's cross too); g2 has no camera angle.
    discs = [c for c in root.iter("circle") if c.get("fill") == figures.GREEN]
    crosses = [p for p in root.iter("path") if p.get("stroke") == figures.RED]
    assert (len(discs), len(crosses)) == (4, 2)


def test_the_histogram_and_the_board_show_every_method_and_corner():
    rng = np.random.default_rng(1)
    hist = _tree(figures.plot_plane_histogram({"bm": rng.normal(0, 0.3, 36),
                                                "lm": rng.normal(0, 0.4, 36)}))
    assert {"bm", "lm", "corners", "signed distance to the TLS plane (mm)"} <= \
        set(_texts(hist))
    p = np.c_[rng.uniform(0, 100, (36, 2)), rng.normal(600, 0.5, 36)]
    p[3] = np.nan  # a corner not triangulated is left out
    d = p[:, 2] - 600
    m = SimpleNamespace(points_base_mm=p, metrics=SimpleNamespace(
        plane_distance_mm=d, plane_normal=np.array([0, 0, 1.0]),
        plane_point_mm=np.array([50, 50, 600.0])))
    board = _tree(figures.plot_board_3d(m, 10.0))
    corners = [c for c in board.iter("circle") if c.get("r") == "3"]
    assert len(corners) == 35
    assert {"x (mm)", "y (mm)", "z (mm)", "to plane (mm)"} <= set(_texts(board))


def test_no_finite_data_gives_a_placeholder_not_an_error():
    nan = np.full((4, 2), np.nan)
    broken = [StationResidual(0, 0, nan, nan, float("nan"), None, True)]
    assert "no finite residual" in figures.plot_quiver(broken, IMAGE_SIZE)
    assert "no corner" in figures.plot_coverage([], IMAGE_SIZE)
    assert "no station" in figures.plot_residual_bars(broken)
    assert "no motion to screen" in figures.plot_screening([], 0.036)
    assert "no finite distance" in figures.plot_plane_histogram({"bm": np.full(3, np.nan)})
    m = SimpleNamespace(points_base_mm=np.full((4, 3), np.nan), metrics=SimpleNamespace(
        plane_distance_mm=np.full(4, np.nan), plane_normal=np.array([0, 0, 1.0]),
        plane_point_mm=np.zeros(3)))
    assert "no corner triangulated" in figures.plot_board_3d(m, 10.0)
    for markup in (figures.plot_quiver(broken, IMAGE_SIZE), figures.plot_board_3d(m, 10.0)):
        _tree(markup)


def test_the_same_data_draws_the_same_markup():
    # Pages can be compared byte for byte.
    assert figures.residual_figures(_residuals(), IMAGE_SIZE) == \
        figures.residual_figures(_residuals(), IMAGE_SIZE)


def test_screening_without_a_single_camera_angle_still_draws():
    # An arm's one group with a refused view: every motion has theta_A, none of the two that
    # touch the refused view a theta_B; with all of them missing the band alone sets the axis.
    nan = float("nan")
    motions = [MotionCheck(0, (k - 1, k), 40.0 + k, nan, (39.9 + k, 40.1 + k),
                           missing="station 4: board not found") for k in range(1, 6)]
    root = _tree(figures.plot_screening(motions, 0.06))
    assert [t for t in _texts(root) if t.startswith("g0 m")] == [f"g0 m{k}" for k in range(1, 6)]
    assert "+-2 delta = +-0.120 deg" in _texts(root)
    # Only the legend's disc and cross: no motion is marked.
    assert len([c for c in root.iter("circle") if c.get("fill") == figures.GREEN]) == 1
