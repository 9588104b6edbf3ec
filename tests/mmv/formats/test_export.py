"""``mmv export``: every format read back the way the tool that owns it reads it (issues 12
and 23): easy_handeye's and easy_handeye2's loaders mirrored, tf2_ros's argument parsing
mirrored, the launch file parsed, the URDF loaded by yourdfpy, OpenCV's FileStorage."""

import argparse
import ast
import io
import json
import shlex
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
import yourdfpy
from click.testing import CliRunner

from mmv.calibration.geometry import rot_x, rot_y
from mmv.cli import main
from mmv.cli.main import all_commands
from mmv.formats import exporter
from mmv.formats.calibration_file import load_calibration
from mmv.formats.records import pose_from_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

DATA = Path(__file__).resolve().parents[3] / "data"
EXACT = 1e-9
MM = {"m": 1000.0, "mm": 1.0}
OPTICAL = "camera_optical_frame"


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module", params=["eye_in_hand", "eye_to_hand"])
def calibration(request, tmp_path_factory) -> Path:
    """calibration.json of a small simulated arm session of board poses (park)."""
    folder = tmp_path_factory.mktemp(request.param)
    simulate_session(SimConfig(arm=True, eye_to_hand=request.param == "eye_to_hand",
                               poses_only=True, groups=3, measure_triples=0, seed=5),
                     folder / "session")
    out = folder / "calibration.json"
    result = _run("calibrate", folder / "session", "-o", out, "--method", "park")
    assert result.exit_code == 0, result.output
    return out


def _X(path: Path) -> np.ndarray:
    return pose_from_json(json.loads(path.read_text())["hand_eye"])


def _X_m(path: Path) -> np.ndarray:
    """X with its translation in metres, as every ROS format and URDF carry it."""
    X = _X(path)
    X[:3, 3] /= 1000.0
    return X


def _R_from_quaternion(x, y, z, w) -> np.ndarray:
    """Hamilton's unit quaternion as a rotation matrix, written out."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _T(xyz, q_xyzw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _R_from_quaternion(*q_xyzw), xyz
    return T


# --- easy_handeye (ROS 1, 0.4 and later): HandeyeCalibration.from_dict's key access ---

def _easy_handeye_parameters(namespace, move_group_namespace="/", move_group="manipulator",
                             eye_on_hand=None, robot_base_frame=None, robot_effector_frame=None,
                             tracking_base_frame=None, tracking_marker_frame=None):
    """HandeyeCalibrationParameters(**in_dict['parameters']): its keyword arguments, so that
    a key it does not take fails here as it fails there (TypeError)."""
    return {"eye_on_hand": eye_on_hand, "robot_base_frame": robot_base_frame,
            "robot_effector_frame": robot_effector_frame,
            "tracking_base_frame": tracking_base_frame}


def _easy_handeye_from_dict(doc: dict) -> tuple[str, str, np.ndarray]:
    """(frame_id, child_frame_id, T) of the TransformStamped easy_handeye builds and
    publishes: effector (eye-on-hand) or base to the tracking base."""
    parameters = _easy_handeye_parameters(**doc["parameters"])
    tr = doc["transformation"]
    frame_id = parameters["robot_effector_frame" if parameters["eye_on_hand"]
                          else "robot_base_frame"]
    return (frame_id, parameters["tracking_base_frame"],
            _T((tr["x"], tr["y"], tr["z"]), (tr["qx"], tr["qy"], tr["qz"], tr["qw"])))


# --- easy_handeye2 (ROS 2): yaml -> set_message_fields(HandeyeCalibration(), ...) ---

_EASY_HANDEYE2_MESSAGE = {
    "parameters": {"name": str, "calibration_type": str, "robot_base_frame": str,
                   "robot_effector_frame": str, "tracking_base_frame": str,
                   "tracking_marker_frame": str, "freehand_robot_movement": bool,
                   "move_group_namespace": str, "move_group": str},
    "transform": {"translation": dict.fromkeys("xyz", float),
                  "rotation": dict.fromkeys("xyzw", float)},
}


def _set_message_fields(fields: dict, values: dict) -> dict:
    """rosidl's set_message_fields: a key that is no field of the message fails, a nested
    message is filled field by field; here each value must also have its field's type."""
    for key, value in values.items():
        if key not in fields:
            raise AttributeError(f"message has no field {key!r}")
        if isinstance(fields[key], dict):
            _set_message_fields(fields[key], value)
        else:
            assert type(value) is fields[key], (key, value)
    return values


