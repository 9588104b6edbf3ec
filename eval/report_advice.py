"""The report's advice and verdict: what to change in the capture, and whether to trust X.

The rules and their thresholds come from the paper's section 2 and Tables 1 and 3 (docs/method.md,
"The distance effect"); each piece of advice carries the numbers it rests on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import rotation_angles, rotation_error_rad
from mmv.calibration.results import GroupVerdict
from mmv.eval.report_data import Advice, MethodOutcome, MotionCheck, StationResidual
from mmv.formats.dataset import Dataset

Array = NDArray[np.float64]

# Paper sec. 2 / Table 3: the translation error grows from 1.7 mm at 0.5 m to 27.5 mm at 1.3 m,
# and the paper works at 0.5-0.7 m; beyond that the report says to move the board closer.
FAR_BOARD_MM = 700.0
NEAR_BOARD_MM = 500.0
# Views whose distances differ by less than this are quoted as one distance.
SAME_DISTANCE_MM = 5.0

# The paper's motions are 10 deg, "as large as the image allows"; smaller ones amplify the
# encoder's angle error in X.
SMALL_MOTION_DEG = 10.0

# The paper uses 7 groups; with fewer the least squares has little to average. A robot's
# stations give one motion per consecutive pair: as many as the paper's 7 groups of two.
FEW_GROUPS = 7
FEW_MOTIONS = 2 * FEW_GROUPS

# Corner residuals predicted from the encoders: well under a pixel for a good X (corner noise
# ~0.1 px plus the encoders' quantisation); beyond this the verdict flags them.
RESIDUAL_WARN_PX = 1.0

# Methods that disagree with the chosen one by more than this are worth a look, when the
# chosen method gives no uncertainty of its own; when it does, its largest 1 sigma per axis
# beyond these is.
SPREAD_WARN_DEG = 0.2
SPREAD_WARN_MM = 5.0
SIGMA_WARN_DEG = 0.1
SIGMA_WARN_MM = 1.0

# On end-pose datasets: a chosen method whose held-out prediction is this much worse than
# the best method's.
HELD_OUT_WARN_RATIO = 1.25

# A board spanning less than this share of the image width leaves accuracy unused (the
# paper's 30 mm board at 0.6 m spans about 20%).
SMALL_FILL = 0.15


def _fov_deg(camera: CameraModel) -> tuple[float, float]:
    w, h = camera.image_size
    return (float(np.degrees(2 * np.arctan(w / 2 / camera.K[0, 0]))),
            float(np.degrees(2 * np.arctan(h / 2 / camera.K[1, 1]))))


def advise(dataset: Dataset, camera: CameraModel | None, verdicts: Sequence[GroupVerdict],
           distances_mm: Sequence[float], fill: float, residuals: Sequence[StationResidual],
           motions: Sequence[MotionCheck] = ()) -> list[Advice]:
    """What to change in the capture, from the paper's section 2, with the numbers.

    Parameters
    ----------
    distances_mm : the board's distance from the camera at every view that saw it, mm.
    motions : every motion between consecutive stations (:func:`~mmv.eval.report.
        check_motions`); without them the angles come from ``verdicts``.

    The words follow the platform: a pan/tilt head's encoders and pitch and yaw steps, or a
    robot's end poses and its stations.
    """
    arm = any(s.end_pose is not None for g in dataset.groups for s in g)
    cols, rows = dataset.board.inner_corners
    # The plate spans the pattern plus a square on each side (the simulator's plate too).
    plate_mm = max(cols + 1, rows + 1) * dataset.board.square_mm
    fov_v = _fov_deg(camera)[1] if camera is not None else float("nan")
    d = np.asarray([v for v in distances_mm if np.isfinite(v)], float)
    out = [a for a in (_distance_advice(d, plate_mm, fov_v, arm),) if a is not None]
    if np.isfinite(fill) and fill < SMALL_FILL:
        out.append(Advice("warn", "Board size in the image",
                          f"The board's corners span {100 * fill:.0f}% of the image width; "
                          f"bring it closer or use larger squares so it fills more of the "
                          f"image (PnP, and so every camera motion B, gets more accurate)."))
    angles = [m.theta_A_deg for m in motions] or [a for v in verdicts for a in v.theta_A_deg]
    if angles:
        board_deg = float(np.degrees(2 * np.arctan(plate_mm / 2 / np.median(d)))) \
            if d.size else float("nan")
        out.append(_stations_motion_advice(dataset, angles, fov_v, board_deg) if arm else
                   _pan_tilt_motion_advice(angles, fov_v, board_deg))
    out.append(_station_count_advice(dataset, verdicts, motions) if arm and motions else
               _group_count_advice(dataset, verdicts))
    if residuals:
        worst = max(residuals, key=lambda r: r.rms_px)
        if worst.rms_px > RESIDUAL_WARN_PX:
            check = ("its recorded end pose (a pose logged before the arm settled, or at "
                     "another moment than the image) or a blurred image, and recapture that "
                     "station" if arm else "a slip between encoder and camera or a blurred "
                     "image, and recapture its group")
            out.append(Advice(
                "warn", "Residuals",
                f"Group {worst.group} station {worst.station} is predicted {worst.rms_px:.2f} "
                f"px RMS from its {'end pose' if arm else 'encoder reading'} (limit "
                f"{RESIDUAL_WARN_PX:g} px): check {check}."))
    return out


def _distance_advice(d: Array, plate_mm: float, fov_v: float, arm: bool) -> Advice | None:
    """The board's distance (``d``, mm per view) against the paper's working range."""
    if not d.size:
        return None
    near, med, far = float(d.min()), float(np.median(d)), float(d.max())
    where = f"{med / 1000:.2f} m" if far - near < SAME_DISTANCE_MM else \
        f"{near / 1000:.2f}-{far / 1000:.2f} m (median {med / 1000:.2f} m)"
    errors = "the robot's pose errors" if arm else "the platform's angle errors"
    paper = f"the paper's {NEAR_BOARD_MM / 1000:.1f}-{FAR_BOARD_MM / 1000:.1f} m working range"
    if med > FAR_BOARD_MM:
        if arm or not np.isfinite(fov_v):
            closer = (f"to {NEAR_BOARD_MM / 1000:.1f}-{FAR_BOARD_MM / 1000:.1f} m or nearer, "
                      "as near as keeps the whole board in view at every station")
        else:
            # The nearest distance at which the plate still fits the vertical field of view
            # with room for the motion: its angular size plus the motion inside the FOV.
            near_mm = plate_mm / 2 / np.tan(np.radians(max(fov_v - SMALL_MOTION_DEG, 5.0)) / 2)
            closer = (f"to about {max(near_mm, 400.0) / 1000:.2f}-{FAR_BOARD_MM / 1000:.1f} m "
                      f"(the nearest at which this {plate_mm:.0f} mm plate still fits the "
                      f"{fov_v:.0f} deg vertical field of view with a {SMALL_MOTION_DEG:.0f} "
                      f"deg motion)")
        return Advice(
            "warn" if med < 1.5 * FAR_BOARD_MM else "bad", "Board distance",
            f"The board is {where} from the camera. The paper's Table 3 measured the hand-eye "
            f"translation error growing from 1.7 mm at 0.5 m to 27.5 mm at 1.3 m: {errors} "
            f"move the camera by an amount that grows with distance. Move the board closer, "
            f"{closer}, or use a smaller board close up.")
    if far > FAR_BOARD_MM:
        return Advice("ok", "Board distance",
                      f"The board is {where} from the camera; its farthest views lie beyond "
                      f"{paper}, where {errors} weigh more (the paper's Table 3).")
    if near >= NEAR_BOARD_MM:
        return Advice("ok", "Board distance", f"The board is {where} from the camera, within "
                                              f"{paper}.")
    return Advice("ok", "Board distance",
                  f"The board is {where} from the camera, nearer than {paper}: the hand-eye "
                  f"error that {errors} cause grows with the distance (the paper's Table 3), so "
                  f"a near board helps as long as it stays whole and sharp in every view.")


def _pan_tilt_motion_advice(angles: list[float], fov_v: float, board_deg: float) -> Advice:
    smallest = float(min(angles))
    if smallest >= SMALL_MOTION_DEG - 0.05:
        return Advice("ok", "Motion angles",
                      f"The end motions turn {smallest:.3f}-{max(angles):.3f} deg, at least "
                      f"the paper's 10 deg.")
    room = fov_v - board_deg
    room_text = (f"; with the plate covering {board_deg:.0f} deg of the {fov_v:.0f} deg "
                 f"vertical field of view there is room for about {max(room, 0):.0f} deg"
                 if np.isfinite(room) else "")
    return Advice("warn", "Motion angles",
                  f"The smallest end motion turns {smallest:.3f} deg. The paper shows the "
                  f"hand-eye error falls as the rotation angle grows; make the pitch and yaw "
                  f"steps as large as the image allows (the paper uses 10 deg){room_text}.")


def _stations_motion_advice(dataset: Dataset, angles: list[float], fov_v: float,
                            board_deg: float) -> Advice:
    """A robot's motions between consecutive stations, and how far apart its stations turn."""
    R = np.array([s.T_base_end[:3, :3] for g in dataset.groups for s in g])
    spread = float(np.degrees(max((rotation_angles(np.einsum("ji,njk->nik", R[i], R[i + 1:]))
                                   .max() for i in range(len(R) - 1)), default=0.0)))
    a = np.asarray(angles)
    turns = (f"The motions between consecutive stations turn {a.min():.1f}-{a.max():.1f} deg "
             f"(median {np.median(a):.1f} deg), and the stations' orientations lie up to "
             f"{spread:.0f} deg apart")
    if a.min() >= SMALL_MOTION_DEG - 0.05:
        return Advice("ok", "Motion angles", f"{turns}.")
    room = (f" (the board covers {board_deg:.0f} deg of the {fov_v:.0f} deg vertical field of "
            f"view)" if np.isfinite(fov_v - board_deg) else "")
    return Advice("warn", "Motion angles",
                  f"{turns}. The robot's rotation error ({dataset.precision_deg:g} deg) enters "
                  f"X about in inverse proportion to a motion's angle (the paper: the error "
                  f"falls as the rotation angle grows, and it uses {SMALL_MOTION_DEG:g} deg): "
                  f"turn the end more between consecutive stations, tilting the view further "
                  f"from the board's normal and rolling the camera about its axis, as far as "
                  f"the board stays in view{room}.")


