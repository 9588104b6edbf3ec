"""A dataset from files other tools wrote: ``mmv import`` (docs/formats.md, "mmv import").

Each pose file gives the end's pose in the robot base, ``T_base_end``, in metres or mm:

- ``visp``: one ViSP ``vpPoseVector`` YAML file per image (tx ty tz, theta-u in radians);
- ``csv-matrix``: a CSV row per image, an optional image name, then the 4x4 row-major (or
  column-major, ``layout``);
- ``csv-quat``: a CSV row per image, an optional image name, then x y z qx qy qz qw;
- ``json``: a list of ``{"image": name, "R": 3x3, "t": [3]}`` (R row by row, or column by
  column).

Images and poses pair by the last integer in their names (``image-3.png`` with
``pose_fPe_3.yaml``, or a row naming ``image-3.png``), or by row order when a single pose file
names no image (the images in name order, numbers compared as numbers). The dataset is one
group of every station in image order, each with its ``end_pose`` and its image hard-linked
(else copied) into ``OUT_DIR/images/``.
"""

from __future__ import annotations

import csv
import errno
import glob
import math
import os
import re
import shutil
import stat
import tempfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import INPUT_TOLERANCE
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.geometry import homogeneous, matrix_from_quaternion_xyzw, matrix_from_rotvec
from mmv.calibration.intrinsics import IntrinsicsResult
from mmv.errors import InputError, OutputError
from mmv.formats.calibration_file import load_calibration
from mmv.formats.camera_files import MAX_FILE_BYTES, yaml_documents
from mmv.formats.dataset import DATASET_FORMAT, Dataset, image_header_size, load_dataset, read_image
from mmv.formats.fields import FieldReader
from mmv.formats.files import (
    LENGTH_UNITS_MM,
    json_bytes,
    read_json_value,
    read_text_file,
    refuse_existing,
    stat_path,
    write_bytes_atomic,
)
from mmv.formats.limits import MAX_ROTATION_VECTOR_RAD
from mmv.formats.records import camera_json, pose_json
from mmv.formats.setups import SETUPS
from mmv.formats.truth import load_truth
from mmv.pipeline import Timings, resolve_camera

Array = NDArray[np.float64]

POSE_FORMATS = ("visp", "csv-matrix", "csv-quat", "json")
# How a pose file lays out its matrices: row by row (the default) or column by column.
POSE_LAYOUTS = ("row-major", "column-major")
MATRIX_FORMATS = ("csv-matrix", "json")
# Numbers in one CSV row, after the optional image name.
CSV_NUMBERS = {"csv-matrix": 16, "csv-quat": 7}
# The screening interval of an imported robot, when the user names none (deg).
DEFAULT_ROTATION_PRECISION_DEG = 0.05
_LAST_INTEGER = re.compile(r"(\d+)\D*$")


@dataclass(frozen=True)
class PoseRow:
    """One end pose of a pose file.

    where : the file and row, for messages ("poses.csv: row 3").
    name : the name whose last integer pairs it with an image: the image the row names, or
        the pose file's own name (visp); None for a row that names no image.
    T_base_end : (4, 4), mm.
    """

    where: str
    name: str | None
    T_base_end: Array


@dataclass(frozen=True)
class ImportResult:
    """What ``mmv import`` wrote: the dataset read back, how it paired, and its notes."""

    dataset: Dataset
    paired_by: str  # "number" or "row order"
    intrinsics: IntrinsicsResult | None
    notes: tuple[str, ...]


def expand_glob(pattern: str, option: str) -> list[Path]:
    """The files a glob matches (``**`` spans folders), sorted; none is an InputError."""
    found = sorted(Path(p) for p in glob.glob(os.path.expanduser(pattern), recursive=True)
                   if Path(p).is_file())
    if not found:
        raise InputError(f"{option} {pattern!r}: matches no file")
    return found


def number_in_name(name: str) -> int | None:
    """The last integer in a file name (its folder left out): 3 for ``image-3.png``."""
    m = _LAST_INTEGER.search(Path(name).name)
    return None if m is None else int(m.group(1))


# --- pose files ------------------------------------------------------------------------------

