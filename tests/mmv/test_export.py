"""``mmv export``: every format read back by the library that owns it (issue 12)."""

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
from click.testing import CliRunner

from mmv import exporter
from mmv.calibration.geometry import rot_x, rot_y
from mmv.cli import all_commands, main
from mmv.results import load_calibration, pose_from_json
from mmv.simulator import SimConfig, simulate_session

DATA = Path(__file__).resolve().parents[2] / "data"
EXACT = 1e-9
MM = {"m": 1000.0, "mm": 1.0}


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


def _R_from_quaternion(x, y, z, w) -> np.ndarray:
    """Hamilton's unit quaternion as a rotation matrix, written out."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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


@pytest.mark.parametrize("units", ["m", "mm"])
def test_ros_is_easy_handeyes_layout(calibration, units):
    doc = yaml.safe_load(_export(calibration, "ros", "--units", units))
    parent, child = _frames(calibration)
    assert doc["eye_on_hand"] is (parent == "end")
    assert (doc["robot_base_frame"], doc["robot_effector_frame"],
            doc["tracking_base_frame"]) == ("base", "end", child)
    tr = doc["transformation"]
    X = _X(calibration)
    np.testing.assert_allclose(_R_from_quaternion(tr["qx"], tr["qy"], tr["qz"], tr["qw"]),
                               X[:3, :3], atol=EXACT, rtol=0)
    np.testing.assert_allclose(np.array([tr["x"], tr["y"], tr["z"]]) * MM[units], X[:3, 3],
                               atol=EXACT, rtol=0)
    assert tr["qw"] >= 0


def test_tf_is_one_static_transform_publisher_line(calibration):
    text = _export(calibration, "tf", "--parent-frame", "tool0", "--child-frame", "cam")
    assert text.count("\n") == 1
    words = shlex.split(text)
    assert words[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    args = dict(zip(words[4::2], words[5::2]))
    assert set(args) == {"--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw", "--frame-id",
                         "--child-frame-id"}
    assert (args["--frame-id"], args["--child-frame-id"]) == ("tool0", "cam")
    X = _X(calibration)
    q = [float(args[f"--q{k}"]) for k in "xyzw"]
    np.testing.assert_allclose(_R_from_quaternion(*q), X[:3, :3], atol=EXACT, rtol=0)
    np.testing.assert_allclose([float(args[f"--{k}"]) * 1000.0 for k in "xyz"], X[:3, 3],
                               atol=EXACT, rtol=0)


@pytest.mark.parametrize("units", ["m", "mm"])
def test_urdf_joint_has_fixed_axis_rpy(calibration, units):
    joint = ET.fromstring(_export(calibration, "urdf", "--units", units))
    parent, child = _frames(calibration)
    assert joint.tag == "joint" and joint.get("type") == "fixed"
    assert joint.find("parent").get("link") == parent
    assert joint.find("child").get("link") == child
    origin = joint.find("origin")
    roll, pitch, yaw = map(float, origin.get("rpy").split())
    X = _X(calibration)
    np.testing.assert_allclose(_rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), X[:3, :3], atol=EXACT,
                               rtol=0)
    np.testing.assert_allclose(np.array(origin.get("xyz").split(), float) * MM[units],
                               X[:3, 3], atol=EXACT, rtol=0)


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
    doc = yaml.safe_load(text)
    renamed = ("base", "p", "c") if parent == "end" else ("p", "end", "c")
    assert (doc["robot_base_frame"], doc["robot_effector_frame"],
            doc["tracking_base_frame"]) == renamed
    assert not Path("-").exists()


def test_a_calibration_before_the_frames_were_named_is_eye_in_hand():
    old = DATA / "regression" / "reference" / "bm.json"
    assert "parent" not in json.loads(old.read_text())["hand_eye"]
    joint = ET.fromstring(_export(old, "urdf"))
    assert (joint.find("parent").get("link"), joint.find("child").get("link")) == \
        ("end", "camera")


def test_the_cli_lists_the_formats_the_exporter_writes():
    choices = {p.name: tuple(p.type.choices) for p in all_commands()["export"].params
               if hasattr(p.type, "choices")}
    assert choices == {"fmt": exporter.EXPORT_FORMATS,
                       "units": tuple(exporter.LENGTH_UNITS_MM)}


def _edited(tmp_path: Path, source: Path, **changes) -> Path:
    cal = json.loads(source.read_text())
    for key, value in changes.items():
        target, _, field = key.rpartition("__")
        (cal[target] if target else cal)[field] = value
    out = tmp_path / "edited.json"
    out.write_text(json.dumps(cal))
    return out


@pytest.mark.parametrize("args, message", [
    (["--parent-frame", "my end"], "--parent-frame: 'my end': a frame name is one word"),
    (["--child-frame", "end"], "the frames must keep three names"),
])
def test_bad_frame_names_are_refused(calibration, args, message):
    result = _run("export", calibration, "--format", "tf", *args)
    assert result.exit_code == 2 and message in result.stderr, result.output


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
            "print(sorted(m for m in ('cv2', 'yaml', 'jsonschema', 'mmv.exporter', "
            "'mmv.importer') if m in sys.modules))")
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