def _group_count_advice(dataset: Dataset, verdicts: Sequence[GroupVerdict]) -> Advice:
    """A pan/tilt capture's groups against the paper's seven."""
    kept = sum(v.kept for v in verdicts)
    n = len(verdicts)
    notes = []
    if n < FEW_GROUPS:
        notes.append(f"The dataset has {n} groups; the paper captures {FEW_GROUPS}: capture "
                     f"{FEW_GROUPS - n} more from other start poses.")
    if kept < min(3, n):
        notes.append(f"Only {kept} of {n} groups pass the paper's screening (theta_B within "
                     f"theta_A +- {2 * dataset.precision_deg:.3f} deg), so bm rests on few "
                     f"groups; lm uses every group with the board in all its views, refine "
                     f"every station with the board found.")
    if notes:
        return Advice("warn", "Groups", " ".join(notes))
    return Advice("ok", "Groups", f"{kept} of {n} groups pass the screening.")


def _station_count_advice(dataset: Dataset, verdicts: Sequence[GroupVerdict],
                          motions: Sequence[MotionCheck]) -> Advice:
    """A robot's stations: how many motions they give, against the paper's fourteen."""
    seen = sum(1 for m in motions if np.isfinite(m.theta_B_deg))
    inside = sum(m.inside for m in motions)
    n_st = sum(len(g) for g in dataset.groups)
    found = len({(m.group, k) for m in motions for k, used in zip(m.stations, m.views) if used})
    facts = (f"{found} of {n_st} stations have the board in view, giving {seen} motions "
             f"between consecutive stations with both views")
    # The delta the screening used: a robot's declared precision, widened to its motions'
    # spread where that is wider (mmv.calibration.handeye.robot_screening).
    widths = [(hi - lo) / 2 for v in verdicts for lo, hi in v.interval_deg]
    half = widths[0] if widths else 2 * dataset.precision_deg
    interval = f"theta_A +- {half:.3f} deg (2 delta, the screening's)"
    notes = []
    if seen < FEW_MOTIONS:
        notes.append(f"{facts}; the paper's least squares averages {FEW_MOTIONS} ({FEW_GROUPS} "
                     f"groups of two motions): add {FEW_MOTIONS - seen} more stations at other "
                     f"orientations.")
    kept = sum(v.kept for v in verdicts)
    if kept < min(3, len(verdicts)):
        notes.append(f"Of those motions {inside} lie inside {interval}; bm uses the groups "
                     f"with every view used and every motion inside ({kept} of "
                     f"{len(verdicts)} here) and, of the others, each run of two or more "
                     f"motions inside; refine every station with the board found.")
    if notes:
        return Advice("warn", "Stations", " ".join(notes))
    return Advice("ok", "Stations", f"{facts}; {inside} of them lie inside {interval}.")


