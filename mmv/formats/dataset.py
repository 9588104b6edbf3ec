"""Reading a dataset folder (``dataset.json``, format ``mmv-dataset/1``, docs/formats.md).

Every problem is an :class:`InputError` naming the file and the field. Paths in the manifest
are relative to its folder and must stay inside it.
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
import tempfile
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import BOARD_TYPES, Board
from mmv.calibration.camera import DIST_LENGTHS, CameraModel
from mmv.calibration.geometry import T_base_end_from_angles, invert
from mmv.calibration.kinematics import IDEAL_HEAD, Chain, Joint
from mmv.errors import InputError
from mmv.formats.fields import FieldReader
from mmv.formats.files import read_json, stat_path
from mmv.formats.limits import (
    ANGULAR_PRECISION_DEG,
    MAX_DISTORTION,
    MAX_IMAGE_SIDE_PX,
    MAX_JOINT_DEG,
    MOTION_PRECISION_DEG,
    SQUARE_MM,
    TRANSLATION_PRECISION_MM,
)
from mmv.formats.setups import SETUPS, hand_eye_frames

Array = NDArray[np.float64]

DATASET_FORMAT = "mmv-dataset/1"



@dataclass(frozen=True)
class Station:
    """One station: where the end was and what the camera saw.

    Exactly one of (pitch_deg and yaw_deg) or end_pose; exactly one of image or board_pose.
    """

    where: str  # "groups[2].stations[1]", for messages
    pitch_deg: float | None
    yaw_deg: float | None
    end_pose: Array | None  # (4, 4) T_base_end
    image: Path | None
    board_pose: Array | None  # (4, 4) T_cam_board
    # From which side each joint reached its reading, (yaw, pitch), +1 or -1; None: not
    # recorded. For backlash (docs/formats.md, "Platform kinematics").
    approach: tuple[int, ...] | None = None
    # The head the readings go through: None for the ideal one; the dataset's nominal chain
    # (platform.kinematics, when it is another), or a calibrated head's chain (mmv calibrate
    # --kinematics) where mmv measure uses it (with_chain).
    chain: Chain | None = None
    # Every reading by its field name, for a chain that reads others than pitch_deg and
    # yaw_deg (platform.kinematics); () for the pan/tilt head's two.
    readings: tuple[tuple[str, float], ...] = ()

    @property
    def T_base_end(self) -> Array:
        """(4, 4) the end pose: the robot's reading, or the encoders' through the kinematics."""
        if self.end_pose is not None:
            return self.end_pose
        if self.chain is not None:
            return self.chain.T_base_end(self.readings_deg(self.chain), self.approach)
        assert self.pitch_deg is not None and self.yaw_deg is not None  # one of the two
        return T_base_end_from_angles(np.radians(self.pitch_deg), np.radians(self.yaw_deg))

    def readings_deg(self, chain: Chain) -> tuple[float, ...]:
        """The readings of ``chain``'s joints, in its order, from this station's fields."""
        fields = {"pitch_deg": self.pitch_deg, "yaw_deg": self.yaw_deg, **dict(self.readings)}
        missing = [name for name in chain.readings if fields.get(name) is None]
        if missing:
            raise InputError(f"{self.where}: the head's chain reads {', '.join(missing)}, "
                             "which this station does not give")
        return tuple(float(fields[name]) for name in chain.readings)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Dataset:
    """A parsed dataset. ``camera`` is None when intrinsics come from ``intrinsics_images``,
    or when no station gives an image (board poses only)."""

    root: Path
    camera: CameraModel | None
    intrinsics_images: tuple[Path, ...]
    board: Board
    encoder_resolution_deg: float | None
    rotation_precision_deg: float | None
    groups: tuple[tuple[Station, ...], ...]
    measure: tuple[tuple[Station, ...], ...]
    raw: dict
    notes: tuple[str, ...] = ()  # what the reader changed, e.g. rotations projected onto SO(3)
    setup: str = "eye_in_hand"  # or "eye_to_hand": the camera fixed, the board on the end
    # The nominal chain of platform.kinematics when it is not the ideal pan/tilt head (every
    # reading station then goes through it); None for the ideal head.
    chain: Chain | None = None
    # platform.kinematics as declared, the ideal head too (its joints' tolerances are the
    # priors of --kinematics); None without it.
    declared: Chain | None = None

    @property
    def hand_eye_frames(self) -> tuple[str, str]:
        """X's (parent, child) frames for this dataset's setup."""
        return hand_eye_frames(self.setup)

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file the dataset is made of: the manifest and the images it names (what no
        command may write its output over)."""
        images = [s.image for g in self.groups + self.measure for s in g
                  if s.image is not None]
        return (self.root / "dataset.json", *self.intrinsics_images, *images)

    @property
    def measure_frame(self) -> str:
        """The frame measured points are in: ``base``, or ``end`` eye-to-hand (the camera is
        fixed and the object rides on the end)."""
        return "base" if self.setup == "eye_in_hand" else "end"

    def view_pose(self, station: Station) -> Array:
        """(4, 4) the pose that carries the camera relative to the board's rest frame.

        Eye-in-hand (X = T_end_cam): ``T_base_end``. Eye-to-hand (X = T_base_cam, the board
        on the end): ``T_end_base``, so that ``T_view @ X @ T_cam_board`` is again the same
        for every station (``T_end_board``) and every solver applies unchanged, with the
        roles of base and end swapped (docs/conventions.md, "Setups").
        """
        T = station.T_base_end
        return T if self.setup == "eye_in_hand" else invert(T)

    @property
    def precision_deg(self) -> float:
        """The screening's delta: the robot's rotation precision, else the encoder resolution."""
        uses_pose = any(s.end_pose is not None for g in self.groups for s in g)
        if uses_pose and self.rotation_precision_deg is not None:
            return self.rotation_precision_deg
        if self.encoder_resolution_deg is not None:
            return self.encoder_resolution_deg
        if self.rotation_precision_deg is not None:
            return self.rotation_precision_deg
        raise InputError(
            f"{self.root / 'dataset.json'}: platform.encoder_resolution_deg (or "
            "platform.rotation_precision_deg for end_pose stations) is required for screening"
        )


