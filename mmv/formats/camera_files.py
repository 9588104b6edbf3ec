"""Camera intrinsics in other tools' files (docs/formats.md, "mmv import").

Read, the kind told by the file's content:

- OpenCV FileStorage YAML or XML as OpenCV's calibration sample writes it (``camera_matrix``,
  ``distortion_coefficients``, ``image_width``, ``image_height``);
- ROS ``camera_info`` YAML as camera_calibration_parsers writes it (the same names, the
  matrices as ``{rows, cols, data}``);
- a ROS ``sensor_msgs/CameraInfo`` message as YAML (``ros2 topic echo``: ``k``, ``d``,
  ``width``, ``height``, ``distortion_model``; ROS 1's ``K``, ``D``);
- ViSP's camera XML (``vpXmlParserCamera``: ``<root><camera>``, its ``<model>``s);
- Kalibr's camchain YAML (``cam0: {camera_model, intrinsics, distortion_model,
  distortion_coeffs, resolution}``);
- an mmv calibration or dataset file.

Written: the OpenCV form, through ``cv2.FileStorage``.

OpenCV and PyYAML are imported inside the functions, so that ``mmv --help`` stays fast.
"""

from __future__ import annotations

import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mmv.calibration.camera import DIST_LENGTHS, CameraModel
from mmv.errors import InputError
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.fields import numbers_only
from mmv.formats.files import read_json, read_text_file, stat_path
from mmv.formats.limits import MAX_DISTORTION, MAX_IMAGE_SIDE_PX

# ROS camera_info distortion models that are OpenCV's (k1 k2 p1 p2 k3 [k4 k5 k6]).
ROS_DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")
# ViSP's perspective models, preferred first: the images are distorted, so the model fitted
# with distortion describes them; vpXmlParserCamera writes kud = 0 when there is none.
VISP_MODELS = ("perspectiveProjWithDistortion", "perspectiveProjWithoutDistortion")
# Kalibr's pinhole distortion models that are OpenCV's, and their coefficient counts: radtan
# is k1 k2 r1 r2, OpenCV's k1 k2 p1 p2.
KALIBR_DISTORTION_MODELS = {"radtan": 4, "none": 0}
# Distortion models of a fisheye lens, named in their refusals: mmv's camera is OpenCV's
# pinhole model, whose distortion cannot hold them.
FISHEYE_MODELS = ("equidistant", "fov", "ProjWithKannalaBrandtDistortion")
# An intrinsics file is a few kB. The cap bounds what reading costs, and YAML aliases
# expanding past what an alias-free file this long could hold are refused (a "YAML bomb").
MAX_FILE_BYTES = 1 << 20
MAX_YAML_NODES = MAX_FILE_BYTES
_KALIBR_CAMERA = re.compile(r"cam\d+")


@dataclass(frozen=True)
class IntrinsicsFile:
    """The camera of an intrinsics file, the file's kind, and what reading chose.

    kind : "OpenCV FileStorage", "ROS camera_info", "ROS CameraInfo message",
        "ViSP camera XML", "Kalibr camchain" or "mmv".
    notes : what reading chose, for the summary ("cam0 of cam0, cam1").
    """

    camera: CameraModel
    kind: str
    notes: tuple[str, ...] = ()


def read_intrinsics(path: Path, name: str | None = None) -> CameraModel:
    """The camera of an intrinsics file, by its content (:func:`read_intrinsics_file`)."""
    return read_intrinsics_file(path, name).camera


