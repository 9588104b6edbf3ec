"""Replay `mmv calibrate` on the stored regression session and compare with the reference."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.geometry import rotation_error_rad
from mmv.cli import main
from mmv.formats.records import pose_from_json

DATA = Path(__file__).resolve().parents[2] / "data" / "regression"


@pytest.mark.parametrize("method", ["refine", "bm", "park"])
def test_calibrate_replays_the_reference(tmp_path, method):
    # The references were made with the sector-based detector, the default until the
    # saddle fit took its place; the default's own results are held to the truth below.
    out = tmp_path / "calibration.json"
    result = CliRunner().invoke(main, ["calibrate", str(DATA), "-o", str(out),
                                       "--method", method, "--detector", "sb"])
    assert result.exit_code == 0, result.output
    got = json.loads(out.read_text())
    ref = json.loads((DATA / "reference" / f"{method}.json").read_text())
    assert got["format"] == ref["format"] == "mmv-calibration/1"
    assert got["method"] == method
    X, X_ref = pose_from_json(got["hand_eye"]), pose_from_json(ref["hand_eye"])
    # Same images, same detector: only a change of OpenCV may move the result, and not far.
    assert np.degrees(rotation_error_rad(X[:3, :3], X_ref[:3, :3])) < 0.005
    assert np.linalg.norm(X[:3, 3] - X_ref[:3, 3]) < 0.05
    assert [g["kept"] for g in got["groups"]] == [g["kept"] for g in ref["groups"]]
    for g, r in zip(got["groups"], ref["groups"]):
        np.testing.assert_allclose(g["theta_B_deg"], r["theta_B_deg"], atol=1e-3)
    # And against the truth it was simulated from (bm drops group 3 here).
    X_true = pose_from_json(json.loads((DATA / "truth.json").read_text())["hand_eye"])
    assert np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3])) < 0.2
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < 2.0


@pytest.mark.parametrize("method,bound_deg,bound_mm", [
    # The saddle detector's results on this session (the sb references: 0.023, 0.029 and
    # 0.055 deg; 0.22, 0.44 and 0.62 mm).
    ("refine", 0.03, 0.3), ("bm", 0.12, 0.7), ("park", 0.12, 0.7),
])
def test_the_default_detector_keeps_the_groups_and_the_accuracy(tmp_path, method, bound_deg,
                                                                 bound_mm):
    out = tmp_path / "calibration.json"
    result = CliRunner().invoke(main, ["calibrate", str(DATA), "-o", str(out),
                                       "--method", method])
    assert result.exit_code == 0, result.output
    got = json.loads(out.read_text())
    ref = json.loads((DATA / "reference" / f"{method}.json").read_text())
    assert [g["kept"] for g in got["groups"]] == [g["kept"] for g in ref["groups"]]
    assert {s["detector"] for g in got["groups"] for s in g["stations"]} == {"saddle"}
    X_true = pose_from_json(json.loads((DATA / "truth.json").read_text())["hand_eye"])
    rot, trans = _errors(got, X_true)
    assert rot < bound_deg and trans < bound_mm


ARM = DATA.parent / "regression_arm"
CHARUCO = DATA.parent / "regression_charuco"


def _calibrate(tmp_path, dataset: Path, method: str) -> dict:
    out = tmp_path / f"{method}.json"
    result = CliRunner().invoke(main, ["calibrate", str(dataset), "-o", str(out),
                                       "--method", method])
    assert result.exit_code == 0, result.output
    return json.loads(out.read_text())


def _errors(got: dict, X_ref) -> tuple[float, float]:
    X = pose_from_json(got["hand_eye"])
    return (float(np.degrees(rotation_error_rad(X[:3, :3], X_ref[:3, :3]))),
            float(np.linalg.norm(X[:3, 3] - X_ref[:3, 3])))


@pytest.mark.parametrize("dataset,method,bound_deg,bound_mm", [
    # An arm over the whole roll circle with a symmetric 8x6 board (the motions fix its order).
    (ARM, "refine", 0.05, 1.5), (ARM, "park", 0.15, 2.5), (ARM, "bm", 0.15, 2.5),
    # A pan/tilt session with a ChArUco board, partly hidden in 40% of its views. Park takes
    # all 11 views with the board found (group 0 lacks one) and is fragile on the unit's 10
    # deg motions: 1.14 deg off the truth, and 0.5 to 1.8 deg with any one view left out.
    (CHARUCO, "refine", 0.2, 1.5), (CHARUCO, "park", 2.0, 15.0),
])
def test_arm_and_charuco_sessions_replay_their_reference(tmp_path, dataset, method, bound_deg,
                                                         bound_mm):
    got = _calibrate(tmp_path, dataset, method)
    ref = json.loads((dataset / "reference" / f"{method}.json").read_text())
    rot, trans = _errors(got, pose_from_json(ref["hand_eye"]))
    assert rot < 0.005 and trans < 0.05
    assert got["rejected_views"] == ref["rejected_views"]
    X_true = pose_from_json(json.loads((dataset / "truth.json").read_text())["hand_eye"])
    rot, trans = _errors(got, X_true)
    assert rot < bound_deg and trans < bound_mm


def test_a_charuco_view_with_too_few_corners_is_named_not_used(tmp_path):
    got = _calibrate(tmp_path, CHARUCO, "refine")
    refused = {v["where"]: v["reason"] for v in got["rejected_views"]}
    # One view of the session (data/README.md) shows too few corners.
    (where,) = refused
    assert "ChArUco corners" in refused[where]
    group, index = map(int, re.fullmatch(r"groups\[(\d+)\]\.stations\[(\d+)\]", where).groups())
    station = got["groups"][group]["stations"][index]
    assert station["board_found"] is False and "ChArUco" in station["failure"]


def test_a_charuco_measurement_carries_its_corner_ids(tmp_path):
    cal = _calibrate(tmp_path, CHARUCO, "refine")
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    out = tmp_path / "measurement.json"
    result = CliRunner().invoke(main, ["measure", str(CHARUCO), "--calibration",
                                       str(tmp_path / "cal.json"), "-o", str(out)])
    assert result.exit_code == 0, result.output
    triple = json.loads(out.read_text())["triples"][0]
    ids = triple["ids"]
    assert len(ids) == len(triple["points_mm"]) >= 6 and ids == sorted(ids)
    truth = np.array(json.loads((CHARUCO / "truth.json").read_text())["corners_base_mm"])
    # Monocular motion stereo is weak in depth (a few mm here, as for the chessboard
    # session), but each point must lie nearest the true corner of its own id.
    d = np.linalg.norm(np.array(triple["points_mm"])[:, None] - truth[None], axis=2)
    assert list(d.argmin(axis=1)) == ids
    assert triple["metrics"]["M_mean_mm"] < 2.0
