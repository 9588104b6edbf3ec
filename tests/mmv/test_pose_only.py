"""Datasets of board poses detected elsewhere: no images, maybe no camera (issue 10, part 6)."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.geometry import rotation_error_rad
from mmv.cli import main
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.records import pose_from_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


@pytest.fixture(scope="module")
def poses(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("poses") / "session"
    simulate_session(SimConfig(groups=5, poses_only=True, measure_triples=0, seed=4), out)
    manifest = json.loads((out / "dataset.json").read_text())
    del manifest["camera"]
    (out / "dataset.json").write_text(json.dumps(manifest))
    return out


def test_a_dataset_of_board_poses_needs_no_camera(poses):
    assert load_dataset(poses).camera is None


def test_the_default_method_falls_back_to_park_and_says_so_first(poses, tmp_path):
    out = tmp_path / "cal.json"
    result = CliRunner().invoke(main, ["calibrate", str(poses), "-o", str(out)])
    assert result.exit_code == 0, result.output
    first = result.output.splitlines()[0]
    assert first.startswith("Note: refine needs detected corners") and "park" in first
    cal = json.loads(out.read_text())
    assert cal["method"] == "park" and cal["camera"] is None
    assert any("park" in n for n in cal["notes"])
    X = pose_from_json(cal["hand_eye"])
    X_true = pose_from_json(json.loads((poses / "truth.json").read_text())["hand_eye"])
    assert np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3])) < 1.0
    assert load_calibration(out).camera is None
    result = CliRunner().invoke(main, ["report", str(poses), "--calibration", str(out),
                                       "-o", str(tmp_path / "r.html")])
    assert result.exit_code == 0, result.output
    assert "none given (board poses only)" in (tmp_path / "r.html").read_text()


def test_cross_validation_needs_corners(poses, tmp_path):
    result = CliRunner().invoke(main, ["calibrate", str(poses), "-o", str(tmp_path / "c.json"),
                                       "--cross-validate", "2"])
    assert result.exit_code == 2 and "board poses only" in result.output


def test_measuring_without_any_camera_is_refused(poses, tmp_path):
    from mmv.errors import InputError
    from mmv.measure import check_camera

    out = tmp_path / "cal.json"
    CliRunner().invoke(main, ["calibrate", str(poses), "-o", str(out)])
    with pytest.raises(InputError, match="names no camera either"):
        check_camera(load_dataset(poses), load_calibration(out))
