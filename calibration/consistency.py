"""Whether the robot's motions and the camera's agree, and which plausible mistake would make
them disagree (docs/method.md, "Plausible mistakes").

For any two stations the end motion A and the camera motion B satisfy ``A X = X B``, so their
rotation angles and their screw pitches (the translation along the rotation axis) are equal
whatever X is (:func:`mmv.calibration.orientation.motion_screws`). A mistake in the inputs
breaks that in its own way, before any solver runs:

- poses in mm read as metres (or the reverse) scale every end pitch by 1000 (or 1/1000);
- a square size or focal length k times off scales every camera pitch by k (PnP distances
  scale with the square; with the focal length, nearly so);
- rotations transposed in the pose file change the end pitches without a pattern.

So the agreement is measured as given and, where it fails, again under each mistake's
correction: the correction that makes the motions agree names the mistake. The scale of the
camera's pitches against the end's is estimated by their median ratio. A pan/tilt unit's
motions are pure rotations (no pitch): there the scale cannot be seen, and a square size
error only scales X's translation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import invert
from mmv.calibration.orientation import MIN_PITCH_ANGLE_DEG, motion_screws
from mmv.calibration.results import JointMisfit

Array = NDArray[np.float64]

# Fewer turning motions than this say too little to diagnose anything.
MIN_MOTIONS = 5
# The motions agree when at least this share of them is within the tolerances.
AGREEING_SHARE = 0.5
DISAGREE = "the camera's motions disagree with the robot's"
# A correction names the mistake when this share of the motions agrees under it.
CORRECTED_SHARE = 0.8
# The camera's pitches are compared with the end's where both turn and the camera's pitch is
# at least this many pitch tolerances (a smaller one is mostly PnP noise).
MIN_PITCH_TOLERANCES = 3.0
# A scale off 1 by more than this (and four times its own spread) is reported: 2% is a
# 0.5 mm error on a 25 mm square, more than a printed board's.
SCALE_TOLERANCE = 0.02
SCALE_SPREADS = 4.0


@dataclass(frozen=True)
class MotionAgreement:
    """How the camera's motions agree with the end's over every pair of stations.

    Attributes
    ----------
    motions : pairs of stations compared (both motions turning by MIN_PITCH_ANGLE_DEG).
    agreeing : of those, pairs within the angle and pitch tolerances (best corner order).
    angles_agreeing : pairs within the angle tolerance alone (a scale error leaves those).
    scale : median of camera pitch over end pitch (None: too few pitched motions).
    scale_spread : the median's spread (1.4826 MAD over the square root of the count).
    pitched : motions the scale was estimated from.
    """

    motions: int
    agreeing: int
    angles_agreeing: int
    scale: float | None
    scale_spread: float | None
    pitched: int

    @property
    def share(self) -> float:
        """The share of the motions that agree (1 with none compared)."""
        return self.agreeing / self.motions if self.motions else 1.0


def motion_agreement(T_view: Sequence[Array], candidates: Sequence[Sequence[Array]],
                     angle_tolerance_deg: float, pitch_tolerance_mm: float) -> MotionAgreement:
    """The agreement of every pair of stations' motions, each at its best corner orders.

    Parameters
    ----------
    T_view : per station (4, 4) the view pose (``Dataset.view_pose``).
    candidates : per station its (4, 4) ``T_cam_board`` candidates (one unless the board is
        symmetric); stations without any are left out.
    angle_tolerance_deg, pitch_tolerance_mm : how far a camera motion's angle and pitch may
        be from the end motion's.
    """
    keep = [i for i, c in enumerate(candidates) if len(c)]
    if len(keep) < 2:
        return MotionAgreement(0, 0, 0, None, None, 0)
    views = [T_view[i] for i in keep]
    cands = [candidates[i] for i in keep]
    angle_A, pitch_A, angle_B, pitch_B, exists = motion_screws(views, cands)
    n = len(keep)
    real = exists[:, :, None, None] & exists[None, None, :, :]
    d_angle = np.where(real, np.abs(angle_B - angle_A[:, None, :, None]), np.inf)
    d_pitch = np.abs(pitch_B - pitch_A[:, None, :, None])
    score = np.maximum(d_angle / np.radians(angle_tolerance_deg), d_pitch / pitch_tolerance_mm)
    min_angle = np.radians(MIN_PITCH_ANGLE_DEG)
    motions = agreeing = angles_agreeing = 0
    ratios = []
    for i in range(n):
        for j in range(i + 1, n):
            if angle_A[i, j] < min_angle:
                continue
            motions += 1
            s = score[i, :, j, :]
            agreeing += bool(np.min(s) <= 1.0)
            angles_agreeing += bool(np.min(d_angle[i, :, j, :]) <=
                                    np.radians(angle_tolerance_deg))
            # The scale at the orders whose angles agree best: angles do not scale.
            a, b = np.unravel_index(np.argmin(d_angle[i, :, j, :]), s.shape)
            pB, pA = pitch_B[i, a, j, b], pitch_A[i, j]
            if abs(pB) >= MIN_PITCH_TOLERANCES * pitch_tolerance_mm and abs(pA) > 0:
                ratios.append(pB / pA)
    if len(ratios) < MIN_MOTIONS:
        return MotionAgreement(motions, agreeing, angles_agreeing, None, None, len(ratios))
    r = np.asarray(ratios)
    scale = float(np.median(r))
    spread = float(1.4826 * np.median(np.abs(r - scale)) / np.sqrt(r.size))
    return MotionAgreement(motions, agreeing, angles_agreeing, scale, spread, int(r.size))


def _scaled(k: float) -> Callable[[Array], Array]:
    def f(T: Array) -> Array:
        out = T.copy()
        out[:3, 3] *= k
        return out
    return f


def _transposed(T: Array) -> Array:
    out = T.copy()
    out[:3, :3] = T[:3, :3].T
    return out


# Each plausible mistake in the poses, as the correction that would undo it, and its words.
CORRECTIONS: tuple[tuple[str, Callable[[Array], Array]], ...] = (
    ("the poses' translations are in mm but were read as metres: import them with "
     "--units mm", _scaled(1e-3)),
    ("the poses' translations are in metres but were read as mm: import them with "
     "--units m", _scaled(1e3)),
    ("the rotations are transposed in the pose file (columns written as rows): check the "
     "layout of R (--pose-layout)", _transposed),
)
# Not among them: inverted poses (T_end_base for T_base_end, or the other setup). A pair's
# end motion then becomes a conjugate of its inverse, with the same angle and pitch, so the
# invariants cannot see it; the solve's board check does (calibration.checks).


def diagnose_motions(T_view: Sequence[Array], candidates: Sequence[Sequence[Array]],
                     angle_tolerance_deg: float, pitch_tolerance_mm: float,
                     inverted_readings: bool = False) -> list[str]:
    """What the motions say is wrong with the inputs, one sentence each; empty when they
    agree (or are too few to tell).

    Where the motions disagree, each of :data:`CORRECTIONS` is tried on the readings (the
    view poses, or their inverses where ``inverted_readings``: eye-to-hand, the view is
    ``inv(T_base_end)``, and a mistake is in ``T_base_end`` as read); one that makes them
    agree is named. Where they agree, a camera/end pitch scale away from 1 names the unit,
    the square size or the focal length.
    """
    T_view = _subsample(T_view)
    candidates = _subsample(candidates)
    given = motion_agreement(T_view, candidates, angle_tolerance_deg, pitch_tolerance_mm)
    if given.motions < MIN_MOTIONS:
        return []
    if given.share < AGREEING_SHARE:
        head = (f"{DISAGREE}: {given.agreeing} of "
                f"{given.motions} pairs of stations agree in rotation angle and screw pitch")
        for words, correct in CORRECTIONS:
            if inverted_readings:
                views = [invert(correct(invert(np.asarray(T, float)))) for T in T_view]
            else:
                views = [correct(np.asarray(T, float)) for T in T_view]
            fixed = motion_agreement(views, candidates, angle_tolerance_deg,
                                     pitch_tolerance_mm)
            if fixed.share >= CORRECTED_SHARE:
                return [f"{head}, {fixed.agreeing} with the correction for this mistake: "
                        f"{words}"]
        # Angles that agree and pitches off by one factor: a scale, not a pairing.
        if given.angles_agreeing >= CORRECTED_SHARE * given.motions:
            scale = _scale_finding(given)
            if scale:
                return scale
        return [f"{head}: check the intrinsics (another camera's, or a focal length off, turn "
                "every camera motion), that each image is paired with its own pose, and that "
                "the poses are the end's in the robot base"]
    return _scale_finding(given)


# Every pair of stations is compared (O(n^2), and (n k)^2 camera motions for a symmetric
# board): beyond this many stations an evenly spaced subset says the same.
MAX_STATIONS = 150


def _subsample(items: Sequence) -> Sequence:
    if len(items) <= MAX_STATIONS:
        return items
    keep = np.linspace(0, len(items) - 1, MAX_STATIONS).round().astype(int)
    return [items[i] for i in keep]


def disagreement(finding: str) -> bool:
    """Whether a finding of :func:`diagnose_motions` is that the motions disagree (which can
    explain a solver's refusal), not a scale they agree under."""
    return finding.startswith(DISAGREE)


def _scale_finding(m: MotionAgreement) -> list[str]:
    if m.scale is None or m.scale_spread is None:
        return []
    k = m.scale
    if abs(k - 1) <= max(SCALE_TOLERANCE, SCALE_SPREADS * m.scale_spread):
        return []
    what = (f"the camera moves {k:.3g}x as far along each rotation axis as the robot's poses "
            f"say (screw pitches over {m.pitched} motions)")
    if k <= 0:
        return [f"{what}: a camera moving against the robot's direction is no scale, the "
                "poses or the images are not what they seem: check that each image is "
                "paired with its own pose and the poses' layout"]
    # k is the camera's pitch over the end's: poses in mm read as metres make the end's
    # 1000x long, so k is near 1/1000; metres read as mm, near 1000.
    if 1 / 3000 < k < 1 / 300:
        return [f"{what}: the poses are in mm but were read as metres? import them with "
                "--units mm"]
    if 300 < k < 3000:
        return [f"{what}: the poses are in metres but were read as mm? import them with "
                "--units m"]
    if 7 < k < 14 or 1 / 14 < k < 1 / 7:
        return [f"{what}: the declared square is about {k:.3g}x the board's real one "
                "(--square-mm 10x off?)"]
    return [f"{what}: the board's square size (--square-mm) or the focal length is "
            f"{abs(k - 1):.0%} off (each scales the camera's distances by as much)"]


# A camera whose optical axis is further than this from the end's z (which looks at the board
# at the home pose, docs/conventions.md) looks backwards.
BACKWARDS_DEG = 90.0


def diagnose_pan_tilt_hand_eye(X: Array) -> list[str]:
    """What a pan/tilt unit's X (4, 4) says about its encoders' signs.

    ``Rot_y(yaw) Rot_x(-pitch) = Rot_y(pi) Rot_y(yaw) Rot_x(pitch) Rot_y(pi)^T``: a pitch (or
    yaw) encoder that counts the other way explains the same images exactly, with X and the
    board turned by half a turn about the yaw axis. No residual can tell them apart; a camera
    that then looks backwards is the trace.
    """
    axis = np.asarray(X, float)[:3, 2]
    angle = float(np.degrees(np.arccos(np.clip(axis[2] / np.linalg.norm(axis), -1.0, 1.0))))
    if angle <= BACKWARDS_DEG:
        return []
    return [f"X has the camera looking backwards ({angle:.0f} deg from the end's z axis): a "
            "pitch or yaw encoder that counts the other way gives exactly this X from the "
            "same images (no residual tells them apart); unless the camera really looks "
            "backwards at the home pose, check the encoders' signs"]


# A joint misfit is said when it is both unlikely under the ideal head (p below this) and
# large (the corrections' variance this many times what the encoders allow): on many
# stations a chi-square test alone flags deviations far below any effect on X.
JOINT_MISFIT_P = 1e-3
JOINT_MISFIT_RATIO = 1.5


def joint_misfit_finding(misfit: JointMisfit | None) -> str | None:
    """What a refinement's joint corrections say of the head, or None when the ideal head
    explains them (:class:`~mmv.calibration.results.JointMisfit`)."""
    if misfit is None or misfit.p >= JOINT_MISFIT_P or misfit.ratio < JOINT_MISFIT_RATIO:
        return None
    return (f"the ideal pan/tilt head does not explain these stations: refine corrects the "
            f"joint readings by {misfit.ratio:.1f}x the variance their encoders allow "
            f"(chi-square p = {misfit.p:.1g} on {misfit.dof:.0f} degrees of freedom). The "
            "head's axes may miss each other or be off square, an encoder's scale be off, or "
            "its gears have backlash; X then absorbs part of that, and its sigma is too small")