def read_intrinsics_file(path: Path, name: str | None = None) -> IntrinsicsFile:
    """The camera of an intrinsics file, the kind told by its content.

    ``.json`` or a folder: an mmv calibration or dataset. Otherwise XML by its root element
    (OpenCV's ``<opencv_storage>``, ViSP's ``<root>``), OpenCV FileStorage YAML by its
    ``%YAML:1.0`` line or ``!!opencv-matrix``, else YAML by its keys: ``camera_matrix``
    (ROS camera_info), ``k`` (a ROS CameraInfo message), ``cam0`` (Kalibr).

    Parameters
    ----------
    path : the file, or an mmv dataset folder.
    name : the camera to read from a file of several (ViSP's ``<name>``, Kalibr's ``cam1``);
        None takes a ViSP file's only camera, a Kalibr camchain's ``cam0``.
    """
    path = Path(path)
    st = stat_path(path, "intrinsics")
    if (st is not None and stat.S_ISDIR(st.st_mode)) or path.suffix.lower() == ".json":
        if name is not None:
            raise InputError(f"{path}: an mmv file holds one camera; a camera name is for "
                             "ViSP and Kalibr files")
        return IntrinsicsFile(_mmv_camera(path), "mmv")
    if st is None or not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: intrinsics file not found")
    if st.st_size > MAX_FILE_BYTES:
        raise InputError(f"{path}: {st.st_size} bytes is no intrinsics file (they are a few "
                         f"kB; at most {MAX_FILE_BYTES} bytes are read)")
    text = read_text_file(path, "intrinsics file")
    if text.lstrip("\ufeff \t\r\n").startswith("<"):
        # A byte-order mark before the XML declaration is legal in the file, not in the text.
        return _xml_camera(path, text.lstrip("\ufeff"), name)
    if "!!opencv-matrix" in text or text.startswith("%YAML:"):
        _one_camera(path, name, "an OpenCV FileStorage file")
        return IntrinsicsFile(_opencv_camera(path), "OpenCV FileStorage")
    return _yaml_camera(path, text, name)


def write_opencv_camera(fs: Any, camera: CameraModel) -> None:
    """Write ``camera_matrix``, ``distortion_coefficients`` (k x 1), ``image_width`` and
    ``image_height`` into an open ``cv2.FileStorage``, as OpenCV's calibration sample does."""
    fs.write("camera_matrix", np.asarray(camera.K, dtype=float))
    fs.write("distortion_coefficients", np.asarray(camera.dist, dtype=float).reshape(-1, 1))
    fs.write("image_width", int(camera.image_size[0]))
    fs.write("image_height", int(camera.image_size[1]))


