"""A result written to a stdout that cannot take it (issue 24, part 3): a full device
(``> /dev/full``), a closed descriptor (``>&-``), a pipe whose reader has gone. Each is one
``mmv: error:`` line on stderr, status 1, no traceback.

The commands run as real processes (the descriptors are the point), waited for without a
timeout: nothing here depends on how fast the machine is.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parents[2] / "data"
ARM = DATA / "regression_arm"
FULL = Path("/dev/full")
MMV = str(Path(sys.executable).with_name("mmv"))


@pytest.fixture(scope="module")
def calibration(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stdout") / "cal.json"
    done = subprocess.run([MMV, "calibrate", str(ARM), "--method",
                           "park", "-o", str(out), "-q"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return out


def _commands(cal: Path, tmp: Path) -> dict[str, list[str]]:
    return {
        "export": ["export", str(cal), "--format", "matrix"],
        "calibrate -o -": ["calibrate", str(ARM), "--method", "park", "-o", "-", "-q"],
        "calibrate --json": ["calibrate", str(ARM), "--method", "park", "-o",
                             str(tmp / "c.json"), "--json", "-q"],
        "measure -o -": ["measure", str(ARM), "--calibration", str(cal), "-o", "-", "-q"],
        "report -o -": ["report", str(ARM), "--calibration", str(cal), "-o", "-", "-q"],
        "compare --json": ["compare", str(cal), str(ARM / "truth.json"), "--json", "-q"],
    }


def _full(args):
    with FULL.open("w") as f:
        return subprocess.run(args, stdout=f, stderr=subprocess.PIPE, text=True)


def _closed(args):
    return subprocess.run(args, stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: os.close(1))


def _pipe_without_reader(args):
    r, w = os.pipe()
    os.close(r)
    try:
        return subprocess.run(args, stdout=w, stderr=subprocess.PIPE, text=True)
    finally:
        os.close(w)


TARGETS = {"/dev/full": _full, ">&-": _closed, "closed pipe": _pipe_without_reader}
REASONS = {"/dev/full": "no space left on the device", ">&-": "stdout is closed",
           "closed pipe": "the reading end of the pipe closed"}


@pytest.mark.parametrize("target", sorted(TARGETS))
@pytest.mark.parametrize("command", ["export", "calibrate -o -", "calibrate --json",
                                     "measure -o -", "report -o -", "compare --json"])
def test_a_stdout_that_cannot_take_the_result_is_one_line_and_status_1(
        calibration, tmp_path, command, target):
    if target == "/dev/full" and not FULL.exists():
        pytest.skip("no /dev/full on this system")
    args = [MMV, *_commands(calibration, tmp_path)[command]]
    done = TARGETS[target](args)
    assert done.returncode == 1, done.stderr
    assert done.stderr.splitlines() == [f"mmv: error: could not write to stdout: "
                                        f"{REASONS[target]}"]