def check_format(found: Any, expected: str, path: Path) -> None:
    """Refuse a missing format string, another kind of file or an unknown major version."""
    if not isinstance(found, str):
        raise InputError(f"{path}: format: missing or not a string (expected {expected!r})")
    name, _, version = found.partition("/")
    want_name, _, want_version = expected.partition("/")
    if name != want_name:
        raise InputError(f"{path}: format: {found!r} is not a {want_name} file")
    if version.split(".")[0] != want_version.split(".")[0]:
        raise InputError(
            f"{path}: format: unknown version {found!r}; this mmv reads {expected!r}"
        )


def parse_camera(reader: FieldReader, obj: dict, field: str) -> CameraModel:
    """The camera model of ``obj`` (``image_size``, ``K``, ``dist``), each value checked;
    ``field`` names it in errors."""
    size = reader.get(obj, "image_size", field, list)
    if len(size) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and
                                 0 < v <= MAX_IMAGE_SIDE_PX for v in size):
        raise reader.fail(f"{field}.image_size", "must be [width, height] in pixels")
    K = reader.matrix(reader.get(obj, "K", field), f"{field}.K", (3, 3))
    raw_dist = reader.get(obj, "dist", field, list)
    if len(raw_dist) not in DIST_LENGTHS or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw_dist):
        raise reader.fail(f"{field}.dist", "must hold 4, 5, 8, 12 or 14 numbers")
    dist = reader.matrix(raw_dist, f"{field}.dist", (len(raw_dist),))
    if np.abs(dist).max(initial=0.0) > MAX_DISTORTION:
        raise reader.fail(f"{field}.dist", f"coefficients beyond +-{MAX_DISTORTION:g} are no "
                                           "lens's distortion")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise reader.fail(f"{field}.K", "focal lengths must be positive")
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise reader.fail(f"{field}.K", "must be a camera matrix [[fx, s, cx], [0, fy, cy], "
                                        "[0, 0, 1]]")
    return CameraModel((size[0], size[1]), K, dist)


