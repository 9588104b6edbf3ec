"""``mmv import``: pose and intrinsics files written by the libraries that own them (issue 12)."""

import csv
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from mmv.calibration.geometry import rotation_error_rad
from mmv.cli import main
from mmv.cli.main import all_commands
from mmv.errors import InputError
from mmv.formats import importer
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.importer import read_visp_pose
from mmv.formats.records import pose_from_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

EXACT = 1e-9
MM = {"m": 1000.0, "mm": 1.0}
K = [[570.0, 0.0, 359.5], [0.0, 570.0, 287.5], [0.0, 0.0, 1.0]]
DIST = [-0.25, 0.1, 0.0, 0.0, 0.0]
SIZE = (720, 576)


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def poses() -> list[np.ndarray]:
    """Six end poses T_base_end (mm) of a simulated arm session of board poses."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        simulate_session(SimConfig(arm=True, poses_only=True, groups=2, measure_triples=0,
                                   seed=8), Path(tmp))
        dataset = load_dataset(Path(tmp))
        return [s.T_base_end for g in dataset.groups for s in g]


@pytest.fixture(scope="module")
def blank_images(tmp_path_factory, poses) -> Path:
    """image-1.png .. image-6.png, blank, the camera's size: import reads only their size."""
    folder = tmp_path_factory.mktemp("images")
    for n in range(1, len(poses) + 1):
        cv2.imwrite(str(folder / f"image-{n}.png"), np.zeros(SIZE[::-1], np.uint8))
    return folder


@pytest.fixture(scope="module")
def opencv_yaml(tmp_path_factory) -> Path:
    """Intrinsics as OpenCV's calibration sample writes them, through cv2.FileStorage."""
    path = tmp_path_factory.mktemp("intrinsics") / "camera.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", SIZE[0])
    fs.write("image_height", SIZE[1])
    fs.write("camera_matrix", np.array(K))
    fs.write("distortion_coefficients", np.array(DIST).reshape(-1, 1))
    fs.release()
    return path


def _rotvec(T: np.ndarray) -> list[float]:
    return list(Rotation.from_matrix(T[:3, :3]).as_rotvec())


def write_visp_with_yaml(folder: Path, poses, units: str = "m") -> None:
    """vpPoseVector files as ViSP lays them out, by PyYAML."""
    for n, T in enumerate(poses, 1):
        data = [[float(v)] for v in [*(T[:3, 3] / MM[units]), *_rotvec(T)]]
        (folder / f"pose_fPe_{n}.yaml").write_text(
            yaml.safe_dump({"rows": 6, "cols": 1, "data": data}))


