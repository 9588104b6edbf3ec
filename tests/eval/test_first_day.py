"""The first-day run's pieces: a step's status and warnings, and the reference it writes."""

from pathlib import Path

import numpy as np

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.eval.first_day import run, write_visp_pose
from mmv.formats.importer import read_reference

DATA = Path(__file__).parents[2] / "data"


def test_the_reference_is_read_back_as_written(tmp_path):
    X = homogeneous(matrix_from_rotvec([0.1, -0.2, 0.3]), [-36.0, -59.0, 30.0])
    ref = read_reference(write_visp_pose(tmp_path / "eMc.yaml", X), "m", "row-major")
    np.testing.assert_allclose(ref.X, X, atol=1e-9)


def test_a_step_gives_its_status_and_error(tmp_path):
    ok = run(["calibrate", str(DATA / "regression_arm"), "--method", "park", "-o",
              str(tmp_path / "c.json"), "-q"])
    assert ok.status == 0 and not ok.error
    bad = run(["export", str(tmp_path / "missing.json"), "--format", "matrix"])
    assert bad.status == 2 and bad.error.startswith("mmv: error:")
