"""eval/bench_speed: one quick run prints every row of issue 14's table (no figure is judged)."""

import json
import sys

import numpy as np
import pytest

from mmv.eval import bench_speed

ROWS = ("mmv calibrate (refine) 21 images / detection alone",
        "detection per 720x576 image, --workers 2",
        "  the same, --detector sb",
        "mmv calibrate --kinematics, 21 images of an imperfect head",
        "mmv measure, one triple",
        "one measure triple in the library, warm",
        "  the same, --detector sb",
        "mmv simulate, default session (24 images)",
        "mmv report data/regression",
        "mmv --help",
        "virtual environment")


def test_one_run_prints_every_row(tmp_path, capsys):
    out = tmp_path / "speed.json"
    rows = bench_speed.main(["--repeat", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    assert [r.what for r in rows] == list(ROWS)
    lines = printed.splitlines()
    assert "cores" in lines[0] and "median of 1 runs" in lines[0]
    for what in ROWS:
        line = next(line for line in lines if line.startswith(what))
        # Each row: what, the figure, the goal and a verdict, beside the figure.
        assert any(v in line.split() for v in ("ok", "NOT", "-")), line
    assert json.loads(out.read_text())["cores"] >= 1


def test_a_row_shows_its_figure_goal_and_verdict():
    row = bench_speed.Row("w", "2.00 s / 1.00 s = 2.00x", "<= 1.2x", False, 2.0, "x", "")
    table = bench_speed.format_table([row], 5)
    assert "2.00x" in table and "NOT" in table and "median of 5 runs" in table


def test_a_failing_command_is_named_with_its_error():
    """A row whose command fails says which and why, instead of exiting without a table."""
    with pytest.raises(RuntimeError, match=r"exited 1: boom"):
        bench_speed.process_s([sys.executable, "-c", "import sys; sys.exit('boom')"], 2)


def test_the_ratio_is_the_median_of_pairs_run_in_turn(monkeypatch):
    """The two commands alternate (every other pair the reference first), and the ratio is
    each pair's, not the medians': a slow spell of the machine slows both of a pair."""
    walls = iter([2.0, 1.0, 2.1, 4.0, 2.2, 2.0])  # cmd, ref; ref, cmd; cmd, ref
    order = []

    def once(cmd):
        order.append(cmd[0])
        return next(walls)

    monkeypatch.setattr(bench_speed, "_process_once", once)
    a, b, ratio = bench_speed.paired_process_s(["cmd"], ["ref"], 3)
    assert order == ["cmd", "ref", "ref", "cmd", "cmd", "ref"]
    assert (a, b) == (2.2, 2.0)
    assert ratio == pytest.approx(np.median([2.0, 4.0 / 2.1, 1.1]))
