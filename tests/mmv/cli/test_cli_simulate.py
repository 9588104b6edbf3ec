"""``mmv simulate``: board, occlusion and arm options, and their bad combinations."""

import json

import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.formats.dataset import load_dataset


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_an_arm_session_with_a_charuco_board(tmp_path):
    r = _run("simulate", tmp_path, "--arm", "--charuco", "4x5", "--marker", 20, "--groups", 2,
             "--measure", 0, "--poses-only", "--arm-tilt", 20, "--arm-rotation-noise", 0.05,
             "--seed", 3)
    assert r.exit_code == 0, r.output
    ds = load_dataset(tmp_path)
    assert ds.board.json() == {"type": "charuco", "squares": [4, 5], "square_mm": 30.0,
                               "marker_mm": 20.0, "dictionary": "DICT_5X5_100"}
    assert all(s.end_pose is not None for g in ds.groups for s in g)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["config"]["arm_tilt_deg"] == 20.0
    assert max(s["tilt_deg"] for g in truth["groups"] for s in g) <= 20.0
    assert ds.rotation_precision_deg == pytest.approx(0.15)


def test_a_rendered_occluded_charuco_session(tmp_path):
    r = _run("simulate", tmp_path, "--board-type", "charuco", "--groups", 1, "--measure", 0,
             "--occlusion", 1, "--occluders", 2, "--board-roll", 30, "--seed", 2)
    assert r.exit_code == 0, r.output
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert all(len(s["occluders"]) == 2 and s["hidden_ids"] for s in truth["groups"][0])
    assert truth["config"]["board_roll_deg"] == 30.0
    assert load_dataset(tmp_path).board.squares == (5, 7)


@pytest.mark.parametrize("args,message", [
    (["--arm", "--alpha", "5"], "--alpha-deg: pan/tilt options"),
    (["--arm", "--board-roll", "5", "--encoder-resolution", "0"],
     "--encoder-resolution-deg, --board-roll-deg: pan/tilt options"),
    (["--arm-tilt", "10"], "--arm-tilt-deg: options of --arm sessions"),
    (["--eye-to-hand"], "--eye-to-hand: options of --arm sessions"),
    (["--marker", "20"], "--marker-mm: ChArUco options"),
    (["--board", "7x6", "--charuco", "5x7"], "--board: a chessboard's inner corners"),
    (["--board-type", "chessboard", "--charuco", "5x7"], "--charuco: gives a ChArUco board's"),
    (["--occluders", "2"], "--occluders: needs --occlusion"),
    (["--occlusion", "0.5", "--poses-only"], "occlusion hides parts of rendered images"),
    (["--board-type", "charuco", "--dictionary", "DICT_9X9_50"], "board.dictionary"),
    (["--charuco", "12x20"], "more than DICT_5X5_100 holds"),
    (["--arm", "--arm-tilt", "80"], "arm_tilt_deg must be in 0..75"),
])
def test_bad_combinations_are_one_line_and_exit_2(tmp_path, args, message):
    # Refused before anything is drawn or written.
    r = _run("simulate", tmp_path / "x", "--groups", 1, "--measure", 0, *args)
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_a_malformed_charuco_size_is_a_usage_error(tmp_path):
    r = _run("simulate", tmp_path, "--charuco", "5")
    assert r.exit_code == 2 and "expected SXxSY squares" in r.output


def test_an_eye_to_hand_arm_session(tmp_path):
    out = tmp_path / "e2h"
    result = CliRunner().invoke(main, ["simulate", str(out), "--arm", "--eye-to-hand",
                                       "--poses-only", "--groups", "2", "--measure", "0"])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "dataset.json").read_text())["setup"] == "eye_to_hand"


def test_the_default_session_does_without_scipy(tmp_path):
    # scipy.spatial alone took a third of a second to import; a pan/tilt session needs no
    # rotation vector (issue 14). A real process: CliRunner shares this one's imports.
    import subprocess
    import sys

    code = ("import sys; from mmv.cli import main\n"
            "try:\n    main(['simulate', sys.argv[1], '--groups', '1', '--measure', '0'])\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                         text=True, check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_exact_encoders_write_a_dataset_that_calibrates(tmp_path):
    # --encoder-resolution-deg 0 ("exact") wrote a resolution of 0, which a dataset may not
    # state: the file now says the finest one it may, 1e-9 deg.
    out = tmp_path / "s"
    r = CliRunner().invoke(main, ["simulate", str(out), "--groups", "2", "--measure", "0",
                                  "--encoder-resolution-deg", "0", "-q"])
    assert r.exit_code == 0, r.output
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["platform"]["encoder_resolution_deg"] == 1e-9
    r = CliRunner().invoke(main, ["calibrate", str(out), "-o", str(tmp_path / "c.json"), "-q"])
    assert r.exit_code == 0, r.output
