"""calibration.json through one module: what calibrate writes, load_calibration reads typed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mmv.errors import InputError
from mmv.formats.calibration_file import calibration_json, load_calibration
from mmv.formats.files import write_json_atomic
from mmv.session import calibrate_dataset

DATA = Path(__file__).resolve().parents[3] / "data"


@pytest.fixture(scope="module")
def refine_run():
    from mmv.formats.dataset import load_dataset

    dataset = load_dataset(DATA / "regression")
    return dataset, calibrate_dataset(dataset, "refine", workers=1)


@pytest.fixture()
def written(refine_run, tmp_path) -> Path:
    dataset, run = refine_run
    path = tmp_path / "calibration.json"
    write_json_atomic(path, calibration_json(run, dataset.notes, dataset.setup))
    return path


def test_a_refine_calibration_round_trips(refine_run, written):
    _, run = refine_run
    cal = load_calibration(written)
    ref = run.refinement
    assert cal.method == "refine" and cal.setup == "eye_in_hand"
    assert cal.hand_eye_frames == ("end", "camera")
    np.testing.assert_allclose(cal.X, run.result.X, atol=1e-12)
    np.testing.assert_allclose(cal.covariance, ref.covariance, rtol=1e-12)
    np.testing.assert_allclose(cal.sigma_rotation_deg, ref.sigma_rotation_deg, rtol=1e-12)
    np.testing.assert_allclose(cal.sigma_translation_mm, ref.sigma_translation_mm, rtol=1e-12)
    assert cal.corner_sigma_px == pytest.approx(ref.corner_sigma_px, rel=1e-12)
    assert cal.used_groups == run.result.used_groups
    np.testing.assert_allclose(cal.camera.K, run.camera.K, atol=1e-12)
    np.testing.assert_allclose(cal.camera.dist, run.camera.dist, atol=1e-12)


def test_a_pose_method_has_no_uncertainty(tmp_path):
    from mmv.formats.dataset import load_dataset

    dataset = load_dataset(DATA / "regression")
    run = calibrate_dataset(dataset, "park", workers=1)
    path = tmp_path / "park.json"
    write_json_atomic(path, calibration_json(run, (), dataset.setup))
    cal = load_calibration(path)
    assert cal.covariance is None and cal.sigma_rotation_deg is None
    assert cal.corner_sigma_px is None


@pytest.mark.parametrize("field,value,match", [
    ("hand_eye_covariance", "big", "hand_eye_covariance: must be numbers"),
    ("hand_eye_covariance", [[1.0] * 5] * 6, "hand_eye_covariance: must be finite numbers"),
    ("hand_eye_covariance", [[float("nan")] * 6] * 6, "must be finite numbers"),
    ("hand_eye_covariance", (-np.eye(6)).tolist(), "positive semi-definite"),
    ("corner_sigma_px", float("inf"), "corner_sigma_px: must be finite"),
    ("used_groups", 3, "used_groups: must be"),
    ("used_groups", ["a"], "used_groups: must be a list of group indices"),
    ("hand_eye_sigma", {"rotation_deg": "x", "translation_mm": [0, 0, 0]},
     "hand_eye_sigma.rotation_deg: must be numbers"),
    ("hand_eye_sigma", {"rotation_deg": [-1, 0, 0]}, "a sigma must be >= 0"),
])
def test_a_malformed_optional_field_is_named(written, field, value, match):
    raw = json.loads(written.read_text())
    raw[field] = value
    written.write_text(json.dumps(raw))
    with pytest.raises(InputError, match=match):
        load_calibration(written)