def _easy_handeye2_load(doc: dict) -> tuple[str, str, np.ndarray]:
    """(frame_id, child_frame_id, T) as easy_handeye2's publisher sends it."""
    msg = _set_message_fields(_EASY_HANDEYE2_MESSAGE, doc)
    p, tr = msg["parameters"], msg["transform"]
    assert p["calibration_type"] in ("eye_in_hand", "eye_on_base")
    frame_id = p["robot_effector_frame" if p["calibration_type"] == "eye_in_hand"
                 else "robot_base_frame"]
    return (frame_id, p["tracking_base_frame"],
            _T([tr["translation"][k] for k in "xyz"], [tr["rotation"][k] for k in "xyzw"]))


# --- tf2_ros static_transform_publisher's command line ---

def _parse(parser: argparse.ArgumentParser, args: list[str]) -> argparse.Namespace:
    try:
        return parser.parse_args(args)
    except (SystemExit, argparse.ArgumentError):
        raise AssertionError(f"static_transform_publisher refuses {args}") from None


def _static_transform_publisher_named(args: list[str]) -> tuple[str, str, np.ndarray]:
    """ROS 2's named flags (rpy flags left out: the export gives the quaternion)."""
    parser = argparse.ArgumentParser(exit_on_error=False)
    for k, default in (("x", 0.0), ("y", 0.0), ("z", 0.0), ("qx", 0.0), ("qy", 0.0),
                       ("qz", 0.0), ("qw", 1.0)):
        parser.add_argument(f"--{k}", type=float, default=default)
    parser.add_argument("--frame-id", required=True)
    parser.add_argument("--child-frame-id", required=True)
    a = _parse(parser, args)
    return a.frame_id, a.child_frame_id, _T((a.x, a.y, a.z), (a.qx, a.qy, a.qz, a.qw))


def _static_transform_publisher_positional(args: list[str]) -> tuple[str, str, np.ndarray]:
    """ROS 1's, and every ROS 2 release's, ``x y z qx qy qz qw frame_id child_frame_id``."""
    parser = argparse.ArgumentParser(exit_on_error=False)
    for k in ("x", "y", "z", "qx", "qy", "qz", "qw"):
        parser.add_argument(k, type=float)
    parser.add_argument("frame_id")
    parser.add_argument("child_frame_id")
    a = _parse(parser, args)
    return a.frame_id, a.child_frame_id, _T((a.x, a.y, a.z), (a.qx, a.qy, a.qz, a.qw))


def _urdf_robot(text: str) -> yourdfpy.URDF:
    robot = yourdfpy.URDF.load(io.StringIO(text))
    assert robot.validate()
    return robot


def _export(calibration: Path, fmt: str, *more) -> str:
    result = _run("export", calibration, "--format", fmt, *more)
    assert result.exit_code == 0, result.output + result.stderr
    return result.stdout


def _frames(calibration: Path) -> tuple[str, str]:
    setup = json.loads(calibration.read_text())["setup"]
    return ("end" if setup == "eye_in_hand" else "base"), "camera"


def test_calibration_json_names_the_frames_and_gives_a_quaternion_and_metres(calibration):
    cal = json.loads(calibration.read_text())
    he = cal["hand_eye"]
    assert (he["parent"], he["child"]) == _frames(calibration)
    q = np.array(he["q_xyzw"])
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[3] >= 0.0
    np.testing.assert_allclose(_R_from_quaternion(*q), np.array(he["R"]), atol=1e-12)
    np.testing.assert_allclose(np.array(he["t_m"]) * 1000.0, he["t_mm"], atol=1e-12)
    assert load_calibration(calibration).setup == cal["setup"]


