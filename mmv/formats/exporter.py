"""A calibration for other tools: ``mmv export`` (docs/formats.md, "mmv export").

Every format carries X = ``T_parent_child``: ``T_end_camera`` eye-in-hand, ``T_base_camera``
eye-to-hand (docs/conventions.md, "Setups"). The ROS formats and URDF are in metres and name
the camera ``camera_optical_frame``, the frame X really ends in (REP 103: z forward, x right,
y down); ``matrix`` and ``opencv`` may be in millimetres. Every name and string that reaches
the text is checked or escaped for its language: frame names are ``[A-Za-z0-9_/]`` only, so a
name cannot break out of a shell line, and the rest goes through the YAML, XML or Python
writer. OpenCV and PyYAML are imported inside the writers, so that ``mmv --help`` stays fast.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import quaternion_xyzw, rpy_from_matrix
from mmv.calibration.kinematics import Chain
from mmv.errors import InputError
from mmv.formats.calibration_file import Calibration
from mmv.formats.camera_files import write_opencv_camera
from mmv.formats.files import LENGTH_UNITS_MM
from mmv.formats.limits import MAX_JOINT_DEG

Array = NDArray[np.float64]

EXPORT_FORMATS = ("opencv", "ros", "tf", "launch", "urdf", "matrix")
ROS_LAYOUTS = ("easy_handeye", "easy_handeye2")
"""``--layout`` of ``ros``: easy_handeye (ROS 1, 0.4 and later) or easy_handeye2 (ROS 2)."""
TF_FORMS = ("named", "positional", "ros1")
"""``tf``'s command: ``ros2 run`` with named flags (newer ROS 2 releases), ``ros2 run`` with
the positional arguments every ROS 2 release takes, or ROS 1's ``rosrun`` (positional)."""
MM_FORMATS = ("opencv", "matrix")
"""The formats that may be written in millimetres: ROS and URDF are metres by definition."""
OPTICAL_FORMATS = ("ros", "tf", "launch", "urdf")
"""The formats whose camera is by default ``camera_optical_frame`` (REP 103 names)."""
OPTICAL_SUFFIX = "_optical_frame"
BOARD_FRAME = "board"
"""easy_handeye's ``tracking_marker_frame``: the board, as docs/conventions.md names it."""

# ROS's graph-name characters: no shell, YAML, XML or Python metacharacter among them, so
# a checked name can stand unquoted in every format.
_FRAME_NAME = re.compile(r"[A-Za-z0-9_/]+")

# R of URDF's rpy (-pi/2, 0, -pi/2), Rz(-pi/2) Rx(-pi/2): the optical frame in the camera
# link (REP 103), optical z = link x, optical x = -link y, optical y = -link z. Written out
# so that its zeros are exact.
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
RPY_LINK_OPTICAL = (-np.pi / 2, 0.0, -np.pi / 2)


@dataclass(frozen=True)
class Frames:
    """The robot's frames by the names the export gives them, and which two X joins.

    ``camera_link``, where given (``urdf --camera-link``), is the camera's body frame (x
    forward), whose child the optical frame ``camera`` is.
    """

    base: str
    end: str
    camera: str
    eye_in_hand: bool
    camera_link: str | None = None

    @property
    def parent(self) -> str:
        """X's parent frame: the end (eye-in-hand) or the base (eye-to-hand)."""
        return self.end if self.eye_in_hand else self.base

    @property
    def child(self) -> str:
        """X's child frame: the camera."""
        return self.camera


def check_frame_name(option: str, name: str) -> str:
    """``name`` if it is a frame name every format can carry, else an :class:`InputError`."""
    if not _FRAME_NAME.fullmatch(name):
        raise InputError(f"{option}: {name!r}: a frame name is letters, digits, '_' and '/' "
                         "only")
    return name


