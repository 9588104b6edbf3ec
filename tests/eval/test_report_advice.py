"""The report's advice and verdict, on hand-made outcomes and screenings."""

import json

import numpy as np
import pytest

from mmv.calibration.crossval import LeaveOneOut
from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.calibration.results import GroupVerdict
from mmv.eval.report_advice import (
    FEW_GROUPS,
    FEW_MOTIONS,
    RESIDUAL_WARN_PX,
    SMALL_MOTION_DEG,
    advise,
    verdict,
)
from mmv.eval.report_data import MethodOutcome, MotionCheck, StationResidual
from mmv.formats.dataset import load_dataset
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


def _outcome(method, angle_deg=0.0, sigma=None):
    X = homogeneous(matrix_from_rotvec([0.0, 0.0, np.radians(angle_deg)]), np.zeros(3))
    s = None if sigma is None else np.full(3, sigma)
    return MethodOutcome(method, X, (0, 1, 2, 3), s, s, "", 0.0)


def test_the_verdict_rests_on_the_chosen_methods_own_uncertainty():
    refine = _outcome("refine", sigma=0.02)
    off = [_outcome("bm", 1.0), _outcome("lm", 1.2), _outcome("park", 0.9)]
    # Methods a degree away do not condemn a result whose own sigma is small ...
    level, line = verdict(refine, [refine] + off, [], None, 4)
    assert level == "ok" and "1 sigma 0.020 deg" in line
    # ... but they do when the chosen method has no uncertainty of its own,
    park = _outcome("park")
    level, line = verdict(park, [park] + off, [], None, 4)
    assert level == "warn" and "no uncertainty of its own" in line
    # its own sigma can, and so can a better held-out prediction by another method.
    loose = _outcome("refine", sigma=0.5)
    assert verdict(loose, [loose], [], None, 4)[0] == "warn"
    nan3 = np.full(3, np.nan)
    loo = {"refine": LeaveOneOut((), 2.0, nan3, nan3), "park": LeaveOneOut((), 1.0, nan3, nan3)}
    level, line = verdict(refine, [refine] + off, [], None, 4, loo)
    assert level == "warn" and "park predicts held-out stations better" in line


def test_a_failed_method_is_a_bad_verdict_with_its_reason():
    failed = MethodOutcome("bm", None, (), None, None, "no group kept", 0.0)
    assert verdict(failed, [failed], [], None, 4) == ("bad", "No result: bm failed "
                                                              "(no group kept).")


def _screening(n, kept, angle_deg=10.0):
    return [GroupVerdict(i, i < kept, (angle_deg, angle_deg), (angle_deg, angle_deg),
                         ((angle_deg - 0.1, angle_deg + 0.1),) * 2, "") for i in range(n)]


def _residual(group, station, rms_px):
    return StationResidual(group, station, np.zeros((4, 2)), np.zeros((4, 2)), rms_px, 0.1,
                           True)


def test_advice_counts_groups_and_names_the_worst_station(poses_session):
    dataset = load_dataset(poses_session)
    advice = advise(dataset, None, _screening(4, 2), [], float("nan"),
                    [_residual(0, 0, 0.2), _residual(1, 2, RESIDUAL_WARN_PX + 0.5)])
    by_topic = {a.topic: a for a in advice}
    # No camera and no distance: no distance rule, but the motions and the groups still speak.
    assert "Board distance" not in by_topic
    assert by_topic["Motion angles"].level == "ok"
    groups = by_topic["Groups"]
    assert groups.level == "warn" and f"capture {FEW_GROUPS - 4} more" in groups.text
    assert "Only 2 of 4 groups pass" in groups.text
    residuals = by_topic["Residuals"]
    assert residuals.level == "warn" and "Group 1 station 2" in residuals.text


def test_enough_groups_and_small_residuals_give_no_warning(poses_session):
    dataset = load_dataset(poses_session)
    advice = advise(dataset, None, _screening(FEW_GROUPS, FEW_GROUPS), [], float("nan"),
                    [_residual(0, 0, 0.2)])
    assert {a.topic: a.level for a in advice} == {"Motion angles": "ok", "Groups": "ok"}


@pytest.fixture(scope="module")
def arm_dataset(tmp_path_factory):
    """An arm's stations (end poses), one group of six: the words and counts of an arm."""
    out = tmp_path_factory.mktemp("arm") / "s"
    simulate_session(SimConfig(groups=2, arm=True, poses_only=True, measure_triples=0, seed=8),
                     out)
    raw = json.loads((out / "dataset.json").read_text())
    raw["groups"] = [{"stations": [s for g in raw["groups"] for s in g["stations"]]}]
    (out / "dataset.json").write_text(json.dumps(raw))
    return load_dataset(out)