@pytest.mark.parametrize("units", ["m", "mm"])
def test_opencv_reads_back_the_hand_eye_and_the_camera(calibration, tmp_path, units):
    path = tmp_path / "handeye.yaml"
    result = _run("export", calibration, "--format", "opencv", "--units", units, "-o", path)
    assert result.exit_code == 0 and result.stdout == "", result.output
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    X, cal = _X(calibration), json.loads(calibration.read_text())
    np.testing.assert_allclose(fs.getNode("hand_eye_R").mat(), X[:3, :3], atol=EXACT, rtol=0)
    np.testing.assert_allclose(fs.getNode("hand_eye_t").mat().ravel() * MM[units], X[:3, 3],
                               atol=EXACT, rtol=0)
    assert fs.getNode("hand_eye_t").mat().shape == (3, 1)
    assert (fs.getNode("hand_eye_parent").string(),
            fs.getNode("hand_eye_child").string()) == _frames(calibration)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), cal["camera"]["K"])
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(),
                                  cal["camera"]["dist"])
    assert [int(fs.getNode(k).real()) for k in ("image_width", "image_height")] == \
        cal["camera"]["image_size"]


@pytest.mark.parametrize("layout, load", [
    ((), _easy_handeye_from_dict),
    (("--layout", "easy_handeye"), _easy_handeye_from_dict),
    (("--layout", "easy_handeye2"), _easy_handeye2_load),
])
def test_ros_loads_in_easy_handeye_as_X_in_metres(calibration, layout, load):
    doc = yaml.safe_load(_export(calibration, "ros", *layout))
    frame_id, child_frame_id, T = load(doc)
    assert (frame_id, child_frame_id) == (_frames(calibration)[0], OPTICAL)
    np.testing.assert_allclose(T, _X_m(calibration), atol=EXACT, rtol=0)


def test_ros_names_the_base_the_end_and_the_board(calibration):
    parent, _ = _frames(calibration)
    eye_in_hand = parent == "end"
    p = yaml.safe_load(_export(calibration, "ros"))["parameters"]
    assert p["eye_on_hand"] is eye_in_hand
    assert (p["robot_base_frame"], p["robot_effector_frame"], p["tracking_marker_frame"]) == \
        ("base", "end", "board")
    p2 = yaml.safe_load(_export(calibration, "ros", "--layout", "easy_handeye2"))["parameters"]
    assert p2["calibration_type"] == ("eye_in_hand" if eye_in_hand else "eye_on_base")


def test_the_layout_before_easy_handeye_0_4_is_gone(calibration):
    """Issue 23: easy_handeye 0.4 and later failed with KeyError: 'parameters'."""
    doc = yaml.safe_load(_export(calibration, "ros"))
    assert set(doc) == {"parameters", "transformation"}


@pytest.mark.parametrize("flags, runner, parse", [
    ((), ["ros2", "run"], _static_transform_publisher_named),
    (("--positional",), ["ros2", "run"], _static_transform_publisher_positional),
    (("--ros1",), ["rosrun"], _static_transform_publisher_positional),
])
def test_tf_is_one_static_transform_publisher_line_giving_X(calibration, flags, runner, parse):
    text = _export(calibration, "tf", *flags, "--parent-frame", "tool0", "--child-frame", "cam")
    assert text.count("\n") == 1 and text.endswith("\n")
    words = shlex.split(text)
    n = len(runner) + 2
    assert words[:n] == [*runner, "tf2_ros", "static_transform_publisher"]
    frame_id, child_frame_id, T = parse(words[n:])
    assert (frame_id, child_frame_id) == ("tool0", "cam")
    np.testing.assert_allclose(T, _X_m(calibration), atol=EXACT, rtol=0)


def test_tf_names_the_optical_frame_and_takes_no_other_form(calibration):
    words = shlex.split(_export(calibration, "tf"))
    frame_id, child_frame_id, _ = _static_transform_publisher_named(words[4:])
    assert (frame_id, child_frame_id) == (_frames(calibration)[0], OPTICAL)
    with pytest.raises(AssertionError, match="refuses"):
        _static_transform_publisher_positional(words[4:])