def write_visp_with_opencv(folder: Path, poses) -> None:
    """The same files by cv2.FileStorage (its own %YAML line, a sequence of 1-lists)."""
    for n, T in enumerate(poses, 1):
        fs = cv2.FileStorage(str(folder / f"pose_fPe_{n}.yaml"), cv2.FILE_STORAGE_WRITE)
        fs.write("rows", 6)
        fs.write("cols", 1)
        fs.startWriteStruct("data", cv2.FileNode_SEQ)
        for v in [*(T[:3, 3] / 1000.0), *_rotvec(T)]:
            fs.startWriteStruct("", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
            fs.write("", float(v))
            fs.endWriteStruct()
        fs.endWriteStruct()
        fs.release()


def write_csv(path: Path, rows: list[list]) -> None:
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def _matrix_rows(poses, units: str, named: bool, layout: str = "row-major") -> list[list]:
    rows = []
    for n, T in enumerate(poses, 1):
        M = T.copy()
        M[:3, 3] /= MM[units]
        numbers = M.ravel(order="C" if layout == "row-major" else "F")
        rows.append(([f"image-{n}.png"] if named else []) + [float(v) for v in numbers])
    return rows


def _quat_rows(poses, units: str, named: bool) -> list[list]:
    return [([f"image-{n}.png"] if named else []) + [float(v) for v in T[:3, 3] / MM[units]]
            + [float(v) for v in Rotation.from_matrix(T[:3, :3]).as_quat()]
            for n, T in enumerate(poses, 1)]


def _import(out: Path, images: Path, poses_arg, pose_format: str, intrinsics: Path,
            *more):
    return _run("import", out, "--images", f"{images}/image-*.png", "--poses", poses_arg,
                "--pose-format", pose_format, "--board", "8x6", "--square", "25",
                "--intrinsics", intrinsics, *more)


def _check_poses(out: Path, poses) -> None:
    dataset = load_dataset(out)
    (group,) = dataset.groups
    assert [s.image.name for s in group] == [f"image-{n}.png" for n in range(1, len(poses) + 1)]
    for s, T in zip(group, poses):
        np.testing.assert_allclose(s.T_base_end, T, atol=EXACT, rtol=0)
    np.testing.assert_array_equal(dataset.camera.K, K)
    np.testing.assert_array_equal(dataset.camera.dist, DIST)
    assert dataset.camera.image_size == SIZE


@pytest.mark.parametrize("writer", [write_visp_with_yaml, write_visp_with_opencv])
def test_visp_pose_files(tmp_path, poses, blank_images, opencv_yaml, writer):
    writer(tmp_path, poses)
    r = _import(tmp_path / "ds", blank_images, f"{tmp_path}/pose_fPe_*.yaml", "visp",
                opencv_yaml)
    assert r.exit_code == 0, r.output
    assert "6 stations (image-1.png .. image-6.png), paired by number" in r.output
    _check_poses(tmp_path / "ds", poses)
    # Hard-linked where the file system allows it, as here.
    assert os.path.samefile(tmp_path / "ds" / "images" / "image-3.png",
                            blank_images / "image-3.png")


def test_visp_in_millimetres(tmp_path, poses, blank_images, opencv_yaml):
    write_visp_with_yaml(tmp_path, poses, units="mm")
    r = _import(tmp_path / "ds", blank_images, f"{tmp_path}/pose_fPe_*.yaml", "visp",
                opencv_yaml, "--units", "mm")
    assert r.exit_code == 0, r.output
    _check_poses(tmp_path / "ds", poses)


@pytest.mark.parametrize("pose_format, rows_of", [("csv-matrix", _matrix_rows),
                                                  ("csv-quat", _quat_rows)])
@pytest.mark.parametrize("units", ["m", "mm"])
@pytest.mark.parametrize("named", [True, False])
def test_csv_pose_files(tmp_path, poses, blank_images, opencv_yaml, pose_format, rows_of,
                        units, named):
    rows = rows_of(poses, units, named)
    header = (["image"] if named else []) + [f"v{i}" for i in range(len(rows[0]) - named)]
    # Named rows in another order than the images: they pair by number, not by row.
    write_csv(tmp_path / "poses.csv", [header] + (rows[::-1] if named else rows))
    r = _import(tmp_path / "ds", blank_images, tmp_path / "poses.csv", pose_format,
                opencv_yaml, "--units", units)
    assert r.exit_code == 0, r.output
    assert f"paired by {'number' if named else 'row order'}" in r.output
    _check_poses(tmp_path / "ds", poses)


@pytest.mark.parametrize("named", [True, False])
def test_csv_matrix_column_major(tmp_path, poses, blank_images, opencv_yaml, named):
    write_csv(tmp_path / "poses.csv", _matrix_rows(poses, "m", named, "column-major"))
    r = _import(tmp_path / "ds", blank_images, tmp_path / "poses.csv", "csv-matrix",
                opencv_yaml, "--pose-layout", "column-major")
    assert r.exit_code == 0, r.output
    _check_poses(tmp_path / "ds", poses)


@pytest.mark.parametrize("written, asked, hint", [
    ("column-major", "row-major", "this looks column-major: try --pose-layout column-major"),
    ("row-major", "column-major", "this looks row-major: try --pose-layout row-major"),
])
def test_a_matrix_in_the_other_layout_is_refused_with_a_hint(tmp_path, poses, blank_images,
                                                             opencv_yaml, written, asked,
                                                             hint):
    write_csv(tmp_path / "poses.csv", _matrix_rows(poses, "m", True, written))
    r = _import(tmp_path / "ds", blank_images, tmp_path / "poses.csv", "csv-matrix",
                opencv_yaml, "--pose-layout", asked)
    _fails(r, "poses.csv: row 1: the 4x4's last row must be 0 0 0 1, got ")
    assert hint in r.output, r.output
    assert not (tmp_path / "ds").exists()


def test_a_last_row_wrong_either_way_gets_no_hint(tmp_path, poses, blank_images, opencv_yaml):
    rows = _matrix_rows(poses, "m", True)
    rows[0] = rows[0][:13] + [0.0, 0.0, 1.0, 1.0]  # the last column holds t, not 0 0 0 1
    write_csv(tmp_path / "poses.csv", rows)
    r = _import(tmp_path / "ds", blank_images, tmp_path / "poses.csv", "csv-matrix",
                opencv_yaml)
    assert r.exit_code == 2 and "last row must be 0 0 0 1" in r.output, r.output
    assert "--pose-layout" not in r.output


@pytest.mark.parametrize("pose_format", ["visp", "csv-quat"])
def test_the_layout_is_for_matrices_only(tmp_path, poses, blank_images, opencv_yaml,
                                         pose_format):
    write_visp_with_yaml(tmp_path, poses)
    poses_arg = f"{tmp_path}/pose_fPe_*.yaml" if pose_format == "visp" else \
        tmp_path / "poses.csv"
    write_csv(tmp_path / "poses.csv", _quat_rows(poses, "m", True))
    _fails(_import(tmp_path / "ds", blank_images, poses_arg, pose_format, opencv_yaml,
                   "--pose-layout", "column-major"),
           f"--pose-layout column-major: {pose_format} holds no matrix; the layout is for "
           "csv-matrix and json")


@pytest.mark.parametrize("layout", ["row-major", "column-major"])
@pytest.mark.parametrize("units", ["m", "mm"])
def test_json_pose_file(tmp_path, poses, blank_images, opencv_yaml, units, layout):
    # Column-major: the inner lists are R's columns.
    items = [{"image": f"image-{n}.png",
              "R": (T[:3, :3] if layout == "row-major" else T[:3, :3].T).tolist(),
              "t": (T[:3, 3] / MM[units]).tolist()} for n, T in enumerate(poses, 1)]
    (tmp_path / "poses.json").write_text(json.dumps(items))
    r = _import(tmp_path / "ds", blank_images, tmp_path / "poses.json", "json", opencv_yaml,
                "--units", units, "--pose-layout", layout)
    assert r.exit_code == 0, r.output
    _check_poses(tmp_path / "ds", poses)


def _ros_camera_info(path: Path, model: str = "plumb_bob") -> Path:
    path.write_text(yaml.safe_dump({
        "image_width": SIZE[0], "image_height": SIZE[1], "camera_name": "cam",
        "camera_matrix": {"rows": 3, "cols": 3, "data": [v for r in K for v in r]},
        "distortion_model": model,
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": DIST},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": [0.0] * 12}}))
    return path