def _int_pair(r: FieldReader, obj: dict, key: str, minimum: int, what: str) -> tuple[int, int]:
    v = r.get(obj, key, "board", list)
    if len(v) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) and x >= minimum
                              for x in v):
        raise r.fail(f"board.{key}", f"must be {what}, integers >= {minimum}")
    return v[0], v[1]


def parse_board(r: FieldReader, b: dict) -> Board:
    """The dataset's ``board`` (docs/formats.md, "Boards"): a chessboard or a ChArUco board."""
    kind = r.get(b, "type", "board", str, required=False) or "chessboard"
    if kind not in BOARD_TYPES:
        raise r.fail("board.type", f"{kind!r} is not one of {', '.join(BOARD_TYPES)}")
    square = r.bounded(b, "square_mm", "board", SQUARE_MM, required=True)
    assert square is not None  # required: bounded raised
    try:
        if kind == "charuco":
            squares = _int_pair(r, b, "squares", 3, "[squares_x, squares_y]")
            marker = r.bounded(b, "marker_mm", "board", SQUARE_MM, required=True)
            return Board.charuco(squares, square, marker,
                                 r.get(b, "dictionary", "board", str))
        return Board(_int_pair(r, b, "inner_corners", 2, "[columns, rows]"), square)
    except InputError as e:
        if str(e).startswith(str(r.path)):
            raise
        raise InputError(f"{r.path}: {e}") from None


def load_dataset(folder: Path) -> Dataset:
    """Parse ``folder/dataset.json`` and check every field docs/formats.md names."""
    root = Path(folder)
    st = stat_path(root, "dataset folder")
    if st is None or not stat.S_ISDIR(st.st_mode):
        raise InputError(f"{root}: dataset folder not found")
    path = root / "dataset.json"
    raw = read_json(path, "dataset manifest (dataset.json)")
    r = FieldReader(path)
    check_format(raw.get("format"), DATASET_FORMAT, path)

    camera = parse_camera(r, r.get(raw, "camera", "", dict), "camera") \
        if "camera" in raw else None
    intr = r.get(raw, "intrinsics_images", "", list, required=False) or []
    intrinsics = tuple(r.inside(root, p, f"intrinsics_images[{i}]") for i, p in enumerate(intr))

    board = parse_board(r, r.get(raw, "board", "", dict))

    plat = r.get(raw, "platform", "", dict, required=False) or {}
    enc = r.bounded(plat, "encoder_resolution_deg", "platform", ANGULAR_PRECISION_DEG)
    rot = r.bounded(plat, "rotation_precision_deg", "platform", ANGULAR_PRECISION_DEG)
    # The refinement's prior reads these two from ``raw`` (mmv.pipeline.joint_prior): checked
    # here, so that a string or a wild figure is refused rather than passed over.
    r.bounded(plat, "motion_precision_deg", "platform", MOTION_PRECISION_DEG)
    r.bounded(plat, "translation_precision_mm", "platform", TRANSLATION_PRECISION_MM)
    chain: Chain | None = None
    declared: Chain | None = None
    if "kinematics" in plat:
        declared = parse_chain(r, r.get(plat, "kinematics", "platform", dict),
                               "platform.kinematics")
        if is_ideal_head(declared):
            # The ideal head, whatever its joints are called: its own joints, with the
            # declared tolerances (by position) as the priors of --kinematics.
            declared = Chain(tuple(replace(ideal, tolerance=j.tolerance)
                                   for ideal, j in zip(IDEAL_HEAD.joints, declared.joints)))
        else:
            chain = declared

    groups = _parse_groups(r, root, r.get(raw, "groups", "", list), "groups", 3, chain)
    measure_raw = r.get(raw, "measure", "", list, required=False) or []
    measure = _parse_groups(r, root, measure_raw, "measure", 2, chain)
    images = [s for g in groups + measure for s in g if s.image is not None]
    if camera is None and not intrinsics and images:
        raise r.fail("camera", f"missing, and no intrinsics_images to calibrate it from "
                               f"({images[0].where} gives an image)")
    if any(s.end_pose is not None for g in groups for s in g) and rot is None and enc is None:
        raise r.fail("platform.rotation_precision_deg",
                     "required when stations give end_pose (the screening interval)")
    setup = r.get(raw, "setup", "", str, required=False) or "eye_in_hand"
    if setup not in SETUPS:
        raise r.fail("setup", f"{setup!r} is not one of {', '.join(SETUPS)}")
    if chain is not None and setup != "eye_in_hand" and any(
            s.end_pose is None for g in groups for s in g):
        raise r.fail("platform.kinematics", "a chain's readings are for a camera on the "
                                            "platform (setup eye_in_hand)")
    return Dataset(root, camera, intrinsics, board, enc, rot, groups, measure, raw, r.notes(),
                   setup, chain, declared)


