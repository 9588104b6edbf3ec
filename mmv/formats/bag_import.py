"""A dataset from a ROS bag: ``mmv import --bag`` (docs/formats.md, "mmv import").

The images of one topic (``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``), each paired
with the end's pose in the base at the image's stamp, looked up in the bag's tf (``/tf`` and
``/tf_static``, ``tf2_msgs/TFMessage``) as tf2 looks it up: every transform on the tree's path
from the base frame to the end frame is interpolated at the stamp (translation linearly,
rotation by slerp) and the path composed. An image whose stamp lies further than
``max_pose_gap_ms`` from a tf sample it would be interpolated from (or, before the first or
after the last sample, from the one nearest) is dropped, and the drops are counted in a note.

``rosbags`` reads the bags (ROS 1 ``.bag``; ROS 2 folders, ``.db3`` and ``.mcap`` files)
without a ROS installation. The images are written as files (raw images as PNG, compressed
ones as the PNG or JPEG they hold) and the dataset by :func:`mmv.formats.importer.import_dataset`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import INPUT_TOLERANCE
from mmv.calibration.geometry import homogeneous, invert
from mmv.errors import InputError, OutputError
from mmv.formats.dataset import image_header_size
from mmv.formats.files import write_bytes_atomic
from mmv.formats.importer import (
    DEFAULT_ROTATION_PRECISION_DEG,
    ImportResult,
    PoseRow,
    check_new_dataset,
    import_dataset,
)

Array = NDArray[np.float64]

DEFAULT_MAX_POSE_GAP_MS = 50.0
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
TF_TOPICS = {"/tf": False, "/tf_static": True}  # topic: static
TF_TYPE = "tf2_msgs/msg/TFMessage"
PAIRED_BY = "tf at the image stamps"
# sensor_msgs/Image encodings read: (channels, numpy type, OpenCV conversion to BGR or None).
_ENCODINGS: dict[str, tuple[int, str, str | None]] = {
    "mono8": (1, "u1", None), "8uc1": (1, "u1", None),
    "mono16": (1, "u2", None), "16uc1": (1, "u2", None),
    "bgr8": (3, "u1", None), "8uc3": (3, "u1", None), "rgb8": (3, "u1", "COLOR_RGB2BGR"),
    "bgra8": (4, "u1", "COLOR_BGRA2BGR"), "8uc4": (4, "u1", "COLOR_BGRA2BGR"),
    "rgba8": (4, "u1", "COLOR_RGBA2BGR"),
    "bgr16": (3, "u2", None), "16uc3": (3, "u2", None), "rgb16": (3, "u2", "COLOR_RGB2BGR"),
}
_MAGIC = {b"\x89PNG\r\n\x1a\n": ".png", b"\xff\xd8\xff": ".jpg"}
_NS_PER_MS = 1_000_000


@dataclass(frozen=True)
class _Edge:
    """One tf transform ``T_parent_child`` of the tree, sampled over time.

    stamps_ns : (N,) sorted; rotations : scipy Rotation of N; t_mm : (N, 3).
    """

    parent: str
    child: str
    static: bool
    stamps_ns: NDArray[np.int64]
    rotations: Any
    t_mm: Array

    def at(self, stamp_ns: int) -> tuple[Array, float]:
        """(4, 4) ``T_parent_child`` at the stamp, and the gap (ms): the largest distance from
        the stamp to a sample used; 0 for a static transform."""
        from scipy.spatial.transform import Rotation

        if self.static:
            return homogeneous(self.rotations[-1].as_matrix(), self.t_mm[-1]), 0.0
        stamps = self.stamps_ns
        i = int(np.searchsorted(stamps, stamp_ns, side="left"))
        if i < len(stamps) and stamps[i] == stamp_ns:
            return homogeneous(self.rotations[i].as_matrix(), self.t_mm[i]), 0.0
        if i == 0 or i == len(stamps):  # before the first or after the last: hold the nearest
            j = 0 if i == 0 else len(stamps) - 1
            gap = abs(int(stamps[j]) - stamp_ns) / _NS_PER_MS
            return homogeneous(self.rotations[j].as_matrix(), self.t_mm[j]), gap
        t0, t1 = int(stamps[i - 1]), int(stamps[i])
        s = (stamp_ns - t0) / (t1 - t0)
        r0, r1 = self.rotations[i - 1], self.rotations[i]
        R = (r0 * Rotation.from_rotvec(s * (r0.inv() * r1).as_rotvec())).as_matrix()
        t = (1.0 - s) * self.t_mm[i - 1] + s * self.t_mm[i]
        return homogeneous(R, t), max(stamp_ns - t0, t1 - stamp_ns) / _NS_PER_MS

    def interval_ms(self) -> float:
        """The median time between samples, ms (0 for one sample)."""
        return float(np.median(np.diff(self.stamps_ns))) / _NS_PER_MS \
            if len(self.stamps_ns) > 1 else 0.0


@dataclass(frozen=True)
class TfChain:
    """The tf tree's path from ``base`` to ``end``: the transforms up from base to the frame
    the two share, each inverted, then down to end. ``T_base_end`` at a stamp is their
    product."""

    base: str
    end: str
    up: tuple[_Edge, ...]
    down: tuple[_Edge, ...]

    def at(self, stamp_ns: int) -> tuple[Array, float, _Edge | None]:
        """(4, 4) ``T_base_end`` (mm) at the stamp, the largest gap (ms) of its transforms,
        and the transform of that gap (None when every one is static)."""
        T = np.eye(4)
        worst: tuple[float, _Edge | None] = (0.0, None)
        for edges, inverse in ((self.up, True), (self.down, False)):
            for edge in edges:
                T_edge, gap = edge.at(stamp_ns)
                T = T @ (invert(T_edge) if inverse else T_edge)
                if gap > worst[0]:
                    worst = (gap, edge)
        return T, worst[0], worst[1]


def tf_chain(edges: dict[str, _Edge], base: str, end: str, where: str) -> TfChain:
    """The path from ``base`` to ``end`` in the tree of ``edges`` ({child: edge})."""
    frames = set(edges) | {e.parent for e in edges.values()}
    for option, frame in (("--base-frame", base), ("--end-frame", end)):
        if frame not in frames:
            known = ", ".join(sorted(frames)[:12]) + (", ..." if len(frames) > 12 else "")
            raise InputError(f"{option} {frame}: no such frame in {where}'s tf "
                             f"({f'its frames: {known}' if frames else 'it holds no transform'})")

    def up_from(frame: str) -> list[str]:
        path = [frame]
        while path[-1] in edges:
            path.append(edges[path[-1]].parent)
            if len(path) > len(edges) + 1:
                raise InputError(f"{where}: the tf frames around {frame} form a loop")
        return path

    from_base, from_end = up_from(base), up_from(end)
    shared = next((f for f in from_base if f in from_end), None)
    if shared is None:
        raise InputError(f"{where}: tf joins no path from {base} to {end} (their roots are "
                         f"{from_base[-1]} and {from_end[-1]})")
    up = tuple(edges[f] for f in from_base[:from_base.index(shared)])
    down = tuple(edges[f] for f in reversed(from_end[:from_end.index(shared)]))
    return TfChain(base, end, up, down)


def _frame(name: str) -> str:
    # ROS 1 names frames with a leading slash at times; tf2 drops it.
    return name.lstrip("/")


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def read_tf(reader: Any, where: str) -> dict[str, _Edge]:
    """Every transform of the bag's ``/tf`` and ``/tf_static``: {child frame: its edge}."""
    from scipy.spatial.transform import Rotation

    connections = [c for c in reader.connections if c.topic in TF_TOPICS]
    bad = next((c for c in connections if c.msgtype != TF_TYPE), None)
    if bad is not None:
        raise InputError(f"{where}: {bad.topic} is {bad.msgtype}, not {TF_TYPE}")
    samples: dict[tuple[str, str, bool], list[tuple[int, list[float], list[float]]]] = {}
    for connection, _, raw in reader.messages(connections=connections):
        static = TF_TOPICS[connection.topic]
        for tf in _deserialize(reader, raw, connection, where).transforms:
            key = (_frame(tf.header.frame_id), _frame(tf.child_frame_id), static)
            r, p = tf.transform.rotation, tf.transform.translation
            samples.setdefault(key, []).append(
                (_stamp_ns(tf.header.stamp), [r.x, r.y, r.z, r.w], [p.x, p.y, p.z]))
    edges: dict[str, _Edge] = {}
    for (parent, child, static), rows in samples.items():
        if child in edges:
            other = edges[child]
            if other.parent != parent:
                raise InputError(f"{where}: tf frame {child} has two parents, {other.parent} "
                                 f"and {parent}")
            raise InputError(f"{where}: tf {parent} -> {child} is on both /tf and /tf_static")
        rows.sort(key=lambda row: row[0])
        q = np.array([row[1] for row in rows], float)
        t = np.array([row[2] for row in rows], float)
        norms = np.linalg.norm(q, axis=1)
        k = int(np.argmax(np.abs(norms - 1.0)))
        if not np.all(np.isfinite(q)) or not np.all(np.isfinite(t)) or \
                abs(norms[k] - 1.0) > INPUT_TOLERANCE:
            raise InputError(f"{where}: tf {parent} -> {child}: every sample must be finite with "
                             f"a unit quaternion, got norm {norms[k]:.6g} at "
                             f"{rows[k][0] / 1e9:.9f} s")
        edges[child] = _Edge(parent, child, static, np.array([row[0] for row in rows], np.int64),
                             Rotation.from_quat(q / norms[:, None]), 1000.0 * t)
    return edges


