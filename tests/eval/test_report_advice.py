"""The report's advice and verdict, on hand-made outcomes and screenings."""

import numpy as np

from mmv.calibration.crossval import LeaveOneOut
from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.calibration.handeye import GroupVerdict
from mmv.dataset import load_dataset
from mmv.eval.report import MethodOutcome
from mmv.eval.report_advice import FEW_GROUPS, RESIDUAL_WARN_PX, advise, verdict
from mmv.eval.report_residuals import StationResidual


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
    advice = advise(dataset, None, _screening(4, 2), float("nan"), float("nan"),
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
    advice = advise(dataset, None, _screening(FEW_GROUPS, FEW_GROUPS), float("nan"),
                    float("nan"), [_residual(0, 0, 0.2)])
    assert {a.topic: a.level for a in advice} == {"Motion angles": "ok", "Groups": "ok"}
