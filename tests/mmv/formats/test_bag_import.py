"""``mmv import --bag``: a simulated session written into ROS 1 and ROS 2 bags by rosbags'
own writers, imported, and checked against the simulator's truth (issue 23)."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from mmv.calibration.geometry import homogeneous, invert, rotation_error_rad
from mmv.cli import main
from mmv.cli.main import all_commands
from mmv.errors import InputError
from mmv.formats.bag_import import DEFAULT_MAX_POSE_GAP_MS, read_bag_stations
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.records import pose_from_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

# Poses go through tf in metres and back to mm, and through quaternions and slerp.
POSE_TOL_MM = 1e-9
ROTATION_TOL = 1e-12  # max |R - R_true| per entry
IMAGE_TOPIC = "/camera/image_raw"
S = 1_000_000_000  # ns per s
MS = 1_000_000  # ns per ms
# Around each image's stamp, the dynamic transforms are sampled this long before and after (ns):
# well inside the default gap, and not symmetric, so that the slerp is not a midpoint.
BEFORE_NS, AFTER_NS = 7 * MS, 13 * MS


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """A rendered eye-in-hand arm session: two groups of three stations."""
    out = tmp_path_factory.mktemp("bag-session") / "session"
    simulate_session(SimConfig(arm=True, groups=2, measure_triples=0, seed=3), out)
    return out


@pytest.fixture(scope="module")
def stations(session):
    dataset = load_dataset(session)
    return [s for g in dataset.groups for s in g]


def _pose(rotvec, t_mm) -> np.ndarray:
    return homogeneous(Rotation.from_rotvec(rotvec).as_matrix(), np.asarray(t_mm, float))


# The tf tree the robot publishes, with the base not at its root, so that the chain goes up
# (inverted) then down through two moving joints:
#   world -> base (static),  world -> link1 (moves) -> link2 (moves) -> flange (static)
#   -> tool0 (static);  link2 -> camera_link (static) and world -> cart (moves), beside it.
T_WORLD_BASE = _pose([0.1, -0.2, 0.3], [500.0, -250.0, 80.0])
T_LINK2_FLANGE = _pose([0.0, 0.4, 0.0], [0.0, 0.0, 120.0])
T_FLANGE_TOOL0 = _pose([0.0, 0.0, np.pi / 2], [0.0, 0.0, 15.0])
T_LINK2_CAMERA = _pose([0.2, 0.0, 0.0], [30.0, 0.0, 0.0])
# The joints' motion about each stamp: a constant rate in the moving frame (rad/s, mm/s),
# along which slerp and linear interpolation are exact.
OMEGA = np.array([0.3, -0.1, 0.2])
VELOCITY = np.array([40.0, -10.0, 25.0])


def _moving(T_at: np.ndarray, dt_ns: int) -> np.ndarray:
    """The joint's transform dt_ns from the stamp where it is T_at."""
    dt = dt_ns / S
    return homogeneous(T_at[:3, :3] @ Rotation.from_rotvec(dt * OMEGA).as_matrix(),
                       T_at[:3, 3] + dt * VELOCITY)


def tf_tree(T_base_end: list[np.ndarray], stamps_ns: list[int], seed: int = 5,
            skip: tuple[int, ...] = ()):
    """(static, dynamic) transforms (parent, child, stamp ns, T mm) whose chain from base to
    tool0 is ``T_base_end[i]`` at ``stamps_ns[i]``; the stations in ``skip`` get no samples."""
    rng = np.random.default_rng(seed)
    static = [("world", "base", 0, T_WORLD_BASE), ("link2", "flange", 0, T_LINK2_FLANGE),
              ("flange", "tool0", 0, T_FLANGE_TOOL0),
              ("link2", "camera_link", 0, T_LINK2_CAMERA)]
    dynamic = []
    for i, (T, stamp) in enumerate(zip(T_base_end, stamps_ns)):
        if i in skip:
            continue
        link1 = _pose(rng.normal(0, 0.5, 3), rng.normal(0, 300, 3))
        # T_base_end = T_base_world T_world_link1 T_link1_link2 T_link2_flange T_flange_tool0
        link2 = invert(link1) @ T_WORLD_BASE @ T @ invert(T_LINK2_FLANGE @ T_FLANGE_TOOL0)
        for dt in (-BEFORE_NS, AFTER_NS):
            dynamic.append(("world", "link1", stamp + dt, _moving(link1, dt)))
            dynamic.append(("link1", "link2", stamp + dt, _moving(link2, dt)))
        dynamic.append(("world", "cart", stamp, _pose(rng.normal(0, 1, 3), [0, 0, 0])))
    return static, dynamic


