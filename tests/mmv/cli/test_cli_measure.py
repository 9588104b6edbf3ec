"""``mmv measure`` through CliRunner (simulate -> calibrate -> measure) and one real process."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from mmv.cli import main


def invoke(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """A rendered session with two measure triples and its cm calibration from one group."""
    root = tmp_path_factory.mktemp("cli")
    simulated = invoke("simulate", root, "--groups", 1, "--measure", 2, "--distance", 700,
                       "--seed", 5)
    assert simulated.exit_code == 0, simulated.output
    calibrated = invoke("calibrate", root, "-o", root / "cal.json", "--method", "cm")
    assert calibrated.exit_code == 0, calibrated.output
    return root


def test_measure_json_and_stdout(session, tmp_path, monkeypatch):
    out = tmp_path / "m.json"
    result = invoke("measure", session, "--calibration", session / "cal.json", "-o", out,
                    "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["format"] == "mmv-measurement/1" and record == json.loads(out.read_text())
    assert "2 of 2 triples measured" in result.stderr
    monkeypatch.chdir(tmp_path)
    result = invoke("measure", session, "--calibration", session / "cal.json", "-o", "-", "-q")
    assert result.exit_code == 0 and result.stderr == ""
    assert len(json.loads(result.stdout)["triples"]) == 2
    assert not (tmp_path / "-").exists()


def test_measure_writes_file_ply_and_summary(session, tmp_path):
    pytest.importorskip("open3d")
    out, ply = tmp_path / "m.json", tmp_path / "m.ply"
    result = invoke("measure", session, "--calibration", session / "cal.json", "-o", out,
                    "--ply", ply)
    assert result.exit_code == 0, result.output
    for text in ("M_max_mm", "M_mean_mm", "D_max_mm", "D_mean_mm", "2 of 2 triples measured",
                 "Worst corners by reprojection RMS", "Worst corners by M", "corner detection",
                 f"wrote {out}", "(72 points)", "points in the base frame, mm"):
        assert text in result.output
    data = json.loads(out.read_text())
    assert data["format"] == "mmv-measurement/1" and data["frame"] == "base"
    assert [len(t["points_mm"]) for t in data["triples"]] == [36, 36]
    assert ply.stat().st_size > 0


def test_missing_calibration_file_exits_2(session, tmp_path):
    result = invoke("measure", session, "--calibration", tmp_path / "nope.json",
                    "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    assert "calibration file not found" in result.output
    assert "Traceback" not in result.output


def test_unknown_calibration_version_exits_2(session, tmp_path):
    cal = json.loads((session / "cal.json").read_text())
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(dict(cal, format="mmv-calibration/9")))
    result = invoke("measure", session, "--calibration", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    assert "unknown version 'mmv-calibration/9'" in result.output


def test_camera_mismatch_exits_2(session, tmp_path):
    cal = json.loads((session / "cal.json").read_text())
    cal["camera"]["K"][1][1] += 5.0
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(cal))
    result = invoke("measure", session, "--calibration", path, "-o", tmp_path / "m.json")
    assert result.exit_code == 2
    assert "camera.K differs" in result.output
    assert not (tmp_path / "m.json").exists()


def test_bad_ply_name_exits_2(session, tmp_path):
    result = invoke("measure", session, "--calibration", session / "cal.json",
                    "-o", tmp_path / "m.json", "--ply", tmp_path / "m.txt")
    assert result.exit_code == 2
    assert "must end in .ply" in result.output


def test_no_triple_measured_exits_2_with_the_reason_and_writes_nothing(session, tmp_path):
    # Every triple's views collapse onto one station: too close, whatever the calibration.
    root = tmp_path / "ds"
    shutil.copytree(session, root)
    manifest = json.loads((root / "dataset.json").read_text())
    for t in manifest["measure"]:
        t["stations"] = [dict(t["stations"][0]) for _ in range(3)]
    (root / "dataset.json").write_text(json.dumps(manifest))
    out = tmp_path / "m.json"
    out.write_text("an earlier measurement")
    result = invoke("measure", root, "--calibration", session / "cal.json", "-o", out)
    assert result.exit_code == 2
    assert "no measure triple" in result.stderr and "ray angle" in result.stderr
    assert out.read_text() == "an earlier measurement"


def test_real_process(session, tmp_path):
    out = tmp_path / "m.json"
    mmv = Path(sys.executable).with_name("mmv")
    proc = subprocess.run([str(mmv), "measure", str(session), "--calibration",
                           str(session / "cal.json"), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "2 of 2 triples measured" in proc.stdout
    assert json.loads(out.read_text())["format"] == "mmv-measurement/1"


def test_a_ply_without_open3d_is_one_line_before_any_work(session, tmp_path, monkeypatch):
    # Python 3.13 and newer install mmv without Open3D, which has no wheels for them.
    monkeypatch.setitem(sys.modules, "open3d", None)
    out, ply = tmp_path / "m.json", tmp_path / "m.ply"
    result = invoke("measure", session, "--calibration", session / "cal.json", "-o", out,
                    "--ply", ply)
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and "--ply needs Open3D" in result.stderr
    assert "leave the option out" in result.stderr and "triples" not in result.stderr
    assert not out.exists() and not ply.exists()
    # Without --ply, the same measurement runs.
    result = invoke("measure", session, "--calibration", session / "cal.json", "-o", out)
    assert result.exit_code == 0 and out.exists()


@pytest.mark.parametrize("ply", [False, True])
def test_open3d_is_loaded_only_for_the_ply(session, tmp_path, ply):
    # Importing Open3D (and scipy.spatial) took most of an `mmv measure` process (issue 14).
    # A real process each: CliRunner shares this one's imports.
    if ply:
        pytest.importorskip("open3d")
    args = ["measure", str(session), "--calibration", str(session / "cal.json"),
            "-o", str(tmp_path / "m.json")] + (["--ply", str(tmp_path / "m.ply")] if ply else [])
    code = ("import sys; from mmv.cli import main\n"
            "try:\n    main(sys.argv[1:])\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'open3d', 'scipy'}))")
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == ("['open3d']" if ply else "[]")


def test_the_ransac_default_is_the_metrics_one():
    """The CLI spells the default out so that `mmv --help` loads no numpy."""
    from mmv.calibration import metrics
    from mmv.cli import measure

    assert measure.DEFAULT_RANSAC_THRESHOLD_MM == metrics.DEFAULT_RANSAC_THRESHOLD_MM
