"""The report's measurement rows: a triple that cannot be triangulated is a row, not an error."""

from types import SimpleNamespace

import numpy as np

from mmv.errors import InputError
from mmv.eval import report_measure
from mmv.eval.report_data import MethodOutcome
from mmv.formats.dataset import load_dataset


def _outcomes():
    return [MethodOutcome("lm", np.eye(4), (0,), None, None, "", 0.0),
            MethodOutcome("bm", None, (), None, None, "no group kept", 0.0)]


def test_a_triple_seen_in_fewer_than_two_views_is_a_failed_row(poses_session):
    dataset = load_dataset(poses_session)
    seen = SimpleNamespace(q_px=np.zeros((4, 2)), failure="")
    lost = SimpleNamespace(q_px=None, failure="board not found in t0.png")
    rows = report_measure.measure_all(_outcomes(), ((seen, lost, lost),), None, dataset, None)
    # One row per successful method and triple; the failed method has none.
    assert [(r.method, r.triple, r.measurement) for r in rows] == [("lm", 0, None)]
    assert rows[0].failure == ("board found in fewer than two views: board not found in "
                               "t0.png; board not found in t0.png")
    assert np.isnan(rows[0].truth_rms_mm)


def test_boards_never_found_keep_the_report(poses_session, monkeypatch):
    from mmv import pipeline

    def never_found(*args):
        raise InputError("measure: the board was found in no image")

    monkeypatch.setattr(pipeline, "observe", never_found)
    dataset = load_dataset(poses_session)
    rows = report_measure.measure_methods(_outcomes(), "lm (file)", dataset, None, None, "sb",
                                          1, None)
    assert [(r.method, r.triple, r.failure) for r in rows] == \
        [("lm (file)", -1, "measure: the board was found in no image")]


def _grid(board):
    return board.corners_mm() + np.array([100.0, -50.0, 600.0])


def test_a_symmetric_boards_triple_is_compared_with_the_truth_in_its_own_order():
    # A triple's views fix an 8x6 board's corner order among themselves only: labelled a half
    # turn from the truth's, the same geometry once read as a 171 mm error.
    from mmv.calibration.boards import Board

    board = Board((8, 6), 30.0)
    truth = _grid(board)
    ids = np.arange(board.n_corners)
    turned = truth[::-1]  # corner i measured where the truth has corner N-1-i
    assert report_measure.truth_rms_mm(turned, ids, truth, board) < 1e-9
    shifted = truth + [0.0, 0.0, 0.5]
    assert abs(report_measure.truth_rms_mm(shifted[::-1], ids, truth, board) - 0.5) < 1e-9
    # A 9x6 board fixes its order by its pattern: no turn is forgiven.
    fixed = Board((9, 6), 30.0)
    truth = _grid(fixed)
    assert report_measure.truth_rms_mm(truth[::-1], np.arange(fixed.n_corners), truth,
                                       fixed) > 100.0


def test_a_square_board_is_forgiven_its_quarter_turns():
    from mmv.calibration.boards import Board

    board = Board((6, 6), 30.0)
    truth = _grid(board)
    ids = np.arange(board.n_corners)
    for perm in report_measure.symmetries(board):
        assert sorted(perm) == list(ids)
        assert report_measure.truth_rms_mm(truth[perm], ids, truth, board) < 1e-9
    assert len(report_measure.symmetries(board)) == 4