def _typestore(ros1: bool):
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # noetic's store leaves out tf2_msgs
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                          "tf2_msgs/msg/TFMessage"))
    return store


class BagWriter:
    """A bag of rosbags' writers: "ros1" (a .bag), "sqlite3" or "mcap" (a ROS 2 folder)."""

    def __init__(self, path: Path, kind: str):
        self.ros1 = kind == "ros1"
        self.store = _typestore(self.ros1)
        self.writer = Writer1(path) if self.ros1 else Writer2(
            path, version=9, storage_plugin={"sqlite3": StoragePlugin.SQLITE3,
                                             "mcap": StoragePlugin.MCAP}[kind])
        self.connections: dict = {}

    def __enter__(self):
        self.writer.open()
        return self

    def __exit__(self, *exc):
        self.writer.close()

    def _header(self, stamp_ns: int, frame: str = ""):
        T = self.store.types
        stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // S, nanosec=stamp_ns % S)
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame) if self.ros1 \
            else T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def write(self, topic: str, msgtype: str, stamp_ns: int, msg) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype,
                                                                 typestore=self.store)
        serialize = self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr
        self.writer.write(self.connections[topic], stamp_ns, serialize(msg, msgtype))

    def tf(self, topic: str, rows, q_xyzw=None) -> None:
        """Each (parent, child, stamp, T mm) as its own TFMessage, at its stamp; ``q_xyzw``
        instead of the rotation's quaternion, to write a bad one."""
        T = self.store.types
        for parent, child, stamp, M in rows:
            q = Rotation.from_matrix(M[:3, :3]).as_quat() if q_xyzw is None else q_xyzw
            p = M[:3, 3] / 1000.0
            transform = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
            stamped = T["geometry_msgs/msg/TransformStamped"](
                header=self._header(stamp, parent), child_frame_id=child, transform=transform)
            self.write(topic, "tf2_msgs/msg/TFMessage", stamp,
                       T["tf2_msgs/msg/TFMessage"](transforms=[stamped]))

    def image(self, stamp_ns: int, gray: np.ndarray, encoding: str) -> None:
        """A sensor_msgs/Image (mono8, rgb8, mono16) or, for "png", a CompressedImage."""
        T = self.store.types
        header = self._header(stamp_ns, "camera_optical_frame")
        if encoding == "png":
            data = np.frombuffer(cv2.imencode(".png", gray)[1].tobytes(), np.uint8)
            self.write(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", stamp_ns,
                       T["sensor_msgs/msg/CompressedImage"](header=header, format="png",
                                                            data=data))
            return
        pixels = {"mono8": gray, "rgb8": np.dstack([gray] * 3),
                  "mono16": gray.astype(np.uint16) * 257}[encoding]
        h, w = gray.shape
        step = pixels[0].nbytes + 16  # rows padded, as some drivers do
        raw = np.zeros((h, step), np.uint8)
        raw[:, :pixels[0].nbytes] = pixels.reshape(h, -1).view(np.uint8)
        self.write(IMAGE_TOPIC, "sensor_msgs/msg/Image", stamp_ns,
                   T["sensor_msgs/msg/Image"](header=header, height=h, width=w,
                                              encoding=encoding, is_bigendian=0, step=step,
                                              data=raw.ravel()))


def _stamps(n: int) -> list[int]:
    return [1_700_000_000 * S + i * S + 123_456_789 for i in range(n)]


def write_session_bag(path: Path, kind: str, stations, encoding: str = "mono8",
                      skip: tuple[int, ...] = (), extra_images: tuple[int, ...] = ()) -> Path:
    """The stations' images on IMAGE_TYPES at their stamps, and the tf tree; the images
    ``extra_images`` (stamps, ns) again after them, a copy of the first image."""
    stamps = _stamps(len(stations))
    static, dynamic = tf_tree([s.T_base_end for s in stations], stamps, skip=skip)
    grays = [cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE) for s in stations]
    with BagWriter(path, kind) as bag:
        bag.tf("/tf_static", static)
        events = [(stamp, "image", gray) for stamp, gray in zip(stamps, grays)]
        events += [(stamp, "image", grays[0]) for stamp in extra_images]
        events += [(row[2], "tf", row) for row in dynamic]
        for stamp, what, item in sorted(events, key=lambda e: e[0]):
            if what == "image":
                bag.image(stamp, item, encoding)
            else:
                bag.tf("/tf", [item])
    return path


