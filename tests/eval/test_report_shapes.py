"""`mmv report` on every shape of dataset `mmv calibrate` runs on, each simulated here.

Pan/tilt and arm platforms, eye-in-hand and eye-to-hand, symmetric and ChArUco boards, views
refused, board poses without images, a truth file that holds only what the contract promises:
each must give a page, with no traceback, whichever methods fail on it.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


def _blank(folder: Path, group: int, station: int) -> None:
    """Replace one station's image by a flat grey one: its view is refused (no board)."""
    raw = json.loads((folder / "dataset.json").read_text())
    path = folder / raw["groups"][group]["stations"][station]["image"]
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(path), np.full_like(grey, 128))


def _one_group(folder: Path) -> None:
    """Every station in one group, as `mmv import` writes an arm's capture."""
    raw = json.loads((folder / "dataset.json").read_text())
    raw["groups"] = [{"stations": [s for g in raw["groups"] for s in g["stations"]]}]
    (folder / "dataset.json").write_text(json.dumps(raw))


def _contract_truth(folder: Path) -> None:
    """truth.json as the contract promises it (docs/formats.md): ``hand_eye`` and no more."""
    raw = json.loads((folder / "truth.json").read_text())
    (folder / "truth.json").write_text(json.dumps({"hand_eye": raw["hand_eye"]}))


# name: (simulator settings, edits after simulating, what the page must say)
SHAPES = {
    "pan/tilt": (dict(groups=2, measure_triples=1), [], ["theta_A1", "pan/tilt encoder"]),
    "pan/tilt, a view refused": (dict(groups=3, measure_triples=0),
                                 [lambda d: _blank(d, 1, 2)],
                                 ["Views not used (1)", "g01_s2.png"]),
    "ChArUco": (dict(groups=2, measure_triples=0, board_type="charuco", squares=(7, 5)), [],
                ["ChArUco"]),
    # The case of issue 23: an arm's one group, symmetric 8x6 board, one view refused.
    "arm, symmetric board, one group, a view refused": (
        dict(groups=2, arm=True, inner_corners=(8, 6), measure_triples=0),
        [_one_group, lambda d: _blank(d, 0, 3)],
        ["Views not used (1)", "theta_B - theta_A", "g0 m3: s2-s3", "no camera angle",
         "robot end poses"]),
    "arm, symmetric board, a measure triple": (
        dict(groups=2, arm=True, inner_corners=(8, 6), measure_triples=1), [],
        ["M_max", "vs truth RMS"]),
    "eye-to-hand": (dict(groups=2, arm=True, eye_to_hand=True, measure_triples=0), [],
                    ["X = T_base_cam", "eye-to-hand"]),
    "pan/tilt board poses": (dict(groups=3, poses_only=True, measure_triples=0), [],
                             ["of the recorded board poses"]),
    "arm board poses": (dict(groups=2, arm=True, poses_only=True, measure_triples=0), [],
                        ["of the recorded board poses"]),
    "truth with hand_eye only": (dict(groups=2, poses_only=True, measure_triples=0),
                                 [_contract_truth], ["vs truth: rot (deg)"]),
}


@pytest.fixture(scope="module", params=list(SHAPES))
def shape(request, tmp_path_factory):
    config, edits, expected = SHAPES[request.param]
    folder = tmp_path_factory.mktemp("shape") / "d"
    simulate_session(SimConfig(seed=3, **config), folder)
    for edit in edits:
        edit(folder)
    return request.param, folder, expected


def _report(folder: Path, out: Path, *args: str) -> str:
    r = CliRunner().invoke(main, ["report", str(folder), "-o", str(out), "-q", *args])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert r.exit_code == 0, r.output
    assert "Traceback" not in r.output
    page = out.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>") and "<h2>6. Advice</h2>" in page
    return page


# bm needs a whole group whose every view is used and every motion screened in; park takes
# board poses one by one: on some shapes one fails and the other does not, and the page shows
# the failure's message in its row either way.
METHODS = "bm,park,lm"


def test_every_shape_gives_a_page(shape, tmp_path):
    name, folder, expected = shape
    page = _report(folder, tmp_path / "r.html", "--methods", METHODS)
    for text in expected:
        assert text in page, (name, text)
    assert "Left out." not in page


def test_every_shape_with_its_own_calibration_file(shape, tmp_path):
    _, folder, _ = shape
    cal = tmp_path / "c.json"
    r = CliRunner().invoke(main, ["calibrate", str(folder), "-o", str(cal), "--method", "park",
                                  "-q"])
    if r.exit_code != 0:
        pytest.skip(f"park does not calibrate this shape here: {r.output.strip()}")
    page = _report(folder, tmp_path / "r.html", "--calibration", str(cal), "--methods", "park")
    assert "park (file) (chosen)" in page


def test_the_arm_case_of_the_issue_with_every_method(tmp_path_factory):
    # `mmv report DIR` with its default, all methods: the screening figure once had no camera
    # angle to draw and raised TypeError; now every method's outcome has its row.
    from mmv.calibration.methods import METHOD_NAMES

    config, edits, _ = SHAPES["arm, symmetric board, one group, a view refused"]
    folder = tmp_path_factory.mktemp("arm") / "d"
    simulate_session(SimConfig(seed=3, **config), folder)
    for edit in edits:
        edit(folder)
    page = _report(folder, tmp_path_factory.mktemp("out") / "r.html")
    for method in METHOD_NAMES:
        assert f'<td class="l">{method}' in page
    # bm needs a whole group (its one group lacks a view): its failure is on the page, with
    # why and what to use instead.
    assert "bm needs at least one group with the board found in all its stations" in page
    assert "Screening: camera angle minus end angle" in page
