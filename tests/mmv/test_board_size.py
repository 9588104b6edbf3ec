"""mmv calibrate names a board that does not match its images, with the likely fix."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from click.testing import CliRunner

from mmv.cli import main

DATA = Path(__file__).resolve().parents[2] / "data" / "regression"


def _with_board(tmp_path: Path, board: dict) -> Path:
    root = tmp_path / "s"
    shutil.copytree(DATA, root)
    raw = json.loads((root / "dataset.json").read_text())
    raw["board"] = board
    (root / "dataset.json").write_text(json.dumps(raw))
    return root


def test_a_square_in_metres_is_a_warning_in_the_output_and_the_file(tmp_path):
    root = _with_board(tmp_path, {"inner_corners": [6, 6], "square_mm": 0.03})
    out = tmp_path / "cal.json"
    r = CliRunner().invoke(main, ["calibrate", str(root), "-o", str(out), "--method", "park",
                                  "-q"])
    assert r.exit_code == 0, r.output
    (line,) = r.stderr.splitlines()
    assert line.startswith("mmv: warning: board.square_mm: 0.03 puts the board ")
    assert "if 0.03 was in metres, square_mm 30 puts it at" in line
    assert line.removeprefix("mmv: warning: ") in json.loads(out.read_text())["notes"]


def test_a_board_found_in_under_a_third_of_the_images_is_named(tmp_path):
    import cv2

    root = _with_board(tmp_path, {"inner_corners": [6, 6], "square_mm": 30.0})
    images = sorted((root / "images").glob("g*.png"))  # the 12 station images
    blank = cv2.imread(str(images[0]))
    blank[:] = 128  # a view where the board is not seen
    for path in images[3:]:
        cv2.imwrite(str(path), blank)
    r = CliRunner().invoke(main, ["calibrate", str(root), "-o", str(tmp_path / "c.json"),
                                  "--method", "park"])
    assert r.stderr.splitlines()[0] == (
        "mmv: warning: board: the 6x6 chessboard, 30 mm squares was found in only 3 of 12 "
        "images; check board.inner_corners: it counts inner corners, not "
        "squares (a board of 7x7 squares has 6x6 inner corners), or the board's type")


def test_the_right_board_gives_no_warning(tmp_path):
    r = CliRunner().invoke(main, ["calibrate", str(DATA), "-o", str(tmp_path / "c.json"),
                                  "--method", "park", "-q"])
    assert r.exit_code == 0 and r.stderr == ""