@dataclass(frozen=True)
class _Drop:
    name: str
    gap_ms: float
    edge: _Edge


def read_bag_stations(bag: Path, image_topic: str, base_frame: str, end_frame: str,
                      folder: Path, max_pose_gap_ms: float = DEFAULT_MAX_POSE_GAP_MS,
                      image_size: tuple[int, int] | None = None
                      ) -> tuple[list[tuple[Path, PoseRow]], tuple[str, ...]]:
    """The stations of a bag: each image of ``image_topic`` written into ``folder``, paired
    with ``T_base_end`` at its stamp; and notes (the images dropped, and why).

    Parameters
    ----------
    bag : a ROS 1 ``.bag`` file, a ROS 2 bag folder, or a ROS 2 ``.db3`` or ``.mcap`` file.
    image_topic : a topic of ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``.
    base_frame, end_frame : the tf frames of the robot's base and of its end (the flange).
    folder : where the images are written, ``image-0001.png`` on (numbered in topic order).
    max_pose_gap_ms : an image whose stamp lies further than this from a tf sample its pose
        is interpolated from is dropped.
    image_size : (width, height) px the images must have (the camera's), checked as each is
        read; None to take any.

    Returns
    -------
    (image file, pose) per station kept, in topic order; the pose's translation in mm (tf's
    are in metres, REP 103).
    """
    if not max_pose_gap_ms > 0 or not np.isfinite(max_pose_gap_ms):
        raise InputError(f"--max-pose-gap-ms: must be a positive number, got {max_pose_gap_ms}")
    base_frame, end_frame = _frame(base_frame), _frame(end_frame)
    with _open_bag(bag) as reader:
        connections = [c for c in reader.connections if c.topic == image_topic]
        if not connections:
            topics = sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})
            raise InputError(f"--image-topic {image_topic}: not in {bag} ("
                             + (f"its image topics: {', '.join(topics)})" if topics
                                else "it holds no sensor_msgs/Image or CompressedImage topic)"))
        bad = next((c for c in connections if c.msgtype not in IMAGE_TYPES), None)
        if bad is not None:
            raise InputError(f"--image-topic {image_topic}: is {bad.msgtype}, not "
                             "sensor_msgs/Image or CompressedImage")
        chain = tf_chain(read_tf(reader, str(bag)), base_frame, end_frame, str(bag))
        total = sum(max(c.msgcount, 0) for c in connections)
        digits = max(4, len(str(total)))
        pairs: list[tuple[Path, PoseRow]] = []
        drops: list[_Drop] = []
        unstamped = 0
        count = 0
        for count, (connection, bag_ns, raw) in enumerate(
                reader.messages(connections=connections), 1):
            msg = _deserialize(reader, raw, connection, str(bag))
            where = f"{bag}: {image_topic} message {count}"
            stamp_ns = _stamp_ns(msg.header.stamp)
            if stamp_ns == 0:  # a driver that stamps nothing: the time it was recorded
                unstamped += 1
                stamp_ns = int(bag_ns)
            T_base_end, gap_ms, edge = chain.at(stamp_ns)
            if gap_ms > max_pose_gap_ms:
                assert edge is not None  # a gap comes from a transform that moves
                drops.append(_Drop(f"message {count}", gap_ms, edge))
                continue
            data, ext = _image_file(msg, connection.msgtype, where)
            size = image_header_size(data)
            if image_size is not None and size != tuple(image_size):
                got = "of no size its header tells" if size is None else \
                    f"{size[0]}x{size[1]}"
                raise InputError(f"{where}: the image is {got} but the intrinsics are for "
                                 f"{image_size[0]}x{image_size[1]}")
            path = Path(folder) / f"image-{count:0{digits}d}{ext}"
            write_bytes_atomic(path, data)  # mmv's one writer: a full disk leaves no part
            pairs.append((path, PoseRow(f"{where} (stamp {stamp_ns / 1e9:.9f} s)", path.name,
                                        T_base_end)))
    notes = []
    if unstamped:
        notes.append(f"{unstamped} of {count} images on {image_topic} have no stamp (0); "
                     "they are paired at the time the bag recorded them")
    notes += _drop_notes(drops, count, image_topic, max_pose_gap_ms)
    if len(pairs) < 3:
        raise InputError(f"{bag}: {len(pairs)} of {count} images on {image_topic} have a pose; "
                         "a calibration needs at least 3" + (f" ({notes[-1]})" if drops else ""))
    return pairs, tuple(notes)


