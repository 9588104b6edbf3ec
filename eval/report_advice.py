"""The report's advice and verdict: what to change in the capture, and whether to trust X.

The rules and their thresholds come from the paper's section 2 and Tables 1 and 3 (docs/method.md,
"The distance effect"); each piece of advice carries the numbers it rests on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import rotation_error_rad
from mmv.calibration.handeye import GroupVerdict
from mmv.dataset import Dataset
from mmv.eval.report_residuals import StationResidual

if TYPE_CHECKING:
    from mmv.eval.report import MethodOutcome

Array = NDArray[np.float64]

# Paper sec. 2 / Table 3: the translation error grows from 1.7 mm at 0.5 m to 27.5 mm at 1.3 m,
# and the paper works at 0.5-0.7 m; beyond that the report says to move the board closer.
FAR_BOARD_MM = 700.0

# The paper's motions are 10 deg, "as large as the image allows"; smaller ones amplify the
# encoder's angle error in X.
SMALL_MOTION_DEG = 10.0

# The paper uses 7 groups; with fewer the least squares has little to average.
FEW_GROUPS = 7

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


@dataclass(frozen=True)
class Advice:
    """One piece of advice: ``level`` is "ok", "warn" or "bad"; ``text`` has the numbers."""

    level: str
    topic: str
    text: str


def _fov_deg(camera: CameraModel) -> tuple[float, float]:
    w, h = camera.image_size
    return (float(np.degrees(2 * np.arctan(w / 2 / camera.K[0, 0]))),
            float(np.degrees(2 * np.arctan(h / 2 / camera.K[1, 1]))))


def advise(dataset: Dataset, camera: CameraModel, verdicts: Sequence[GroupVerdict],
           distance_mm: float, fill: float, residuals: Sequence[StationResidual]) -> list[Advice]:
    """What to change in the capture, from the paper's section 2, with the numbers."""
    out: list[Advice] = []
    cols, rows = dataset.board.inner_corners
    s = dataset.board.square_mm
    # The plate spans the pattern plus a square on each side (the simulator's plate too).
    plate_mm = max(cols + 1, rows + 1) * s
    fov_h, fov_v = _fov_deg(camera) if camera is not None else (np.nan, np.nan)
    if np.isfinite(distance_mm) and camera is not None:
        # Nearest distance at which the plate still fits the shorter field of view with room
        # for the motion: the plate's angular size plus the motion must stay inside the FOV.
        near_mm = plate_mm / 2 / np.tan(np.radians(max(fov_v - SMALL_MOTION_DEG, 5.0)) / 2)
        if distance_mm > FAR_BOARD_MM:
            out.append(Advice(
                "warn" if distance_mm < 1.5 * FAR_BOARD_MM else "bad", "Board distance",
                f"The board is {distance_mm / 1000:.2f} m from the camera. The paper's Table 3 "
                f"measured the hand-eye translation error growing from 1.7 mm at 0.5 m to "
                f"27.5 mm at 1.3 m: the platform's angle errors move the camera by an amount "
                f"that grows with distance. Move the board closer, to about "
                f"{max(near_mm, 400.0) / 1000:.2f}-{FAR_BOARD_MM / 1000:.1f} m (the nearest "
                f"at which this {plate_mm:.0f} mm plate still fits the {fov_v:.0f} deg "
                f"vertical field of view with a {SMALL_MOTION_DEG:.0f} deg motion), or use a "
                f"smaller board close up."))
        else:
            out.append(Advice("ok", "Board distance",
                              f"The board is {distance_mm / 1000:.2f} m from the camera, "
                              f"within the paper's 0.5-0.7 m working range."))
    if np.isfinite(fill) and fill < SMALL_FILL:
        out.append(Advice("warn", "Board size in the image",
                          f"The board's corners span {100 * fill:.0f}% of the image width; "
                          f"bring it closer or use larger squares so it fills more of the "
                          f"image (PnP, and so every camera motion B, gets more accurate)."))
    angles = [a for v in verdicts for a in v.theta_A_deg]
    if angles:
        smallest = float(min(angles))
        board_deg = float(np.degrees(2 * np.arctan(plate_mm / 2 / distance_mm))) \
            if np.isfinite(distance_mm) else float("nan")
        room = fov_v - board_deg
        if smallest < SMALL_MOTION_DEG - 0.05:
            room_text = (f"; with the plate covering {board_deg:.0f} deg of the "
                         f"{fov_v:.0f} deg vertical field of view there is room for about "
                         f"{max(room, 0):.0f} deg" if np.isfinite(room) else "")
            out.append(Advice(
                "warn", "Motion angles",
                f"The smallest end motion turns {smallest:.3f} deg. The paper shows the "
                f"hand-eye error falls as the rotation angle grows; make the pitch and yaw "
                f"steps as large as the image allows (the paper uses 10 deg){room_text}."))
        else:
            out.append(Advice("ok", "Motion angles",
                              f"The end motions turn {smallest:.3f}-{max(angles):.3f} deg, at "
                              f"least the paper's 10 deg."))
    kept = sum(v.kept for v in verdicts)
    n = len(verdicts)
    group_notes = []
    if n < FEW_GROUPS:
        group_notes.append(f"The dataset has {n} groups; the paper captures {FEW_GROUPS}: "
                           f"capture {FEW_GROUPS - n} more from other start poses.")
    if kept < min(3, n):
        group_notes.append(f"Only {kept} of {n} groups pass the paper's screening (theta_B "
                           f"within theta_A +- {2 * dataset.precision_deg:.3f} deg), so bm "
                           f"rests on few groups; lm and refine use them all.")
    if group_notes:
        out.append(Advice("warn", "Groups", " ".join(group_notes)))
    else:
        out.append(Advice("ok", "Groups", f"{kept} of {n} groups pass the screening."))
    if residuals:
        worst = max(residuals, key=lambda r: r.rms_px)
        if worst.rms_px > RESIDUAL_WARN_PX:
            out.append(Advice(
                "warn", "Residuals",
                f"Group {worst.group} station {worst.station} is predicted {worst.rms_px:.2f} "
                f"px RMS from its encoder reading (limit {RESIDUAL_WARN_PX:g} px): check that "
                f"station for a slip between encoder and camera or a blurred image, and "
                f"recapture its group."))
    return out


def verdict(chosen: MethodOutcome, outcomes: Sequence[MethodOutcome],
            residuals: Sequence[StationResidual], X_true: Array | None,
            n_groups: int, leave_one_out: dict | None = None) -> tuple[str, str]:
    """("ok"|"warn"|"bad", one line) on the chosen result.

    It rests on the chosen result's own evidence: its 1 sigma when the method gives one, the
    residuals predicted from the encoders, and, on end-pose datasets, how well it predicts
    held-out stations against the best method. How far the other methods lie from it only
    counts when the method has no uncertainty of its own: a correct refine is not made
    doubtful by a paper method that is a degree off.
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
    if not worries:
        return "ok", f"Trust it: {facts}; the other methods differ from it by " \
                     f"{spread_deg:.3f} deg / {spread_mm:.1f} mm (median)."
    level = "bad" if len(worries) > 1 else "warn"
    return level, f"Use with care: {'; '.join(worries)} ({facts})."
