"""A calibration for other tools: ``mmv export`` (docs/formats.md, "mmv export").

Every format carries X = ``T_parent_child``: ``T_end_camera`` eye-in-hand, ``T_base_camera``
eye-to-hand (docs/conventions.md, "Setups"), its translation in the chosen unit. OpenCV and
PyYAML are imported inside the writers, so that ``mmv --help`` stays fast.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import quaternion_xyzw, rpy_from_matrix
from mmv.errors import InputError
from mmv.files import LENGTH_UNITS_MM
from mmv.results import Calibration

Array = NDArray[np.float64]

EXPORT_FORMATS = ("opencv", "ros", "tf", "urdf", "matrix")


@dataclass(frozen=True)
class Frames:
    """The robot's three frames by the names the export gives them, and which two X joins."""

    base: str
    end: str
    camera: str
    eye_in_hand: bool

    @property
    def parent(self) -> str:
        """X's parent frame: the end (eye-in-hand) or the base (eye-to-hand)."""
        return self.end if self.eye_in_hand else self.base

    @property
    def child(self) -> str:
        """X's child frame: the camera."""
        return self.camera


def export_frames(cal: Calibration, parent: str | None = None,
                  child: str | None = None) -> Frames:
    """``base``, ``end``, ``camera``, with X's parent and child renamed where given."""
    default_parent, default_child = cal.hand_eye_frames
    names = {"base": "base", "end": "end", default_child: child or default_child}
    names[default_parent] = parent or default_parent
    for frame, name in (("--parent-frame", parent), ("--child-frame", child)):
        if name is not None and (not name or any(c.isspace() for c in name)):
            raise InputError(f"{frame}: {name!r}: a frame name is one word")
    frames = Frames(names["base"], names["end"], names["camera"], cal.setup == "eye_in_hand")
    if len({frames.base, frames.end, frames.camera}) < 3:
        raise InputError(f"--parent-frame, --child-frame: the frames must keep three names, "
                         f"got base {frames.base!r}, end {frames.end!r}, camera "
                         f"{frames.camera!r}")
    return frames


def export_calibration(cal: Calibration, fmt: str, units: str = "m",
                       parent: str | None = None, child: str | None = None) -> str:
    """The text of ``cal`` in format ``fmt`` (one of :data:`EXPORT_FORMATS`).

    Parameters
    ----------
    cal : the calibration read back (:func:`mmv.results.load_calibration`).
    fmt : "opencv", "ros", "tf", "urdf" or "matrix".
    units : "m" or "mm", the unit of every exported translation.
    parent, child : frame names in place of ``end`` (``base`` eye-to-hand) and ``camera``.
    """
    if fmt not in _WRITERS:
        raise InputError(f"--format: {fmt!r} is not one of {', '.join(EXPORT_FORMATS)}")
    if units not in LENGTH_UNITS_MM:
        raise InputError(f"--units: {units!r} is not one of {', '.join(LENGTH_UNITS_MM)}")
    frames = export_frames(cal, parent, child)
    t = cal.X[:3, 3] / LENGTH_UNITS_MM[units]
    return _WRITERS[fmt](cal, cal.X[:3, :3], t, units, frames)


def _number(v: float) -> str:
    """The shortest text that reads back as the same double."""
    return repr(float(v))


def _description(cal: Calibration, units: str, frames: Frames) -> str:
    return (f"mmv hand-eye calibration ({cal.method}, {cal.setup}) of {cal.path.name}: "
            f"T_{frames.parent}_{frames.child}, maps {frames.child} into {frames.parent}; "
            f"translation in {units}")


def _opencv(cal: Calibration, R: Array, t: Array, units: str, frames: Frames) -> str:
    import cv2

    from mmv.camera_files import write_opencv_camera

    if cal.camera is None:
        raise InputError(f"{cal.path}: camera: null (a calibration from board poses alone); "
                         "the opencv format carries the intrinsics: export --format matrix, "
                         "ros, tf or urdf instead")
    fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.writeComment(_description(cal, units, frames))
    write_opencv_camera(fs, cal.camera)
    fs.write("hand_eye_R", np.ascontiguousarray(R))
    fs.write("hand_eye_t", t.reshape(3, 1))
    fs.write("hand_eye_parent", frames.parent)
    fs.write("hand_eye_child", frames.child)
    return fs.releaseAndGetString()


def _ros(cal: Calibration, R: Array, t: Array, units: str, frames: Frames) -> str:
    """easy_handeye's calibration file: eye-on-hand X is T_effector_tracking, else
    T_base_tracking, the camera being its tracking base."""
    import yaml

    q = quaternion_xyzw(R)
    record = {
        "eye_on_hand": frames.eye_in_hand,
        "robot_base_frame": frames.base,
        "robot_effector_frame": frames.end,
        "tracking_base_frame": frames.camera,
        "transformation": {**{k: float(v) for k, v in zip("xyz", t)},
                           **{k: float(v) for k, v in zip(("qx", "qy", "qz", "qw"), q)}},
    }
    return f"# {_description(cal, units, frames)}\n" + yaml.safe_dump(record, sort_keys=False)


def _tf(cal: Calibration, R: Array, t: Array, units: str, frames: Frames) -> str:
    values = [*zip(("x", "y", "z"), t), *zip(("qx", "qy", "qz", "qw"), quaternion_xyzw(R))]
    args = " ".join(f"--{k} {_number(v)}" for k, v in values)
    return (f"ros2 run tf2_ros static_transform_publisher {args} --frame-id {frames.parent} "
            f"--child-frame-id {frames.child}\n")


def _urdf(cal: Calibration, R: Array, t: Array, units: str, frames: Frames) -> str:
    from xml.sax.saxutils import quoteattr

    xyz = " ".join(map(_number, t))
    rpy = " ".join(map(_number, rpy_from_matrix(R)))
    comment = _description(cal, units, frames).replace("--", "-")
    return (f"<!-- {comment}; rpy: fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll) -->\n"
            f"<joint name={quoteattr(f'{frames.parent}_to_{frames.child}')} type=\"fixed\">\n"
            f"  <parent link={quoteattr(frames.parent)}/>\n"
            f"  <child link={quoteattr(frames.child)}/>\n"
            f"  <origin xyz=\"{xyz}\" rpy=\"{rpy}\"/>\n"
            "</joint>\n")


def _matrix(cal: Calibration, R: Array, t: Array, units: str, frames: Frames) -> str:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return "".join(" ".join(map(_number, row)) + "\n" for row in T)


_WRITERS: dict[str, Callable[[Calibration, Array, Array, str, Frames], str]] = {
    "opencv": _opencv, "ros": _ros, "tf": _tf, "urdf": _urdf, "matrix": _matrix,
}
