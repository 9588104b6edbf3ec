"""Checked reading of JSON fields: what every mmv file reader (dataset, calibration, camera
files, imports) uses to turn a parsed file into numbers, with errors that name the field."""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.checks import INPUT_TOLERANCE, orthonormality_error
from mmv.calibration.geometry import homogeneous, project_to_so3
from mmv.errors import InputError
from mmv.formats.limits import MAX_TRANSLATION_MM, Range

Array = NDArray[np.float64]

# A rotation read from a file closer than this to orthonormal is taken as it is: double
# precision written in full. Between this and checks.INPUT_TOLERANCE it is rounding (a robot
# controller printing six digits gives ~1e-5) and is projected onto SO(3) with a note.
EXACT_ROTATION = 1e-9
# A rotation matrix entry beyond this is refused as it is, before any product of two.
MAX_ROTATION_ENTRY = 1e6
# With more projected rotations than this, the notes give their count and the worst.
NOTES_LISTED = 3


class FieldReader:
    """Reads the fields of one JSON file, each checked, every problem an :class:`InputError`
    naming the file and the field (``groups[2].stations[0].pitch_deg: must be finite``).

    Rotations that rounding has moved off orthonormal are projected onto SO(3) and noted
    (:meth:`notes`); anything further from a rotation is refused.
    """

    def __init__(self, path: Path):
        """A reader of the file at ``path`` (named in every error)."""
        self.path = path
        self.projected: list[tuple[str, float]] = []  # (field, max |R'R - I|) per rotation

    def notes(self) -> tuple[str, ...]:
        """One line per rotation projected onto SO(3), or one line for many."""
        if len(self.projected) <= NOTES_LISTED:
            return tuple(f"{field}: off orthonormal by {err:.1e}, projected onto SO(3)"
                         for field, err in self.projected)
        field, err = max(self.projected, key=lambda p: p[1])
        return (f"{len(self.projected)} rotations off orthonormal by rounding, projected onto "
                f"SO(3); the worst {field}: {err:.1e}",)

    def fail(self, field: str, message: str) -> InputError:
        """The error of one field: ``PATH: FIELD: MESSAGE``."""
        return InputError(f"{self.path}: {field}: {message}")

    def get(self, obj: dict, key: str, where: str, kind=None, required: bool = True) -> Any:
        """``obj[key]`` of type ``kind`` (any when None); None when absent and not
        ``required``."""
        field = f"{where}.{key}" if where else key
        if not isinstance(obj, dict):
            raise self.fail(where or "(top level)", "must be an object")
        if key not in obj:
            if required:
                raise self.fail(field, "missing")
            return None
        value = obj[key]
        if kind is not None and not isinstance(value, kind) or isinstance(value, bool) and \
                kind in (int, float, (int, float)):
            raise self.fail(field, f"must be {_kind_name(kind)}, got {type(value).__name__}")
        return value

    def required_number(self, obj: dict, key: str, where: str) -> float:
        """:meth:`number` of a key that must be there (a missing one is an error)."""
        v = self.number(obj, key, where, True)
        assert v is not None  # required: number raised
        return v

    def number(self, obj: dict, key: str, where: str, required: bool = True) -> float | None:
        """A finite number (not a string, not a boolean); None when absent and not
        ``required``. :meth:`bounded` for one with a range."""
        v = self.get(obj, key, where, (int, float), required)
        if v is None:
            return None
        try:
            v = float(v)
        except OverflowError:  # an integer of hundreds of digits
            v = float("inf")
        if not np.isfinite(v):
            raise self.fail(f"{where}.{key}" if where else key, "must be finite")
        return v

    def bounded(self, obj: dict, key: str, where: str, limits: Range,
                required: bool = False) -> float | None:
        """:meth:`number` of a key, within ``limits``; None when it is absent (and not
        ``required``)."""
        v = self.number(obj, key, where, required)
        if v is not None and not limits.holds(v):
            raise self.fail(f"{where}.{key}" if where else key, limits.refusal(v))
        return v

    def matrix(self, value: Any, field: str, shape: tuple[int, ...]) -> Array:
        """``value`` as an array of finite numbers of exactly ``shape``."""
        try:
            if not numbers_only(value):  # numpy would take "1" (a string) as 1.0
                raise TypeError
            m = np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self.fail(field, f"must be a {'x'.join(map(str, shape))} array of numbers") \
                from None
        if m.shape != shape or not np.all(np.isfinite(m)):
            raise self.fail(field, f"must be a {'x'.join(map(str, shape))} array of finite "
                                   f"numbers, got shape {m.shape}")
        return m

    def pose(self, obj: dict, key: str, where: str) -> Array:
        """(4, 4) the pose record ``obj[key]``: ``{"R": 3x3, "t_mm": 3}``, mm."""
        p = self.get(obj, key, where, dict)
        field = f"{where}.{key}"
        R = self.rotation(self.get(p, "R", field), f"{field}.R")
        t = self.matrix(self.get(p, "t_mm", field), f"{field}.t_mm", (3,))
        self.translation(t, f"{field}.t_mm")
        return homogeneous(R, t)

    def translation(self, t: Array, field: str, unit: str = "mm", mm: float = 1.0) -> None:
        """Refuse a translation beyond any robot's or view's
        (:data:`~mmv.formats.limits.MAX_TRANSLATION_MM`). ``t`` is in its file's ``unit``, ``mm``
        millimetres each, and checked before it is scaled: 1e308 m is no number in mm."""
        worst = float(np.abs(t).max())
        if not worst <= MAX_TRANSLATION_MM / mm:
            raise self.fail(field, f"{worst:g} {unit} is beyond any robot's reach or view (at "
                                   f"most {MAX_TRANSLATION_MM / mm:g} {unit}, 1 km); check "
                                   "the numbers and their unit")

    def rotation(self, value: Any, field: str) -> Array:
        """(3, 3) a rotation matrix read from the file; rounding is projected onto SO(3) and
        noted, anything further from a rotation refused."""
        R = self.matrix(value, field, (3, 3))
        entry = float(np.abs(R).max())
        # Entries far beyond a rotation's +-1 are said as they are: R'R and det of 1e308
        # overflow (inf - inf, NaN, passed every comparison below). Nearer ones get their
        # R'R error, which says how far from a rotation they are.
        if entry > MAX_ROTATION_ENTRY:
            raise self.fail(field, f"must be a rotation matrix, but it holds {entry:g} (a "
                                   "rotation's entries lie within +-1)")
        det = np.linalg.det(R)
        if det < 0:
            raise self.fail(field, f"must be a rotation matrix, got a reflection "
                                   f"(det {det:+.3f})")
        err = orthonormality_error(R)
        if not err <= INPUT_TOLERANCE:  # NaN too: entries of 1e308 overflow R'R
            raise self.fail(field, f"must be a rotation matrix, but max |R'R - I| is "
                                   f"{err:.1e} (rounding up to {INPUT_TOLERANCE:g} is "
                                   "projected onto SO(3))")
        if err > EXACT_ROTATION:
            R = project_to_so3(R)
            self.projected.append((field, err))
        return R

    def inside(self, root: Path, rel: Any, field: str) -> Path:
        """The relative path ``rel`` resolved under ``root``; one that leaves it is refused."""
        if not isinstance(rel, str) or not rel:
            raise self.fail(field, "must be a relative path string")
        if "\0" in rel:
            raise self.fail(field, "the path holds a NUL byte")
        candidate = Path(rel)
        try:
            resolved = (root / candidate).resolve()
        except (OSError, RuntimeError) as e:  # a symlink loop (RuntimeError before 3.13)
            raise self.fail(field, f"path {rel!r} cannot be resolved: {e}") from None
        if candidate.is_absolute() or not resolved.is_relative_to(root.resolve()):
            raise self.fail(field, f"path {rel!r} leaves the dataset folder {root}")
        return resolved


def numbers_only(value: Any) -> bool:
    """Whether ``value`` is a number or nested lists (or numeric arrays) of them: no strings,
    no booleans. Without recursion: a file may nest lists as deep as JSON's parser allows."""
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, np.ndarray) and v.dtype.kind in "fiu":
            continue  # arrays other readers (mmv import) made
        if isinstance(v, (list, tuple, np.ndarray)):
            todo.extend(v)
        elif not isinstance(v, numbers.Real) or isinstance(v, (bool, np.bool_)):
            return False
    return True


def _kind_name(kind) -> str:
    names = {dict: "an object", list: "a list", str: "a string", int: "an integer"}
    if kind in names:
        return names[kind]
    return "a number"
