"""The prior-figure benchmark: a row per figure, on any arm dataset; a clear exit without data."""

import json
import shutil
from pathlib import Path

import numpy as np

from mmv.eval.bench_prior import main, row
from mmv.formats.records import pose_from_json

ARM = Path(__file__).parents[2] / "data" / "regression_arm"


def test_a_row_sets_the_figure_and_measures_x_and_its_prediction(tmp_path):
    data = tmp_path / "arm"
    shutil.copytree(ARM, data)
    truth = pose_from_json(json.loads((ARM / "truth.json").read_text())["hand_eye"])
    r = row(data, 0.2, truth)
    assert json.loads((data / "dataset.json").read_text())["platform"][
        "rotation_precision_deg"] == 0.2
    assert r["figure_deg"] == 0.2 and 0 < r["robot_rotation_deg"] < 1.0
    assert r["vs_visp_deg"] < 0.2 and r["vs_visp_mm"] < 2.0
    assert np.isfinite(r["loo_px"]) and 0 < r["loo_px"] < 2.0


def test_a_missing_real_set_is_one_line_and_exit_1(tmp_path, capsys):
    assert main(["--real", str(tmp_path / "nowhere")]) == 1
    assert "real set not found" in capsys.readouterr().err