def opencv_camera_text(camera: CameraModel, suffix: str = ".yaml") -> str:
    """The camera as an OpenCV FileStorage file (``suffix`` ``.yaml`` or ``.xml``)."""
    import cv2

    fs = cv2.FileStorage(suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    write_opencv_camera(fs, camera)
    return fs.releaseAndGetString()


# The fields a camera's values come from, named in the messages: width, height, K, dist.
OPENCV_FIELDS = ("image_width", "image_height", "camera_matrix", "distortion_coefficients")


def _camera(path: Path, size: tuple[Any, Any], K: Any, dist: Any,
            fields: tuple[str, str, str, str] = OPENCV_FIELDS) -> CameraModel:
    """A CameraModel of values read from ``path``, each checked with the field it came from
    (``fields``: the width's, height's, K's and distortion's names in the file)."""
    for name, v in zip(fields[:2], size):
        # Compared as they are: math.isfinite of a 400-digit integer overflows.
        if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                not 0 < v <= MAX_IMAGE_SIDE_PX or v != int(v):
            raise InputError(f"{path}: {name}: must be a positive integer of at most "
                             f"{MAX_IMAGE_SIDE_PX}, got {v!r}")
    try:
        if not numbers_only(K):
            raise TypeError
        K = np.array(K, dtype=float).reshape(3, 3)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{path}: {fields[2]}: must hold 3x3 numbers") from None
    try:
        if not numbers_only(dist):
            raise TypeError
        dist = np.array(dist, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{path}: {fields[3]}: must be numbers") from None
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{path}: {fields[2]}: must be finite with positive focal lengths")
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise InputError(f"{path}: {fields[2]}: must be [[fx, s, cx], [0, fy, cy], "
                         "[0, 0, 1]]")
    if dist.size not in DIST_LENGTHS or not np.all(np.isfinite(dist)) or \
            np.abs(dist).max() > MAX_DISTORTION:
        raise InputError(f"{path}: {fields[3]}: must hold 4, 5, 8, 12 or 14 "
                         f"finite numbers within +-{MAX_DISTORTION:g} (OpenCV's model), got "
                         f"{dist.size}")
    return CameraModel((int(size[0]), int(size[1])), K, dist)


def _pinhole_K(fx: float, fy: float, cx: float, cy: float) -> list[list[float]]:
    return [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]


def _one_camera(path: Path, name: str | None, kind: str) -> None:
    if name is not None:
        raise InputError(f"{path}: {kind} holds one camera; a camera name is for ViSP and "
                         "Kalibr files")


def _opencv_camera(path: Path) -> CameraModel:
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:
        # A parse error is cv2.error; the Python binding wraps some as SystemError.
        cause = e.__cause__ or e.__context__ or e
        where = getattr(cause, "func", "") or getattr(cause, "err", "") or str(cause)
        raise InputError(f"{path}: OpenCV cannot read it as a FileStorage file: "
                         f"{where}") from None
    if not fs.isOpened():
        raise InputError(f"{path}: OpenCV cannot open it as a FileStorage file")
    try:
        values, size = _opencv_nodes(path, fs)
    except cv2.error as e:  # a node of another kind than asked for (a map, a sequence)
        raise InputError(f"{path}: OpenCV cannot read it as a camera file: "
                         f"{e.err or e}") from None
    finally:
        fs.release()
    return _camera(path, (size[0], size[1]), *values)


def _opencv_nodes(path: Path, fs: Any) -> tuple[list[Any], list[float]]:
    """The camera_matrix and distortion_coefficients matrices and the image size of an open
    FileStorage."""
    values = []
    for name in ("camera_matrix", "distortion_coefficients"):
        node = fs.getNode(name)
        m = None if node.isNone() else node.mat()
        if m is None:
            raise InputError(f"{path}: {name}: missing, or not an OpenCV matrix")
        values.append(m)
    size = []
    for name in ("image_width", "image_height"):
        node = fs.getNode(name)
        if not (node.isInt() or node.isReal()):
            raise InputError(f"{path}: {name}: missing, or not a number")
        size.append(node.real())
    return values, size


# --- YAML: ROS camera_info, ROS CameraInfo messages, Kalibr ----------------------------------

def _yaml_camera(path: Path, text: str, name: str | None) -> IntrinsicsFile:
    docs = yaml_documents(path, text)
    notes: tuple[str, ...] = ()
    if len(docs) > 1:  # ros2 topic echo of a stream: the same message, again and again
        notes = (f"{path.name}: holds {len(docs)} YAML documents; the first is read",)
    info = docs[0] if docs else None
    if not isinstance(info, dict):
        raise InputError(f"{path}: expected a ROS camera_info mapping (camera_matrix, "
                         "distortion_coefficients, image_width, image_height), a ROS "
                         "CameraInfo message (k, d, width, height) or a Kalibr camchain "
                         "(cam0: intrinsics, distortion_coeffs, resolution)")
    if "camera_matrix" in info or "distortion_model" in info:
        _ros_distortion_model(path, info)
        if "camera_matrix" in info or not ({"k", "K"} & info.keys()):
            _one_camera(path, name, "a ROS camera_info file")
            return IntrinsicsFile(_ros_camera(path, info), "ROS camera_info", notes)
    if {"k", "K"} & info.keys():
        _one_camera(path, name, "a ROS CameraInfo message")
        camera, more = _ros_message_camera(path, info)
        return IntrinsicsFile(camera, "ROS CameraInfo message", notes + more)
    cameras = sorted((k for k in info if isinstance(k, str) and _KALIBR_CAMERA.fullmatch(k)),
                     key=lambda k: int(k[3:]))
    if cameras:
        camera, more = _kalibr_camera(path, info, cameras, name)
        return IntrinsicsFile(camera, "Kalibr camchain", notes + more)
    keys = ", ".join(sorted(str(k) for k in info)[:6]) or "none"
    raise InputError(f"{path}: holds none of camera_matrix (ROS camera_info), k (a ROS "
                     f"CameraInfo message) or cam0 (a Kalibr camchain); its keys: {keys}")


def yaml_documents(path: Path, text: str, what: str = "camera file") -> list[Any]:
    """The file's YAML documents, empty ones left out. Aliases are read, but a file whose
    aliases expand past :data:`MAX_YAML_NODES` nodes, or refer to themselves, is refused:
    the values read are walked element by element, and a few nested aliases stand for
    billions of them. ``what`` the file is, for the refusals (the pose files of
    :mod:`mmv.formats.importer` are read here too); the caller caps the file's size
    (:data:`MAX_FILE_BYTES`)."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        for node in yaml.compose_all(text, Loader=loader):
            if node is not None:
                _check_yaml_size(path, node, what)
        return [d for d in yaml.load_all(text, Loader=loader) if d is not None]
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not a YAML file: {e}") from None
    except RecursionError:
        raise InputError(f"{path}: nests too deep to be a {what}") from None


def _check_yaml_size(path: Path, root: Any, what: str) -> None:
    """Refuse a YAML node graph that expands (aliases repeated) past MAX_YAML_NODES nodes,
    or holds a cycle. Sizes are memoised by node, so the walk is linear in the file."""
    import yaml

    size: dict[int, int] = {}
    open_: set[int] = set()
    todo = [(root, False)]
    while todo:
        node, children_done = todo.pop()
        key = id(node)
        if key in size:
            continue
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        else:
            children = []
        if children_done:
            size[key] = 1 + sum(size[id(c)] for c in children)
            open_.discard(key)
            if size[key] > MAX_YAML_NODES:
                raise InputError(f"{path}: its aliases expand to more than {MAX_YAML_NODES} "
                                 f"values; no {what} does")
            continue
        if key in open_:
            raise InputError(f"{path}: an alias refers to the node that holds it; no {what} "
                             "does")
        open_.add(key)
        todo.append((node, True))
        todo.extend((c, False) for c in children if id(c) not in size)


def _ros_distortion_model(path: Path, info: dict) -> None:
    model = info.get("distortion_model", "plumb_bob")
    if model not in ROS_DISTORTION_MODELS:
        fisheye = ("; it is a fisheye model, which mmv's camera does not hold"
                   if model in FISHEYE_MODELS else "")
        raise InputError(f"{path}: distortion_model: {model!r} is not OpenCV's pinhole model "
                         f"({', '.join(ROS_DISTORTION_MODELS)}){fisheye}")


def _ros_camera(path: Path, info: dict) -> CameraModel:
    """camera_calibration_parsers' YAML: image_width, image_height, camera_matrix.data,
    distortion_coefficients.data."""
    def data(name: str) -> Any:
        node = info.get(name)
        if not isinstance(node, dict) or "data" not in node:
            raise InputError(f"{path}: {name}.data: missing (ROS camera_info gives "
                             f"{name}: {{rows, cols, data}})")
        return node["data"]

    for name in ("image_width", "image_height"):
        if name not in info:
            raise InputError(f"{path}: {name}: missing")
    return _camera(path, (info["image_width"], info["image_height"]), data("camera_matrix"),
                   data("distortion_coefficients"))


def _ros_message_camera(path: Path, info: dict) -> tuple[CameraModel, tuple[str, ...]]:
    """A ``sensor_msgs/CameraInfo`` message: ``width``, ``height``, ``k`` (9, row-major),
    ``d`` (ROS 1: ``K``, ``D``). Its K is of the sensor's full image: binned or cropped
    images (``binning_x``, ``roi``) would need another K, so they are refused."""
    k_name = "k" if "k" in info else "K"
    d_name = "d" if "d" in info or "D" not in info else "D"
    for name in ("width", "height"):
        if name not in info:
            raise InputError(f"{path}: {name}: missing (a CameraInfo message gives width, "
                             "height, k and d)")
    w, h = info["width"], info["height"]
    for name in ("binning_x", "binning_y"):
        if info.get(name, 0) not in (0, 1):
            raise InputError(f"{path}: {name}: {info[name]!r}; k is of the unbinned image, "
                             "give the intrinsics of the images themselves")
    roi = info["roi"] if isinstance(info.get("roi"), dict) else {}
    if (roi.get("x_offset", 0), roi.get("y_offset", 0)) != (0, 0) or \
            roi.get("width", 0) not in (0, w) or roi.get("height", 0) not in (0, h):
        raise InputError(f"{path}: roi: a region of interest; k is of the full image, give "
                         "the intrinsics of the images themselves")
    K, dist = info[k_name], info.get(d_name, [])
    notes: tuple[str, ...] = ()
    if isinstance(K, list) and len(K) == 9 and numbers_only(K) and not any(K):
        raise InputError(f"{path}: {k_name}: all zero: the camera that published it was not "
                         "calibrated")
    if isinstance(dist, list) and not dist:
        dist = [0.0] * 5
        notes = (f"{path.name}: {d_name}: empty; read as no distortion",)
    return _camera(path, (w, h), K, dist, ("width", "height", k_name, d_name)), notes


def _kalibr_camera(path: Path, info: dict, cameras: list[str],
                   name: str | None) -> tuple[CameraModel, tuple[str, ...]]:
    """One camera of a Kalibr camchain: ``camera_model`` pinhole, ``intrinsics``
    [fu, fv, pu, pv], ``distortion_model`` radtan (k1 k2 r1 r2) or none,
    ``distortion_coeffs``, ``resolution`` [w, h]."""
    if name is not None and name not in cameras:
        raise InputError(f"{path}: no camera {name!r}; it holds {', '.join(cameras)}")
    chosen = name or ("cam0" if "cam0" in cameras else cameras[0])
    notes = () if len(cameras) == 1 or name is not None else \
        (f"{path.name}: holds {', '.join(cameras)}; {chosen} is read (Kalibr's reference "
         "camera)",)
    cam = info[chosen]
    if not isinstance(cam, dict):
        raise InputError(f"{path}: {chosen}: must be a mapping (camera_model, intrinsics, ...)")
    for field in ("camera_model", "intrinsics", "distortion_model", "resolution"):
        if field not in cam:
            raise InputError(f"{path}: {chosen}.{field}: missing")
    if cam["camera_model"] != "pinhole":
        raise InputError(f"{path}: {chosen}.camera_model: {cam['camera_model']!r}; mmv's camera "
                         "is the pinhole model (with OpenCV's distortion)")
    model = cam["distortion_model"]
    if model not in KALIBR_DISTORTION_MODELS:
        fisheye = (", a fisheye model, which mmv's camera does not hold"
                   if model in FISHEYE_MODELS else "")
        raise InputError(f"{path}: {chosen}.distortion_model: {model!r}{fisheye}; mmv reads "
                         f"{' and '.join(KALIBR_DISTORTION_MODELS)}")
    intrinsics, coeffs = cam["intrinsics"], cam.get("distortion_coeffs", [])
    if not (isinstance(intrinsics, list) and len(intrinsics) == 4 and numbers_only(intrinsics)):
        raise InputError(f"{path}: {chosen}.intrinsics: must be [fu, fv, pu, pv], got "
                         f"{intrinsics!r}"[:300])
    n = KALIBR_DISTORTION_MODELS[model]
    if not (isinstance(coeffs, list) and len(coeffs) == n):
        raise InputError(f"{path}: {chosen}.distortion_coeffs: {model} takes {n} numbers"
                         + (" (k1 k2 r1 r2)" if n else "") + f", got {coeffs!r}"[:300])
    size = cam["resolution"]
    if not (isinstance(size, list) and len(size) == 2):
        raise InputError(f"{path}: {chosen}.resolution: must be [width, height]")
    fields = (f"{chosen}.resolution[0]", f"{chosen}.resolution[1]", f"{chosen}.intrinsics",
              f"{chosen}.distortion_coeffs")
    return _camera(path, tuple(size), _pinhole_K(*intrinsics), coeffs or [0.0] * 4,
                   fields), notes


# --- XML: OpenCV FileStorage, ViSP ----------------------------------------------------------

def _xml_camera(path: Path, text: str, name: str | None) -> IntrinsicsFile:
    import xml.etree.ElementTree as ET

    # No camera file declares a DTD; refused, the parser cannot be tricked into expanding
    # entities or fetching anything.
    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise InputError(f"{path}: declares a DOCTYPE or entities, which no camera file does")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise InputError(f"{path}: not an XML file: {e}") from None
    if root.tag == "opencv_storage":
        _one_camera(path, name, "an OpenCV FileStorage file")
        return IntrinsicsFile(_opencv_camera(path), "OpenCV FileStorage")
    if root.tag == "root" and root.find("camera") is not None:
        camera, notes = _visp_camera(path, root, name)
        return IntrinsicsFile(camera, "ViSP camera XML", notes)
    raise InputError(f"{path}: XML root <{root.tag}>: expected OpenCV's <opencv_storage> "
                     "(camera_matrix, distortion_coefficients, ...) or ViSP's "
                     "<root><camera> (vpXmlParserCamera)")


def _visp_camera(path: Path, root: Any, name: str | None) -> tuple[CameraModel, tuple[str, ...]]:
    """A camera of a ``vpXmlParserCamera`` file, its model with distortion when it has one.

    ViSP's "with distortion" model, ``u = u0 + px x (1 + kud r^2)`` on the normalised
    undistorted ``(x, y)``, ``r^2 = x^2 + y^2`` (``vpMeterPixelConversion``), is OpenCV's
    with k1 = kud and the other coefficients zero, exactly. ``kdu``, ViSP's approximate
    inverse, is not needed: OpenCV's undistortion inverts k1 itself.
    """
    cameras = root.findall("camera")
    names = [(c.findtext("name") or "").strip() for c in cameras]
    if name is not None:
        cameras = [c for c, n in zip(cameras, names) if n == name]
        if not cameras:
            raise InputError(f"{path}: no camera named {name!r}; it holds "
                             f"{', '.join(repr(n) for n in names)}")
    if len(cameras) > 1:
        # As vpXmlParserCamera, which refuses to guess between several.
        listed = ", ".join(f"{(c.findtext('name') or '').strip()!r} "
                           f"{(c.findtext('image_width') or '?').strip()}x"
                           f"{(c.findtext('image_height') or '?').strip()}" for c in cameras)
        raise InputError(f"{path}: holds {len(cameras)} cameras ({listed}); mmv reads a file "
                         "of one (keep the one these images are of)")
    (camera,) = cameras
    models = {(m.findtext("type") or "").strip(): m for m in camera.findall("model")}
    kind = next((t for t in VISP_MODELS if t in models), None)
    if kind is None:
        fisheye = ("; ProjWithKannalaBrandtDistortion is a fisheye model, which mmv's camera "
                   "does not hold" if FISHEYE_MODELS[-1] in models else "")
        raise InputError(f"{path}: camera.model: no {' or '.join(VISP_MODELS)}, got "
                         f"{sorted(models) or 'none'}{fisheye}")
    model = models[kind]

    def number(node: Any, tag: str, where: str) -> float:
        text = node.findtext(tag)
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise InputError(f"{path}: {where}.{tag}: must be a number, got "
                             f"{text!r}"[:300]) from None
        if not np.isfinite(v):
            raise InputError(f"{path}: {where}.{tag}: must be finite, got {text!r}")
        return v

    size = (number(camera, "image_width", "camera"), number(camera, "image_height", "camera"))
    K = _pinhole_K(*(number(model, tag, "camera.model") for tag in ("px", "py", "u0", "v0")))
    kud = number(model, "kud", "camera.model") if kind == VISP_MODELS[0] else 0.0
    label = f"camera {names[0] if name is None else name!r}"
    notes = (f"{path.name}: {label}, {kind}" + (f", kud {kud + 0.0:g} as OpenCV's k1"
                                                 if kind == VISP_MODELS[0] else ""),)
    fields = ("camera.image_width", "camera.image_height", "camera.model (px, py, u0, v0)",
              "camera.model.kud")
    return _camera(path, size, K, [kud, 0.0, 0.0, 0.0, 0.0], fields), notes


def _mmv_camera(path: Path) -> CameraModel:
    """The camera of a calibration.json, or of a dataset (its folder or its dataset.json)."""
    if path.is_dir() or path.name == "dataset.json":
        camera = load_dataset(path if path.is_dir() else path.parent).camera
    else:
        found = read_json(path, "intrinsics file").get("format")
        if not (isinstance(found, str) and found.startswith("mmv-calibration/")):
            raise InputError(f"{path}: format: {found!r}; --intrinsics takes a calibration.json "
                             "or a dataset (its folder or dataset.json), an OpenCV "
                             "FileStorage file, a ROS camera_info or CameraInfo YAML, a "
                             "ViSP camera XML or a Kalibr camchain")
        camera = load_calibration(path).camera
    if camera is None:
        raise InputError(f"{path}: camera: missing (calibrate the intrinsics first, e.g. "
                         "mmv calibrate)")
    return camera