def test_small_negative_numbers_stay_numbers_to_an_argument_parser(calibration, tmp_path):
    """``-1e-06`` reads as an option to argparse; the export writes ``-0.000001``."""
    # q_xyzw and t_m go: they would still say the old X, which the reader refuses.
    path = _edited(tmp_path, calibration, hand_eye__R=rot_x(-1e-7).tolist(),
                   hand_eye__t_mm=[-0.001, 1e-6, -250.0], hand_eye__q_xyzw=None,
                   hand_eye__t_m=None)
    X = _X_m(path)
    words = shlex.split(_export(path, "tf"))
    np.testing.assert_allclose(_static_transform_publisher_named(words[4:])[2], X,
                               atol=EXACT, rtol=0)
    words = shlex.split(_export(path, "tf", "--ros1"))
    np.testing.assert_allclose(_static_transform_publisher_positional(words[3:])[2], X,
                               atol=EXACT, rtol=0)


def test_launch_is_a_ros2_launch_file_publishing_X(calibration):
    tree = ast.parse(_export(calibration, "launch"))
    imports = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
               for a in n.names}
    assert imports == {("launch", "LaunchDescription"), ("launch_ros.actions", "Node")}
    assert [n.name for n in tree.body if isinstance(n, ast.FunctionDef)] == \
        ["generate_launch_description"]
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Name) and n.func.id == "Node"]
    assert len(nodes) == 1
    node = {k.arg: ast.literal_eval(k.value) for k in nodes[0].keywords}
    assert (node["package"], node["executable"]) == ("tf2_ros", "static_transform_publisher")
    assert all(isinstance(a, str) for a in node["arguments"])
    frame_id, child_frame_id, T = _static_transform_publisher_named(node["arguments"])
    assert (frame_id, child_frame_id) == (_frames(calibration)[0], OPTICAL)
    np.testing.assert_allclose(T, _X_m(calibration), atol=EXACT, rtol=0)


def test_urdf_is_a_robot_whose_fixed_joint_is_X(calibration):
    text = _export(calibration, "urdf")
    parent, _ = _frames(calibration)
    robot = _urdf_robot(text)
    assert robot.base_link == parent and set(robot.link_map) == {parent, OPTICAL}
    assert [(j.type, j.parent, j.child) for j in robot.joint_map.values()] == \
        [("fixed", parent, OPTICAL)]
    np.testing.assert_allclose(robot.get_transform(OPTICAL, parent), _X_m(calibration),
                               atol=EXACT, rtol=0)
    # URDF's rpy convention written out, independently of yourdfpy's.
    origin = ET.fromstring(text).find("joint/origin")
    roll, pitch, yaw = map(float, origin.get("rpy").split())
    np.testing.assert_allclose(_rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), _X(calibration)[:3, :3],
                               atol=EXACT, rtol=0)


def test_urdf_camera_link_points_x_forward_along_the_optical_z(calibration):
    text = _export(calibration, "urdf", "--camera-link", "cam_link")
    parent, _ = _frames(calibration)
    robot = _urdf_robot(text)
    assert set(robot.link_map) == {parent, "cam_link", "cam_link_optical_frame"}
    X = _X_m(calibration)
    np.testing.assert_allclose(robot.get_transform("cam_link_optical_frame", parent), X,
                               atol=EXACT, rtol=0)
    T_link = robot.get_transform("cam_link", parent)
    # REP 103: the body's x forward is the optical z, its y left the optical -x, its z up
    # the optical -y; one origin.
    np.testing.assert_allclose(T_link[:3, :3], np.column_stack([X[:3, 2], -X[:3, 0], -X[:3, 1]]),
                               atol=EXACT, rtol=0)
    np.testing.assert_allclose(T_link[:3, 3], X[:3, 3], atol=EXACT, rtol=0)
    joint = next(j for j in ET.fromstring(text).iter("joint")
                 if j.find("child").get("link") == "cam_link_optical_frame")
    np.testing.assert_allclose([float(v) for v in joint.find("origin").get("rpy").split()],
                               [-np.pi / 2, 0.0, -np.pi / 2], atol=EXACT, rtol=0)