def read_poses(paths: list[Path], pose_format: str, units: str = "m",
               layout: str = "row-major") -> tuple[list[PoseRow], tuple[str, ...]]:
    """Every end pose of the pose files, and notes on what reading changed (rotations
    projected onto SO(3) from rounding).

    ``visp`` takes one file per pose; the others one file of every pose. ``layout``
    (:data:`POSE_LAYOUTS`) is how ``csv-matrix`` and ``json`` files lay out their matrices.
    """
    if pose_format not in POSE_FORMATS:
        raise InputError(f"--pose-format: {pose_format!r} is not one of "
                         f"{', '.join(POSE_FORMATS)}")
    _check_layout(layout, pose_format)
    if units not in LENGTH_UNITS_MM:
        raise InputError(f"--units: {units!r} is not one of {', '.join(LENGTH_UNITS_MM)}")
    mm = LENGTH_UNITS_MM[units]
    if pose_format == "visp":
        return [PoseRow(str(p), p.name, read_visp_pose(p, units)) for p in paths], ()
    if len(paths) != 1:
        raise InputError(f"--poses: {pose_format} takes one file of every pose, got "
                         f"{len(paths)} ({paths[0].name}, {paths[1].name}, ...)")
    path = paths[0]
    reader = FieldReader(path)
    rows = (_read_pose_json(reader, mm, layout) if pose_format == "json"
            else _read_pose_csv(reader, pose_format, mm, layout))
    if not rows:
        raise InputError(f"{path}: holds no pose")
    named = {row.name is not None for row in rows}
    if len(named) > 1:
        raise InputError(f"{path}: some rows name their image and some do not; name every "
                         "image, or none (then rows pair with images in order)")
    return rows, tuple(f"{path.name}: {n}" for n in reader.notes())


def read_visp_pose(path: Path, units: str = "m") -> Array:
    """(4, 4) ``T_base_end`` (mm) of a ViSP ``vpPoseVector`` YAML file.

    ``rows: 6``, ``cols: 1``, and ``data``: six one-element lists (or six numbers), tx ty tz
    in ``units``, then theta-u in radians. OpenCV's ``%YAML:1.0`` first line, which is not
    YAML, is passed over.
    """
    st = stat_path(path, "pose file")
    if st is not None and not stat.S_ISREG(st.st_mode):  # /dev/zero would never end
        raise InputError(f"{path}: the pose file is not a regular file")
    if st is not None and st.st_size > MAX_FILE_BYTES:
        raise InputError(f"{path}: {st.st_size} bytes is no vpPoseVector file (they are a few "
                         f"hundred; at most {MAX_FILE_BYTES} bytes are read)")
    text = read_text_file(path, "pose file")
    if text.startswith("%YAML:"):
        text = text.partition("\n")[2]
    # Sized before it is built: a few nested aliases in a 1 kB file stand for billions of
    # values (a "YAML bomb").
    docs = yaml_documents(path, text, "vpPoseVector file")
    if len(docs) > 1:
        raise InputError(f"{path}: holds {len(docs)} YAML documents; a vpPoseVector file "
                         "holds one")
    doc = docs[0] if docs else None
    if not isinstance(doc, dict) or "data" not in doc:
        raise InputError(f"{path}: data: missing (a ViSP vpPoseVector YAML file has one)")
    for key, expected in (("rows", 6), ("cols", 1)):
        if key in doc and doc[key] != expected:
            raise InputError(f"{path}: {key}: a vpPoseVector has {expected}, got "
                             f"{_short(doc[key])}")
    data = doc["data"]
    items = data if isinstance(data, list) else [data]
    values = [_yaml_number(v[0] if isinstance(v, list) and len(v) == 1 else v)
              for v in items[:7]]  # one more than a vpPoseVector holds tells it is too long
    if len(values) != 6 or None in values:
        raise InputError(f"{path}: data: must hold 6 finite numbers (tx ty tz [{units}], "
                         f"theta-u [rad]), got {_short(data)}")
    theta_u = np.array(values[3:], float)
    angle = math.hypot(*theta_u)  # without overflow: theta-u of 1e308 is no rotation
    if not angle <= MAX_ROTATION_VECTOR_RAD:
        raise InputError(f"{path}: data: theta-u of {angle:g} rad is more than a turn "
                         f"({MAX_ROTATION_VECTOR_RAD:.4g} rad; ViSP writes 0 to pi)")
    t = np.array(values[:3], float)
    FieldReader(path).translation(t, "data (tx ty tz)", units, LENGTH_UNITS_MM[units])
    return homogeneous(matrix_from_rotvec(theta_u), LENGTH_UNITS_MM[units] * t)


def _short(value: object) -> str:
    """``repr`` cut to a line, without walking all of a large value: a YAML file's aliases
    may nest a few lists into millions of elements."""
    import reprlib

    short = reprlib.Repr()
    short.maxlevel, short.maxlist, short.maxdict = 2, 8, 4
    short.maxstring = short.maxother = 60
    return short.repr(value)


def _yaml_number(v) -> float | None:
    """A finite number, or None. YAML 1.1 (PyYAML) reads ``1e-05``, which has no dot, as a
    string; YAML 1.2 and the C++ that writes ViSP's files mean a number."""
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        v = float(v)
    except OverflowError:  # an integer of hundreds of digits
        return None
    return v if np.isfinite(v) else None