def _arm_motions(angles_deg, refused=()):
    """Motions between consecutive stations of group 0, station ``refused`` not seen."""
    out = []
    for k, a in enumerate(angles_deg, 1):
        views = (k - 1 not in refused, k not in refused)
        b = a + 0.01 if all(views) else float("nan")
        out.append(MotionCheck(0, (k - 1, k), a, b, (a - 0.12, a + 0.12), views,
                               "" if all(views) else "station: board not found"))
    return out


ARM_WORDS = ("encoder", "pitch", "yaw", "the paper captures", "more groups")


def test_an_arm_gets_arm_words_and_its_own_numbers(arm_dataset):
    # One group of six stations, the fourth refused: three motions with both views.
    motions = _arm_motions([40.0, 55.0, 70.0, 35.0, 90.0], refused=(3,))
    verdicts = [GroupVerdict(0, False, tuple(m.theta_A_deg for m in motions), None, (),
                             "station 3: board not found")]
    advice = advise(arm_dataset, None, verdicts, [300.0, 360.0, 430.0], float("nan"),
                    [_residual(0, 2, RESIDUAL_WARN_PX + 0.3)], motions)
    by_topic = {a.topic: a for a in advice}
    text = " ".join(a.text for a in advice)
    for word in ARM_WORDS:
        assert word not in text
    # The real distance, said as it is: nearer than the paper's range, not "within" it.
    board = by_topic["Board distance"]
    assert board.level == "ok" and "0.30-0.43 m (median 0.36 m)" in board.text
    assert "nearer than the paper's 0.5-0.7 m" in board.text and "within" not in board.text
    assert by_topic["Motion angles"].level == "ok"
    assert "turn 35.0-90.0 deg" in by_topic["Motion angles"].text
    stations = by_topic["Stations"]
    assert stations.level == "warn" and "Groups" not in by_topic
    assert "5 of 6 stations have the board in view, giving 3 motions" in stations.text
    assert f"add {FEW_MOTIONS - 3} more stations" in stations.text
    assert "from its end pose" in by_topic["Residuals"].text


def test_an_arms_small_motions_and_far_board_are_told_in_arm_words(arm_dataset):
    motions = _arm_motions([4.0, 6.0] + [20.0] * FEW_MOTIONS)
    verdicts = [GroupVerdict(0, True, tuple(m.theta_A_deg for m in motions),
                             tuple(m.theta_B_deg for m in motions), (), "")]
    advice = advise(arm_dataset, None, verdicts, [900.0, 950.0, 1000.0], float("nan"), [],
                    motions)
    by_topic = {a.topic: a for a in advice}
    board = by_topic["Board distance"]
    assert board.level == "warn" and "0.90-1.00 m (median 0.95 m)" in board.text
    assert "Move the board closer" in board.text and "robot's pose errors" in board.text
    motion = by_topic["Motion angles"]
    assert motion.level == "warn" and "turn 4.0-20.0 deg" in motion.text
    assert f"uses {SMALL_MOTION_DEG:g} deg" in motion.text and "tilting the view" in motion.text
    assert by_topic["Stations"].level == "ok"
    text = " ".join(a.text for a in advice)
    for word in ARM_WORDS:
        assert word not in text


def test_a_pan_tilt_board_within_the_range_is_said_so(poses_session):
    dataset = load_dataset(poses_session)
    advice = advise(dataset, None, _screening(FEW_GROUPS, FEW_GROUPS), [590.0, 600.0, 610.0],
                    float("nan"), [])
    board = {a.topic: a for a in advice}["Board distance"]
    assert board.level == "ok"
    assert board.text == ("The board is 0.59-0.61 m (median 0.60 m) from the camera, within "
                          "the paper's 0.5-0.7 m working range.")


def test_an_arms_interval_is_the_one_its_screening_used(arm_dataset):
    # The motions' spread widened delta to 0.3 deg: the advice quotes that interval, not the
    # declared precision's.
    motions = _arm_motions([20.0] * FEW_MOTIONS)
    intervals = tuple((m.theta_A_deg - 0.6, m.theta_A_deg + 0.6) for m in motions)
    verdicts = [GroupVerdict(0, False, tuple(m.theta_A_deg for m in motions),
                             tuple(m.theta_B_deg for m in motions), intervals, "")]
    advice = advise(arm_dataset, None, verdicts, [400.0], float("nan"), [], motions)
    text = {a.topic: a for a in advice}["Stations"].text
    assert "theta_A +- 0.600 deg" in text and "each run of two or more motions" in text
