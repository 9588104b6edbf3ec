"""Plausible mistakes that used to give exit 0 and a wrong X without a word (issue 24, part 6):
each is now a warning (or a refusal) that names the mistake, in the summary and in
calibration.json's ``warnings``."""

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from mmv.cli import main

DATA = Path(__file__).parents[2] / "data"


def _edited(tmp_path, name, edit):
    folder = tmp_path / "d"
    shutil.copytree(DATA / name, folder)
    manifest = json.loads((folder / "dataset.json").read_text())
    edit(manifest)
    (folder / "dataset.json").write_text(json.dumps(manifest))
    return folder


def _poses(manifest, f):
    for g in manifest["groups"]:
        for s in g["stations"]:
            f(s["end_pose"] if "end_pose" in s else s)


def _metres_read_as_mm(m):
    _poses(m, lambda p: p.update(t_mm=[v / 1000 for v in p["t_mm"]]))


def _square_ten_percent_large(m):
    m["board"]["square_mm"] *= 1.1


def _pitch_sign_flipped(m):
    _poses(m, lambda s: s.update(pitch_deg=-s["pitch_deg"]))


@pytest.mark.parametrize("name,edit,words", [
    ("regression_arm", _metres_read_as_mm, "--units m"),
    ("regression_arm", _square_ten_percent_large, "--square-mm"),
    ("regression", _pitch_sign_flipped, "encoders' signs"),
])
def test_a_plausible_mistake_is_named_in_the_summary_and_the_file(tmp_path, name, edit, words):
    folder = _edited(tmp_path, name, edit)
    out = tmp_path / "cal.json"
    result = CliRunner().invoke(main, ["calibrate", str(folder), "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    warnings = [x for x in result.output.splitlines() if x.startswith("mmv: warning:")]
    assert any(words in w for w in warnings), result.output
    assert any(words in w for w in json.loads(out.read_text())["warnings"])


def test_the_untouched_sets_carry_no_warning(tmp_path):
    for name in ("regression_arm", "regression"):
        out = tmp_path / f"{name}.json"
        result = CliRunner().invoke(main, ["calibrate", str(DATA / name), "-o", str(out), "-q"])
        assert result.exit_code == 0 and "mmv: warning" not in result.output, result.output
        assert "warnings" not in json.loads(out.read_text())


def test_a_refusal_names_the_likely_cause(tmp_path):
    def transposed(m):
        _poses(m, lambda p: p.update(R=[list(r) for r in zip(*p["R"])]))

    folder = _edited(tmp_path, "regression_arm", transposed)
    result = CliRunner().invoke(main, ["calibrate", str(folder), "-o", str(tmp_path / "c.json"),
                                       "--method", "park"])
    assert result.exit_code == 2
    assert "the likely cause" in result.output and "transposed" in result.output


def test_the_reports_verdict_rests_on_the_named_mistake(tmp_path):
    folder = _edited(tmp_path, "regression_arm", _square_ten_percent_large)
    page = tmp_path / "r.html"
    result = CliRunner().invoke(main, ["report", str(folder), "-o", str(page), "--methods",
                                       "park", "-q"])
    assert result.exit_code == 0, result.output
    text = page.read_text()
    assert "Do not trust it: the camera moves 1.09x" in text and "--square-mm" in text


def test_another_cameras_intrinsics_are_a_refusal_that_names_them(tmp_path):
    def other_camera(m):
        m["camera"].update(K=[[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]],
                           dist=[0.1, 0, 0, 0, 0])

    folder = _edited(tmp_path, "regression", other_camera)
    result = CliRunner().invoke(main, ["calibrate", str(folder), "-o", str(tmp_path / "c.json")])
    assert result.exit_code == 2
    assert "the likely cause" in result.output and "another camera's" in result.output
