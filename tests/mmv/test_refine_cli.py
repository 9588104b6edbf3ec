"""``mmv calibrate --method refine`` and ``--cross-validate`` (issue 5), through the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.formats.records import pose_from_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("refine") / "session"
    simulate_session(SimConfig(groups=4, measure_triples=0, seed=3), out)
    return out


def _calibrate(args: list[str]) -> tuple[int, str]:
    result = CliRunner().invoke(main, ["calibrate", *args])
    return result.exit_code, result.output


def test_refine_writes_the_new_fields_and_keeps_the_old(rendered: Path, tmp_path: Path):
    out = tmp_path / "c.json"
    code, text = _calibrate([str(rendered), "-o", str(out), "--method", "refine"])
    assert code == 0, text
    assert "corner noise estimated" in text
    # Every sigma says what it is of.
    assert "rotation: 1-sigma of the rotation vector per axis (R = Exp(w) R_hat, w in end), " \
        "deg [" in text
    assert "translation: 1-sigma per axis, mm [" in text
    cal = json.loads(out.read_text())
    for key in ("format", "method", "hand_eye", "camera", "groups", "used_groups"):
        assert key in cal
    assert cal["method"] == "refine"
    assert np.array(cal["hand_eye_covariance"]).shape == (6, 6)
    assert len(cal["hand_eye_sigma"]["rotation_deg"]) == 3
    assert cal["hand_eye_sigma_meaning"].startswith(
        "1-sigma per axis: rotation_deg of the rotation vector w (R = Exp(w) R_hat, w in the "
        "end frame)")
    assert "in the end frame" in cal["hand_eye_covariance_parametrisation"]
    assert len(cal["hand_eye_sigma"]["translation_mm"]) == 3
    assert 0 < cal["corner_sigma_px"] < 0.2
    assert cal["start_method"] in ("bm", "lm", "park")
    assert cal["rejections"] == []
    station = cal["groups"][0]["stations"][1]
    assert {"pnp_rms_px", "residual_rms_px", "corrected_angles"} <= set(station)
    truth = json.loads((rendered / "truth.json").read_text())
    X, X_true = pose_from_json(cal["hand_eye"]), pose_from_json(truth["hand_eye"])
    # Rendered and detected corners, 4 groups: within 6 predicted sigma (mm).
    sigma_t = np.linalg.norm(cal["hand_eye_sigma"]["translation_mm"])
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < 6 * sigma_t


def test_cross_validate_reports_every_fold(rendered: Path, tmp_path: Path):
    out = tmp_path / "c.json"
    code, text = _calibrate([str(rendered), "-o", str(out), "--method", "refine",
                             "--cross-validate", "2"])
    assert code == 0, text
    assert "fold 0: groups 0, 2" in text and "fold 1: groups 1, 3" in text
    cv = json.loads(out.read_text())["cross_validation"]
    assert [f["held_out_groups"] for f in cv["folds"]] == [[0, 2], [1, 3]]
    assert all(0 < f["prediction_rms_px"] < 1.0 for f in cv["folds"])
    assert len(cv["jackknife_sigma"]["rotation_deg"]) == 3


def test_cross_validate_needs_refine(rendered: Path, tmp_path: Path):
    code, text = _calibrate([str(rendered), "-o", str(tmp_path / "c.json"), "--method", "bm",
                             "--cross-validate", "2"])
    assert code == 2
    assert "--cross-validate needs --method refine" in text


def test_cross_validate_more_folds_than_groups(rendered: Path, tmp_path: Path):
    code, text = _calibrate([str(rendered), "-o", str(tmp_path / "c.json"), "--method",
                             "refine", "--cross-validate", "9"])
    assert code == 2
    assert "mmv: error: --cross-validate 9: cross-validation needs 2 <= k <= the 4 groups" in text


def test_refine_on_board_poses_only_names_its_fallback_first(tmp_path: Path):
    simulate_session(SimConfig(groups=3, poses_only=True, measure_triples=0, seed=1),
                     tmp_path / "poses")
    code, text = _calibrate([str(tmp_path / "poses"), "-o", str(tmp_path / "c.json"),
                             "--method", "refine"])
    assert code == 0, text
    assert "board poses only" in text.splitlines()[0] and "park" in text.splitlines()[0]
    assert json.loads((tmp_path / "c.json").read_text())["method"] == "park"


def test_refine_as_a_real_subprocess(rendered: Path, tmp_path: Path):
    out = tmp_path / "c.json"
    mmv = Path(sys.executable).with_name("mmv")
    proc = subprocess.run([str(mmv), "calibrate", str(rendered), "-o", str(out), "--method",
                           "refine"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["method"] == "refine"


ARM = Path(__file__).resolve().parents[2] / "data" / "regression_arm"


def test_leave_one_out_predicts_every_station_with_any_method(tmp_path: Path):
    out = tmp_path / "park.json"
    code, text = _calibrate([str(ARM), "-o", str(out), "--method", "park", "--leave-one-out"])
    assert code == 0, text
    assert "Leave-one-station-out prediction" in text
    loo = json.loads(out.read_text())["leave_one_out"]
    assert loo["method"] == "park" and len(loo["stations"]) == 12
    rms = np.array([s["prediction_rms_px"] for s in loo["stations"]])
    n = np.array([s["n_corners"] for s in loo["stations"]])
    # The whole figure is the RMS over every held-out corner.
    assert loo["rms_px"] == pytest.approx(np.sqrt(np.sum(n * rms**2) / n.sum()), rel=1e-9)
    assert 0.05 < loo["rms_px"] < 2.0


def test_cross_validate_on_an_end_pose_dataset_also_leaves_one_station_out(tmp_path: Path):
    out = tmp_path / "refine.json"
    code, text = _calibrate([str(ARM), "-o", str(out), "--cross-validate", "4"])
    assert code == 0, text
    cal = json.loads(out.read_text())
    assert len(cal["cross_validation"]["folds"]) == 4
    assert cal["leave_one_out"]["method"] == "refine"
    # More folds than groups: only the leave-one-station-out prediction, no error.
    code, text = _calibrate([str(ARM), "-o", str(out), "--cross-validate", "9"])
    assert code == 0, text
    cal = json.loads(out.read_text())
    assert "cross_validation" not in cal and len(cal["leave_one_out"]["stations"]) == 12