def _opencv_xml(path: Path) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", np.array(K))
    fs.write("distortion_coefficients", np.array(DIST).reshape(1, -1))
    fs.write("image_width", SIZE[0])
    fs.write("image_height", SIZE[1])
    fs.release()
    return path


def _mmv_dataset(folder: Path) -> Path:
    folder.mkdir()
    (folder / "dataset.json").write_text(json.dumps({
        "format": "mmv-dataset/1",
        "camera": {"image_size": list(SIZE), "K": K, "dist": DIST},
        "board": {"inner_corners": [8, 6], "square_mm": 25.0}, "groups": []}))
    return folder


@pytest.mark.parametrize("make", [_ros_camera_info, _opencv_xml, _mmv_dataset])
def test_intrinsics_files(tmp_path, poses, blank_images, make):
    write_visp_with_yaml(tmp_path, poses)
    intrinsics = make(tmp_path / {"_ros_camera_info": "camera_info.yaml",
                                  "_opencv_xml": "camera.xml",
                                  "_mmv_dataset": "cam"}[make.__name__])
    r = _import(tmp_path / "ds", blank_images, f"{tmp_path}/pose_fPe_*.yaml", "visp",
                intrinsics)
    assert r.exit_code == 0, r.output
    _check_poses(tmp_path / "ds", poses)


