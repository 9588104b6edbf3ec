"""Every number mmv reads has a range, checked where it is read, the field named (issue 24,
item 4): one test per case the audit found, built from that case."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from mmv.calibration.boards import Board
from mmv.calibration.geometry import matrix_from_rotvec
from mmv.cli import main
from mmv.errors import InputError
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.importer import read_poses, read_reference, read_visp_pose
from mmv.formats.limits import (
    ANGULAR_PRECISION_DEG,
    MAX_SIM_GROUPS,
    MAX_TRANSLATION_MM,
    REPEATED_ROTATION_DEG,
    REPEATED_TRANSLATION_MM,
    SQUARE_MM,
    TRANSLATION_PRECISION_MM,
)
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

SIZE = (720, 576)
K = [[570.0, 0.0, 359.5], [0.0, 570.0, 287.5], [0.0, 0.0, 1.0]]


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _refused(result, *words: str) -> None:
    """Exit 2, one ``mmv: error:`` line holding every one of ``words``, no traceback."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("mmv: error: "), result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert "Traceback" not in result.output


# --- pose files ------------------------------------------------------------------------------

def _visp(path: Path, values) -> Path:
    path.write_text(yaml.safe_dump({"rows": 6, "cols": 1,
                                    "data": [[float(v)] for v in values]}))
    return path


def test_a_visp_pose_of_1e308_metres_is_refused_naming_the_field(tmp_path):
    path = _visp(tmp_path / "pose_fPe_1.yaml", [1e308, 0.2, 0.3, 0.0, 0.1, 0.2])
    with pytest.raises(InputError, match=r"pose_fPe_1.yaml: data \(tx ty tz\): 1e\+308 m is "
                                         r"beyond any robot's reach or view \(at most 1000 m"):
        read_visp_pose(path, "m")
    # In mm the limit is said in mm.
    with pytest.raises(InputError, match=r"2e\+06 mm is beyond .* \(at most 1e\+06 mm"):
        read_visp_pose(_visp(tmp_path / "pose_fPe_2.yaml", [0, 2e6, 0, 0, 0, 0]), "mm")


def test_a_visp_pose_at_the_limit_is_read(tmp_path):
    T = read_visp_pose(_visp(tmp_path / "pose_fPe_1.yaml", [1000.0, 0, 0, 0, 0, 0.1]), "m")
    assert T[0, 3] == MAX_TRANSLATION_MM


def test_a_visp_theta_u_of_more_than_a_turn_is_refused(tmp_path):
    path = _visp(tmp_path / "pose_fPe_1.yaml", [0.1, 0.2, 0.3, 1e308, 0.0, 0.0])
    with pytest.raises(InputError, match=r"data: theta-u of 1e\+308 rad is more than a turn"):
        read_visp_pose(path)


@pytest.mark.parametrize("pose_format,row,field", [
    ("csv-quat", "a-1.png,1e308,0.2,0.3,0,0,0,1", "row 1: the translation: 1e+308 m"),
    ("csv-quat", "a-1.png,-5e3,0.2,0.3,0,0,0,1", "row 1: the translation: 5000 m"),
    ("csv-matrix", "1,0,0,1e300,0,1,0,0.2,0,0,1,0.3,0,0,0,1",
     "row 1: the translation: 1e+300 m"),
])
def test_huge_csv_poses_are_refused_naming_the_row(tmp_path, pose_format, row, field):
    path = tmp_path / "poses.csv"
    path.write_text(row + "\n")
    with pytest.raises(InputError, match="beyond any robot's reach") as e:
        read_poses([path], pose_format, "m")
    assert f"poses.csv: {field}" in str(e.value)


def test_huge_json_poses_are_refused_naming_the_item(tmp_path):
    path = tmp_path / "poses.json"
    items = [{"image": f"a-{i}.png", "R": np.eye(3).tolist(), "t": [0.1, 0.2, 0.3]}
             for i in range(3)]
    items[2]["t"] = [0.1, 1e200, 0.3]
    path.write_text(json.dumps(items))
    with pytest.raises(InputError, match=r"poses.json: \[2\].t: 1e\+200 m is beyond"):
        read_poses([path], "json", "m")


