"""A disk that is really full (issue 24): a small tmpfs, filled, as the target of every command
that writes. Each ends with one ``mmv: error:`` line, leaves an existing target as it was and
nothing new behind. Needs a tmpfs mount (root, as on the project's machines); skipped with
the reason where the system refuses one (the seam-level faults of test_faults.py run
everywhere)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from mmv.cli import main

DATA = Path(__file__).parents[2] / "data"
ARM = DATA / "regression_arm"
SIZE = 256 * 1024
ROOM = 512  # bytes left free: less than any command's output


@pytest.fixture
def full(tmp_path):
    mount = tmp_path / "full"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a tmpfs mount needs root and mount(8)")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={SIZE}", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"this system refuses a tmpfs mount: {done.stderr.strip()}")
    try:
        (mount / "kept.json").write_text('{"kept": true}\n')
        free = shutil.disk_usage(mount).free
        with (mount / "filler").open("wb") as f:
            f.write(b"\0" * max(0, free - ROOM))
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


@pytest.fixture(scope="module")
def calibration(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cal") / "c.json"
    r = CliRunner().invoke(main, ["calibrate", str(ARM), "--method", "park", "-o", str(out),
                                  "-q"])
    assert r.exit_code == 0, r.output
    return out


def _commands(full: Path, cal: Path, tmp: Path) -> dict[str, list[str]]:
    poses = tmp / "poses.json"
    poses.write_text(json.dumps([{"image": f"g00_s{i}.png", "R": [[1, 0, 0], [0, 1, 0],
                                                                 [0, 0, 1]],
                                  "t": [0.1 * i, 0.0, 0.5]} for i in range(3)]))
    return {
        "calibrate": ["calibrate", str(ARM), "--method", "park", "-o", str(full / "c.json")],
        "calibrate over a file": ["calibrate", str(ARM), "--method", "park", "-o",
                                  str(full / "kept.json")],
        "export": ["export", str(cal), "--format", "urdf", "-o", str(full / "x.urdf")],
        "measure": ["measure", str(ARM), "--calibration", str(cal), "-o",
                    str(full / "m.json")],
        "report": ["report", str(ARM), "--calibration", str(cal), "-o", str(full / "r.html")],
        "simulate": ["simulate", str(full / "sim"), "--groups", "1", "--measure", "0"],
        "import": ["import", str(full / "ds"), "--images", str(ARM / "images/g00_s*.png"),
                   "--poses", str(poses), "--pose-format", "json", "--board",
                   "8x6", "--square-mm", "25", "--intrinsics", str(cal)],
    }


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` (but the filler), with its bytes (None for a folder)."""
    return {str(p.relative_to(folder)): None if p.is_dir() else p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.name != "filler"}


@pytest.mark.parametrize("command", ["calibrate", "calibrate over a file", "export", "measure",
                                     "report", "simulate", "import"])
def test_a_full_disk_is_one_line_and_loses_nothing(full, calibration, tmp_path, command):
    args = _commands(full, calibration, tmp_path)[command]
    before = _tree(full)
    r = CliRunner().invoke(main, args)
    assert r.exit_code in (1, 2), r.output
    errors = [x for x in r.output.splitlines() if x.startswith("mmv: error:")]
    assert len(errors) == 1, r.output
    assert "Traceback" not in r.output and "wrote" not in r.output
    after = _tree(full)
    assert after == before, sorted(set(after) ^ set(before))
