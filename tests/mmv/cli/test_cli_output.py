"""Scriptable output: --json, -o -, -q, and progress as a bar on a terminal, lines elsewhere."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.cli.output import Output

DATA = Path(__file__).resolve().parents[3] / "data" / "regression"


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_in_a_pipe_is_one_whole_line_per_step():
    stream = io.StringIO()
    with Output(stream=stream).progress("cells") as progress:
        for done in range(4):
            progress(done, 3)
        progress(3, 3)  # a repeated step is not a new line
    assert stream.getvalue() == "cells 0/3\ncells 1/3\ncells 2/3\ncells 3/3\n"


def test_progress_on_a_terminal_is_a_bar():
    stream = _Terminal()
    with Output(stream=stream).progress("cells") as progress:
        for done in range(1, 4):
            progress(done, 3)
    text = stream.getvalue()
    # click's bar redraws itself in place: carriage returns, not a line per step.
    assert "\r" in text and "cells" in text and "100%" in text
    assert "cells 1/3\n" not in text


def test_quiet_prints_no_progress():
    stream = _Terminal()
    with Output(quiet=True, stream=stream).progress("cells") as progress:
        progress(1, 1)
    assert stream.getvalue() == ""


def test_simulate_progress_in_a_pipe_is_lines_on_stderr(tmp_path):
    r = _run("simulate", tmp_path / "s", "--groups", 1, "--measure", 0, "--seed", 1)
    assert r.exit_code == 0, r.output
    lines = r.stderr.splitlines()
    assert lines[0] == "rendering 1/3" and lines[-1] == "rendering 3/3"
    assert r.stdout.startswith("wrote ")
    quiet = _run("simulate", tmp_path / "q", "--groups", 1, "--measure", 0, "--seed", 1, "-q")
    assert quiet.exit_code == 0 and quiet.output == ""


@pytest.fixture(scope="module")
def poses(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("script") / "s"
    r = _run("simulate", root, "--groups", 3, "--poses-only", "--seed", 4)
    assert r.exit_code == 0, r.output
    return root


def test_calibrate_json_is_one_object_on_stdout_and_the_file(poses, tmp_path):
    out = tmp_path / "cal.json"
    r = _run("calibrate", poses, "-o", out, "--method", "park", "--json")
    assert r.exit_code == 0, r.output
    record = json.loads(r.stdout)
    assert record == json.loads(out.read_text())
    assert record["hand_eye"]["parent"] == "end" and record["hand_eye"]["child"] == "camera"
    # The human summary is still there, on stderr.
    assert "Hand-eye X = T_end_cam by park" in r.stderr and f"wrote {out}" in r.stderr


def test_calibrate_to_stdout_writes_no_file_named_dash(poses, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for extra in ([], ["--json"]):
        r = _run("calibrate", poses, "-o", "-", "--method", "park", *extra)
        assert r.exit_code == 0, r.output
        assert json.loads(r.stdout)["method"] == "park"  # one object, also with --json
        assert "Screening" in r.stderr
    assert not (tmp_path / "-").exists() and not (tmp_path / "calibration.json").exists()


def test_calibrate_quiet_prints_nothing_but_writes(poses, tmp_path):
    out = tmp_path / "cal.json"
    r = _run("calibrate", poses, "-o", out, "--method", "park", "-q")
    assert r.exit_code == 0 and r.output == ""
    assert out.exists()
    r = _run("calibrate", poses, "-o", out, "--method", "park", "-q", "--json")
    assert r.stderr == "" and json.loads(r.stdout)["method"] == "park"


def test_compare_json(poses, tmp_path):
    out = tmp_path / "cal.json"
    assert _run("calibrate", poses, "-o", out, "--method", "park", "-q").exit_code == 0
    r = _run("compare", out, poses / "truth.json", "--json")
    assert r.exit_code == 0, r.output
    record = json.loads(r.stdout)
    truth = json.loads((poses / "truth.json").read_text())["hand_eye"]
    assert np.allclose(record["truth"]["R"], truth["R"], atol=1e-12)
    assert record["truth"]["parent"] == "end"
    dt = np.subtract(record["estimate"]["t_mm"], truth["t_mm"])
    assert record["error"]["translation_mm_xyz"] == pytest.approx(dt.tolist(), abs=1e-12)
    assert record["error"]["translation_mm"] == pytest.approx(np.linalg.norm(dt), abs=1e-12)
    assert 0 < record["error"]["rotation_deg"] < 1
    assert "Error: rotation" in r.stderr
    r = _run("compare", out, poses / "truth.json", "--json", "-q")
    assert r.stderr == "" and json.loads(r.stdout) == record


def test_report_to_stdout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = _run("report", DATA, "-o", "-", "--methods", "park")
    assert r.exit_code == 0, r.output
    assert r.stdout.lstrip().startswith("<!DOCTYPE html>") and "wrote -" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_export_quiet(tmp_path):
    out = tmp_path / "x.yaml"
    r = _run("export", DATA / "reference" / "bm.json", "--format", "ros", "-o", out)
    assert r.exit_code == 0 and r.stderr == f"wrote {out}\n"
    r = _run("export", DATA / "reference" / "bm.json", "--format", "ros", "-o", out, "-q")
    assert r.exit_code == 0 and r.output == "" and out.exists()