# A gear's backlash beyond this is a loose joint, not a head to calibrate.
MAX_BACKLASH_DEG = 5.0
# How far a nominal axis or point may be from the ideal head's and still be it: rounding.
CHAIN_TOLERANCE = 1e-9


def parse_chain(r: FieldReader, kinematics: dict, where: str) -> Chain:
    """A chain of revolute joints (docs/formats.md, "Platform kinematics") from
    ``kinematics`` (its ``joints``), every field checked: ``axis`` a direction (normalised),
    ``point_mm`` three numbers, ``reading`` a name; ``scale`` (default 1, positive),
    ``zero_offset_deg`` and ``backlash_deg`` (default 0, backlash >= 0) where given."""
    joints = r.get(kinematics, "joints", where, list)
    if not joints:
        raise r.fail(f"{where}.joints", "must list at least one joint")
    out = []
    for i, joint in enumerate(joints):
        field = f"{where}.joints[{i}]"
        if not isinstance(joint, dict):
            raise r.fail(field, "must be an object")
        axis = r.matrix(r.get(joint, "axis", field), f"{field}.axis", (3,))
        point = r.matrix(r.get(joint, "point_mm", field), f"{field}.point_mm", (3,))
        if not np.linalg.norm(axis) > 0:
            raise r.fail(f"{field}.axis", "must be a direction (not all zero)")
        axis = axis / np.linalg.norm(axis)
        name = r.get(joint, "name", field, str, required=False) or f"joint{i + 1}"
        reading = r.get(joint, "reading", field, str, required=False) or f"{name}_deg"
        scale = r.number(joint, "scale", field, required=False)
        if scale is not None and not 0.5 < scale < 2.0:
            raise r.fail(f"{field}.scale", f"{scale:g} is no encoder's scale (0.5 to 2)")
        zero = r.number(joint, "zero_offset_deg", field, required=False)
        backlash = r.number(joint, "backlash_deg", field, required=False)
        if backlash is not None and not 0.0 <= backlash <= MAX_BACKLASH_DEG:
            raise r.fail(f"{field}.backlash_deg", f"{backlash:g} deg: must be 0 to "
                                                  f"{MAX_BACKLASH_DEG:g} deg")
        tolerance = _tolerance(r, joint, field)
        out.append(Joint(name, reading, (float(axis[0]), float(axis[1]), float(axis[2])),
                         (float(point[0]), float(point[1]), float(point[2])),
                         1.0 if scale is None else scale, zero or 0.0, backlash or 0.0,
                         tolerance))
    if len({j.reading for j in out}) != len(out):
        raise r.fail(f"{where}.joints", "two joints read the same field")
    if len({j.name for j in out}) != len(out):
        raise r.fail(f"{where}.joints", "two joints have the same name")
    reserved = {"joints_deg", "approach", "image", "board_pose", "end_pose"}
    for i, j in enumerate(out):
        if j.reading in reserved:
            raise r.fail(f"{where}.joints[{i}].reading", f"{j.reading!r} is a station field "
                                                         "of its own, not a reading")
    return Chain(tuple(out))


# A joint's tolerance is a 1 sigma; beyond these it is no nominal value at all.
TOLERANCE_LIMITS = {"axis_deg": 45.0, "point_mm": 1000.0, "scale": 0.5,
                    "zero_offset_deg": 180.0, "backlash_deg": MAX_BACKLASH_DEG}