def test_eye_to_hand_and_charuco_are_written_as_given(tmp_path, poses, blank_images,
                                                     opencv_yaml):
    write_visp_with_yaml(tmp_path, poses)
    r = _run("import", tmp_path / "ds", "--images", f"{blank_images}/image-*.png", "--poses",
             f"{tmp_path}/pose_fPe_*.yaml", "--pose-format", "visp", "--charuco", "5x7",
             "--square", "30", "--marker", "22", "--dictionary", "DICT_5X5_100",
             "--intrinsics", opencv_yaml, "--setup", "eye_to_hand",
             "--rotation-precision-deg", "0.02", "--translation-precision-mm", "0.05")
    assert r.exit_code == 0, r.output
    raw = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert raw["setup"] == "eye_to_hand"
    assert raw["board"] == {"type": "charuco", "squares": [5, 7], "square_mm": 30.0,
                            "marker_mm": 22.0, "dictionary": "DICT_5X5_100"}
    assert raw["platform"] == {"rotation_precision_deg": 0.02,
                               "translation_precision_mm": 0.05}


def test_the_cli_lists_the_formats_the_importer_reads():
    choices = {p.name: tuple(p.type.choices) for p in all_commands()["import"].params
               if hasattr(p.type, "choices")}
    assert choices["pose_format"] == importer.POSE_FORMATS
    assert choices["pose_layout"] == importer.POSE_LAYOUTS
    assert choices["units"] == tuple(importer.LENGTH_UNITS_MM)
    assert choices["setup"] == importer.SETUPS
    (precision,) = [p for p in all_commands()["import"].params
                    if p.name == "rotation_precision_deg"]
    assert precision.default == importer.DEFAULT_ROTATION_PRECISION_DEG


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A rendered arm session with intrinsics images: two groups of three, four views."""
    out = tmp_path_factory.mktemp("rendered") / "session"
    simulate_session(SimConfig(arm=True, groups=2, measure_triples=0, intrinsics_images=4,
                               seed=3), out)
    return out


def test_imported_images_calibrate_to_the_truth(rendered, tmp_path):
    """A session taken apart into other tools' files (numbered images, one CSV of
    quaternions, board images for the intrinsics), imported and calibrated."""
    dataset = load_dataset(rendered)
    stations = [s for g in dataset.groups for s in g]
    (tmp_path / "shots").mkdir()
    for n, s in enumerate(stations):
        os.link(s.image, tmp_path / "shots" / f"shot_{n:03d}.png")
    write_csv(tmp_path / "poses.csv", _quat_rows([s.T_base_end for s in stations], "m", False))
    r = _run("import", tmp_path / "ds", "--images", f"{tmp_path}/shots/*.png", "--poses",
             tmp_path / "poses.csv", "--pose-format", "csv-quat", "--board", "6x6",
             "--square", "30", "--intrinsics-images", f"{rendered}/intrinsics/*.png")
    assert r.exit_code == 0, r.output
    assert "calibrated from 4 images" in r.output
    imported = load_dataset(tmp_path / "ds")
    assert [p.name for p in imported.intrinsics_images] == [f"{i:03d}.png" for i in range(4)]
    np.testing.assert_allclose(imported.camera.K, dataset.camera.K, rtol=0.02)
    out = tmp_path / "cal.json"
    r = _run("calibrate", tmp_path / "ds", "-o", out, "--method", "park")
    assert r.exit_code == 0, r.output
    X = load_calibration(out).X
    X_true = pose_from_json(json.loads((rendered / "truth.json").read_text())["hand_eye"])
    assert np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3])) < 0.5
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < 5.0


# --- bad input -------------------------------------------------------------------------------

@pytest.fixture
def visp_poses(tmp_path, poses) -> Path:
    folder = tmp_path / "poses"
    folder.mkdir()
    write_visp_with_yaml(folder, poses)
    return folder


def _fails(result, message: str) -> None:
    assert result.exit_code == 2, result.output
    assert message in result.stderr or message in result.output, result.output
    assert "Traceback" not in result.output


def test_an_image_without_its_pose_is_named(tmp_path, visp_poses, blank_images, opencv_yaml):
    (visp_poses / "pose_fPe_4.yaml").unlink()
    _fails(_import(tmp_path / "ds", blank_images, f"{visp_poses}/*.yaml", "visp", opencv_yaml),
           "unpaired: image-4.png: no pose numbered 4")
    assert not (tmp_path / "ds").exists()


def test_a_pose_without_its_image_is_named(tmp_path, visp_poses, blank_images, opencv_yaml,
                                           poses):
    write_visp_with_yaml(visp_poses, poses + [poses[0]])
    _fails(_import(tmp_path / "ds", blank_images, f"{visp_poses}/*.yaml", "visp", opencv_yaml),
           "pose_fPe_7.yaml: no image numbered 7 in --images")


def test_two_images_of_one_number_are_refused(tmp_path, visp_poses, blank_images,
                                              opencv_yaml):
    images = tmp_path / "images"
    images.mkdir()
    for p in blank_images.iterdir():
        os.link(p, images / p.name)
    os.link(blank_images / "image-2.png", images / "image-02.png")
    _fails(_import(tmp_path / "ds", images, f"{visp_poses}/*.yaml", "visp", opencv_yaml),
           "are both numbered 2")


def test_an_existing_dataset_is_not_overwritten(tmp_path, visp_poses, blank_images,
                                                opencv_yaml):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "dataset.json").write_text("{}")
    _fails(_import(tmp_path / "ds", blank_images, f"{visp_poses}/*.yaml", "visp", opencv_yaml),
           "already holds a dataset (dataset.json)")
    assert (tmp_path / "ds" / "dataset.json").read_text() == "{}"


@pytest.mark.parametrize("names", [
    # Not by the last integer alone (the station numbers repeat) ...
    ["g00_s0", "g00_s1", "g00_s2", "g01_s0", "g01_s1", "g01_s2"],
    # ... and not as plain strings (s10 would come before s2).
    ["s2", "s3", "s4", "s9", "s10", "s11"],
])
def test_row_order_takes_the_images_numbers_as_numbers(tmp_path, poses, opencv_yaml, names):
    for name in names:
        cv2.imwrite(str(tmp_path / f"{name}.png"), np.zeros(SIZE[::-1], np.uint8))
    write_csv(tmp_path / "poses.csv", _quat_rows(poses, "m", False))
    r = _run("import", tmp_path / "ds", "--images", f"{tmp_path}/*.png", "--poses",
             tmp_path / "poses.csv", "--pose-format", "csv-quat", "--board", "8x6",
             "--square", "25", "--intrinsics", opencv_yaml)
    assert r.exit_code == 0, r.output
    (group,) = load_dataset(tmp_path / "ds").groups
    assert [s.image.stem for s in group] == names
    for s, T in zip(group, poses):
        np.testing.assert_allclose(s.T_base_end, T, atol=EXACT, rtol=0)


def test_row_order_needs_as_many_rows_as_images(tmp_path, poses, blank_images, opencv_yaml):
    write_csv(tmp_path / "poses.csv", _quat_rows(poses[:5], "m", False))
    _fails(_import(tmp_path / "ds", blank_images, tmp_path / "poses.csv", "csv-quat",
                   opencv_yaml), "6 images (--images) but 5 pose rows (--poses)")


@pytest.mark.parametrize("pose_format, edit, message", [
    ("csv-matrix", lambda rows: rows[:2] + [rows[2][:12]] + rows[3:],
     "poses.csv: row 3: csv-matrix takes 16 numbers, or an image name and 16, got 12 cells"),
    ("csv-matrix", lambda rows: rows[:1] + [rows[1][:3] + ["abc"] + rows[1][4:]] + rows[2:],
     "poses.csv: row 2: 'abc' is not a number"),
    ("csv-matrix", lambda rows: [rows[0][:1] + [2.0 * v for v in rows[0][1:13]]
                                 + rows[0][13:]] + rows[1:],
     "poses.csv: row 1: R: must be a rotation matrix, but max |R'R - I|"),
    ("csv-matrix", lambda rows: [rows[0][:1] + [-v for v in rows[0][1:13]] + rows[0][13:]]
     + rows[1:], "poses.csv: row 1: R: must be a rotation matrix, got a reflection"),
    ("csv-matrix", lambda rows: [rows[0][:13] + [0.0, 0.0, 1.0, 1.0]] + rows[1:],
     "poses.csv: row 1: the 4x4's last row must be 0 0 0 1"),
    ("csv-quat", lambda rows: [rows[0][:4] + [0.5, 0.5, 0.5, 0.9]] + rows[1:],
     "poses.csv: row 1: qx qy qz qw must be a unit quaternion"),
    ("csv-quat", lambda rows: [rows[0][1:]] + rows[1:],
     "some rows name their image and some do not"),
])
def test_bad_csv_rows_are_named(tmp_path, poses, blank_images, opencv_yaml, pose_format,
                                edit, message):
    rows = (_matrix_rows if pose_format == "csv-matrix" else _quat_rows)(poses, "m", True)
    write_csv(tmp_path / "poses.csv", edit(rows))
    _fails(_import(tmp_path / "ds", blank_images, tmp_path / "poses.csv", pose_format,
                   opencv_yaml), message)


@pytest.mark.parametrize("items, message", [
    ({"image": "image-1.png"}, "the top level must be a list"),
    ([{"image": "image-1.png", "t": [0, 0, 0]}], "poses.json: [0].R: missing"),
    ([{"image": "image-1.png", "R": np.eye(3).tolist(), "t": [0, 0]}],
     "poses.json: [0].t: must be a 3 array"),
    ([{"image": 3, "R": np.eye(3).tolist(), "t": [0, 0, 0]}],
     "poses.json: [0].image: must be a string"),
    ([], "poses.json: holds no pose"),
])
def test_bad_json_poses_are_named(tmp_path, blank_images, opencv_yaml, items, message):
    (tmp_path / "poses.json").write_text(json.dumps(items))
    _fails(_import(tmp_path / "ds", blank_images, tmp_path / "poses.json", "json",
                   opencv_yaml), message)


def test_csv_and_json_take_one_file(tmp_path, blank_images, opencv_yaml):
    for name in ("a.csv", "b.csv"):
        (tmp_path / name).write_text("")
    _fails(_import(tmp_path / "ds", blank_images, f"{tmp_path}/*.csv", "csv-quat",
                   opencv_yaml), "--poses: csv-quat takes one file of every pose, got 2")


@pytest.mark.parametrize("text, match", [
    ("rows: 6\ncols: 1\n", "data: missing"),
    ("rows: 4\ncols: 1\ndata: [[1], [2], [3], [4]]\n", "rows: a vpPoseVector has 6, got 4"),
    ("rows: 6\ncols: 1\ndata:\n  - [1]\n  - [2]\n",
     r"must hold 6 finite numbers.*got \[\[1\], \[2\]\]"),
    ("rows: 6\ncols: 1\ndata: [[1], [2], [3], [4], [5], [x]]\n", "must hold 6 finite numbers"),
    ("data: [[1], [2]\n", "not a YAML file"),
])
def test_visp_reader_refuses_what_is_not_a_pose_vector(tmp_path, text, match):
    p = tmp_path / "pose_fPe_1.yaml"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        read_visp_pose(p)


def test_visp_reader_takes_opencvs_directive_and_a_flow_list(tmp_path):
    p = tmp_path / "pose_fPe_1.yaml"
    p.write_text("%YAML:1.0\n---\nrows: 6\ncols: 1\ndata: [[0.1], [-0.2], [3e-1], [0], [0], "
                 "[1.5707963267948966]]\n")
    T = read_visp_pose(p)
    np.testing.assert_allclose(T[:3, 3], [100.0, -200.0, 300.0])
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_visp_reader_names_an_unreadable_file(tmp_path):
    with pytest.raises(InputError, match="pose_fPe_9.yaml: cannot read"):
        read_visp_pose(tmp_path / "pose_fPe_9.yaml")


@pytest.mark.parametrize("text, message", [
    ("%YAML:1.0\n---\nimage_width: 720\nimage_height: 576\n",
     "camera_matrix: missing, or not an OpenCV matrix"),
    ("image_width: 720\nimage_height: 576\ncamera_matrix: {rows: 3, cols: 3}\n",
     "camera_matrix.data: missing"),
    ("image_width: 720\ncamera_matrix: {data: [1]}\n", "image_height: missing"),
    ("distortion_model: equidistant\n",
     "distortion_model: 'equidistant' is not OpenCV's pinhole model"),
    ("image_width: 720\nimage_height: 576\ncamera_matrix: {data: [1, 2, 3]}\n"
     "distortion_coefficients: {data: [0, 0, 0, 0, 0]}\n", "camera_matrix: must hold 3x3"),
    ("image_width: 720\nimage_height: 576\ncamera_matrix: {data: [570, 0, 360, 0, 570, 288, "
     "0, 0, 1]}\ndistortion_coefficients: {data: [0, 0, 0]}\n",
     "distortion_coefficients: must hold 4, 5, 8, 12 or 14"),
    ("- just\n- a list\n", "expected a ROS camera_info mapping"),
])
def test_bad_intrinsics_files_are_named(tmp_path, visp_poses, blank_images, text, message):
    bad = tmp_path / "intrinsics.yaml"
    bad.write_text(text)
    _fails(_import(tmp_path / "ds", blank_images, f"{visp_poses}/*.yaml", "visp", bad),
           f"intrinsics.yaml: {message}")


def test_images_must_be_the_intrinsics_size(tmp_path, visp_poses, opencv_yaml, poses):
    for n in range(1, len(poses) + 1):
        cv2.imwrite(str(tmp_path / f"image-{n}.png"), np.zeros((480, 640), np.uint8))
    _fails(_import(tmp_path / "ds", tmp_path, f"{visp_poses}/*.yaml", "visp", opencv_yaml),
           "image-1.png: the image is 640x480 but the intrinsics are for 720x576")


@pytest.mark.parametrize("args, message", [
    (["--board", "8x6", "--charuco", "5x7"], "give --board COLSxROWS (a chessboard) or"),
    ([], "give --board COLSxROWS (a chessboard) or"),
    (["--charuco", "5x7"], "--charuco needs --marker-mm MM and --dictionary NAME"),
    (["--board", "8x6", "--marker", "20"], "--marker-mm and --dictionary are for --charuco"),
    (["--board", "8x6", "--intrinsics-images", "x/*.png"],
     "give --intrinsics FILE or --intrinsics-images GLOB (one)"),
    (["--board", "1x6"], "at least 2x2 inner corners"),
])
def test_bad_options_are_refused(tmp_path, visp_poses, blank_images, opencv_yaml, args,
                                 message):
    r = _run("import", tmp_path / "ds", "--images", f"{blank_images}/*.png", "--poses",
             f"{visp_poses}/*.yaml", "--pose-format", "visp", "--square", "25",
             "--intrinsics", opencv_yaml, *args)
    assert r.exit_code == 2 and message in r.output, r.output


def test_a_glob_that_matches_nothing_is_named(tmp_path, visp_poses, opencv_yaml):
    _fails(_import(tmp_path / "ds", tmp_path / "none", f"{visp_poses}/*.yaml", "visp",
                   opencv_yaml), "--images '")
    with pytest.raises(InputError, match="matches no file"):
        importer.expand_glob(str(tmp_path / "none" / "*.png"), "--images")


def test_three_stations_at_least(tmp_path, poses, opencv_yaml):
    for n in (1, 2):
        cv2.imwrite(str(tmp_path / f"image-{n}.png"), np.zeros(SIZE[::-1], np.uint8))
    write_csv(tmp_path / "poses.csv", _quat_rows(poses[:2], "m", False))
    _fails(_import(tmp_path / "ds", tmp_path, tmp_path / "poses.csv", "csv-quat",
                   opencv_yaml), "2 stations paired; a calibration needs at least 3")


def test_the_summary_names_the_intrinsics_files_kind_and_what_reading_chose(tmp_path):
    import cv2
    from click.testing import CliRunner

    from mmv.cli import main

    for i in range(3):
        cv2.imwrite(str(tmp_path / f"image-{i}.png"), np.full((48, 64), 128, np.uint8))
    (tmp_path / "poses.csv").write_text("".join(
        f"image-{i}.png,0.1,0.{i},0.3,0,0,0,1\n" for i in range(3)))
    (tmp_path / "camera.xml").write_text(
        "<?xml version='1.0'?><root><camera><name>Cam</name><image_width>64</image_width>"
        "<image_height>48</image_height><model><type>perspectiveProjWithoutDistortion</type>"
        "<px>60</px><py>60</py><u0>32</u0><v0>24</v0></model></camera></root>")
    result = CliRunner().invoke(main, [
        "import", str(tmp_path / "out"), "--images", str(tmp_path / "image-*.png"),
        "--poses", str(tmp_path / "poses.csv"), "--pose-format", "csv-quat",
        "--board", "9x6", "--square-mm", "26.2", "--intrinsics", str(tmp_path / "camera.xml")])
    assert result.exit_code == 0, result.output
    line = next(x for x in result.output.splitlines() if x.startswith("camera 64x48"))
    assert "(ViSP camera XML; " in line and "'Cam'" in line


def test_a_camera_of_a_file_of_several_is_chosen_by_name(tmp_path):
    import cv2
    from click.testing import CliRunner

    from mmv.cli import main

    for i in range(3):
        cv2.imwrite(str(tmp_path / f"image-{i}.png"), np.full((48, 64), 128, np.uint8))
    (tmp_path / "poses.csv").write_text("".join(
        f"image-{i}.png,0.1,0.{i},0.3,0,0,0,1\n" for i in range(3)))

    def camera(name, px):
        return (f"<camera><name>{name}</name><image_width>64</image_width><image_height>48"
                f"</image_height><model><type>perspectiveProjWithoutDistortion</type><px>{px}"
                f"</px><py>{px}</py><u0>32</u0><v0>24</v0></model></camera>")

    (tmp_path / "cameras.xml").write_text(
        f"<?xml version='1.0'?><root>{camera('Left', 60)}{camera('Right', 70)}</root>")
    base = ["import", "--images", str(tmp_path / "image-*.png"), "--poses",
            str(tmp_path / "poses.csv"), "--pose-format", "csv-quat", "--board", "9x6",
            "--square-mm", "26.2", "--intrinsics", str(tmp_path / "cameras.xml")]
    refused = CliRunner().invoke(main, [base[0], str(tmp_path / "a"), *base[1:]])
    assert refused.exit_code == 2
    chosen = CliRunner().invoke(main, [base[0], str(tmp_path / "b"), *base[1:],
                                       "--intrinsics-camera", "Right"])
    assert chosen.exit_code == 0, chosen.output
    K = json.loads((tmp_path / "b/dataset.json").read_text())["camera"]["K"]
    assert K[0][0] == 70.0
    lone = CliRunner().invoke(main, [base[0], str(tmp_path / "c"), "--intrinsics-camera", "x",
                                     *[a for a in base[1:] if a != "--intrinsics"
                                       and a != str(tmp_path / "cameras.xml")],
                                     "--intrinsics-images", str(tmp_path / "image-*.png")])
    assert lone.exit_code == 2 and "--intrinsics-camera" in lone.output


def test_a_measure_group_is_declared_at_import(tmp_path, poses, blank_images, opencv_yaml):
    # The six views for calibration, and three of them again as the measure group.
    write_visp_with_yaml(tmp_path, poses)
    (tmp_path / "m").mkdir()
    write_visp_with_yaml(tmp_path / "m", poses[:3])
    for n in range(1, 4):
        os.link(blank_images / f"image-{n}.png", tmp_path / "m" / f"view-{n}.png")
    r = _import(tmp_path / "ds", blank_images, f"{tmp_path}/pose_fPe_*.yaml", "visp",
                opencv_yaml, "--measure-images", f"{tmp_path}/m/view-*.png",
                "--measure-poses", f"{tmp_path}/m/pose_fPe_*.yaml")
    assert r.exit_code == 0, r.output
    assert "measure group: 3 stations" in r.output
    dataset = load_dataset(tmp_path / "ds")
    (measure,) = dataset.measure
    assert [s.image.parent.name for s in measure] == ["measure"] * 3
    for s, T in zip(measure, poses[:3]):
        np.testing.assert_allclose(s.T_base_end, T, atol=EXACT, rtol=0)
    # Together or not at all.
    r = _import(tmp_path / "ds2", blank_images, f"{tmp_path}/pose_fPe_*.yaml", "visp",
                opencv_yaml, "--measure-images", f"{tmp_path}/m/view-*.png")
    assert r.exit_code == 2 and "--measure-images and --measure-poses together" in r.output