def _check_layout(layout: str, pose_format: str) -> None:
    if layout not in POSE_LAYOUTS:
        raise InputError(f"--pose-layout: {layout!r} is not one of {', '.join(POSE_LAYOUTS)}")
    if layout != "row-major" and pose_format not in MATRIX_FORMATS:
        raise InputError(f"--pose-layout {layout}: {pose_format} holds no matrix; the layout "
                         f"is for {' and '.join(MATRIX_FORMATS)}")


def _read_pose_csv(reader: FieldReader, pose_format: str, mm: float,
                   layout: str = "row-major") -> list[PoseRow]:
    n = CSV_NUMBERS[pose_format]
    path = reader.path
    st = stat_path(path, "pose file")
    if st is not None and not stat.S_ISREG(st.st_mode):  # a FIFO would wait for ever
        raise InputError(f"{path}: the pose file is not a regular file")
    try:
        with path.open(newline="", encoding="utf-8") as f:
            sample = f.read(4096)
            f.seek(0)
            try:
                dialect = csv.Sniffer().sniff(sample, delimiters=",;\t")
            except csv.Error:
                dialect = csv.excel
            reader_ = csv.reader(f, dialect)
            lines = [(reader_.line_num, [c.strip() for c in row]) for row in reader_]
    except OSError as e:
        raise InputError(f"{path}: cannot read the pose file: {e.strerror}") from None
    except (UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{path}: not a CSV text file: {e}") from None
    rows: list[PoseRow] = []
    for line, cells in lines:
        if not any(cells) or cells[0].startswith("#"):
            continue
        if not rows and not any(_is_number(c) for c in cells):
            continue  # a header row
        where = f"row {line}"
        if len(cells) not in (n, n + 1):
            raise reader.fail(where, f"{pose_format} takes {n} numbers, or an image name and "
                                     f"{n}, got {len(cells)} cells")
        name = cells[0] if len(cells) == n + 1 else None
        values = cells[len(cells) - n:]
        bad = next((c for c in values if not _is_number(c)), None)
        if bad is not None:
            raise reader.fail(where, f"{bad!r} is not a number")
        v = np.array([float(c) for c in values])
        if not np.all(np.isfinite(v)):
            raise reader.fail(where, "the numbers must be finite")
        T = _pose_from_matrix(reader, v, where, layout) if pose_format == "csv-matrix" else \
            _pose_from_quaternion(reader, v, where)
        reader.translation(T[:3, 3], f"{where}: the translation", _unit_name(mm), mm)
        T[:3, 3] *= mm
        rows.append(PoseRow(f"{path}: {where}", name, T))
    return rows


def _unit_name(mm: float) -> str:
    """The name of the length unit of ``mm`` millimetres ("m" for 1000)."""
    return next(name for name, scale in LENGTH_UNITS_MM.items() if scale == mm)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _pose_from_matrix(reader: FieldReader, v: Array, where: str,
                      layout: str = "row-major") -> Array:
    """(4, 4) of 16 numbers in ``layout``; a last row that is not 0 0 0 1 is refused, with
    a hint when the numbers read the other way would pass."""
    M = v.reshape(4, 4) if layout == "row-major" else v.reshape(4, 4).T
    if not _is_last_row_homogeneous(M):
        other = POSE_LAYOUTS[1 - POSE_LAYOUTS.index(layout)]
        hint = f"; this looks {other}: try --pose-layout {other}" \
            if _is_last_row_homogeneous(M.T) else ""
        raise reader.fail(where, f"the 4x4's last row must be 0 0 0 1, got "
                                 f"{' '.join(f'{x:g}' for x in M[3])}{hint}")
    return homogeneous(reader.rotation(M[:3, :3], f"{where}: R"), M[:3, 3])


def _is_last_row_homogeneous(M: Array) -> bool:
    return bool(np.abs(M[3] - [0.0, 0.0, 0.0, 1.0]).max() <= INPUT_TOLERANCE)


def _pose_from_quaternion(reader: FieldReader, v: Array, where: str) -> Array:
    q = v[3:]
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > INPUT_TOLERANCE:
        raise reader.fail(where, f"qx qy qz qw must be a unit quaternion, got norm {norm:.6g}")
    return homogeneous(matrix_from_quaternion_xyzw(q / norm), v[:3])


def _read_pose_json(reader: FieldReader, mm: float, layout: str = "row-major") -> list[PoseRow]:
    path = reader.path
    items = read_json_value(path, "pose file")
    if not isinstance(items, list):
        raise InputError(f"{path}: the top level must be a list of {{image, R, t}}")
    rows = []
    for i, item in enumerate(items):
        where = f"[{i}]"
        R = reader.rotation(reader.get(item, "R", where), f"{where}.R")
        if layout == "column-major":  # the inner lists are R's columns
            R = R.T
        t = reader.matrix(reader.get(item, "t", where), f"{where}.t", (3,))
        reader.translation(t, f"{where}.t", _unit_name(mm), mm)
        name = reader.get(item, "image", where, str, required=False)
        rows.append(PoseRow(f"{path}: {where}", name, homogeneous(R, mm * t)))
    return rows


# --- a published hand-eye transform (mmv compare --reference) --------------------------------

@dataclass(frozen=True)
class Reference:
    """A hand-eye transform that another tool, or a paper, gives: ``mmv compare --reference``.

    X : (4, 4) ``T_parent_child`` (docs/conventions.md, "Setups"), mm.
    kind : what the file is, in words ("a ViSP vpPoseVector").
    setup : the setup the file names (mmv calibrations name one), else None.
    notes : what reading changed (a rotation projected onto SO(3) from rounding).
    """

    X: Array
    kind: str
    setup: str | None = None
    notes: tuple[str, ...] = ()


REFERENCE_KINDS = ("an mmv calibration or truth file", "a ViSP vpPoseVector YAML",
                   "a 4x4 matrix as text", "a JSON {R, t}")


def read_reference(path: Path, units: str = "m", layout: str = "row-major") -> Reference:
    """X of a file of any kind mmv reads a pose from, told by its content.

    Parameters
    ----------
    path : an mmv ``calibration.json`` or ``truth.json`` (their ``hand_eye``, in mm); a ViSP
        ``vpPoseVector`` YAML (e.g. ViSP's ``eMc``: tx ty tz in ``units``, theta-u in rad);
        a 4x4 matrix as text, 16 numbers separated by spaces, commas or semicolons, ``#``
        lines passed over (``mmv export --format matrix`` writes one); or a JSON
        ``{"R": 3x3, "t": [3]}`` (``t`` in ``units``; ``t_mm`` instead is in mm).
    units : "m" or "mm", for the files that name no unit.
    layout : "row-major" or "column-major", for the matrix and the JSON R.
    """
    path = Path(path)
    if units not in LENGTH_UNITS_MM:
        raise InputError(f"--units: {units!r} is not one of {', '.join(LENGTH_UNITS_MM)}")
    if layout not in POSE_LAYOUTS:
        raise InputError(f"--pose-layout: {layout!r} is not one of {', '.join(POSE_LAYOUTS)}")
    st = stat_path(path, "reference file")
    if st is None:
        raise InputError(f"{path}: reference file not found")
    if not os.path.isfile(path):
        raise InputError(f"{path}: the reference file is not a regular file")
    text = read_text_file(path, "reference file")
    content = [line for line in text.splitlines()
               if line.strip() and not line.lstrip().startswith(("#", "%"))]
    if not content:
        raise InputError(f"{path}: the reference file is empty")
    if content[0].lstrip().startswith(("{", "[")):
        return _json_reference(path, LENGTH_UNITS_MM[units], layout)
    if any(":" in line for line in content):
        if layout != "row-major":
            raise InputError(f"--pose-layout {layout}: {path} is a YAML file, whose "
                             "vpPoseVector holds no matrix")
        return Reference(read_visp_pose(path, units), "a ViSP vpPoseVector")
    cells = [c for line in content for c in re.split(r"[\s,;]+", line.strip()) if c]
    if len(cells) != 16 or not all(_is_number(c) for c in cells):
        raise InputError(f"{path}: not a reference mmv reads (a 4x4 matrix as text holds 16 "
                         f"numbers, this {len(cells)} cells); give "
                         f"{', '.join(REFERENCE_KINDS[:-1])} or {REFERENCE_KINDS[-1]}")
    v = np.array([float(c) for c in cells])
    if not np.all(np.isfinite(v)):
        raise InputError(f"{path}: the 4x4's numbers must be finite")
    reader = FieldReader(path)
    X = _pose_from_matrix(reader, v, "4x4", layout)
    reader.translation(X[:3, 3], "4x4: the translation", units, LENGTH_UNITS_MM[units])
    X[:3, 3] *= LENGTH_UNITS_MM[units]
    return Reference(X, "a 4x4 matrix", None, reader.notes())


def _json_reference(path: Path, mm: float, layout: str) -> Reference:
    raw = read_json_value(path, "reference file")
    reader = FieldReader(path)
    if not isinstance(raw, dict):
        raise InputError(f"{path}: the top level must be an object: an mmv calibration or "
                         "truth file, or {R, t}")
    fmt = raw.get("format")
    if isinstance(fmt, str) and fmt.startswith("mmv-calibration/"):
        cal = load_calibration(path)
        return Reference(cal.X, "an mmv calibration", cal.setup)
    if isinstance(fmt, str) and fmt.startswith("mmv-truth/"):
        return Reference(load_truth(path).X, "an mmv truth file")
    if fmt is not None:
        raise reader.fail("format", f"{fmt!r} is neither an mmv calibration nor truth file")
    R = reader.rotation(reader.get(raw, "R", ""), "R")
    if layout == "column-major":  # the inner lists are R's columns
        R = R.T
    if ("t" in raw) == ("t_mm" in raw):
        raise reader.fail("t", "give t (in --units) or t_mm (in mm), one")
    key, scale = ("t", mm) if "t" in raw else ("t_mm", 1.0)
    t = reader.matrix(raw[key], key, (3,))
    reader.translation(t, key, _unit_name(scale), scale)
    return Reference(homogeneous(R, scale * t), "a JSON {R, t}", None, reader.notes())


# --- pairing ---------------------------------------------------------------------------------

def pair_stations(images: list[Path],
                  poses: list[PoseRow]) -> tuple[list[tuple[Path, PoseRow]], str]:
    """(image, pose) in image order, and how they paired ("number", "row order").

    By the last integer in the names where the poses have names, in number order; else row by
    row with the images in :func:`natural_key` order.
    """
    if all(p.name is not None for p in poses):
        by_image = _numbered(images, [p.name for p in images], [str(p) for p in images])
        by_pose = _numbered(poses, [p.name or "" for p in poses], [p.where for p in poses])
        unpaired = [f"{by_image[k].name}: no pose numbered {k}" for k in by_image
                    if k not in by_pose]
        unpaired += [f"{by_pose[k].where}: no image numbered {k} in --images" for k in by_pose
                     if k not in by_image]
        if unpaired:
            more = f" (and {len(unpaired) - 3} more)" if len(unpaired) > 3 else ""
            raise InputError("unpaired: " + "; ".join(unpaired[:3]) + more)
        return [(by_image[k], by_pose[k]) for k in sorted(by_image)], "number"
    if len(images) != len(poses):
        raise InputError(f"{len(images)} images (--images) but {len(poses)} pose rows "
                         f"(--poses): rows that name no image pair with the images in order")
    return list(zip(sorted(images, key=natural_key), poses)), "row order"


def natural_key(path: Path) -> list:
    """Sort key of a file name with its numbers compared as numbers: ``image-2.png`` before
    ``image-10.png``, ``g00_s2.png`` before ``g01_s0.png``."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t)
            for t in re.split(r"(\d+)", Path(path).name)]


def _numbered(items: list, names: list[str], wheres: list[str]) -> dict:
    """{number: item} by the last integer in each item's name; ``wheres`` name them."""
    out: dict = {}
    first: dict[int, str] = {}
    for item, name, where in zip(items, names, wheres):
        n = number_in_name(name)
        if n is None:
            raise InputError(f"{where}: {name!r} has no number to pair it by")
        if n in out:
            raise InputError(f"{first[n]} and {where} are both numbered {n}")
        out[n], first[n] = item, where
    return out


# --- the dataset -----------------------------------------------------------------------------

def calibrate_camera(paths: list[Path], board: Board, out_dir: Path,
                     detector: str = DEFAULT_DETECTOR) -> IntrinsicsResult:
    """Intrinsics from board images, as ``mmv calibrate`` does from ``intrinsics_images``: the
    distortion model the views determine, the sigmas, and the warnings where the views
    determine the camera poorly (:func:`mmv.calibration.intrinsics.calibrate_intrinsics`)."""
    pending = Dataset(Path(out_dir), None, tuple(paths), board, None, None, (), (), {})
    _, result = resolve_camera(pending, Timings(), detector)
    return result


def import_dataset(out_dir: Path, pairs: list[tuple[Path, PoseRow]], board: Board,
                   camera: CameraModel | None = None,
                   intrinsics_images: Sequence[Path] = (),
                   setup: str = "eye_in_hand",
                   rotation_precision_deg: float = DEFAULT_ROTATION_PRECISION_DEG,
                   translation_precision_mm: float | None = None,
                   notes: tuple[str, ...] = (), paired_by: str = "number",
                   measure_pairs: Sequence[tuple[Path, PoseRow]] = ()) -> ImportResult:
    """Write ``out_dir/dataset.json`` (``mmv-dataset/1``) of paired images and end poses.

    The dataset is made whole in a hidden folder inside ``out_dir``, read back, then moved
    into place with dataset.json last; nothing in ``out_dir`` is ever replaced, and a
    failure leaves nothing behind (docs/formats.md, "mmv import").

    Parameters
    ----------
    out_dir : the dataset folder, new or holding no dataset; refused when it holds
        dataset.json or a file the import would write (``images/image-3.png``), or while
        another import writes into it.
    pairs : (image, pose) per station, in station order (:func:`pair_stations`). A
        symbolic link gives the file it points to.
    board : the board seen in the images.
    camera : the intrinsics; None to calibrate them from ``intrinsics_images``.
    intrinsics_images : board images for the intrinsics, linked into ``out_dir/intrinsics/``.
    setup : "eye_in_hand" or "eye_to_hand" (docs/conventions.md, "Setups").
    rotation_precision_deg : the robot's angular precision, the screening's interval.
    translation_precision_mm : the robot's position precision, refine's prior (optional).
    notes, paired_by : carried into the result, for the summary.
    measure_pairs : (image, pose) per station of one ``measure`` group (at least 2), linked
        into ``out_dir/measure/``: what ``mmv measure`` triangulates (docs/formats.md).

    Raises
    ------
    InputError : a bad argument, an image that is not whole or not the camera's size, an
        ``out_dir`` that holds what the import would write.
    OutputError : the disk is full, a folder cannot be made; ``out_dir`` is as it was.
    """
    out_dir = Path(out_dir)
    check_new_dataset(out_dir)
    if setup not in SETUPS:
        raise InputError(f"--setup: {setup!r} is not one of {', '.join(SETUPS)}")
    if len(pairs) < 3:
        raise InputError(f"{len(pairs)} stations paired; a calibration needs at least 3")
    if not rotation_precision_deg > 0:
        raise InputError("--rotation-precision-deg: must be a positive number")
    if measure_pairs and len(measure_pairs) < 2:
        raise InputError(f"--measure-images: {len(measure_pairs)} station paired; a measure "
                         "group needs at least 2 (3 for --scene)")
    images = [image for image, _ in pairs]
    measure_images = [image for image, _ in measure_pairs]
    folders = [("images", images)] + ([("intrinsics", list(intrinsics_images))]
                                      if intrinsics_images else []) + \
        ([("measure", measure_images)] if measure_images else [])
    entries = [(f"{folder}/{name}", src) for folder, paths in folders
               for name, src in zip(_names(paths, folder), paths)]
    _check_free(out_dir, entries)  # early; checked again once the folder is claimed
    for image in intrinsics_images:
        _check_image(image, camera)
    intrinsics = None
    if camera is None:
        if not intrinsics_images:
            raise InputError("give the intrinsics (--intrinsics FILE) or board images to "
                             "calibrate them from (--intrinsics-images GLOB)")
        intrinsics = calibrate_camera(list(intrinsics_images), board, out_dir)
        camera = intrinsics.camera
        # The dataset has no place for the sigmas: the summary prints them, and the warnings.
        notes = (*notes, intrinsics.summary(), *intrinsics.warnings)
    for image in images + measure_images:
        _check_image(image, camera)
    platform = {"rotation_precision_deg": float(rotation_precision_deg)}
    if translation_precision_mm is not None:
        platform["translation_precision_mm"] = float(translation_precision_mm)
    with _NewDataset(out_dir) as new:
        rels = {folder: _link_all(paths, new, folder) for folder, paths in folders}
        manifest = {
            "format": DATASET_FORMAT,
            "setup": setup,
            "camera": camera_json(camera),
            **({"intrinsics_images": rels["intrinsics"]} if intrinsics_images else {}),
            "board": board.json(),
            "platform": platform,
            "groups": [{"stations": [{"end_pose": pose_json(pose.T_base_end), "image": rel}
                                     for rel, (_, pose) in zip(rels["images"], pairs)]}],
            **({"measure": [{"stations": [
                {"end_pose": pose_json(pose.T_base_end), "image": rel}
                for rel, (_, pose) in zip(rels["measure"], measure_pairs)]}]}
               if measure_pairs else {}),
        }
        new.write("dataset.json", json_bytes(manifest))
        new.check()
        new.commit([*entries, ("dataset.json", None)])
        dataset = load_dataset(out_dir)
    return ImportResult(dataset, paired_by, intrinsics, tuple(notes))


def check_new_dataset(out_dir: Path) -> Path:
    """``out_dir/dataset.json``, checked as a new file an import may write: one that exists
    already, or one that cannot be made, is an InputError."""
    refuse_existing(out_dir, ("dataset.json",), "a dataset", "import into a new folder")
    return Path(out_dir) / "dataset.json"


def _check_image(path: Path, camera: CameraModel | None) -> None:
    """Refuse an image that is not whole (a PNG cut short, pixels that do not decode) or not
    the camera's size (``camera`` None: any size)."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read the image: {e.strerror}") from None
    # The header's size first: a small file that claims a huge image is not decoded.
    size = image_header_size(raw)
    if camera is not None and size is not None and size != tuple(camera.image_size):
        raise InputError(f"{path}: the image is {size[0]}x{size[1]} but the intrinsics are "
                         f"for {camera.image_size[0]}x{camera.image_size[1]}")
    if raw.startswith(_PNG_SIGNATURE):
        # libpng reads a PNG cut short at the end of its pixel data without a word.
        why = _png_incomplete(raw)
        if why is not None:
            raise InputError(f"{path}: not a whole PNG file: {why}")
    try:
        pixels = read_image(path, str(path))
    except InputError:
        raise InputError(f"{path}: not a readable image (its pixels do not decode)") from None
    if size is None:
        size = (pixels.shape[1], pixels.shape[0])
        if camera is not None and size != tuple(camera.image_size):
            raise InputError(f"{path}: the image is {size[0]}x{size[1]} but the intrinsics "
                             f"are for {camera.image_size[0]}x{camera.image_size[1]}")


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_incomplete(raw: bytes) -> str | None:
    """Why a PNG file is not whole (a chunk cut short or corrupt, no IEND), or None."""
    data = memoryview(raw)
    i = len(_PNG_SIGNATURE)
    while True:
        if i + 12 > len(data):
            return f"cut short after {len(data)} bytes, before its IEND chunk"
        length = int.from_bytes(data[i:i + 4], "big")
        kind = bytes(data[i + 4:i + 8]).decode("latin-1")
        end = i + 12 + length
        if end > len(data):
            return (f"cut short in its {kind} chunk at byte {i} (the chunk ends at byte {end}, "
                    f"the file at {len(data)})")
        if zlib.crc32(data[i + 4:end - 4]) != int.from_bytes(data[end - 4:end], "big"):
            return f"its {kind} chunk at byte {i} is corrupt (the CRC does not match)"
        if kind == "IEND":
            return None
        i = end


def _names(paths: Sequence[Path], folder: str) -> list[str]:
    """The names the files keep in ``folder/``; two of one name are refused."""
    names = [Path(p).name for p in paths]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise InputError(f"two files are named {twice}; {folder}/ keeps their names")
    return names


def _link_all(paths: Sequence[Path], new: _NewDataset, folder: str) -> list[str]:
    """Hard-link (else copy) each file into the staged ``folder/``; their relative names. A
    symbolic link gives the file it points to: a dataset holds files, and a link out of
    its folder would not load."""
    names = _names(paths, folder)
    dst_dir = new.stage / folder
    try:
        dst_dir.mkdir()
    except OSError as e:
        raise OutputError(f"{dst_dir}: cannot make the folder: {e.strerror or e}") from None
    for src, name in zip(paths, names):
        real = Path(os.path.realpath(src))
        dst = dst_dir / name
        try:
            os.link(real, dst)
            continue
        except OSError:  # another file system, or one that links no file: a copy
            pass
        try:
            data = real.read_bytes()
        except OSError as e:
            raise InputError(f"{src}: cannot read the image: {e.strerror or e}") from None
        new.write(f"{folder}/{name}", data)
    return [f"{folder}/{n}" for n in names]


def _taken(path: Path) -> str:
    return (f"{path} exists; mmv import never replaces a file it did not make: import into "
            "a new or empty folder")


def _in_place(target: Path, source: Path | None) -> bool:
    """Whether ``target`` is already the regular file ``source`` (an image imported from
    the dataset's own images/ folder): left as it is."""
    if source is None:
        return False
    try:
        return stat.S_ISREG(os.lstat(target).st_mode) and os.path.samefile(target, source)
    except OSError:
        return False


def _check_free(out_dir: Path, entries: Sequence[tuple[str, Path | None]]) -> list[str]:
    """The entries (relative name, source) to place in ``out_dir``: those not in place
    already. Any other file or link at one of their names, or a non-folder where their
    folder goes, is an InputError naming it."""
    todo = []
    for folder in sorted({Path(rel).parent for rel, _ in entries} - {Path(".")}):
        d = out_dir / folder
        if os.path.lexists(d) and not stat.S_ISDIR(os.lstat(d).st_mode):
            raise InputError(f"{d} exists and is not a folder; mmv import never replaces a "
                             "file it did not make: import into a new or empty folder")
    for rel, source in entries:
        target = out_dir / rel
        if _in_place(target, source):
            continue
        if os.path.lexists(target):
            raise InputError(_taken(target))
        todo.append(rel)
    return todo


# link(2)'s errors where the file system makes no hard link (FAT, some network ones) or no
# more of this file's.
_NO_LINKS = (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK)


class _NewDataset:
    """``out_dir`` claimed by one import, and the hidden folder the dataset is made in.

    The claim is an exclusive ``flock`` of ``out_dir`` (made first when missing): a second
    import into the folder is refused at once, and a killed one holds nothing. The folder
    is made inside ``out_dir`` so that moving the files into place is a link on one file
    system (atomic, and refused where a file exists: ``link(2)`` never replaces one), and
    dataset.json is placed last, so that a reader sees no dataset or a whole one. Leaving
    the block by an exception takes back everything the import made.
    """

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.made: list[Path] = []  # folders made for the claim, outermost first
        self.placed: list[Path] = []  # files and folders moved into out_dir, in order
        self.fd = -1
        self.holds = False  # whether this import may remove the folders it made
        self.stage = Path()

    def __enter__(self) -> _NewDataset:
        try:
            self._claim()
        except BaseException:
            self._release(failed=True)
            raise
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self._release(failed=kind is not None)

    def _claim(self) -> None:
        import fcntl

        out_dir = self.out_dir
        missing = []
        folder = out_dir.absolute()
        while not os.path.lexists(folder) and folder.parent != folder:
            missing.append(folder)
            folder = folder.parent
        for folder in reversed(missing):
            try:
                os.mkdir(folder)
                self.made.append(folder)
            except FileExistsError:  # made meanwhile, by another import: not ours to remove
                pass
            except OSError as e:
                raise OutputError(f"{folder}: cannot make the folder: {e.strerror or e}") \
                    from None
        try:
            self.fd = os.open(out_dir, os.O_RDONLY | os.O_DIRECTORY)
        except NotADirectoryError:
            raise InputError(f"OUT_DIR {out_dir}: is a file, not a folder") from None
        except OSError as e:
            raise OutputError(f"{out_dir}: cannot open the folder: {e.strerror or e}") \
                from None
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"{out_dir}: another mmv import is writing into it; wait for it "
                             "to end, or import into another folder") from None
        except OSError:
            # A file system without locks (some network ones): the import goes on
            # unclaimed, and link(2) still never replaces a file, another import's included.
            pass
        self.holds = True
        try:
            same = os.path.samestat(os.fstat(self.fd), os.stat(out_dir))
        except OSError:
            same = False
        if not same:
            raise InputError(f"{out_dir}: the folder was removed or replaced while this "
                             "import claimed it; run the import again")
        check_new_dataset(out_dir)  # another import may have finished before this claim
        try:
            self.stage = Path(tempfile.mkdtemp(prefix=".mmv-import-", suffix=".tmp",
                                               dir=out_dir))
        except OSError as e:
            raise OutputError(f"{out_dir}: cannot write in the folder: {e.strerror or e}") \
                from None

    def write(self, rel: str, data: bytes) -> None:
        """Write ``stage/rel`` through mmv's one writer (the seam a full disk is tested at);
        its errors name the file in ``out_dir`` it becomes."""
        try:
            write_bytes_atomic(self.stage / rel, data)
        except OutputError as e:
            raise OutputError(str(e).replace(str(self.stage), str(self.out_dir))) from None

    def check(self) -> None:
        """Read the staged dataset back as every command will read it."""
        try:
            load_dataset(self.stage)
        except InputError as e:  # mmv wrote what it cannot read: say so, not the user
            raise OutputError(f"{self.out_dir}: the dataset this import made does not load: "
                              f"{str(e).replace(str(self.stage), str(self.out_dir))}") \
                from None

    def commit(self, entries: Sequence[tuple[str, Path | None]]) -> None:
        """Move the staged entries (relative name, source) into ``out_dir``, in order, each
        checked first (:func:`_check_free`): a refusal moves nothing."""
        todo = _check_free(self.out_dir, entries)
        target = self.out_dir
        try:
            for rel in todo:
                target = self.out_dir / rel
                folder = target.parent
                if not os.path.lexists(folder):
                    os.mkdir(folder)
                    self.placed.append(folder)
                try:
                    os.link(self.stage / rel, target)
                except FileExistsError:
                    raise InputError(_taken(target)) from None
                except OSError as e:
                    if e.errno not in _NO_LINKS:
                        raise
                    # A file system that links no file: a rename, checked first (under the
                    # lock, only a program other than mmv could slip a file in between).
                    if os.path.lexists(target):
                        raise InputError(_taken(target)) from None
                    os.rename(self.stage / rel, target)
                self.placed.append(target)
        except OSError as e:
            raise OutputError(f"{target}: cannot write: {e.strerror or e}") from None

    def _release(self, failed: bool) -> None:
        if failed:
            for path in reversed(self.placed):  # files, then the folders made for them
                try:
                    if path.is_dir() and not path.is_symlink():
                        path.rmdir()
                    else:
                        path.unlink()
                except OSError:
                    pass
        if self.stage != Path():
            shutil.rmtree(self.stage, ignore_errors=True)
        # OUT_DIR is removed only by the import that holds it: another may be writing in it.
        if failed and self.holds:
            for folder in reversed(self.made):
                try:
                    folder.rmdir()
                except OSError:
                    pass
        if self.fd >= 0:
            os.close(self.fd)  # releases the lock
            self.fd = -1