def _tolerance(r: FieldReader, joint: dict, field: str) -> tuple[tuple[str, float], ...]:
    """A joint's ``tolerance`` (docs/formats.md, "Platform kinematics"): the datasheet's 1
    sigma of its axis, point, scale, zero and backlash, each positive; () when not given."""
    tol = r.get(joint, "tolerance", field, dict, required=False)
    if tol is None:
        return ()
    unknown = set(tol) - set(TOLERANCE_LIMITS)
    if unknown:
        raise r.fail(f"{field}.tolerance", f"unknown {', '.join(sorted(unknown))} (give "
                                           f"{', '.join(TOLERANCE_LIMITS)})")
    out = []
    for key, limit in TOLERANCE_LIMITS.items():
        v = r.number(tol, key, f"{field}.tolerance", required=False)
        if v is None:
            continue
        if not 0.0 < v <= limit:
            raise r.fail(f"{field}.tolerance.{key}", f"{v:g}: a 1 sigma above 0 and at most "
                                                     f"{limit:g}")
        out.append((key, float(v)))
    return tuple(out)


def is_ideal_head(chain: Chain) -> bool:
    """Whether ``chain`` is the ideal pan/tilt head (what a dataset without
    ``platform.kinematics`` means): yaw about e_y read by yaw_deg, then pitch about e_x read
    by pitch_deg, through the origin, exact readings (to rounding)."""
    return len(chain.joints) == len(IDEAL_HEAD.joints) and all(
        j.reading == want.reading
        and np.allclose(j.axis, want.axis, atol=CHAIN_TOLERANCE, rtol=0)
        and np.allclose(j.point_mm, 0.0, atol=CHAIN_TOLERANCE, rtol=0)
        and j.scale == 1.0 and j.zero_offset_deg == 0.0 and j.backlash_deg == 0.0
        for j, want in zip(chain.joints, IDEAL_HEAD.joints))


def _parse_groups(r: FieldReader, root: Path, items: list, field: str,
                  min_stations: int, chain: Chain | None = None
                  ) -> tuple[tuple[Station, ...], ...]:
    out = []
    for gi, g in enumerate(items):
        where = f"{field}[{gi}]"
        stations = r.get(g, "stations", where, list)
        if len(stations) < min_stations:
            raise r.fail(f"{where}.stations",
                         f"needs at least {min_stations} stations, got {len(stations)}")
        out.append(tuple(_parse_station(r, root, s, f"{where}.stations[{si}]", chain)
                         for si, s in enumerate(stations)))
    return tuple(out)


def _chain_readings(r: FieldReader, s: dict, where: str,
                    chain: Chain) -> tuple[tuple[str, float], ...]:
    """A station's readings of ``chain``'s joints: ``joints_deg`` in joint order, or each
    joint's ``reading`` field; every one a finite number within MAX_JOINT_DEG."""
    names = chain.readings
    if "joints_deg" in s:
        given = [n for n in names if n in s]
        if given:
            raise r.fail(f"{where}.joints_deg", f"gives the readings {', '.join(given)} give "
                                                "too: give one or the other")
        values = [float(v) for v in r.matrix(r.get(s, "joints_deg", where),
                                              f"{where}.joints_deg", (len(names),))]
        keys = [f"joints_deg[{i}]" for i in range(len(names))]
    else:
        values = [r.required_number(s, n, where) for n in names]
        keys = list(names)
    for key, v in zip(keys, values):
        if abs(v) > MAX_JOINT_DEG:
            raise r.fail(f"{where}.{key}", f"{v:g} deg is beyond any joint's reading "
                                           f"(+-{MAX_JOINT_DEG:g} deg)")
    return tuple((n, float(v)) for n, v in zip(names, values))