def verdict(chosen: MethodOutcome, outcomes: Sequence[MethodOutcome],
            residuals: Sequence[StationResidual], X_true: Array | None,
            n_groups: int, leave_one_out: dict | None = None,
            findings: Sequence[str] = ()) -> tuple[str, str]:
    """("ok"|"warn"|"bad", one line) on the chosen result.

    It rests on the chosen result's own evidence: its 1 sigma when the method gives one, the
    residuals predicted from the encoders, and, on end-pose datasets, how well it predicts
    held-out stations against the best method. How far the other methods lie from it only
    counts when the method has no uncertainty of its own: a correct refine is not made
    doubtful by a paper method that is a degree off. ``findings`` (what the motions say is
    wrong with the inputs, :func:`mmv.pipeline.motion_findings`) make it "bad" whatever the
    rest: a small sigma on wrong inputs is the silent wrong answer.
    """
    if not chosen.ok:
        return "bad", f"No result: {chosen.method} failed ({chosen.failure})."
    worries = []
    if len(chosen.used_groups) < min(3, n_groups):
        worries.append(f"only {len(chosen.used_groups)} of {n_groups} groups used")
    if residuals:
        med = float(np.median([r.rms_px for r in residuals]))
        if med > RESIDUAL_WARN_PX:
            worries.append(f"median residual {med:.2f} px")
    # The median over the other methods: one weak solver (cm's single group, an OpenCV
    # method that struggles with pure rotations) does not move it.
    others = [oc for oc in outcomes if oc.ok and oc is not chosen and oc.method != "cm"]
    spread_deg = float(np.median([np.degrees(rotation_error_rad(oc.X[:3, :3], chosen.X[:3, :3]))
                                  for oc in others])) if others else 0.0
    spread_mm = float(np.median([np.linalg.norm(oc.X[:3, 3] - chosen.X[:3, 3])
                                 for oc in others])) if others else 0.0
    own_sigma = chosen.sigma_rotation_deg is not None and chosen.sigma_translation_mm is not None
    if own_sigma:
        sr = float(np.max(chosen.sigma_rotation_deg))
        st = float(np.max(chosen.sigma_translation_mm))
        if sr > SIGMA_WARN_DEG or st > SIGMA_WARN_MM:
            worries.append(f"its own 1 sigma is {sr:.3f} deg / {st:.2f} mm")
    elif spread_deg > SPREAD_WARN_DEG or spread_mm > SPREAD_WARN_MM:
        worries.append(f"it gives no uncertainty of its own, and the other methods differ from "
                       f"it by {spread_deg:.3f} deg / {spread_mm:.1f} mm (median)")
    loo = leave_one_out or {}
    base = chosen.method.removesuffix(" (file)")
    if base in loo and np.isfinite(loo[base].rms_px):
        best = min((r.rms_px, m) for m, r in loo.items() if np.isfinite(r.rms_px))
        if best[1] != base and loo[base].rms_px > HELD_OUT_WARN_RATIO * best[0]:
            worries.append(f"{best[1]} predicts held-out stations better ({best[0]:.3f} px "
                           f"against {loo[base].rms_px:.3f} px)")
    facts = (f"{chosen.method} on {len(chosen.used_groups)} of {n_groups} groups"
             + (f", median residual {np.median([r.rms_px for r in residuals]):.3f} px"
                if residuals else "")
             + (f", 1 sigma {np.max(chosen.sigma_rotation_deg):.3f} deg / "
                f"{np.max(chosen.sigma_translation_mm):.2f} mm" if own_sigma else "")
             + (f", held-out prediction {loo[base].rms_px:.3f} px" if base in loo else ""))
    if X_true is not None:
        err_deg = np.degrees(rotation_error_rad(chosen.X[:3, :3], X_true[:3, :3]))
        err_mm = np.linalg.norm(chosen.X[:3, 3] - X_true[:3, 3])
        facts += f"; against truth {err_deg:.4f} deg, {err_mm:.2f} mm"
    if findings:
        return "bad", f"Do not trust it: {findings[0]} ({facts})."
    if not worries:
        return "ok", f"Trust it: {facts}; the other methods differ from it by " \
                     f"{spread_deg:.3f} deg / {spread_mm:.1f} mm (median)."
    level = "bad" if len(worries) > 1 else "warn"
    return level, f"Use with care: {'; '.join(worries)} ({facts})."
