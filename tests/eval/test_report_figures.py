"""The report's figures: PNGs inlined as data URIs, the same bytes for the same data."""

import base64

import numpy as np

from mmv.calibration.handeye import GroupVerdict
from mmv.eval import report_figures as figures
from mmv.eval.report_residuals import StationResidual

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
IMAGE_SIZE = (720, 576)


def _png(uri: str) -> bytes:
    head, data = uri.split(",", 1)
    assert head == "data:image/png;base64"
    png = base64.b64decode(data, validate=True)
    assert png.startswith(PNG_SIGNATURE)
    return png


def _residuals(seed=0):
    rng = np.random.default_rng(seed)
    return [StationResidual(g, s, rng.uniform((0, 0), IMAGE_SIZE, (20, 2)),
                            rng.normal(0, 0.1, (20, 2)), 0.1 + 0.01 * s, 0.05, True)
            for g in range(2) for s in range(3)]


def test_every_residual_figure_is_a_png():
    residuals = _residuals()
    for uri in (figures.plot_residual_bars(residuals),
                figures.plot_quiver(residuals, IMAGE_SIZE),
                figures.plot_coverage(residuals, IMAGE_SIZE)):
        _png(uri)


def test_screening_and_histogram_figures_are_pngs():
    verdicts = [GroupVerdict(0, True, (10.0, 10.0), (10.01, 9.99), ((9.9, 10.1),) * 2, ""),
                GroupVerdict(1, False, (10.0, 10.0), None, (), "board not found")]
    _png(figures.plot_screening(verdicts, 0.036))
    rng = np.random.default_rng(1)
    _png(figures.plot_plane_histogram({"bm": rng.normal(0, 0.3, 36),
                                       "lm": rng.normal(0, 0.4, 36)}))


def test_the_same_data_draws_the_same_bytes():
    # No timestamp or software name in the PNG: pages can be compared byte for byte.
    assert _png(figures.plot_residual_bars(_residuals())) == \
        _png(figures.plot_residual_bars(_residuals()))


def test_a_second_process_draws_the_bytes_this_one_draws():
    residuals = _residuals()
    with figures.FigureProcess(workers=2) as drawing:
        assert drawing.active
        drawing.submit("residuals", figures.residual_figures, residuals, IMAGE_SIZE)
        drawn = drawing.results()
    assert drawn == {"residuals": figures.residual_figures(residuals, IMAGE_SIZE)}


def test_a_section_whose_drawing_fails_is_left_to_the_page():
    # The page draws it again and raises there, in the first process, with its traceback.
    with figures.FigureProcess(workers=2) as drawing:
        drawing.submit("broken", int, "not a number")
        drawing.submit("screening", figures.screening_figures, [], 0.036)
        assert set(drawing.results()) == {"screening"}


def test_one_worker_draws_nothing_beside_the_collection():
    with figures.FigureProcess(workers=1) as drawing:
        assert not drawing.active
        drawing.submit("residuals", figures.residual_figures, _residuals(), IMAGE_SIZE)
        assert drawing.results() == {}


def test_the_second_process_leaves_ctrl_c_to_the_first():
    # Ctrl-C reaches both; only the first may answer it (mmv.cli's one line, no traceback).
    import signal

    before = signal.getsignal(signal.SIGINT)
    with figures.FigureProcess(workers=2) as drawing:
        drawing.submit("sigint", signal.getsignal, signal.SIGINT)
        assert drawing.results() == {"sigint": signal.SIG_IGN}
    assert signal.getsignal(signal.SIGINT) == before