@pytest.mark.parametrize("text,field", [
    ("1 0 0 1e308\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "4x4: the translation"),
    ('{"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t_mm": [0, 0, 1e300]}', "t_mm: 1e+300 mm"),
])
def test_a_huge_reference_is_refused(tmp_path, text, field):
    path = tmp_path / "reference.txt"
    path.write_text(text)
    with pytest.raises(InputError, match="beyond any robot's reach") as e:
        read_reference(path)
    assert field in str(e.value)


# --- YAML bombs in ViSP pose files -----------------------------------------------------------

def _bomb(depth: int, width: int = 9) -> str:
    """A vpPoseVector whose data is ``width``^``depth`` values in about a kilobyte: each
    anchor a list of ``width`` aliases of the one before."""
    lines = ["rows: 6", "cols: 1", "a0: &a0 [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"]
    for i in range(1, depth):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    lines.append(f"data: [*a{depth - 1}, 1, 2, 3, 4, 5]")
    return "\n".join(lines) + "\n"


def test_a_yaml_bomb_in_a_visp_pose_file_is_refused_unread(tmp_path):
    # 9^9 values (387 million) in 520 bytes: it hung the reader, formatting its message.
    path = tmp_path / "pose_fPe_1.yaml"
    path.write_text(_bomb(9))
    assert path.stat().st_size < 1024
    with pytest.raises(InputError, match=r"pose_fPe_1.yaml: its aliases expand to more than "
                                         r"\d+ values; no vpPoseVector file does"):
        read_visp_pose(path)
    # The same file as a reference (mmv compare --reference) goes through the same reader.
    with pytest.raises(InputError, match="its aliases expand"):
        read_reference(path)


def test_a_smaller_bomb_is_refused_with_a_short_message(tmp_path):
    # 9^5 values, under the node cap: read, and refused with a line, not a repr of them all.
    path = tmp_path / "pose_fPe_1.yaml"
    path.write_text(_bomb(5))
    with pytest.raises(InputError, match="data: must hold 6 finite numbers") as e:
        read_visp_pose(path)
    assert len(str(e.value)) < 600


def test_an_alias_inside_itself_and_an_oversized_file_are_refused(tmp_path):
    path = tmp_path / "pose_fPe_1.yaml"
    path.write_text("rows: 6\ncols: 1\ndata: &d [*d, 1, 2, 3, 4, 5]\n")
    with pytest.raises(InputError, match="(refers to the node that holds it|not a YAML file)"):
        read_visp_pose(path)
    path.write_text("rows: 6\ncols: 1\n#" + "x" * (1 << 20) + "\ndata: [1, 2, 3, 0, 0, 0]\n")
    with pytest.raises(InputError, match="bytes is no vpPoseVector file"):
        read_visp_pose(path)


@pytest.mark.parametrize("pose_format", ["visp", "csv-quat"])
def test_a_device_as_a_pose_file_is_refused_unread(pose_format):
    with pytest.raises(InputError, match="/dev/zero: the pose file is not a regular file"):
        read_poses([Path("/dev/zero")], pose_format)


def test_several_yaml_documents_are_refused(tmp_path):
    path = tmp_path / "pose_fPe_1.yaml"
    one = "rows: 6\ncols: 1\ndata: [0.1, 0.2, 0.3, 0, 0, 0]\n"
    path.write_text(one + "---\n" + one)
    with pytest.raises(InputError, match="holds 2 YAML documents; a vpPoseVector file holds"):
        read_visp_pose(path)


# --- mmv import's options --------------------------------------------------------------------

@pytest.fixture(scope="module")
def import_inputs(tmp_path_factory) -> Path:
    """image-1..3.png (blank, the camera's size), pose_fPe_1..3.yaml and camera.yaml."""
    folder = tmp_path_factory.mktemp("import")
    for n in (1, 2, 3):
        cv2.imwrite(str(folder / f"image-{n}.png"), np.zeros(SIZE[::-1], np.uint8))
        _visp(folder / f"pose_fPe_{n}.yaml", [0.1 * n, 0.2, 0.3, 0.0, 0.1 * n, 0.2])
    fs = cv2.FileStorage(str(folder / "camera.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", SIZE[0])
    fs.write("image_height", SIZE[1])
    fs.write("camera_matrix", np.array(K))
    fs.write("distortion_coefficients", np.zeros((5, 1)))
    fs.release()
    return folder


def _import(out: Path, inputs: Path, *more):
    return _run("import", out, "--images", f"{inputs}/image-*.png", "--poses",
                f"{inputs}/pose_fPe_*.yaml", "--pose-format", "visp", "--board", "6x6",
                "--intrinsics", inputs / "camera.yaml", *more)


@pytest.mark.parametrize("more,flag", [
    (["--square-mm", "1e-9"], "--square-mm"),
    (["--square-mm", "20000"], "--square-mm"),
    (["--square-mm", "30", "--translation-precision-mm", "0"], "--translation-precision-mm"),
    (["--square-mm", "30", "--translation-precision-mm", "1e300"],
     "--translation-precision-mm"),
    (["--square-mm", "30", "--rotation-precision-deg", "0"], "--rotation-precision-deg"),
    (["--square-mm", "30", "--rotation-precision-deg", "57"], "--rotation-precision-deg"),
])
def test_import_refuses_numbers_out_of_range_before_writing(tmp_path, import_inputs, more,
                                                            flag):
    out = tmp_path / "ds"
    _refused(_import(out, import_inputs, *more), flag, "is not in the range")
    assert not out.exists()


def test_import_takes_the_ranges_ends_and_its_dataset_reads_back(tmp_path, import_inputs):
    out = tmp_path / "ds"
    r = _import(out, import_inputs, "--square-mm", SQUARE_MM.high,
                "--rotation-precision-deg", ANGULAR_PRECISION_DEG.high,
                "--translation-precision-mm", TRANSLATION_PRECISION_MM.low)
    assert r.exit_code == 0, r.output
    assert load_dataset(out).board.square_mm == SQUARE_MM.high


def test_a_visp_pose_of_1e308_fails_the_import_naming_the_file(tmp_path, import_inputs):
    inputs = tmp_path / "inputs"
    shutil.copytree(import_inputs, inputs)
    _visp(inputs / "pose_fPe_2.yaml", [1e308, 0.2, 0.3, 0.0, 0.1, 0.2])
    _refused(_import(tmp_path / "ds", inputs, "--square-mm", "30"),
             "pose_fPe_2.yaml: data (tx ty tz): 1e+308 m is beyond")
    assert not (tmp_path / "ds").exists()


# --- the dataset's platform and poses --------------------------------------------------------

@pytest.fixture(scope="module")
def arm_poses(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("arm") / "poses"
    simulate_session(SimConfig(arm=True, poses_only=True, groups=2, measure_triples=0, seed=8),
                     root)
    return root


def _with(folder: Path, tmp_path: Path, edit) -> Path:
    work = tmp_path / "ds"
    shutil.copytree(folder, work)
    raw = json.loads((work / "dataset.json").read_text())
    edit(raw)
    (work / "dataset.json").write_text(json.dumps(raw))
    return work


@pytest.mark.parametrize("field,value,message", [
    ("motion_precision_deg", 1e300, "1e+300 deg is no joint's motion precision (one is 0 to "
                                    "10 deg)"),
    ("motion_precision_deg", -0.1, "-0.1 deg is no joint's motion precision"),
    ("rotation_precision_deg", 1e300, "is no robot's or encoder's angular precision"),
    ("encoder_resolution_deg", 0, "0 deg is no robot's or encoder's angular precision"),
    ("translation_precision_mm", 0, "0 mm is no robot's position precision (one is 1e-06 to "
                                    "100 mm)"),
    ("translation_precision_mm", 1e9, "1e+09 mm is no robot's position precision"),
    # A string was passed over, and refine used its default instead.
    ("translation_precision_mm", "0.1", "must be a number, got str"),
    ("motion_precision_deg", "0.01", "must be a number, got str"),
    ("rotation_precision_deg", "0.05", "must be a number, got str"),
    ("translation_precision_mm", True, "must be a number, got bool"),
])
def test_a_platform_figure_out_of_range_is_refused_naming_it(arm_poses, tmp_path, field, value,
                                                             message):
    work = _with(arm_poses, tmp_path, lambda d: d["platform"].update({field: value}))
    with pytest.raises(InputError, match="platform." + field) as e:
        load_dataset(work)
    assert message in str(e.value)
    assert str(work / "dataset.json") in str(e.value)


def test_a_refused_platform_figure_is_one_line_from_calibrate(arm_poses, tmp_path):
    work = _with(arm_poses, tmp_path,
                 lambda d: d["platform"].update(motion_precision_deg=1e300))
    _refused(_run("calibrate", work, "-o", tmp_path / "c.json"),
             "platform.motion_precision_deg: 1e+300 deg")
    assert not (tmp_path / "c.json").exists()


def test_an_end_pose_of_a_kilometre_and_more_is_refused(arm_poses, tmp_path):
    def far(d):
        d["groups"][1]["stations"][0]["end_pose"]["t_mm"][2] = 1e308
    with pytest.raises(InputError, match=r"groups\[1\].stations\[0\].end_pose.t_mm: 1e\+308 "
                                         r"mm is beyond any robot's reach"):
        load_dataset(_with(arm_poses, tmp_path, far))


def test_a_rotation_of_huge_entries_is_refused_not_taken(arm_poses, tmp_path):
    # Entries of 1e308 overflow R'R to inf - inf: the orthonormality error was NaN, and passed.
    def huge(d):
        d["groups"][0]["stations"][0]["end_pose"]["R"] = [[1e308, -1e308, 0], [1e308, 1e308, 0],
                                                          [0, 0, 1]]
    with pytest.raises(InputError, match=r"stations\[0\].end_pose.R: must be a rotation"):
        load_dataset(_with(arm_poses, tmp_path, huge))


@pytest.mark.parametrize("field,value", [("square_mm", 1e-9), ("square_mm", 20000),
                                         ("square_mm", -30)])
def test_a_square_out_of_range_is_refused(arm_poses, tmp_path, field, value):
    work = _with(arm_poses, tmp_path, lambda d: d["board"].update({field: value}))
    with pytest.raises(InputError, match=f"board.{field}: .* is no board's square "
                                         r"\(one is 0.01 to 10000 mm\)"):
        load_dataset(work)


# --- mmv simulate ----------------------------------------------------------------------------

def test_simulate_refuses_a_runaway_group_count_and_says_the_maximum(tmp_path):
    r = _run("simulate", tmp_path / "x", "--groups", 100000000)
    _refused(r, "--groups", f"0<=x<={MAX_SIM_GROUPS}")
    assert not (tmp_path / "x").exists()
    with pytest.raises(InputError, match=f"groups must be in 0..{MAX_SIM_GROUPS}"):
        SimConfig(groups=100000000)


@pytest.mark.parametrize("flag,value", [("--measure", 10**8), ("--intrinsics-images", 10**8),
                                        ("--occluders", 10**8)])
def test_simulate_refuses_other_runaway_counts(tmp_path, flag, value):
    _refused(_run("simulate", tmp_path / "x", flag, value), flag, "is not in the range")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("field,value,message", [
    ("square_mm", 20000.0, "square_mm must be in 0.01 to 10000 mm"),
    ("distance_mm", 1e300, "distance_mm must be > 0 and at most 1e+06"),
    ("occluders", 1000, "occluders must be in 1..10"),
])
def test_sim_config_ranges(field, value, message):
    with pytest.raises(InputError, match=re.escape(message)):
        SimConfig(**{field: value})


# --- calibration files -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def park_calibration(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cal") / "poses"
    simulate_session(SimConfig(groups=3, poses_only=True, seed=13), root)
    r = _run("calibrate", root, "--method", "park", "-o", root / "calibration.json")
    assert r.exit_code == 0, r.output
    return root


def _edited_calibration(park_calibration: Path, tmp_path: Path, edit) -> Path:
    raw = json.loads((park_calibration / "calibration.json").read_text())
    edit(raw["hand_eye"])
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(raw))
    return path


def _turned(q_xyzw: list, angle_deg: float) -> list:
    """``q_xyzw`` turned by ``angle_deg`` about z."""
    from mmv.calibration.geometry import matrix_from_quaternion_xyzw, quaternion_xyzw

    R = matrix_from_rotvec(np.radians([0.0, 0.0, angle_deg])) @ \
        matrix_from_quaternion_xyzw(np.array(q_xyzw))
    return [float(v) for v in quaternion_xyzw(R)]


def test_a_q_xyzw_that_contradicts_r_is_refused_naming_both(park_calibration, tmp_path):
    path = _edited_calibration(park_calibration, tmp_path,
                               lambda h: h.update(q_xyzw=_turned(h["q_xyzw"], 5.0)))
    with pytest.raises(InputError, match=r"hand_eye.q_xyzw: is 5 deg from hand_eye.R"):
        load_calibration(path)
    # And through a command: one line, exit 2.
    _refused(_run("export", path, "--format", "matrix"), "hand_eye.q_xyzw", "hand_eye.R")


def test_a_t_m_that_contradicts_t_mm_is_refused_naming_both(park_calibration, tmp_path):
    def moved(h):
        h["t_m"][0] += 0.1  # 100 mm
    path = _edited_calibration(park_calibration, tmp_path, moved)
    with pytest.raises(InputError, match=r"hand_eye.t_m: is 100 mm from hand_eye.t_mm"):
        load_calibration(path)


def test_repeated_x_rounded_within_the_tolerance_is_read(park_calibration, tmp_path):
    def rounded(h):
        h["q_xyzw"] = _turned(h["q_xyzw"], 0.5 * REPEATED_ROTATION_DEG)
        h["t_m"] = [v + 0.5e-3 * REPEATED_TRANSLATION_MM for v in h["t_m"]]
    cal = load_calibration(_edited_calibration(park_calibration, tmp_path, rounded))
    raw = json.loads((park_calibration / "calibration.json").read_text())["hand_eye"]
    np.testing.assert_allclose(cal.X[:3, 3], raw["t_mm"], rtol=0, atol=1e-12)  # t_mm is X


def test_a_calibration_without_the_additions_is_read(park_calibration, tmp_path):
    path = _edited_calibration(park_calibration, tmp_path,
                               lambda h: [h.pop(k) for k in ("q_xyzw", "t_m")])
    assert load_calibration(path).X.shape == (4, 4)


@pytest.mark.parametrize("field,value,message", [
    ("q_xyzw", [0.0, 0.0, 0.0, 2.0], "must be a unit quaternion, got norm 2"),
    ("q_xyzw", ["0", 0, 0, 1], "must be a 4 array of numbers"),
    ("t_m", [0.0, 1e308], "must be a 3 array of finite numbers"),
])
def test_malformed_additions_are_named(park_calibration, tmp_path, field, value, message):
    path = _edited_calibration(park_calibration, tmp_path, lambda h: h.update({field: value}))
    with pytest.raises(InputError, match=f"hand_eye.{field}: {message}"):
        load_calibration(path)


@pytest.mark.parametrize("field,value", [("corner_sigma_px", "0.1"),
                                         ("corner_sigma_px", True)])
def test_a_sigma_given_as_a_string_or_boolean_is_refused(park_calibration, tmp_path, field,
                                                         value):
    raw = json.loads((park_calibration / "calibration.json").read_text())
    raw[field] = value
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(InputError, match=f"{field}: must be numbers"):
        load_calibration(path)


def test_a_hand_eye_of_a_kilometre_and_more_is_refused(park_calibration, tmp_path):
    def far(h):
        h["t_mm"][1] = -5e6
        h.pop("t_m")
    with pytest.raises(InputError, match=r"hand_eye.t_mm: 5e\+06 mm is beyond"):
        load_calibration(_edited_calibration(park_calibration, tmp_path, far))


# --- a board declared of another size: refused without searching every image in full ------

@pytest.fixture(scope="module")
def six_by_six_images(tmp_path_factory) -> list:
    """(station, image) of a rendered 6x6 session: 6 views."""
    root = tmp_path_factory.mktemp("six")
    simulate_session(SimConfig(groups=2, measure_triples=0, seed=21), root)
    return [(s, cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE))
            for g in load_dataset(root).groups for s in g]


def _count_full_searches(monkeypatch) -> list:
    import mmv.pipeline as pipeline

    searched: list = []
    real = pipeline.detect_corners

    def counting(image, board, detector="saddle"):
        searched.append(board.inner_corners)
        return real(image, board, detector)

    monkeypatch.setattr(pipeline, "detect_corners", counting)
    return searched


def test_a_5x5_board_in_6x6_images_is_searched_in_full_in_the_probes_only(six_by_six_images,
                                                                        monkeypatch):
    # Declaring 5x5 for a 6x6 board took 59 s to refuse (0.7 s otherwise): every search on
    # every image. A quick look sees it in none, so only the probes are searched in full.
    from mmv.pipeline import FULL_SEARCH_PROBES, _detect_all

    searched = _count_full_searches(monkeypatch)
    found = _detect_all(six_by_six_images, Board((5, 5), 30.0), "saddle", workers=1)
    assert len(searched) == FULL_SEARCH_PROBES
    assert not any(d.found for d in found) and len(found) == len(six_by_six_images)
    assert "a quick look saw it in none of the 6 images" in found[-1].reason


def test_the_right_board_is_searched_in_every_image_as_before(six_by_six_images, monkeypatch):
    from mmv.calibration.corners import detect_corners
    from mmv.pipeline import _detect_all

    board = Board((6, 6), 30.0)
    searched = _count_full_searches(monkeypatch)
    found = _detect_all(six_by_six_images, board, "saddle", workers=1)
    assert len(searched) == len(six_by_six_images)
    for (_, image), d in zip(six_by_six_images, found):
        alone = detect_corners(image, board)
        assert d.found and alone.found
        np.testing.assert_array_equal(d.q_px, alone.q_px)


def test_a_board_the_quick_look_misses_is_still_found_by_the_probes(six_by_six_images,
                                                                    monkeypatch):
    # Squares too small for the half-resolution look: the probes find the board, and then
    # every image is searched in full.
    import mmv.pipeline as pipeline

    monkeypatch.setattr(pipeline, "glimpse_chessboard", lambda image, board: False)
    searched = _count_full_searches(monkeypatch)
    found = pipeline._detect_all(six_by_six_images, Board((6, 6), 30.0), "saddle", workers=1)
    assert len(searched) == len(six_by_six_images) and all(d.found for d in found)


def test_a_wrong_board_size_is_still_one_error_naming_it(tmp_path):
    simulate_session(SimConfig(groups=2, measure_triples=0, seed=21), tmp_path / "ds")
    work = _with(tmp_path / "ds", tmp_path / "w",
                 lambda d: d["board"].update(inner_corners=[5, 5]))
    _refused(_run("calibrate", work, "-o", tmp_path / "c.json"),
             "board.inner_corners: a board of 5x5 inner corners was not found in any of 6 "
             "images")


# --- mmv report ------------------------------------------------------------------------------

def test_report_exits_1_when_every_method_failed_and_writes_the_page(tmp_path):
    # Every group screened out (bm's only way to a result): the page says why, and the status
    # says there is no calibration.
    simulate_session(SimConfig(groups=2, poses_only=True, motion_error_deg=0.5, seed=2),
                     tmp_path / "ds")
    page = tmp_path / "r.html"
    r = _run("report", tmp_path / "ds", "--methods", "bm", "-o", page)
    assert r.exit_code == 1, r.output
    lines = r.stderr.splitlines()
    assert lines[-1].startswith("mmv: error: every method failed (bm: every group was screened "
                                "out"), r.stderr
    assert lines[-1].endswith(f"{page} shows why")
    assert [ln for ln in lines if "error" in ln] == lines[-1:]
    assert "every group was screened out" in page.read_text()


def test_report_refuses_an_eye_to_hand_calibration_for_an_eye_in_hand_set(tmp_path):
    simulate_session(SimConfig(groups=2, poses_only=True, seed=4), tmp_path / "eih")
    simulate_session(SimConfig(arm=True, eye_to_hand=True, poses_only=True, groups=2,
                               measure_triples=0, seed=8), tmp_path / "e2h")
    cal = tmp_path / "e2h.json"
    assert _run("calibrate", tmp_path / "e2h", "--method", "park", "-o", cal).exit_code == 0
    page = tmp_path / "r.html"
    _refused(_run("report", tmp_path / "eih", "--calibration", cal, "-o", page),
             "e2h.json: setup: 'eye_to_hand'", "dataset.json is 'eye_in_hand'")
    assert not page.exists()