def _drop_notes(drops: list[_Drop], count: int, topic: str, max_gap_ms: float) -> list[str]:
    """One line per transform that dropped images."""
    by_edge: dict[tuple[str, str], list[_Drop]] = {}
    for d in drops:
        by_edge.setdefault((d.edge.parent, d.edge.child), []).append(d)
    notes = []
    for (parent, child), ds in by_edge.items():
        names = ", ".join(d.name for d in ds[:3]) + (", ..." if len(ds) > 3 else "")
        interval = ds[0].edge.interval_ms()
        notes.append(f"{len(ds)} of {count} images on {topic} dropped ({names}): their stamps "
                     f"lie up to {max(d.gap_ms for d in ds):.0f} ms from the tf samples of "
                     f"{parent} -> {child} (sampled every {interval:.0f} ms), beyond "
                     f"--max-pose-gap-ms {max_gap_ms:g}")
    return notes


def _open_bag(bag: Path) -> Any:
    """An open ``rosbags`` AnyReader (a context manager); an unreadable bag is an
    InputError."""
    import sqlite3
    from contextlib import contextmanager

    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    unreadable = (AnyReaderError, Reader1Error, Reader2Error, sqlite3.Error)

    @contextmanager
    def opened() -> Iterator[Any]:
        if not bag.exists():
            raise InputError(f"--bag {bag}: not found")
        try:
            # ROS 2 bags before Iron name their types without defining them.
            reader = AnyReader([bag], default_typestore=get_typestore(Stores.LATEST))
            reader.open()
        except (*unreadable, OSError, ValueError, KeyError) as e:
            raise InputError(f"--bag {bag}: not a ROS bag rosbags reads "
                             f"(a .bag file; a ROS 2 folder, .db3 or .mcap): {e}") from None
        try:
            yield reader
        except unreadable as e:  # a bag cut short, a chunk that does not decompress
            raise InputError(f"--bag {bag}: cannot be read to its end: {e}") from None
        finally:
            reader.close()

    return opened()