@pytest.mark.parametrize("args, message", [
    (["--child-frame", "camera"], "--child-frame: 'camera': X ends in the camera's optical frame"),
    (["--camera-link", "cam", "--child-frame", "x_optical_frame"],
     "with --camera-link cam X's child is 'cam_optical_frame'"),
    (["--camera-link", "end"], "--camera-link: 'end' is already the name of the end"),
    (["--camera-link", "cam link"], "--camera-link: 'cam link': a frame name is letters"),
])
def test_urdf_refuses_a_camera_that_is_not_the_optical_frame(calibration, args, message):
    result = _run("export", calibration, "--format", "urdf", *args)
    assert result.exit_code == 2, result.output
    assert message in result.stderr and result.stderr.count("\n") == 1, result.stderr


def test_matrix_is_the_4x4_row_by_row(calibration, tmp_path):
    path = tmp_path / "X.txt"
    assert _run("export", calibration, "--format", "matrix", "--units", "mm",
                "-o", path).exit_code == 0
    T = np.loadtxt(path)
    assert len(path.read_text().splitlines()) == 4
    np.testing.assert_allclose(T, _X(calibration), atol=EXACT, rtol=0)


def test_dash_is_stdout_and_renames_apply_to_every_format(calibration):
    parent, _ = _frames(calibration)
    text = _export(calibration, "ros", "-o", "-", "--parent-frame", "p", "--child-frame", "c")
    doc = yaml.safe_load(text)["parameters"]
    renamed = ("base", "p", "c") if parent == "end" else ("p", "end", "c")
    assert (doc["robot_base_frame"], doc["robot_effector_frame"],
            doc["tracking_base_frame"]) == renamed
    assert not Path("-").exists()
    robot = _urdf_robot(_export(calibration, "urdf", "--parent-frame", "tool0",
                                "--child-frame", "c_optical_frame"))
    assert set(robot.link_map) == {"tool0", "c_optical_frame"}


def test_a_calibration_before_the_frames_were_named_is_eye_in_hand(tmp_path):
    # A file from before calibration.json named X's frames: no setup, no parent or child.
    raw = json.loads((DATA / "regression" / "reference" / "bm.json").read_text())
    raw.pop("setup", None)
    for key in ("parent", "child"):
        raw["hand_eye"].pop(key, None)
    old = tmp_path / "bm.json"
    old.write_text(json.dumps(raw))
    robot = _urdf_robot(_export(old, "urdf"))
    assert (robot.base_link, set(robot.link_map)) == ("end", {"end", OPTICAL})


def test_the_cli_lists_the_formats_the_exporter_writes():
    choices = {p.name: tuple(p.type.choices) for p in all_commands()["export"].params
               if hasattr(p.type, "choices")}
    assert choices == {"fmt": exporter.EXPORT_FORMATS, "layout": exporter.ROS_LAYOUTS,
                       "units": tuple(exporter.LENGTH_UNITS_MM)}
    flags = {o: p.flag_value for p in all_commands()["export"].params if p.name == "tf_form"
             for o in p.opts}
    assert flags == {"--ros1": "ros1", "--positional": "positional"}
    assert set(flags.values()) < set(exporter.TF_FORMS)


@pytest.mark.parametrize("fmt", ["ros", "tf", "launch", "urdf"])
def test_millimetres_are_refused_where_the_format_is_in_metres(calibration, fmt):
    result = _run("export", calibration, "--format", fmt, "--units", "mm")
    assert result.exit_code == 2 and result.stderr.count("\n") == 1, result.output
    assert f"--units mm: --format {fmt} is in metres" in result.stderr


@pytest.mark.parametrize("fmt, args, message", [
    ("tf", ["--layout", "easy_handeye2"], "--layout: for --format ros only, not tf"),
    ("urdf", ["--ros1"], "--ros1/--positional: for --format tf only, not urdf"),
    ("launch", ["--positional"], "--ros1/--positional: for --format tf only, not launch"),
    ("ros", ["--camera-link", "cam"], "--camera-link: for --format urdf only, not ros"),
])
def test_an_option_of_another_format_is_refused(calibration, fmt, args, message):
    result = _run("export", calibration, "--format", fmt, *args)
    assert result.exit_code == 2 and message in result.stderr, result.output


