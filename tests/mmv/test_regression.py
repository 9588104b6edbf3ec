"""Replay `mmv calibrate` on the stored regression session and compare with the reference."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.geometry import rotation_error_rad
from mmv.cli import main
from mmv.results import X_from_json

DATA = Path(__file__).resolve().parents[2] / "data" / "regression"


@pytest.mark.parametrize("method", ["refine", "bm", "park"])
def test_calibrate_replays_the_reference(tmp_path, method):
    out = tmp_path / "calibration.json"
    result = CliRunner().invoke(main, ["calibrate", str(DATA), "-o", str(out),
                                       "--method", method])
    assert result.exit_code == 0, result.output
    got = json.loads(out.read_text())
    ref = json.loads((DATA / "reference" / f"{method}.json").read_text())
    assert got["format"] == ref["format"] == "mmv-calibration/1"
    assert got["method"] == method
    X, X_ref = X_from_json(got["hand_eye"]), X_from_json(ref["hand_eye"])
    # Same images, same detector: only a change of OpenCV may move the result, and not far.
    assert np.degrees(rotation_error_rad(X[:3, :3], X_ref[:3, :3])) < 0.005
    assert np.linalg.norm(X[:3, 3] - X_ref[:3, 3]) < 0.05
    assert [g["kept"] for g in got["groups"]] == [g["kept"] for g in ref["groups"]]
    for g, r in zip(got["groups"], ref["groups"]):
        np.testing.assert_allclose(g["theta_B_deg"], r["theta_B_deg"], atol=1e-3)
    # And against the truth it was simulated from (bm drops group 3 here).
    X_true = X_from_json(json.loads((DATA / "truth.json").read_text())["hand_eye"])
    assert np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3])) < 0.2
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < 2.0