def _bag_arg(path: Path, kind: str, as_file: bool) -> Path:
    """The folder of a ROS 2 bag, or its one storage file (.db3, .mcap)."""
    if kind == "ros1" or not as_file:
        return path
    (storage,) = [p for p in path.iterdir() if p.suffix in (".db3", ".mcap")]
    return storage


def _import_bag(out: Path, bag: Path, session: Path, *more):
    return _run("import", out, "--bag", bag, "--image-topic", IMAGE_TOPIC, "--base-frame",
                "base", "--end-frame", "tool0", "--board", "6x6", "--square", "30",
                "--intrinsics", session, *more)


def _check_poses(out: Path, expected) -> None:
    (group,) = load_dataset(out).groups
    assert len(group) == len(expected)
    for s, T in zip(group, expected):
        np.testing.assert_allclose(s.T_base_end[:3, 3], T[:3, 3], atol=POSE_TOL_MM, rtol=0)
        np.testing.assert_allclose(s.T_base_end[:3, :3], T[:3, :3], atol=ROTATION_TOL, rtol=0)


@pytest.mark.parametrize("kind, encoding, as_file", [
    ("ros1", "mono8", False),
    ("sqlite3", "png", False),
    ("sqlite3", "mono16", True),
    ("mcap", "rgb8", True),
    ("mcap", "png", False),
])
def test_a_bag_imports_the_poses_through_a_multi_hop_tf_chain(tmp_path, session, stations,
                                                              kind, encoding, as_file):
    bag = write_session_bag(tmp_path / ("session.bag" if kind == "ros1" else "session"), kind,
                            stations, encoding)
    r = _import_bag(tmp_path / "ds", _bag_arg(bag, kind, as_file), session)
    assert r.exit_code == 0, r.output
    assert "6 stations (image-0001.png .. image-0006.png), paired by tf at the image " \
           "stamps" in r.output
    assert "dropped" not in r.output
    _check_poses(tmp_path / "ds", [s.T_base_end for s in stations])
    # The pixels as rendered, whatever the encoding; nothing left beside the dataset.
    (group,) = load_dataset(tmp_path / "ds").groups
    for s, truth in zip(group, stations):
        image = cv2.imread(str(s.image), cv2.IMREAD_UNCHANGED)
        expected = cv2.imread(str(truth.image), cv2.IMREAD_GRAYSCALE)
        if encoding == "mono16":
            expected = expected.astype(np.uint16) * 257
        if image.ndim == 3:
            assert np.array_equal(image[..., 0], image[..., 2])
            image = image[..., 0]
        assert np.array_equal(image, expected)
    assert not [p for p in tmp_path.rglob(".mmv-bag-*")]


def test_an_imported_bag_calibrates_to_the_truth(tmp_path, session, stations):
    bag = write_session_bag(tmp_path / "session.bag", "ros1", stations)
    r = _import_bag(tmp_path / "ds", bag, session)
    assert r.exit_code == 0, r.output
    out = tmp_path / "cal.json"
    r = _run("calibrate", tmp_path / "ds", "-o", out, "--method", "park")
    assert r.exit_code == 0, r.output
    X = load_calibration(out).X
    X_true = pose_from_json(json.loads((session / "truth.json").read_text())["hand_eye"])
    # The simulator's robot poses carry noise (0.1 mm, 0.02 deg): the tolerance of the
    # rendered session test in test_import.py.
    assert np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3])) < 0.5
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < 5.0


