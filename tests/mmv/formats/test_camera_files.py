"""Intrinsics files of other tools: ViSP's camera XML, ROS camera_info and CameraInfo
messages, Kalibr's camchain, told by content; bad and hostile files refused by name
(issue 23)."""

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from mmv.cli import main
from mmv.errors import InputError
from mmv.eval.bench_real import default_real_folder
from mmv.formats.camera_files import MAX_FILE_BYTES, read_intrinsics, read_intrinsics_file

EXACT = 1e-9
K = [[570.0, 0.0, 359.5], [0.0, 571.0, 287.5], [0.0, 0.0, 1.0]]
SIZE = (720, 576)
# The GPL tutorial set is read where it lies, never copied into the repository.
REAL = default_real_folder()


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _check(camera, K_=K, dist=None, size=SIZE) -> None:
    assert camera.image_size == size
    np.testing.assert_allclose(camera.K, K_, atol=EXACT)
    if dist is not None:
        np.testing.assert_allclose(camera.dist, dist, atol=EXACT)


# --- ViSP ----------------------------------------------------------------------------------

def visp_xml(cameras: list[tuple[str, list[tuple[str, dict]]]], size=SIZE) -> str:
    """A vpXmlParserCamera file: per camera its name and its models (type, values)."""
    out = ['<?xml version="1.0"?>', "<root>"]
    for name, models in cameras:
        out += ["  <camera>", f"    <name>{name}</name>",
                f"    <image_width>{size[0]}</image_width>",
                f"    <image_height>{size[1]}</image_height>"]
        for kind, values in models:
            out += ["    <model>", f"      <type>{kind}</type>",
                    *(f"      <{k}>{v}</{k}>" for k, v in values.items()), "    </model>"]
        out.append("  </camera>")
    return "\n".join([*out, "</root>", ""])


PLAIN = ("perspectiveProjWithoutDistortion", {"px": 569.0, "py": 570.0, "u0": 359.0,
                                              "v0": 287.0})
DISTORTED = ("perspectiveProjWithDistortion", {"px": 570.0, "py": 571.0, "u0": 359.5,
                                               "v0": 287.5, "kud": -0.2, "kdu": 0.21})


def test_visp_reads_the_model_with_distortion_kud_as_k1(tmp_path):
    path = _write(tmp_path / "camera.xml", visp_xml([("Camera", [PLAIN, DISTORTED])]))
    read = read_intrinsics_file(path)
    assert read.kind == "ViSP camera XML"
    _check(read.camera, dist=[-0.2, 0, 0, 0, 0])
    assert "perspectiveProjWithDistortion" in read.notes[0]


def test_visp_kud_is_opencvs_k1_exactly(tmp_path):
    """ViSP's u = u0 + px x (1 + kud r^2) (vpMeterPixelConversion), written out here, against
    OpenCV's projection of the camera read."""
    import cv2

    path = _write(tmp_path / "camera.xml", visp_xml([("Camera", [DISTORTED])]))
    camera = read_intrinsics(path)
    v = DISTORTED[1]
    xy = np.random.default_rng(1).uniform(-0.5, 0.5, (20, 2))
    r2 = (xy ** 2).sum(axis=1, keepdims=True)
    q_visp = np.array([v["u0"], v["v0"]]) + np.array([v["px"], v["py"]]) * xy * (1 + v["kud"] * r2)
    p = np.c_[xy, np.ones(len(xy))]
    q, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    np.testing.assert_allclose(q.reshape(-1, 2), q_visp, atol=EXACT)


def test_visp_without_distortion_reads_no_distortion(tmp_path):
    path = _write(tmp_path / "camera.xml", visp_xml([("Camera", [PLAIN])]))
    _check(read_intrinsics(path), [[569, 0, 359], [0, 570, 287], [0, 0, 1]], [0] * 5)


def test_visp_of_several_cameras_needs_a_name(tmp_path):
    path = _write(tmp_path / "camera.xml",
                  visp_xml([("left", [DISTORTED]), ("right", [PLAIN])]))
    with pytest.raises(InputError, match=r"camera.xml: holds 2 cameras \('left' 720x576, "
                                         r"'right' 720x576\); mmv reads a file of one"):
        read_intrinsics(path)
    _check(read_intrinsics(path, "right"), [[569, 0, 359], [0, 570, 287], [0, 0, 1]])
    with pytest.raises(InputError, match="no camera named 'middle'; it holds 'left', 'right'"):
        read_intrinsics(path, "middle")