def _parse_station(r: FieldReader, root: Path, s: Any, where: str,
                   chain: Chain | None = None) -> Station:
    if not isinstance(s, dict):
        raise r.fail(where, "must be an object")
    pitch = yaw = end_pose = image = board_pose = None
    readings: tuple[tuple[str, float], ...] = ()
    n_joints = 2 if chain is None else len(chain.joints)
    if "end_pose" in s:
        end_pose = r.pose(s, "end_pose", where)
    elif chain is not None:
        # The dataset's own chain (platform.kinematics): its readings, by name or in order.
        readings = _chain_readings(r, s, where, chain)
        pitch, yaw = dict(readings).get("pitch_deg"), dict(readings).get("yaw_deg")
    elif "joints_deg" in s:
        # All readings in joint order (docs/formats.md, "Platform kinematics"): the head's
        # chain, yaw then pitch.
        if "pitch_deg" in s or "yaw_deg" in s:
            raise r.fail(f"{where}.joints_deg", "gives the readings pitch_deg and yaw_deg "
                                                "give too: give one or the other")
        in_order = r.matrix(r.get(s, "joints_deg", where), f"{where}.joints_deg", (2,))
        yaw, pitch = (float(v) for v in in_order)
        for key, v in (("joints_deg[1]", pitch), ("joints_deg[0]", yaw)):
            if abs(v) > MAX_JOINT_DEG:
                raise r.fail(f"{where}.{key}", f"{v:g} deg is beyond any pan/tilt reading "
                                               f"(+-{MAX_JOINT_DEG:g} deg)")
    else:
        pitch = r.required_number(s, "pitch_deg", where)
        yaw = r.required_number(s, "yaw_deg", where)
        for key, v in (("pitch_deg", pitch), ("yaw_deg", yaw)):
            if abs(v) > MAX_JOINT_DEG:
                raise r.fail(f"{where}.{key}", f"{v:g} deg is beyond any pan/tilt reading "
                                               f"(+-{MAX_JOINT_DEG:g} deg)")
    if "image" in s:
        image = r.inside(root, s["image"], f"{where}.image")
    elif "board_pose" in s:
        board_pose = r.pose(s, "board_pose", where)
        if board_pose[2, 3] <= 0:
            raise r.fail(f"{where}.board_pose.t_mm", f"z = {board_pose[2, 3]:g} mm puts the "
                                                     "board behind the camera (T_cam_board "
                                                     "needs z > 0)")
    else:
        raise r.fail(f"{where}.image", "missing (give image or board_pose)")
    approach = None
    if "approach" in s and end_pose is None:  # a robot's pose has no joint to lag
        sides = r.get(s, "approach", where, list)
        if len(sides) != n_joints or any(v not in (1, -1) or isinstance(v, bool)
                                         for v in sides):
            order = "(yaw, pitch)" if chain is None else f"({', '.join(chain.readings)})"
            signs = "one sign" if n_joints == 1 else f"{n_joints} signs"
            raise r.fail(f"{where}.approach", f"must be {signs}, +1 or -1, in joint order "
                                              f"{order}, got {sides!r}")
        approach = tuple(int(v) for v in sides)
    return Station(where, pitch, yaw, end_pose, image, board_pose, approach,
                   None if end_pose is not None else chain, readings)


def with_chain(dataset: Dataset, chain: Chain) -> Dataset:
    """``dataset`` with every pan/tilt station's readings going through ``chain`` (a
    calibrated head) in place of the ideal head."""
    def move(groups: tuple[tuple[Station, ...], ...]) -> tuple[tuple[Station, ...], ...]:
        return tuple(tuple(st if st.end_pose is not None else replace(st, chain=chain)
                           for st in g) for g in groups)

    return replace(dataset, groups=move(dataset.groups), measure=move(dataset.measure))


def image_header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) px from a PNG's IHDR chunk or a JPEG's frame header (SOFn), without
    decoding; None for another kind of file or a header cut short."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
            i += 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            return (int.from_bytes(data[i + 7:i + 9], "big"),
                    int.from_bytes(data[i + 5:i + 7], "big"))
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