def export_frames(cal: Calibration, parent: str | None = None, child: str | None = None,
                  camera: str = "camera") -> Frames:
    """``base``, ``end`` and ``camera``, with X's parent and child renamed where given.

    Parameters
    ----------
    cal : the calibration; its setup says whether X's parent is ``end`` or ``base``.
    parent, child : ``--parent-frame`` and ``--child-frame``, or None.
    camera : the camera's name when ``child`` does not rename it.
    """
    for option, name in (("--parent-frame", parent), ("--child-frame", child)):
        if name is not None:
            check_frame_name(option, name)
    default_parent, _ = cal.hand_eye_frames
    names = {"base": "base", "end": "end"}
    if parent is not None:
        names[default_parent] = parent
    frames = Frames(names["base"], names["end"], camera if child is None else child,
                    cal.setup == "eye_in_hand")
    if len({frames.base, frames.end, frames.camera}) < 3:
        raise InputError(f"--parent-frame, --child-frame: the frames must keep three names, "
                         f"got base {frames.base!r}, end {frames.end!r}, camera "
                         f"{frames.camera!r}")
    return frames


def urdf_frames(cal: Calibration, parent: str | None = None, child: str | None = None,
                camera_link: str | None = None) -> Frames:
    """:func:`export_frames` for ``urdf``: X's child is the camera's optical frame, so its
    link is named ``*_optical_frame`` (REP 103/105), ``NAME_optical_frame`` with
    ``--camera-link NAME``.

    A camera link (x forward) put where the optical frame (z forward) belongs would be off by
    90 degrees without a word; a name that says which frame it is stops that.
    """
    if camera_link is None:
        frames = export_frames(cal, parent, child, camera="camera" + OPTICAL_SUFFIX)
        if not frames.camera.endswith(OPTICAL_SUFFIX):
            raise InputError(f"--child-frame: {frames.camera!r}: X ends in the camera's optical "
                             f"frame (z forward), whose URDF link is named *{OPTICAL_SUFFIX}; "
                             f"--camera-link NAME adds the NAME -> NAME{OPTICAL_SUFFIX} joint")
        return frames
    optical = check_frame_name("--camera-link", camera_link) + OPTICAL_SUFFIX
    if child is not None and child != optical:
        raise InputError(f"--child-frame: {child!r}: with --camera-link {camera_link} X's "
                         f"child is {optical!r}")
    frames = export_frames(cal, parent, None, camera=optical)
    if camera_link in (frames.base, frames.end):
        raise InputError(f"--camera-link: {camera_link!r} is already the name of the "
                         f"{'base' if camera_link == frames.base else 'end'}")
    return Frames(frames.base, frames.end, frames.camera, frames.eye_in_hand, camera_link)


@dataclass(frozen=True)
class _Request:
    """What a writer needs besides the calibration: checked options and named frames."""

    units: str
    frames: Frames
    layout: str
    tf_form: str


def export_calibration(cal: Calibration, fmt: str, units: str = "m",
                       parent: str | None = None, child: str | None = None, *,
                       layout: str | None = None, tf_form: str | None = None,
                       camera_link: str | None = None) -> str:
    """The text of ``cal`` in format ``fmt`` (one of :data:`EXPORT_FORMATS`).

    Parameters
    ----------
    cal : the calibration read back (:func:`mmv.formats.calibration_file.load_calibration`).
    fmt : "opencv", "ros", "tf", "launch", "urdf" or "matrix".
    units : "m" or "mm", the unit of the translation; "mm" for ``matrix`` and ``opencv``
        only (:data:`MM_FORMATS`).
    parent, child : frame names in place of ``end`` (``base`` eye-to-hand) and the camera
        (``camera``; ``camera_optical_frame`` in :data:`OPTICAL_FORMATS`).
    layout : ``ros`` only: one of :data:`ROS_LAYOUTS`, default easy_handeye.
    tf_form : ``tf`` only: one of :data:`TF_FORMS`, default named.
    camera_link : ``urdf`` only: the camera link whose optical frame X ends in.

    Raises
    ------
    InputError : an unknown format or unit, millimetres for a format in metres, an option of
        another format, or a frame name :func:`check_frame_name` refuses.
    """
    if fmt not in _WRITERS:
        raise InputError(f"--format: {fmt!r} is not one of {', '.join(EXPORT_FORMATS)}")
    if units not in LENGTH_UNITS_MM:
        raise InputError(f"--units: {units!r} is not one of {', '.join(LENGTH_UNITS_MM)}")
    if units != "m" and fmt not in MM_FORMATS:
        raise InputError(f"--units {units}: --format {fmt} is in metres, as ROS and URDF "
                         f"are; only {' and '.join(MM_FORMATS)} take another unit")
    # An option the format would ignore is refused rather than dropped: the file would not
    # be what was asked for.
    for option, value, owner, choices in (("--layout", layout, "ros", ROS_LAYOUTS),
                                          ("--ros1/--positional", tf_form, "tf", TF_FORMS),
                                          ("--camera-link", camera_link, "urdf", None)):
        if value is not None and fmt != owner:
            raise InputError(f"{option}: for --format {owner} only, not {fmt}")
        if value is not None and choices is not None and value not in choices:
            raise InputError(f"{option}: {value!r} is not one of {', '.join(choices)}")
    if fmt == "urdf":
        frames = urdf_frames(cal, parent, child, camera_link)
    else:
        frames = export_frames(cal, parent, child, camera=("camera" + OPTICAL_SUFFIX
                                                           if fmt in OPTICAL_FORMATS
                                                           else "camera"))
    t = cal.X[:3, 3] / LENGTH_UNITS_MM[units]
    request = _Request(units, frames, layout or ROS_LAYOUTS[0], tf_form or TF_FORMS[0])
    return _WRITERS[fmt](cal, cal.X[:3, :3], t, request)