def _edited(tmp_path: Path, source: Path, **changes) -> Path:
    cal = json.loads(source.read_text())
    for key, value in changes.items():
        target, _, field = key.rpartition("__")
        (cal[target] if target else cal)[field] = value
    out = tmp_path / "edited.json"
    out.write_text(json.dumps(cal))
    return out


@pytest.mark.parametrize("fmt", ["tf", "launch", "ros", "urdf", "opencv"])
@pytest.mark.parametrize("args, message", [
    (["--parent-frame", "my end"], "--parent-frame: 'my end': a frame name is letters, digits"),
    (["--child-frame", "cam;touch${IFS}PWNED"], "--child-frame: 'cam;touch${IFS}PWNED': a "),
    (["--child-frame", "$(touch PWNED)"], "--child-frame: '$(touch PWNED)': a frame name"),
    (["--parent-frame", "a<b"], "--parent-frame: 'a<b': a frame name"),
    (["--parent-frame", "a\"b"], "a frame name is letters, digits, '_' and '/' only"),
    (["--child-frame", "x\ny_optical_frame"], "--child-frame: 'x\\ny_optical_frame': a frame"),
    (["--child-frame", ""], "--child-frame: '': a frame name"),
    (["--child-frame", "end"], "the frames must keep three names"),
])
def test_bad_frame_names_are_refused(calibration, tmp_path, monkeypatch, fmt, args, message):
    monkeypatch.chdir(tmp_path)
    result = _run("export", calibration, "--format", fmt, *args)
    assert result.exit_code == 2 and message in result.stderr, result.output
    assert result.stderr.count("\n") == 1 and not (tmp_path / "PWNED").exists()


def test_a_method_or_file_name_of_any_text_leaves_every_format_readable(calibration, tmp_path):
    """What the calibration file says reaches comments and strings: YAML, XML and Python
    must still parse, and still give X."""
    method = "park\n<b>'\"\"\"--> & ]]> -- \u2028 \x85 \r\\ # : {"
    path = _edited(tmp_path, calibration, method=method)
    path = path.rename(tmp_path / "a --> b\n<c> -.json")
    X, parent = _X_m(calibration), _frames(calibration)[0]
    for layout, load in ((), _easy_handeye_from_dict), (("--layout", "easy_handeye2"),
                                                         _easy_handeye2_load):
        doc = yaml.safe_load(_export(path, "ros", *layout))
        assert set(doc) == {"parameters", "transformation" if not layout else "transform"}
        np.testing.assert_allclose(load(doc)[2], X, atol=EXACT, rtol=0)
    robot = _urdf_robot(_export(path, "urdf"))
    np.testing.assert_allclose(robot.get_transform(OPTICAL, parent), X, atol=EXACT, rtol=0)
    tree = ast.parse(_export(path, "launch"))
    assert [type(n).__name__ for n in tree.body] == \
        ["Expr", "ImportFrom", "ImportFrom", "FunctionDef"]
    assert f"({method}, " in ast.get_docstring(tree, clean=False)
    text = _export(path, "tf")
    assert text.count("\n") == 1
    out = tmp_path / "out.yaml"
    assert _run("export", path, "--format", "opencv", "-o", out).exit_code == 0
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("hand_eye_R").mat(), X[:3, :3], atol=EXACT, rtol=0)
    assert fs.getNode("hand_eye_child").string() == "camera"


@pytest.mark.parametrize("changes, message", [
    ({"camera": None}, "camera: null (a calibration from board poses alone)"),
    ({"hand_eye__parent": "base", "setup": "eye_in_hand"},
     "hand_eye.parent: 'base' contradicts setup 'eye_in_hand'"),
    ({"setup": "eye_on_hand"}, "setup: 'eye_on_hand' is not one of"),
    ({"hand_eye__parent": "flange"}, "hand_eye.parent: 'flange' is not one of end, base"),
])
def test_bad_calibration_files_are_refused(calibration, tmp_path, changes, message):
    result = _run("export", _edited(tmp_path, calibration, **changes), "--format", "opencv")
    assert result.exit_code == 2, result.output
    assert message in result.stderr and result.stderr.count("\n") == 1