class _StderrSink:
    """File descriptor 2 sent to one temporary file while any thread is reading an image.

    Threads read images side by side (:func:`mmv.pipeline.observe`); each swapping fd 2 on its
    own would restore another's temporary file as stderr, and every later message of the
    process would vanish into it. So the first thread in sends fd 2 to the sink, the last one
    out restores it, and each takes what was written while it was in (another thread's image
    may add to it: the lines only explain a failure).
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.users = 0
        self.saved = -1
        self.sink: Any = None

    @contextlib.contextmanager
    def captured(self):
        with self.lock:
            if self.users == 0:
                sys.stderr.flush()
                self.saved = os.dup(2)
                self.sink = tempfile.TemporaryFile()
                os.dup2(self.sink.fileno(), 2)
            self.users += 1
            sink = self.sink
            start = os.lseek(sink.fileno(), 0, os.SEEK_END)
        lines: list[str] = []
        try:
            yield lines
        finally:
            with self.lock:
                end = os.lseek(sink.fileno(), 0, os.SEEK_END)
                text = os.pread(sink.fileno(), end - start, start).decode("utf-8", "replace")
                self.users -= 1
                if self.users == 0:
                    os.dup2(self.saved, 2)
                    os.close(self.saved)
                    self.sink.close()
                    self.sink = None
            lines.extend(ln.strip() for ln in text.splitlines() if ln.strip())


_STDERR = _StderrSink()


def _c_stderr_captured():
    """Collect what C libraries (libpng, libjpeg through OpenCV) write to file descriptor 2
    while the block runs, as a list of lines filled in when it ends: their warnings would
    otherwise come before, and in the way of, mmv's own one-line error."""
    return _STDERR.captured()


def read_image(path: Path, where: str,
               size: tuple[int, int] | None = None) -> NDArray[np.uint8]:
    """Read an image as 8-bit grey, or raise an InputError naming the station.

    Takes what cameras and other tools write: 8-bit grey, BGR or BGRA (alpha ignored) PNG or
    JPEG of any size, and 16-bit PNG, scaled to 8 bits by the bit depth its largest value
    needs (a 12-bit sensor stored in 16 bits is divided by 4095/255, not by 257), so that the
    images of one camera keep one scale. The header's size is checked before the pixels are
    decoded: against ``size`` (width, height) when given (a JPEG may be turned by its EXIF
    orientation), and against :data:`MAX_IMAGE_SIDE_PX` always, so that a small file that
    claims a huge image costs nothing.
    """
    import cv2

    st = stat_path(path, f"{where}.image")
    if st is None or not stat.S_ISREG(st.st_mode):
        raise InputError(f"{where}.image: {path} not found")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"{where}.image: {path}: cannot read: {e.strerror}") from None
    header = image_header_size(raw)
    if header is not None:
        w, h = header
        if not (0 < w <= MAX_IMAGE_SIDE_PX and 0 < h <= MAX_IMAGE_SIDE_PX):
            raise InputError(f"{where}.image: {path} claims {w}x{h} pixels, beyond any camera "
                             f"({MAX_IMAGE_SIDE_PX} a side)")
        turned = raw[:2] == b"\xff\xd8" and size is not None and header[::-1] == tuple(size)
        if size is not None and header != tuple(size) and not turned:
            raise InputError(f"{where}.image: {path} is {w}x{h} but the camera is "
                             f"{size[0]}x{size[1]}")
    data = np.frombuffer(raw, dtype=np.uint8)
    # GRAYSCALE | ANYDEPTH: OpenCV mixes colour (and drops alpha) to grey and applies the
    # EXIF orientation as for 8-bit, but keeps 16 bits instead of keeping the high byte.
    with _c_stderr_captured() as said:
        image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH) if data.size \
            else None
    if image is None:
        why = f" ({'; '.join(said)})" if said else ""
        raise InputError(f"{where}.image: {path} is not a readable image{why}")
    if image.dtype == np.uint8:
        return image
    if image.dtype != np.uint16:
        raise InputError(f"{where}.image: {path} holds {image.dtype} pixels; mmv reads 8-bit "
                         "and 16-bit images")
    bits = max(8, int(image.max()).bit_length())
    return np.round(image * (255.0 / (2**bits - 1))).astype(np.uint8)


def dataset_sha256(dataset: Dataset) -> str | None:
    """The SHA-256 of the dataset's ``dataset.json`` (None for one made in memory), which a
    calibration records (``dataset.sha256``) to say which dataset it was made from."""
    import hashlib

    path = dataset.root / "dataset.json"
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