def _number(v: float) -> str:
    """The shortest text that reads back as the same double."""
    return repr(float(v))


def _decimal(v: float) -> str:
    """:func:`_number` without an exponent: a command-line argument such as ``-1e-05`` reads
    as an option to argparse-style parsers, ``-0.00001`` as a number to every parser."""
    return str(np.format_float_positional(float(v), unique=True, trim="0"))


def _one_line(text: str) -> str:
    """``text`` with its line breaks and other unprintable characters escaped (repr's
    escapes), so that a method or file name stays inside a one-line comment: YAML also
    breaks lines at U+0085, U+2028 and U+2029, which repr escapes too."""
    return repr(text)[1:-1]


def _description(cal: Calibration, request: _Request) -> str:
    """What the export is, in words; method and file name as they are (:func:`_one_line`
    makes it a comment)."""
    f = request.frames
    return (f"mmv hand-eye calibration ({cal.method}, {cal.setup}) of {cal.path.name}: "
            f"T_{f.parent}_{f.child}, maps {f.child} into {f.parent}; translation in "
            f"{request.units}")


def _opencv(cal: Calibration, R: Array, t: Array, request: _Request) -> str:
    import cv2


    if cal.camera is None:
        raise InputError(f"{cal.path}: camera: null (a calibration from board poses alone); "
                         "the opencv format carries the intrinsics: export --format matrix, "
                         "ros, tf, launch or urdf instead")
    fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.writeComment(_one_line(_description(cal, request)))
    write_opencv_camera(fs, cal.camera)
    fs.write("hand_eye_R", np.ascontiguousarray(R))
    fs.write("hand_eye_t", t.reshape(3, 1))
    fs.write("hand_eye_parent", request.frames.parent)
    fs.write("hand_eye_child", request.frames.child)
    return fs.releaseAndGetString()


def _ros(cal: Calibration, R: Array, t: Array, request: _Request) -> str:
    """The calibration file easy_handeye (``HandeyeCalibration.from_dict``) or easy_handeye2
    (its ``HandeyeCalibration`` message, filled by ``set_message_fields``) loads.

    Both publish ``T_effector_tracking`` eye-on-hand, else ``T_base_tracking``, the camera
    being their tracking base. Neither takes a key it does not know (easy_handeye passes
    ``parameters`` as keyword arguments, easy_handeye2 sets message fields), so only theirs
    are written, and the description goes in a comment.
    """
    import yaml

    f = request.frames
    q = [float(v) for v in quaternion_xyzw(R)]
    xyz = [float(v) for v in t]
    record: dict[str, object]
    if request.layout == "easy_handeye2":
        kind = "eye_in_hand" if f.eye_in_hand else "eye_on_base"
        record = {
            "parameters": {
                "name": f"mmv_{kind}", "calibration_type": kind,
                "robot_base_frame": f.base, "robot_effector_frame": f.end,
                "tracking_base_frame": f.camera, "tracking_marker_frame": BOARD_FRAME,
                "freehand_robot_movement": True, "move_group_namespace": "/",
                "move_group": "manipulator"},
            "transform": {"translation": dict(zip("xyz", xyz)),
                          "rotation": dict(zip("xyzw", q))},
        }
    else:
        kind = "eye_on_hand" if f.eye_in_hand else "eye_on_base"
        record = {
            "parameters": {
                "eye_on_hand": f.eye_in_hand, "robot_base_frame": f.base,
                "robot_effector_frame": f.end, "tracking_base_frame": f.camera,
                "tracking_marker_frame": BOARD_FRAME,
                # easy_handeye's launch files' namespace for this setup, by default.
                "namespace": f"/easy_handeye_{kind}/",
                "move_group": "manipulator", "move_group_namespace": "/"},
            "transformation": {**dict(zip("xyz", xyz)),
                               **dict(zip(("qx", "qy", "qz", "qw"), q))},
        }
    return (f"# {_one_line(_description(cal, request))}\n"
            + yaml.safe_dump(record, sort_keys=False, default_flow_style=False))