def _deserialize(reader: Any, raw: bytes, connection: Any, where: str) -> Any:
    try:
        return reader.deserialize(raw, connection.msgtype)
    except Exception as e:  # rosbags' serde raises its own and struct's errors alike
        raise InputError(f"{where}: a {connection.msgtype} message on {connection.topic} does "
                         f"not decode: {e}") from None


def _image_file(msg: Any, msgtype: str, where: str) -> tuple[bytes, str]:
    """The bytes of an image file of the message, and its extension."""
    import cv2

    if msgtype.endswith("CompressedImage"):
        blob = bytes(msg.data)  # written as recorded: a JPEG is not compressed twice
        ext = next((e for magic, e in _MAGIC.items() if blob.startswith(magic)), None)
        if ext is None:
            raise InputError(f"{where}: a CompressedImage of format {msg.format!r} that is not "
                             "a PNG or JPEG")
        return blob, ext
    encoding = msg.encoding.lower()
    if encoding not in _ENCODINGS:
        raise InputError(f"{where}: image encoding {msg.encoding!r} is not read (mmv reads "
                         f"{', '.join(_ENCODINGS)}; record a debayered image topic)")
    channels, kind, conversion = _ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * np.dtype(kind).itemsize
    data = np.asarray(msg.data, np.uint8)
    if h == 0 or w == 0 or step < row or data.size < step * h:
        raise InputError(f"{where}: a {w}x{h} {encoding} image needs {h} rows of at least "
                         f"{row} bytes, got step {step} and {data.size} bytes")
    pixels = data[:step * h].reshape(h, step)[:, :row].copy()
    order = ">" if msg.is_bigendian else "<"
    image = pixels.view(np.dtype(order + kind)).astype(kind).reshape(h, w, channels)
    if conversion is not None:
        image = cv2.cvtColor(image, getattr(cv2, conversion))
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise InputError(f"{where}: the {w}x{h} {encoding} image could not be written as PNG")
    return png.tobytes(), ".png"