@pytest.mark.parametrize("models, message", [
    ([("ProjWithKannalaBrandtDistortion", {"px": 1, "py": 1, "u0": 1, "v0": 1})],
     "ProjWithKannalaBrandtDistortion is a fisheye model"),
    ([("perspectiveProjWithDistortion", {"px": 570.0, "py": 571.0, "u0": 1, "v0": 1})],
     r"camera.model.kud: must be a number, got None"),
    ([("perspectiveProjWithoutDistortion", {"px": "nan", "py": 1, "u0": 1, "v0": 1})],
     r"camera.model.px: must be finite"),
    ([("perspectiveProjWithoutDistortion", {"px": -5, "py": 1, "u0": 1, "v0": 1})],
     r"camera.model \(px, py, u0, v0\): must be finite with positive focal lengths"),
])
def test_bad_visp_files_are_named(tmp_path, models, message):
    path = _write(tmp_path / "camera.xml", visp_xml([("Camera", models)]))
    with pytest.raises(InputError, match=message):
        read_intrinsics(path)


@pytest.mark.skipif(not REAL.is_dir(), reason="the ViSP tutorial set is not on this machine")
def test_visps_own_camera_xml_is_read_where_it_lies():
    camera = read_intrinsics(REAL / "camera.xml")
    _check(camera, [[605.146728515625, 0, 325.53253173828125],
                    [0, 604.79150390625, 244.95083618164062], [0, 0, 1]], [0] * 5, (640, 480))


@pytest.mark.skipif(not REAL.is_dir(), reason="the ViSP tutorial set is not on this machine")
def test_the_visp_set_imports_with_its_camera_xml_and_calibrates_near_visps_result(tmp_path):
    from mmv.calibration.geometry import rotation_error_rad
    from mmv.eval.bench_real import visp_reference
    from mmv.formats.calibration_file import load_calibration

    r = CliRunner().invoke(main, [
        "import", str(tmp_path / "ds"), "--images", f"{REAL}/image-*.png",
        "--poses", f"{REAL}/pose_fPe_*.yaml", "--pose-format", "visp", "--board", "9x6",
        "--square-mm", "26.2", "--intrinsics", str(REAL / "camera.xml")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["calibrate", str(tmp_path / "ds"), "-o",
                                  str(tmp_path / "cal.json"), "-q"])
    assert r.exit_code == 0, r.output
    X, X_visp = load_calibration(tmp_path / "cal.json").X, visp_reference()
    # ViSP's result is an estimate, not the truth: measured 0.24 deg and 2.5 mm apart.
    assert np.degrees(rotation_error_rad(X[:3, :3], X_visp[:3, :3])) < 0.5
    assert np.linalg.norm(X[:3, 3] - X_visp[:3, 3]) < 5.0


# --- ROS -----------------------------------------------------------------------------------

def ros2_message(**changes) -> dict:
    """A sensor_msgs/CameraInfo as ros2 topic echo prints it."""
    msg = {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "camera_optical_frame"},
           "height": SIZE[1], "width": SIZE[0], "distortion_model": "plumb_bob",
           "d": [-0.25, 0.1, 0.001, -0.002, 0.0], "k": [v for r in K for v in r],
           "r": np.eye(3).ravel().tolist(), "p": [0.0] * 12, "binning_x": 0, "binning_y": 0,
           "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0,
                   "do_rectify": False}}
    msg.update(changes)
    return msg


def test_a_ros2_camera_info_message_is_read(tmp_path):
    path = _write(tmp_path / "info.yaml", yaml.safe_dump(ros2_message()) + "---\n")
    read = read_intrinsics_file(path)
    assert read.kind == "ROS CameraInfo message"
    _check(read.camera, dist=[-0.25, 0.1, 0.001, -0.002, 0.0])


def test_a_ros1_camera_info_message_with_capitals_is_read(tmp_path):
    msg = ros2_message()
    msg["K"], msg["D"] = msg.pop("k"), msg.pop("d")
    _check(read_intrinsics(_write(tmp_path / "info.yaml", yaml.safe_dump(msg))),
           dist=[-0.25, 0.1, 0.001, -0.002, 0.0])


def test_a_stream_of_messages_reads_the_first(tmp_path):
    text = yaml.safe_dump(ros2_message()) + "---\n" + yaml.safe_dump(ros2_message(width=1))
    read = read_intrinsics_file(_write(tmp_path / "info.yaml", text))
    assert read.camera.image_size == SIZE and "holds 2 YAML documents" in read.notes[0]