def _tf_arguments(R: Array, t: Array, frames: Frames) -> list[str]:
    """ROS 2 static_transform_publisher's named arguments for X."""
    values = [*zip(("x", "y", "z"), t), *zip(("qx", "qy", "qz", "qw"), quaternion_xyzw(R))]
    return [*(w for k, v in values for w in (f"--{k}", _decimal(v))),
            "--frame-id", frames.parent, "--child-frame-id", frames.child]


def _tf(cal: Calibration, R: Array, t: Array, request: _Request) -> str:
    """One shell line. ROS 1 and the older ROS 2 releases take only the positional
    ``x y z qx qy qz qw frame_id child_frame_id``; the newer ones take both."""
    import shlex

    f = request.frames
    if request.tf_form == "named":
        words = ["ros2", "run", "tf2_ros", "static_transform_publisher",
                 *_tf_arguments(R, t, f)]
    else:
        runner = ["rosrun"] if request.tf_form == "ros1" else ["ros2", "run"]
        words = [*runner, "tf2_ros", "static_transform_publisher",
                 *map(_decimal, [*t, *quaternion_xyzw(R)]), f.parent, f.child]
    # The names are checked and the numbers plain, so quoting changes nothing today; it keeps
    # the line one command whatever a later name rule lets through.
    return " ".join(map(shlex.quote, words)) + "\n"


def _launch(cal: Calibration, R: Array, t: Array, request: _Request) -> str:
    """A ROS 2 Python launch file running static_transform_publisher with X, laid out as
    MoveIt 2's hand-eye calibration saves one; every string a Python literal (repr)."""
    f = request.frames
    args = _tf_arguments(R, t, f)
    pairs = "".join(f"                {a!r}, {b!r},\n" for a, b in zip(args[::2], args[1::2]))
    setup = "EYE-IN-HAND" if f.eye_in_hand else "EYE-TO-HAND"
    return (f"{_description(cal, request)!r}\n"
            f"# {setup}: {f.parent} -> {f.child}\n"
            "from launch import LaunchDescription\n"
            "from launch_ros.actions import Node\n"
            "\n"
            "\n"
            "def generate_launch_description() -> LaunchDescription:\n"
            "    return LaunchDescription([\n"
            "        Node(\n"
            "            package='tf2_ros',\n"
            "            executable='static_transform_publisher',\n"
            "            output='log',\n"
            "            arguments=[\n"
            f"{pairs}"
            "            ],\n"
            "        ),\n"
            "    ])\n")


