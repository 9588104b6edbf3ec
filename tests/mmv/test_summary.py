"""The terminal summary formats whatever it is given; it never raises on a solver's output."""

import numpy as np

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.summary import format_comparison, format_pose

X = homogeneous(matrix_from_rotvec([0.1, -0.2, 0.3]), [10.0, -20.0, 30.0])


def _rot(axis: int, deg: float) -> np.ndarray:
    v = np.zeros(3)
    v[axis] = np.radians(deg)
    return matrix_from_rotvec(v)


def test_format_pose_of_a_rotation_gives_its_angles():
    lines = format_pose(X)
    label = "  roll/pitch/yaw (URDF fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll)), deg = ["
    assert lines[-1].startswith(label)
    assert "t_mm = [+10.0000, -20.0000, +30.0000]" in lines[3]
    # The printed angles are what the label says: URDF's fixed-axis roll, pitch, yaw.
    roll, pitch, yaw = (float(v) for v in lines[-1][len(label):-1].split(","))
    R = _rot(2, yaw) @ _rot(1, pitch) @ _rot(0, roll)
    assert np.abs(R - X[:3, :3]).max() < 1e-5  # printed to 4 decimals of a degree


def test_format_comparison_names_the_frames():
    text = format_comparison(X, X, "park", ("base", "camera"))
    assert text.splitlines()[0] == ("X = T_base_cam: parent frame base, child frame camera "
                                    "(camera coordinates into base)")
    assert "mm, in base)" in text


def test_format_pose_of_a_reflection_or_nan_prints_instead_of_raising():
    reflected = X @ np.diag([-1.0, 1.0, 1.0, 1.0])
    assert format_pose(reflected)[-1] == "  roll/pitch/yaw: none, R is a reflection (det -1)"
    nan = np.full((4, 4), np.nan)
    lines = format_pose(nan)
    assert lines[-1] == "  roll/pitch/yaw: none, R is not finite (NaN or inf)"
    assert "nan" in lines[0]


def test_format_comparison_against_a_reflected_truth():
    text = format_comparison(X, X @ np.diag([1.0, 1.0, -1.0, 1.0]), "park")
    assert "Error: rotation none (not both rotations), translation 0.000 mm" in text
    assert "Error: rotation 0.0000 deg" in format_comparison(X, X, "park")


def test_a_robots_screening_is_a_table_of_motions_and_its_delta_says_where_it_is_from(tmp_path):
    import json
    import shutil
    from pathlib import Path

    from click.testing import CliRunner

    from mmv.cli import main

    data = tmp_path / "arm"
    shutil.copytree(Path(__file__).parents[2] / "data/regression_arm", data)
    manifest = json.loads((data / "dataset.json").read_text())
    # A precision far below the robot's real noise: the paper's interval would drop every
    # group; the motions' spread widens it.
    manifest["platform"]["rotation_precision_deg"] = 0.001
    (data / "dataset.json").write_text(json.dumps(manifest))
    result = CliRunner().invoke(main, ["calibrate", str(data), "--method", "bm",
                                       "-o", str(tmp_path / "cal.json")])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    screening = next(i for i, line in enumerate(lines) if line.startswith("Screening:"))
    assert "the motions' spread" in lines[screening]
    assert "wider than the declared rotation precision 0.001 deg" in lines[screening]
    rows = lines[screening + 2:screening + 10]
    assert len(rows) == 8 and all(len(r) <= 80 for r in rows)
    assert [r.split()[1] for r in rows[:2]] == ["0->1", "1->2"]
    assert lines[screening + 10] == "  4 of 4 groups pass the screening"


def test_the_robots_figures_are_tried_smaller_and_larger_and_a_decisive_one_is_said():
    from pathlib import Path

    from mmv.formats.dataset import load_dataset
    from mmv.session import PriorSensitivity, calibrate_dataset
    from mmv.summary import format_prior_sensitivity

    data = Path(__file__).parents[2] / "data"
    arm = calibrate_dataset(load_dataset(data / "regression_arm"))
    ps = arm.prior_sensitivity
    assert ps is not None and not ps.failure and ps.factor == 5.0
    # Twelve stations over the roll circle fix the split: the figures hardly move X.
    assert max(ps.rotation_deg) < ps.sigma_rotation_deg and not ps.decisive
    assert "within its 1-sigma" in format_prior_sensitivity(ps)[0]
    pan_tilt = calibrate_dataset(load_dataset(data / "regression"))
    assert pan_tilt.prior_sensitivity is None
    decisive = PriorSensitivity(5.0, (0.3, 0.1), (0.5, 2.0), 0.1, 1.0)
    line = format_prior_sensitivity(decisive)[0]
    assert decisive.decisive and "more than its 1-sigma (0.100 deg, 1.00 mm)" in line
    assert "--rotation-precision-deg" in line