def test_a_rational_message_keeps_its_eight_coefficients(tmp_path):
    d = [-0.25, 0.1, 0.0, 0.0, 0.01, 0.02, 0.03, 0.04]
    path = _write(tmp_path / "info.yaml",
                  yaml.safe_dump(ros2_message(distortion_model="rational_polynomial", d=d)))
    _check(read_intrinsics(path), dist=d)


def test_an_empty_d_is_no_distortion(tmp_path):
    read = read_intrinsics_file(_write(tmp_path / "info.yaml", yaml.safe_dump(ros2_message(d=[]))))
    _check(read.camera, dist=[0] * 5)
    assert "d: empty" in read.notes[0]


@pytest.mark.parametrize("changes, message", [
    ({"distortion_model": "equidistant", "d": [0.1, 0, 0, 0]},
     "distortion_model: 'equidistant' is not OpenCV's pinhole model .*it is a fisheye model"),
    ({"k": [0.0] * 9}, "k: all zero: the camera that published it was not calibrated"),
    ({"binning_x": 2}, "binning_x: 2; k is of the unbinned image"),
    ({"roi": {"x_offset": 10, "y_offset": 0, "width": 100, "height": 100}},
     "roi: a region of interest"),
    ({"k": [1, 2, 3]}, "k: must hold 3x3 numbers"),
    ({"d": [0.1, 0.2, 0.3]}, "d: must hold 4, 5, 8, 12 or 14"),
    ({"width": "wide"}, "width: must be a positive integer"),
])
def test_bad_ros_messages_are_named(tmp_path, changes, message):
    path = _write(tmp_path / "info.yaml", yaml.safe_dump(ros2_message(**changes)))
    with pytest.raises(InputError, match=message):
        read_intrinsics(path)


def test_a_ros_message_without_its_height_is_named(tmp_path):
    msg = ros2_message()
    del msg["height"]
    with pytest.raises(InputError, match="height: missing"):
        read_intrinsics(_write(tmp_path / "info.yaml", yaml.safe_dump(msg)))


def test_a_ros_camera_info_file_is_still_read(tmp_path):
    info = {"image_width": SIZE[0], "image_height": SIZE[1], "camera_name": "cam",
            "camera_matrix": {"rows": 3, "cols": 3, "data": [v for r in K for v in r]},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": 5, "data": [-0.2, 0, 0, 0, 0]}}
    read = read_intrinsics_file(_write(tmp_path / "ost.yaml", yaml.safe_dump(info)))
    assert read.kind == "ROS camera_info"
    _check(read.camera, dist=[-0.2, 0, 0, 0, 0])


# --- Kalibr --------------------------------------------------------------------------------

def kalibr_camera(**changes) -> dict:
    cam = {"cam_overlaps": [1], "camera_model": "pinhole",
           "distortion_coeffs": [-0.28, 0.07, 0.0002, 1.7e-05], "distortion_model": "radtan",
           "intrinsics": [570.0, 571.0, 359.5, 287.5], "resolution": list(SIZE),
           "rostopic": "/cam0/image_raw"}
    cam.update(changes)
    return cam


def test_kalibr_reads_cam0_and_says_so(tmp_path):
    chain = {"cam0": kalibr_camera(),
             "cam1": kalibr_camera(intrinsics=[500.0, 500.0, 300.0, 200.0],
                                   T_cn_cnm1=np.eye(4).tolist())}
    path = _write(tmp_path / "camchain.yaml", yaml.safe_dump(chain))
    read = read_intrinsics_file(path)
    assert read.kind == "Kalibr camchain"
    _check(read.camera, dist=[-0.28, 0.07, 0.0002, 1.7e-05])
    assert "holds cam0, cam1; cam0 is read" in read.notes[0]
    _check(read_intrinsics(path, "cam1"), [[500, 0, 300], [0, 500, 200], [0, 0, 1]])


def test_kalibr_without_distortion_reads_zeros(tmp_path):
    path = _write(tmp_path / "camchain.yaml", yaml.safe_dump(
        {"cam0": kalibr_camera(distortion_model="none", distortion_coeffs=[])}))
    _check(read_intrinsics(path), dist=[0] * 4)


@pytest.mark.parametrize("changes, message", [
    ({"distortion_model": "equidistant"}, "cam0.distortion_model: 'equidistant', a fisheye"),
    ({"camera_model": "omni"}, "cam0.camera_model: 'omni'; mmv's camera is the pinhole"),
    ({"distortion_coeffs": [0.1, 0.2]}, r"cam0.distortion_coeffs: radtan takes 4 numbers"),
    ({"intrinsics": [570.0, 571.0, 359.5]}, r"cam0.intrinsics: must be \[fu, fv, pu, pv\]"),
    ({"resolution": [720]}, r"cam0.resolution: must be \[width, height\]"),
    ({"resolution": [720, -1]}, r"cam0.resolution\[1\]: must be a positive integer"),
])
def test_bad_kalibr_files_are_named(tmp_path, changes, message):
    path = _write(tmp_path / "camchain.yaml", yaml.safe_dump({"cam0": kalibr_camera(**changes)}))
    with pytest.raises(InputError, match=message):
        read_intrinsics(path)


def test_a_kalibr_camera_without_its_model_is_named(tmp_path):
    cam = kalibr_camera()
    del cam["camera_model"]
    with pytest.raises(InputError, match="cam0.camera_model: missing"):
        read_intrinsics(_write(tmp_path / "camchain.yaml", yaml.safe_dump({"cam0": cam})))
    with pytest.raises(InputError, match="no camera 'cam3'; it holds cam0"):
        read_intrinsics(tmp_path / "camchain.yaml", "cam3")


# --- the kind, from content ----------------------------------------------------------------

def test_an_opencv_xml_file_is_told_by_its_root(tmp_path):
    import cv2

    path = tmp_path / "intrinsics.txt"  # the suffix says nothing
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_XML)
    fs.write("camera_matrix", np.array(K))
    fs.write("distortion_coefficients", np.zeros((5, 1)))
    fs.write("image_width", SIZE[0])
    fs.write("image_height", SIZE[1])
    fs.release()
    read = read_intrinsics_file(path)
    assert read.kind == "OpenCV FileStorage"
    _check(read.camera, dist=[0] * 5)
    with pytest.raises(InputError, match="holds one camera; a camera name is for ViSP"):
        read_intrinsics(path, "cam0")


