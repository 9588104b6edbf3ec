"""Every method on a real eye-in-hand set in ViSP's layout, against ViSP's result and OpenCV.

The set is ViSP's hand-eye tutorial data: ``image-N.png`` with ``pose_fPe_N.yaml``
(``T_base_end`` as a ``vpPoseVector``: tx ty tz in m, then theta-u in rad) and ``camera.xml``
(px py u0 v0), the files of ``tutorial/calibration/`` in ViSP's source tree. It is GPL, so
it is read where it lies (``--real DIR``; by default a ``shared/real/`` folder above the
checkout, where the project's machines keep it) and imported (:mod:`mmv.formats.importer`, as ``mmv
import --pose-format visp`` does) into an mmv dataset in a temporary folder only.

Three kinds of rows:

- every mmv method (``mmv.calibration.methods.METHOD_NAMES``) with both detectors, through
  ``calibrate_dataset``, as a user runs ``mmv calibrate``;
- OpenCV called directly, as the independent reference: ``findChessboardCorners`` (the
  exhaustive sector-based search where it fails) and ``cornerSubPix``, in OpenCV's own corner
  order, ``solvePnP``, then ``calibrateHandEye`` with each of its five methods;
- for the mmv rows of OpenCV's methods, how far mmv's X lies from the direct call's X.

Errors are against ViSP's published X, an estimate, not the truth.

    python -m mmv.eval.bench_real [--real DIR] [--methods park,refine] [--json]
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import homogeneous, matrix_from_rotvec, rotation_error_rad
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.errors import InputError, MmvError
from mmv.formats.dataset import load_dataset, read_image
from mmv.formats.importer import expand_glob, import_dataset, pair_stations, read_poses
from mmv.formats.records import pose_json
from mmv.session import calibrate_dataset

Array = NDArray[np.float64]

REPO = Path(__file__).resolve().parents[1]
REAL_NAME = "visp_tutorial2018_eye_in_hand"

# ViSP's tutorial board (SOURCE.txt of the real set).
VISP_INNER_CORNERS = (9, 6)
VISP_SQUARE_MM = 26.2

# ViSP's published eMc = T_end_cam for the tutorial set (SOURCE.txt): tx ty tz [m], theta-u.
VISP_T_END_CAM_M = (-0.03609519, -0.05872368, 0.03030958)
VISP_THETA_U_RAD = (-0.00260441, 0.00671396, 0.02055947)

DETECTORS = ("sb", "classic")

# The direct reference's own table of OpenCV's solvers, so that it shares no code with mmv's
# adapter (calibration/opencv_handeye.py), which it checks.
CV_HAND_EYE = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}

# OpenCV's calibration sample's cornerSubPix: winSize (11, 11) is half a side, so a 23x23 px
# window, which stays inside the ~36 px squares of the real set.
SUBPIX_HALF_WINDOW_PX = (11, 11)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3)

def default_real_folder() -> Path:
    """``shared/real/visp_tutorial2018_eye_in_hand`` beside the checkout, where the project's
    machines keep the set; for a checkout in a worktree folder (``wt/NAME``), the first such
    folder up the tree.
    """
    for parent in REPO.parents:
        candidate = parent / "shared" / "real" / REAL_NAME
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared" / "real" / REAL_NAME


def visp_reference() -> Array:
    """(4, 4) ViSP's published ``T_end_cam`` for the tutorial set, mm."""
    return homogeneous(matrix_from_rotvec(np.array(VISP_THETA_U_RAD)),
                       1000.0 * np.array(VISP_T_END_CAM_M))


# --- ViSP's files ----------------------------------------------------------------------------