def _urdf(cal: Calibration, R: Array, t: Array, request: _Request) -> str:
    """A ``<robot>`` of the fixed joint X and its links, built by ElementTree (which escapes
    every attribute); with a camera link, X's joint goes to it and the REP 103 joint
    ``camera_link -> camera_link_optical_frame`` follows, so that their product is X."""
    import xml.etree.ElementTree as ET

    f = request.frames
    # "--" may not stand in an XML comment, and no escape exists there.
    comment = re.sub(r"-(?=-)", "- ", _one_line(_description(cal, request)))
    robot = ET.Element("robot", name="mmv_hand_eye")
    robot.append(ET.Comment(f" {comment}; rpy: fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll) "))
    # (name, type, parent, child, xyz, rpy, axis or None)
    joints: list[tuple[str, str, str, str, Array, Array, Array | None]] = []
    if cal.chain is not None:
        joints += _head_joints(cal.chain, f, robot)
    if f.camera_link is None:
        joints.append((f"{f.parent}_to_{f.camera}", "fixed", f.parent, f.camera, t,
                       rpy_from_matrix(R), None))
    else:
        joints.append((f"{f.parent}_to_{f.camera_link}", "fixed", f.parent, f.camera_link, t,
                       rpy_from_matrix(R @ R_LINK_OPTICAL.T), None))
        joints.append((f"{f.camera_link}_to_{f.camera}", "fixed", f.camera_link, f.camera,
                       np.zeros(3), np.array(RPY_LINK_OPTICAL), None))
    for link in dict.fromkeys(name for joint in joints for name in joint[2:4]):
        ET.SubElement(robot, "link", name=link)
    for name, kind, parent, child, xyz, rpy, axis in joints:
        joint = ET.SubElement(robot, "joint", name=name, type=kind)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        ET.SubElement(joint, "origin", xyz=" ".join(map(_number, xyz)),
                      rpy=" ".join(map(_number, rpy)))
        if axis is not None:
            ET.SubElement(joint, "axis", xyz=" ".join(map(_number, axis)))
            # URDF requires limits on a revolute joint; the calibration knows none, so the
            # widest a reading may be (docs/formats.md).
            ET.SubElement(joint, "limit", lower=_number(-np.radians(MAX_JOINT_DEG)),
                          upper=_number(np.radians(MAX_JOINT_DEG)), effort="0", velocity="0")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _head_joints(chain: Chain, f: Frames, robot) -> list:
    """The calibrated head as URDF joints, base to end: joint i a revolute joint about its
    axis at the point on it, the links between named ``NAME_link``, then the fixed joint
    that puts ``end`` where the chain's end frame is (the base frame at zero angles).

    The product of exponentials ``exp(S_1 q_1) ... exp(S_n q_n)`` is ``Trans(p_1) Rot_1(q_1)
    Trans(p_2 - p_1) Rot_2(q_2) ... Trans(-p_n)``, which is URDF's chain of origins and
    rotations about the joint axes. URDF's joint value is the joint's angle ``q``; the
    readings' scale, zero offset and backlash are in a comment, for whoever publishes the
    joint states."""
    import xml.etree.ElementTree as ET

    for joint in chain.joints:
        check_frame_name("kinematics joint name", joint.name)
    links = [f.base] + [f"{j.name}_link" for j in chain.joints]
    taken = {f.base, f.end, f.camera, f.camera_link}
    clash = [name for name in links[1:] if name in taken]
    if clash:
        raise InputError(f"kinematics: the link {clash[0]!r} of the head's joint would take the "
                         "name of another frame; rename the frame")
    readings = "; ".join(f"{j.name}: q = radians({j.scale:.9g} r + {j.zero_offset_deg:.9g} - "
                         f"approach {j.backlash_deg:.9g} / 2)" for j in chain.joints)
    robot.append(ET.Comment(" joint angle q (rad) from the encoder reading r (deg): "
                            + re.sub(r"-(?=-)", "- ", readings) + " "))
    out: list[tuple[str, str, str, str, Array, Array, Array | None]] = []
    previous = np.zeros(3)
    for joint, parent, child in zip(chain.joints, links[:-1], links[1:]):
        point = np.asarray(joint.point_mm, float) / 1000.0
        out.append((joint.name, "revolute", parent, child, point - previous, np.zeros(3),
                    np.asarray(joint.axis, float)))
        previous = point
    out.append((f"{links[-1]}_to_{f.end}", "fixed", links[-1], f.end, 0.0 - previous,
                np.zeros(3), None))
    return out


def _matrix(cal: Calibration, R: Array, t: Array, request: _Request) -> str:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return "".join(" ".join(map(_number, row)) + "\n" for row in T)


_WRITERS: dict[str, Callable[[Calibration, Array, Array, _Request], str]] = {
    "opencv": _opencv, "ros": _ros, "tf": _tf, "launch": _launch, "urdf": _urdf,
    "matrix": _matrix,
}