@pytest.mark.parametrize("text, message", [
    ("<robot><camera/></robot>\n",
     r"XML root <robot>: expected OpenCV's <opencv_storage> .* or ViSP's <root><camera>"),
    ("<root><camera>\n", "not an XML file"),
    ('<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY a "aaaa">]>\n<root><camera/></root>\n',
     "declares a DOCTYPE or entities, which no camera file does"),
    ("fx: 570\nfy: 571\n", "holds none of camera_matrix .*, k .* or cam0 .*; its keys: fx, fy"),
    ("- a\n- list\n", "expected a ROS camera_info mapping"),
    ("k: &a [*a]\n", "an alias refers to the node that holds it"),
    ("k: [" * 2000 + "]" * 2000 + "\n", "not a YAML file|nests too deep"),
])
def test_files_of_no_known_kind_are_named(tmp_path, text, message):
    path = _write(tmp_path / "intrinsics.yaml", text)
    with pytest.raises(InputError, match=message):
        read_intrinsics(path)


def test_a_yaml_bomb_is_refused_without_being_expanded(tmp_path):
    """Ten nested aliases of ten: 10^10 values from 300 bytes."""
    lines = ["a0: &a0 [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 10)]
    path = _write(tmp_path / "bomb.yaml", "\n".join([*lines, "k: *a9", ""]))
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="aliases expand to more than"):
        read_intrinsics(path)
    assert time.perf_counter() - t0 < 5.0  # generous: it is a linear walk of 100 nodes


def test_a_file_over_the_size_cap_is_refused_unread(tmp_path):
    path = _write(tmp_path / "big.yaml", "k: [" + "1, " * (MAX_FILE_BYTES // 3) + "1]\n")
    with pytest.raises(InputError, match="bytes is no intrinsics file"):
        read_intrinsics(path)


def test_a_missing_file_and_an_mmv_file_with_a_name_are_named(tmp_path):
    with pytest.raises(InputError, match="intrinsics file not found"):
        read_intrinsics(tmp_path / "nothing.yaml")
    (tmp_path / "calibration.json").write_text(json.dumps({"format": "mmv-calibration/1"}))
    with pytest.raises(InputError, match="an mmv file holds one camera"):
        read_intrinsics(tmp_path / "calibration.json", "cam0")