def test_a_missing_calibration_is_one_line(tmp_path):
    result = _run("export", tmp_path / "none.json", "--format", "matrix")
    assert result.exit_code == 2 and "calibration file not found" in result.stderr


def test_help_loads_no_format_library():
    code = ("import sys; from mmv.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('cv2', 'yaml', 'jsonschema', 'mmv.formats.exporter', "
            "'mmv.formats.importer') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_export_as_a_process_writes_to_a_pipe(calibration):
    mmv = Path(sys.executable).parent / "mmv"
    p = subprocess.run([str(mmv), "export", str(calibration), "--format", "matrix"],
                       capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    T = np.array([row.split() for row in p.stdout.splitlines()], float)
    X = _X(calibration)
    X[:3, 3] /= 1000.0
    np.testing.assert_allclose(T, X, atol=EXACT, rtol=0)


HEAD = {"joints": [
    {"name": "yaw", "reading": "yaw_deg", "axis": [0.0, 1.0, 0.0], "point_mm": [0.0, 0.0, 0.0],
     "scale": 1.0004, "zero_offset_deg": 0.0, "backlash_deg": 0.02},
    {"name": "pitch", "reading": "pitch_deg", "axis": [0.99999, 0.0052, 0.0011],
     "point_mm": [0.4, -0.3, 2.5], "scale": 0.9997, "zero_offset_deg": 0.0,
     "backlash_deg": 0.0}],
    "estimated": ["axis_offset_mm"], "fixed": [],
    "model_choice": {"statistic": 40.0, "dof": 4, "p": 1e-8, "head_chosen": True}}


@pytest.fixture
def head_calibration(tmp_path) -> Path:
    """A pan/tilt calibration whose head was calibrated (--kinematics)."""
    raw = json.loads((DATA / "regression" / "reference" / "refine.json").read_text())
    raw["kinematics"] = HEAD
    path = tmp_path / "head.json"
    path.write_text(json.dumps(raw))
    return path


@pytest.mark.parametrize("readings", [(0.0, 0.0), (12.5, -7.25), (-30.0, 41.0)])
def test_urdf_of_a_calibrated_head_is_the_whole_head(head_calibration, readings):
    text = _export(head_calibration, "urdf")
    robot = _urdf_robot(text)
    assert robot.base_link == "base"
    assert [(j.type, j.parent, j.child) for j in robot.joint_map.values()] == [
        ("revolute", "base", "yaw_link"), ("revolute", "yaw_link", "pitch_link"),
        ("fixed", "pitch_link", "end"), ("fixed", "end", OPTICAL)]
    chain = load_calibration(head_calibration).chain
    yaw, pitch = readings
    approach = (1, -1)
    q = chain.angles_rad([yaw, pitch], approach)
    robot.update_cfg({"yaw": q[0], "pitch": q[1]})
    T = chain.T_base_end([yaw, pitch], approach) @ _X(head_calibration)
    T[:3, 3] /= 1000.0
    np.testing.assert_allclose(robot.get_transform(OPTICAL, "base"), T, atol=EXACT, rtol=0)
    # What URDF cannot carry, the readings' scale and backlash, is said beside the joints.
    assert "yaw: q = radians(1.0004 r + 0 - approach 0.02 / 2)" in text


def test_urdf_refuses_a_head_joint_that_would_take_a_frames_name(head_calibration):
    raw = json.loads(head_calibration.read_text())
    raw["kinematics"]["joints"][0]["name"] = "end"
    head_calibration.write_text(json.dumps(raw))
    result = _run("export", head_calibration, "--format", "urdf", "--parent-frame", "end_link")
    assert result.exit_code == 2
    assert "the link 'end_link' of the head's joint would take the name" in result.output