@dataclass(frozen=True)
class VispCamera:
    """Intrinsics from ViSP's ``camera.xml``: pixels, and ``kud`` (the undistorted-to-distorted
    radial coefficient, which is OpenCV's k1 on the same normalised coordinates).
    """

    image_size: tuple[int, int]
    px: float
    py: float
    u0: float
    v0: float
    kud: float

    @property
    def K(self) -> Array:
        """(3, 3) camera matrix, px."""
        return np.array([[self.px, 0.0, self.u0], [0.0, self.py, self.v0], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> Array:
        """(5,) OpenCV distortion: ViSP's radial ``kud`` as k1, the rest zero."""
        return np.array([self.kud, 0.0, 0.0, 0.0, 0.0])

    @property
    def camera(self) -> CameraModel:
        """The intrinsics as mmv's camera model."""
        return CameraModel(self.image_size, self.K, self.dist)


def read_visp_camera(path: Path) -> VispCamera:
    """The first camera of a ViSP ``vpXmlParserCamera`` file; its model with distortion when
    it has one (ViSP writes ``kud = 0`` there for a camera without distortion).
    """
    try:
        root = ET.parse(path).getroot()
    except OSError as e:
        raise InputError(f"{path}: cannot read the camera file: {e.strerror}") from None
    except ET.ParseError as e:
        raise InputError(f"{path}: not an XML file: {e}") from None
    camera = root.find("camera")
    if camera is None:
        raise InputError(f"{path}: camera: missing (expected ViSP's <root><camera>)")
    models = {(m.findtext("type") or "").strip(): m for m in camera.findall("model")}
    model = models.get("perspectiveProjWithDistortion",
                       models.get("perspectiveProjWithoutDistortion"))
    if model is None:
        raise InputError(f"{path}: camera.model: no perspectiveProj model, got "
                         f"{sorted(models) or 'none'}")

    def number(node: ET.Element, tag: str, where: str, default: float | None = None) -> float:
        text = node.findtext(tag)
        if text is None and default is not None:
            return default
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise InputError(f"{path}: {where}.{tag}: must be a number, got {text!r}") \
                from None
        if not np.isfinite(v):
            raise InputError(f"{path}: {where}.{tag}: must be finite, got {text!r}")
        return v

    size = (int(number(camera, "image_width", "camera")),
            int(number(camera, "image_height", "camera")))
    return VispCamera(size, number(model, "px", "camera.model"),
                      number(model, "py", "camera.model"), number(model, "u0", "camera.model"),
                      number(model, "v0", "camera.model"),
                      number(model, "kud", "camera.model", default=0.0))


def dataset_from_visp(folder: Path, out_dir: Path,
                      inner_corners: tuple[int, int] = VISP_INNER_CORNERS,
                      square_mm: float = VISP_SQUARE_MM,
                      rotation_precision_deg: float = 0.05) -> Path:
    """Write an mmv dataset (``mmv-dataset/1``) of a ViSP eye-in-hand folder, as ``mmv import
    --pose-format visp`` does, with the intrinsics of its ``camera.xml``.

    One group of every station, in image number order, each with its ``end_pose``
    (``T_base_end``, mm) and its image hard-linked (else copied) into ``out_dir/images/``.

    Parameters
    ----------
    folder : the ViSP folder (``image-N.png``, ``pose_fPe_N.yaml``, ``camera.xml``).
    out_dir : where ``dataset.json`` goes; made if missing, refused if it holds one.
    inner_corners : the board's [columns, rows] of inner corners.
    square_mm : the board's square side, mm.
    rotation_precision_deg : the robot's angular precision, the screening interval.

    Returns
    -------
    ``out_dir``, ready for ``load_dataset``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: ViSP data folder not found")
    camera = read_visp_camera(folder / "camera.xml").camera
    here = glob.escape(str(folder))
    images = expand_glob(f"{here}/image-*.png", "--images")
    poses, notes = read_poses(expand_glob(f"{here}/pose_fPe_*.yaml", "--poses"), "visp")
    pairs, paired_by = pair_stations(images, poses)
    import_dataset(out_dir, pairs, Board(inner_corners, square_mm), camera,
                   rotation_precision_deg=rotation_precision_deg, notes=notes,
                   paired_by=paired_by)
    return Path(out_dir)


# --- OpenCV directly -------------------------------------------------------------------------

@dataclass(frozen=True)
class DirectDetection:
    """OpenCV's corners in one image, in its own order; ``detector`` says which search found
    them ("classic", "sb-exhaustive") or is "" when neither did.
    """

    image: str
    detector: str
    q_px: Array | None


def detect_direct(grey: NDArray[np.uint8], inner_corners: tuple[int, int],
                  name: str) -> DirectDetection:
    """``findChessboardCorners`` plus ``cornerSubPix``; ``findChessboardCornersSB`` with
    ``CALIB_CB_EXHAUSTIVE`` (already sub-pixel) where the classic search fails.
    """
    found, q = cv2.findChessboardCorners(
        grey, inner_corners, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if found:
        q = cv2.cornerSubPix(grey, q, SUBPIX_HALF_WINDOW_PX, (-1, -1), SUBPIX_CRITERIA)
        return DirectDetection(name, "classic", q.reshape(-1, 2).astype(float))
    found, q = cv2.findChessboardCornersSB(grey, inner_corners, flags=cv2.CALIB_CB_EXHAUSTIVE)
    if found:
        return DirectDetection(name, "sb-exhaustive", q.reshape(-1, 2).astype(float))
    return DirectDetection(name, "", None)


def hand_eye_direct(T_base_end: list[Array], T_cam_board: list[Array], method: str) -> Array:
    """X = ``T_end_cam`` (4, 4, mm) from ``cv2.calibrateHandEye`` called directly.

    OpenCV's gripper is our end and its target our board: its ``(R, t)_gripper2base`` are
    ``T_base_end``, ``(R, t)_target2cam`` are ``T_cam_board``, and it returns
    ``(R, t)_cam2gripper`` = ``T_end_cam``. NaN where OpenCV has no answer.
    """
    try:
        R, t = cv2.calibrateHandEye([T[:3, :3] for T in T_base_end],
                                    [T[:3, 3:4] for T in T_base_end],
                                    [T[:3, :3] for T in T_cam_board],
                                    [T[:3, 3:4] for T in T_cam_board],
                                    method=CV_HAND_EYE[method])
    except cv2.error:
        return np.full((4, 4), np.nan)
    return homogeneous(R, t.ravel())


@dataclass(frozen=True)
class DirectRun:
    """The direct-OpenCV reference: per image detection, the number of images that gave a
    board pose, and X per OpenCV method.
    """

    detections: tuple[DirectDetection, ...]
    used: int
    X: dict[str, Array]


def run_direct(dataset_dir: Path) -> DirectRun:
    """OpenCV alone on an mmv dataset's images, poses and camera (its own corner order)."""
    dataset = load_dataset(dataset_dir)
    camera = dataset.camera
    p_board = dataset.board.corners_mm()
    detections, T_base_end, T_cam_board = [], [], []
    for s in (s for g in dataset.groups for s in g):
        d = detect_direct(read_image(s.image, s.where), dataset.board.inner_corners,
                          s.image.name)
        detections.append(d)
        if d.q_px is None:
            continue
        ok, rvec, tvec = cv2.solvePnP(p_board, d.q_px, camera.K, camera.dist)
        if not ok:
            continue
        T_base_end.append(s.T_base_end)
        T_cam_board.append(homogeneous(cv2.Rodrigues(rvec)[0], tvec.ravel()))
    X = {m: (hand_eye_direct(T_base_end, T_cam_board, m) if len(T_base_end) >= 3
             else np.full((4, 4), np.nan)) for m in CV_HAND_EYE}
    return DirectRun(tuple(detections), len(T_base_end), X)


def mmv_on_direct_corners(dataset_dir: Path, direct: DirectRun) -> dict[str, Array | None]:
    """X per OpenCV method from OpenCV's own corners put through mmv: its physical corner
    order (:func:`mmv.calibration.corners.orient_chessboard`), its PnP and its solvers."""
    from mmv.calibration.board_pose import board_pose_from_corners
    from mmv.calibration.corners import orient_chessboard
    from mmv.calibration.results import GroupPoses
    from mmv.calibration.solve import solve_poses as solve

    dataset = load_dataset(dataset_dir)
    T_base_end, T_cam_board = [], []
    stations = [s for g in dataset.groups for s in g]
    for s, d in zip(stations, direct.detections):
        if d.q_px is None:
            continue
        grey = read_image(s.image, s.where)
        problem, q, _ = orient_chessboard(grey, d.q_px, dataset.board.inner_corners)
        if problem:
            continue
        pose = board_pose_from_corners(q, dataset.board.corners_mm(), dataset.camera)
        T_base_end.append(s.T_base_end)
        T_cam_board.append(pose.T_cam_board)
    group = GroupPoses(0, tuple(T_base_end), tuple(T_cam_board),
                       float(np.radians(dataset.precision_deg)), "")
    out: dict[str, Array | None] = {}
    for method in CV_HAND_EYE:
        try:
            out[method] = solve([group], method).X
        except MmvError:
            out[method] = None
    return out


# --- the table -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Row:
    """One line of the table. Errors are None where the method gave no X.

    rotation_deg, translation_mm : X against the reference X.
    vs_opencv_deg, vs_opencv_mm : an mmv row of an OpenCV method against the direct call.
    note : the method's error message, or what else the reader should know.
    """

    method: str
    detector: str
    images_used: int
    images: int
    rotation_deg: float | None = None
    translation_mm: float | None = None
    vs_opencv_deg: float | None = None
    vs_opencv_mm: float | None = None
    note: str = ""


def _is_rotation(R: Array) -> bool:
    return bool(np.all(np.isfinite(R)) and np.abs(R.T @ R - np.eye(3)).max() < 1e-6
                and np.linalg.det(R) > 0)


def _difference(X: Array, Y: Array) -> tuple[float, float]:
    """(deg, mm) between two (4, 4) transforms: rotation angle of X^T Y and |t_X - t_Y|."""
    return (float(np.degrees(rotation_error_rad(X[:3, :3], Y[:3, :3]))),
            float(np.linalg.norm(X[:3, 3] - Y[:3, 3])))


def _row(method: str, detector: str, used: int, images: int, X: Array | None,
         reference: Array, direct: Array | None, note: str = "") -> Row:
    if X is None or not np.all(np.isfinite(X)):
        return Row(method, detector, used, images, note=note or "no result (NaN)")
    if not _is_rotation(X[:3, :3]):
        det = np.linalg.det(X[:3, :3])
        return Row(method, detector, used, images,
                   note=f"not a rotation (det {det:+.3f}); {note}".rstrip("; "))
    rot, tra = _difference(X, reference)
    vs = (None, None)
    if direct is not None and np.all(np.isfinite(direct)):
        vs = _difference(X, direct)
    return Row(method, detector, used, images, rot, tra, *vs, note)


def _images_used(run) -> int:
    if run.refinement is not None:
        return len(run.refinement.stations)
    used = set(run.result.used_groups)
    return sum(o.T_cam_board is not None
               for gi, obs in enumerate(run.observations) if gi in used for o in obs)


def bench(dataset_dir: Path, reference: Array, methods: tuple[str, ...] = METHODS,
          detectors: tuple[str, ...] = DETECTORS) -> tuple[list[Row], DirectRun]:
    """Every mmv method with every detector, and OpenCV directly, on one dataset."""
    images = sum(len(g) for g in load_dataset(dataset_dir).groups)
    direct = run_direct(dataset_dir)
    rows = []
    for detector in detectors:
        for method in methods:
            try:
                run = calibrate_dataset(load_dataset(dataset_dir), method=method,
                                        detector=detector)
            except MmvError as e:
                rows.append(Row(method, detector, 0, images, note=f"failed: {e}"))
                continue
            rows.append(_row(method, detector, _images_used(run), images, run.result.X,
                             reference, direct.X.get(method)))
    # mmv's order, PnP and adapter on OpenCV's own corners: equal to the direct call unless
    # the corner order (or the adapter) is wrong.
    for method, X in mmv_on_direct_corners(dataset_dir, direct).items():
        if method not in methods:
            continue
        rows.append(_row(method, "cv-corners", direct.used, images, X, reference,
                         direct.X.get(method)))
    fallback = [d.image for d in direct.detections if d.detector == "sb-exhaustive"]
    note = f"sb-exhaustive on {', '.join(fallback)}" if fallback else ""
    for method, X in direct.X.items():
        rows.append(_row(method, "opencv", direct.used, images, X, reference, None, note))
    return rows, direct


def _fmt(v: float | None, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def format_table(rows: list[Row]) -> str:
    """The rows as a fixed-width text table."""
    head = ("method", "detector", "images", "rot deg", "trans mm", "vs cv deg", "vs cv mm",
            "note")
    lines = [[r.method, r.detector, f"{r.images_used}/{r.images}", _fmt(r.rotation_deg, 3),
              _fmt(r.translation_mm, 2), _fmt(r.vs_opencv_deg, 4), _fmt(r.vs_opencv_mm, 3),
              r.note] for r in rows]
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(len(head) - 1)]
    out = []
    for cells in [head, *lines]:
        out.append("  ".join(c.ljust(w) for c, w in zip(cells, widths)) + "  " + cells[-1])
    return "\n".join(line.rstrip() for line in out)


def report_json(folder: Path, rows: list[Row], direct: DirectRun, reference: Array) -> dict:
    """The table and the direct detections as one JSON-ready object."""
    return {
        "folder": str(folder),
        "reference": pose_json(reference),
        "opencv_detections": [{"image": d.image, "detector": d.detector or None}
                              for d in direct.detections],
        "opencv_X": {m: pose_json(X) if np.all(np.isfinite(X)) else None
                     for m, X in direct.X.items()},
        "rows": [asdict(r) for r in rows],
    }


def main(argv: list[str] | None = None, reference: Array | None = None) -> int:
    """Run the benchmark; ``reference`` (4, 4, mm) replaces ViSP's published X (for tests)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=None,
                        help="the ViSP-layout folder, e.g. ViSP's tutorial/calibration "
                             "(default: shared/real/visp_tutorial2018_eye_in_hand beside the "
                             "checkout)")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help="comma-separated mmv methods (default: all)")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    args = parser.parse_args(argv)
    folder = (args.real or default_real_folder()).resolve()
    X_ref = visp_reference() if reference is None else np.asarray(reference, float)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    try:
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise InputError(f"--methods: unknown {', '.join(unknown)}; choose from "
                             f"{', '.join(METHODS)}")
        with tempfile.TemporaryDirectory(prefix="mmv-bench-real-") as tmp:
            dataset_dir = dataset_from_visp(folder, Path(tmp))
            rows, direct = bench(dataset_dir, X_ref, methods)
    except MmvError as e:
        print(f"bench_real: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report_json(folder, rows, direct, X_ref), indent=1))
        return 0
    what = "ViSP's published X (an estimate, not truth)" if reference is None else \
        "the given reference X"
    print(f"{folder}: errors against {what}; 'vs cv': mmv's X against OpenCV called directly "
          "on its own detections")
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