def test_images_far_from_the_tf_samples_are_dropped_and_counted(tmp_path, session, stations):
    """Station 3 has no tf near its stamp (the nearest samples are a second away), and a last
    image comes half a second after the last sample: both dropped, and said so."""
    stamps = _stamps(len(stations))
    bag = write_session_bag(tmp_path / "session.bag", "ros1", stations, skip=(2,),
                            extra_images=(stamps[-1] + S // 2,))
    r = _import_bag(tmp_path / "ds", bag, session)
    assert r.exit_code == 0, r.output
    assert "Note: 2 of 7 images on /camera/image_raw dropped (message 3, message 7): their " \
           "stamps lie up to 993 ms from the tf samples of world -> link1" in r.output
    assert f"beyond --max-pose-gap-ms {DEFAULT_MAX_POSE_GAP_MS:g}" in r.output
    assert "5 stations (image-0001.png .. image-0006.png)" in r.output
    _check_poses(tmp_path / "ds", [s.T_base_end for i, s in enumerate(stations) if i != 2])
    # A wider tolerance takes them in: station 3's pose interpolated across the gap, the last
    # image's held from the last sample.
    r = _import_bag(tmp_path / "wide", bag, session, "--max-pose-gap-ms", 1000)
    assert r.exit_code == 0 and "7 stations" in r.output and "dropped" not in r.output, \
        r.output


def test_a_gap_just_inside_the_tolerance_is_kept(tmp_path, stations):
    store = tmp_path / "session.bag"
    write_session_bag(store, "ros1", stations)
    pairs, notes = read_bag_stations(store, IMAGE_TOPIC, "base", "tool0", tmp_path,
                                     max_pose_gap_ms=AFTER_NS / MS)
    assert len(pairs) == len(stations) and notes == ()
    with pytest.raises(InputError, match="0 of 6 images on /camera/image_raw have a pose; a "
                                         "calibration needs at least 3 .6 of 6 images"):
        read_bag_stations(store, IMAGE_TOPIC, "base", "tool0", tmp_path / "x",
                          max_pose_gap_ms=AFTER_NS / MS - 0.001)


def test_the_chain_may_start_below_the_root_and_end_in_another_branch(tmp_path, session,
                                                                      stations):
    """camera_link -> tool0: up from camera_link through link2, then down to tool0; and
    tool0 -> base, the chain backwards."""
    bag = write_session_bag(tmp_path / "session.bag", "ros1", stations)
    pairs, _ = read_bag_stations(bag, IMAGE_TOPIC, "camera_link", "tool0", tmp_path)
    expected = invert(T_LINK2_CAMERA) @ T_LINK2_FLANGE @ T_FLANGE_TOOL0
    for _, pose in pairs:
        np.testing.assert_allclose(pose.T_base_end, expected, atol=POSE_TOL_MM, rtol=0)
    (tmp_path / "backwards").mkdir()
    pairs, _ = read_bag_stations(bag, IMAGE_TOPIC, "tool0", "base", tmp_path / "backwards")
    for (_, pose), s in zip(pairs, stations):
        np.testing.assert_allclose(pose.T_base_end, invert(s.T_base_end), atol=1e-9, rtol=0)


def test_a_compressed_jpeg_is_written_as_recorded(tmp_path):
    gray = np.tile(np.arange(64, dtype=np.uint8), (48, 1))
    jpeg = cv2.imencode(".jpg", gray)[1].tobytes()
    with BagWriter(tmp_path / "b.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, T_FLANGE_TOOL0)])
        T = bag.store.types
        for i in range(3):
            bag.write(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", (i + 1) * S,
                      T["sensor_msgs/msg/CompressedImage"](
                          header=bag._header((i + 1) * S), format="jpeg",
                          data=np.frombuffer(jpeg, np.uint8)))
    (tmp_path / "out").mkdir()
    pairs, notes = read_bag_stations(tmp_path / "b.bag", IMAGE_TOPIC, "base", "tool0",
                                     tmp_path / "out")
    assert [p.name for p, _ in pairs] == ["image-0001.jpg", "image-0002.jpg", "image-0003.jpg"]
    assert all(p.read_bytes() == jpeg for p, _ in pairs) and notes == ()
    np.testing.assert_allclose(pairs[0][1].T_base_end, T_FLANGE_TOOL0, atol=POSE_TOL_MM,
                               rtol=0)


def test_an_image_without_a_stamp_is_paired_at_its_record_time(tmp_path):
    with BagWriter(tmp_path / "b.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, T_FLANGE_TOOL0)])
        T = bag.store.types
        for i in range(3):
            bag.write(IMAGE_TOPIC, "sensor_msgs/msg/Image", (i + 1) * S,
                      T["sensor_msgs/msg/Image"](header=bag._header(0), height=2, width=2,
                                                 encoding="mono8", is_bigendian=0, step=2,
                                                 data=np.zeros(4, np.uint8)))
    (tmp_path / "out").mkdir()
    pairs, notes = read_bag_stations(tmp_path / "b.bag", IMAGE_TOPIC, "base", "tool0",
                                     tmp_path / "out")
    assert len(pairs) == 3
    assert notes == ("3 of 3 images on /camera/image_raw have no stamp (0); they are paired "
                     "at the time the bag recorded them",)


# --- bad input -------------------------------------------------------------------------------

def _fails(result, message: str) -> None:
    assert result.exit_code == 2, result.output
    assert message in result.output, result.output
    assert "Traceback" not in result.output


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory, stations) -> Path:
    return write_session_bag(tmp_path_factory.mktemp("bag") / "session.bag", "ros1", stations)


@pytest.mark.parametrize("args, message", [
    (["--image-topic", "/camera/other"],
     "--image-topic /camera/other: not in {bag} (its image topics: /camera/image_raw)"),
    (["--image-topic", "/tf"], "--image-topic /tf: is tf2_msgs/msg/TFMessage, not "
                               "sensor_msgs/Image or CompressedImage"),
    (["--end-frame", "tool9"], "--end-frame tool9: no such frame in {bag}'s tf (its frames: "
                               "base, camera_link, cart, flange, link1, link2, tool0, world)"),
    (["--base-frame", "/base"], "paired by tf"),  # ROS 1's leading slash is dropped, as tf2 does
    (["--max-pose-gap-ms", "0"], "--max-pose-gap-ms: must be a positive number, got 0.0"),
])
def test_bad_topics_and_frames_are_named(tmp_path, session, small_bag, args, message):
    options = {"--image-topic": IMAGE_TOPIC, "--base-frame": "base", "--end-frame": "tool0"}
    rest = []
    for i in range(0, len(args), 2):
        if args[i] in options:
            options[args[i]] = args[i + 1]
        else:
            rest += args[i:i + 2]
    r = _run("import", tmp_path / "ds", "--bag", small_bag, *[v for kv in options.items()
                                                               for v in kv],
             "--board", "6x6", "--square", "30", "--intrinsics", session, *rest)
    message = message.replace("{bag}", str(small_bag))
    if message == "paired by tf":
        assert r.exit_code == 0 and message in r.output, r.output
        return
    _fails(r, message)
    assert not (tmp_path / "ds").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".mmv-bag-")]


def test_frames_that_tf_does_not_join_are_refused(tmp_path, stations):
    stamps = _stamps(3)
    with BagWriter(tmp_path / "b.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, np.eye(4)), ("map", "odom", 0, np.eye(4))])
        bag.tf("/tf", [("world", "tool0", stamps[0], np.eye(4))])
        bag.image(stamps[0], np.zeros((4, 4), np.uint8), "mono8")
    with pytest.raises(InputError, match="tf frame tool0 has two parents, base and world"):
        read_bag_stations(tmp_path / "b.bag", IMAGE_TOPIC, "base", "tool0", tmp_path)
    with BagWriter(tmp_path / "c.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, np.eye(4)), ("map", "odom", 0, np.eye(4))])
        bag.image(stamps[0], np.zeros((4, 4), np.uint8), "mono8")
    with pytest.raises(InputError, match="tf joins no path from base to odom .their roots are "
                                         "base and map"):
        read_bag_stations(tmp_path / "c.bag", IMAGE_TOPIC, "base", "odom", tmp_path)


def test_unreadable_images_are_named(tmp_path):
    with BagWriter(tmp_path / "b.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, np.eye(4))])
        T = bag.store.types
        bag.write(IMAGE_TOPIC, "sensor_msgs/msg/Image", S, T["sensor_msgs/msg/Image"](
            header=bag._header(S), height=2, width=2, encoding="bayer_rggb8", is_bigendian=0,
            step=2, data=np.zeros(4, np.uint8)))
    with pytest.raises(InputError, match="b.bag: /camera/image_raw message 1: image encoding "
                                         "'bayer_rggb8' is not read"):
        read_bag_stations(tmp_path / "b.bag", IMAGE_TOPIC, "base", "tool0", tmp_path)
    with BagWriter(tmp_path / "c.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, np.eye(4))])
        T = bag.store.types
        bag.write(IMAGE_TOPIC, "sensor_msgs/msg/Image", S, T["sensor_msgs/msg/Image"](
            header=bag._header(S), height=2, width=3, encoding="mono8", is_bigendian=0,
            step=3, data=np.zeros(5, np.uint8)))
        bag.write("/c/compressed", "sensor_msgs/msg/CompressedImage", S,
                  T["sensor_msgs/msg/CompressedImage"](header=bag._header(S),
                                                       format="16UC1; compressedDepth",
                                                       data=np.zeros(20, np.uint8)))
    with pytest.raises(InputError, match="a 3x2 mono8 image needs 2 rows of at least 3 bytes, "
                                         "got step 3 and 5 bytes"):
        read_bag_stations(tmp_path / "c.bag", IMAGE_TOPIC, "base", "tool0", tmp_path)
    with pytest.raises(InputError, match="a CompressedImage of format '16UC1; compressedDepth' "
                                         "that is not a PNG or JPEG"):
        read_bag_stations(tmp_path / "c.bag", "/c/compressed", "base", "tool0", tmp_path)


def test_a_bad_quaternion_in_tf_is_named(tmp_path):
    with BagWriter(tmp_path / "b.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, np.eye(4))], q_xyzw=[0.0, 0.0, 0.0, 1.1])
        bag.image(S, np.zeros((4, 4), np.uint8), "mono8")
    with pytest.raises(InputError, match="tf base -> tool0: every sample must be finite with a "
                                         "unit quaternion"):
        read_bag_stations(tmp_path / "b.bag", IMAGE_TOPIC, "base", "tool0", tmp_path)


@pytest.mark.parametrize("name, content, message", [
    ("x.bag", b"hello", "not a ROS bag rosbags reads"),
    ("x.db3", b"hello", "not a ROS bag rosbags reads"),
    ("x.mcap", b"hello", "not a ROS bag rosbags reads"),
    ("folder", None, "not a ROS bag rosbags reads"),
    ("missing.bag", "missing", "--bag {path}: not found"),
])
def test_what_is_not_a_bag_is_refused(tmp_path, session, name, content, message):
    path = tmp_path / name
    if content is None:
        path.mkdir()
    elif content != "missing":
        path.write_bytes(content)
    _fails(_import_bag(tmp_path / "ds", path, session), message.replace("{path}", str(path)))
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("args, message", [
    (["--images", "x/*.png"], "--bag replaces --images, --poses and --pose-format (given "
                              "--images)"),
    (["--units", "mm"], "--units: a bag's tf is in metres (REP 103)"),
    (["--pose-layout", "column-major"], "--pose-layout is for csv-matrix and json pose files"),
])
def test_bag_options_are_checked(tmp_path, session, small_bag, args, message):
    r = _import_bag(tmp_path / "ds", small_bag, session, *args)
    assert r.exit_code == 2 and message in r.output, r.output


@pytest.mark.parametrize("args, message", [
    (["--bag", "{bag}", "--image-topic", IMAGE_TOPIC],
     "--bag needs --image-topic, --base-frame and --end-frame (missing --base-frame, "
     "--end-frame)"),
    (["--images", "x/*.png", "--poses", "p.csv", "--pose-format", "csv-quat",
      "--end-frame", "tool0"], "--end-frame: for --bag only"),
    (["--images", "x/*.png", "--poses", "p.csv", "--pose-format", "csv-quat",
      "--max-pose-gap-ms", "30"], "--max-pose-gap-ms: for --bag only"),
    ([], "give --images, --poses and --pose-format, or --bag (missing --images, --poses, "
         "--pose-format)"),
])
def test_bag_and_file_options_do_not_mix(tmp_path, session, small_bag, args, message):
    args = [a.replace("{bag}", str(small_bag)) for a in args]
    r = _run("import", tmp_path / "ds", "--board", "6x6", "--square", "30", "--intrinsics",
             session, *args)
    assert r.exit_code == 2 and message in r.output, r.output


def test_an_image_of_another_size_is_refused_as_it_is_read(tmp_path, session):
    with BagWriter(tmp_path / "b.bag", "ros1") as bag:
        bag.tf("/tf_static", [("base", "tool0", 0, np.eye(4))])
        for i in range(3):
            bag.image((i + 1) * S, np.zeros((4, 6), np.uint8), "mono8")
    (tmp_path / "ds").mkdir()  # an empty OUT_DIR: the images are staged inside it
    _fails(_import_bag(tmp_path / "ds", tmp_path / "b.bag", session),
           "b.bag: /camera/image_raw message 1: the image is 6x4 but the intrinsics are for "
           "720x576")
    assert list((tmp_path / "ds").iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bag", "ds"]


def test_an_existing_dataset_is_refused_before_the_bag_is_read(tmp_path, session):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "dataset.json").write_text("{}")
    _fails(_import_bag(tmp_path / "ds", tmp_path / "no.bag", session),
           "already holds a dataset (dataset.json)")


def test_the_cli_default_gap_is_the_librarys():
    (gap,) = [p for p in all_commands()["import"].params if p.name == "max_pose_gap_ms"]
    assert gap.default == DEFAULT_MAX_POSE_GAP_MS
