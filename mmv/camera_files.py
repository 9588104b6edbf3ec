"""Camera intrinsics in other tools' files (docs/formats.md, "mmv import").

Read: OpenCV FileStorage YAML or XML as OpenCV's calibration sample writes it
(``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``), ROS
``camera_info`` YAML (the same names, the matrices as ``{rows, cols, data}``), or an mmv
calibration or dataset file. Written: the OpenCV form, through ``cv2.FileStorage``.

OpenCV and PyYAML are imported inside the functions, so that ``mmv --help`` stays fast.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Any

import numpy as np

from mmv.calibration.camera import DIST_LENGTHS, CameraModel
from mmv.dataset import MAX_DISTORTION, MAX_IMAGE_SIDE_PX, _numbers_only
from mmv.errors import InputError
from mmv.files import stat_path

# ROS camera_info distortion models that are OpenCV's (k1 k2 p1 p2 k3 [k4 k5 k6]).
ROS_DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")


def read_intrinsics(path: Path) -> CameraModel:
    """The camera of an intrinsics file, by its kind.

    ``.json`` or a folder: an mmv calibration or dataset; ``.xml``: OpenCV FileStorage;
    ``.yaml``/``.yml``: OpenCV FileStorage when it holds OpenCV's ``!!opencv-matrix``
    (or its ``%YAML:1.0`` line), else ROS ``camera_info``.
    """
    path = Path(path)
    st = stat_path(path, "intrinsics")
    if (st is not None and stat.S_ISDIR(st.st_mode)) or path.suffix.lower() == ".json":
        return _mmv_camera(path)
    if st is None or not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: intrinsics file not found")
    suffix = path.suffix.lower()
    if suffix == ".xml":
        return _opencv_camera(path)
    if suffix not in (".yaml", ".yml"):
        raise InputError(f"{path}: intrinsics: expected a .yaml, .yml or .xml (OpenCV, ROS "
                         "camera_info) or an mmv .json file")
    text = _read_text(path, "intrinsics file")
    if "!!opencv-matrix" in text or text.startswith("%YAML:"):
        return _opencv_camera(path)
    return _ros_camera(path, text)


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


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read the {what}: "
                         f"{getattr(e, 'strerror', None) or e}") from None


def _camera(path: Path, size: tuple[Any, Any], K: Any, dist: Any) -> CameraModel:
    """A CameraModel of values read from ``path``, each checked with the field it came from."""
    for name, v in zip(("image_width", "image_height"), size):
        # Compared as they are: math.isfinite of a 400-digit integer overflows.
        if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                not 0 < v <= MAX_IMAGE_SIDE_PX or v != int(v):
            raise InputError(f"{path}: {name}: must be a positive integer of at most "
                             f"{MAX_IMAGE_SIDE_PX}, got {v!r}")
    try:
        if not _numbers_only(K):
            raise TypeError
        K = np.array(K, dtype=float).reshape(3, 3)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{path}: camera_matrix: must hold 3x3 numbers") from None
    try:
        if not _numbers_only(dist):
            raise TypeError
        dist = np.array(dist, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{path}: distortion_coefficients: must be numbers") from None
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{path}: camera_matrix: must be finite with positive focal lengths")
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise InputError(f"{path}: camera_matrix: must be [[fx, s, cx], [0, fy, cy], "
                         "[0, 0, 1]]")
    if dist.size not in DIST_LENGTHS or not np.all(np.isfinite(dist)) or \
            np.abs(dist).max() > MAX_DISTORTION:
        raise InputError(f"{path}: distortion_coefficients: must hold 4, 5, 8, 12 or 14 "
                         f"finite numbers within +-{MAX_DISTORTION:g} (OpenCV's model), got "
                         f"{dist.size}")
    return CameraModel((int(size[0]), int(size[1])), K, dist)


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


def _ros_camera(path: Path, text: str) -> CameraModel:
    import yaml

    try:
        info = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not a YAML file: {e}") from None
    if not isinstance(info, dict):
        raise InputError(f"{path}: expected a ROS camera_info mapping (camera_matrix, "
                         "distortion_coefficients, image_width, image_height)")
    model = info.get("distortion_model", "plumb_bob")
    if model not in ROS_DISTORTION_MODELS:
        raise InputError(f"{path}: distortion_model: {model!r} is not OpenCV's pinhole model "
                         f"({', '.join(ROS_DISTORTION_MODELS)})")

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


def _mmv_camera(path: Path) -> CameraModel:
    """The camera of a calibration.json, or of a dataset (its folder or its dataset.json)."""
    from mmv.dataset import load_dataset, load_json
    from mmv.results import load_calibration

    if path.is_dir() or path.name == "dataset.json":
        camera = load_dataset(path if path.is_dir() else path.parent).camera
    else:
        found = load_json(path, "intrinsics file").get("format")
        if not (isinstance(found, str) and found.startswith("mmv-calibration/")):
            raise InputError(f"{path}: format: {found!r}; --intrinsics takes a calibration.json "
                             "or a dataset (its folder or dataset.json), an OpenCV "
                             "FileStorage file or a ROS camera_info YAML")
        camera = load_calibration(path).camera
    if camera is None:
        raise InputError(f"{path}: camera: missing (calibrate the intrinsics first, e.g. "
                         "mmv calibrate)")
    return camera