def import_bag(out_dir: Path, bag: Path, image_topic: str, base_frame: str, end_frame: str,
               board: Board, camera: CameraModel | None = None,
               intrinsics_images: Sequence[Path] = (), setup: str = "eye_in_hand",
               rotation_precision_deg: float = DEFAULT_ROTATION_PRECISION_DEG,
               translation_precision_mm: float | None = None,
               max_pose_gap_ms: float = DEFAULT_MAX_POSE_GAP_MS) -> ImportResult:
    """Write ``out_dir/dataset.json`` of a bag's images and end poses, as
    :func:`mmv.formats.importer.import_dataset` writes one (its parameters), with the bag's
    (:func:`read_bag_stations`). Nothing is left behind on failure.

    The images are first written beside ``out_dir`` (a hidden folder in the nearest folder
    that exists, so that they are hard-linked, not copied, into the import's staged
    ``images/``) and that folder removed, whether the import succeeds or fails.
    """
    out_dir = Path(out_dir)
    check_new_dataset(out_dir)
    near = next(p for p in (out_dir, *out_dir.absolute().parents) if p.is_dir())
    try:
        staging = tempfile.TemporaryDirectory(prefix=".mmv-bag-", suffix=".tmp", dir=near)
    except OSError as e:
        raise OutputError(f"{near}: cannot write the bag's images: {e.strerror or e}") from None
    with staging as folder:
        pairs, notes = read_bag_stations(bag, image_topic, base_frame, end_frame, Path(folder),
                                         max_pose_gap_ms,
                                         None if camera is None else camera.image_size)
        return import_dataset(out_dir, pairs, board, camera, intrinsics_images, setup,
                              rotation_precision_deg, translation_precision_mm, notes,
                              PAIRED_BY)

