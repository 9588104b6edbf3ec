"""Which way round a symmetric board was seen, from the motions (no hand-eye needed).

A chessboard with two even counts, two odd counts or a square grid looks the same after a half
(or quarter) turn, so its pattern leaves two (or four) corner orders for each view
(:func:`mmv.calibration.corners.orient_chessboard`). The motions decide: for any two stations
i, j the end motion ``A = inv(T_base_end_i) @ T_base_end_j`` and the camera motion
``B = T_cam_board_i @ inv(T_cam_board_j)`` satisfy ``A X = X B``, so their rotation angles
are equal and so are their screw pitches (the translation along the rotation axis,
``k_A . t_A = k_B . t_B``), whatever X is. Under a wrong order at one station, B turns by the
board's symmetry as well and these invariants break.

Each station takes the order under which its motions to the stations already decided agree
(the median over them, so one bad station does not decide another); a station whose best two
orders agree about equally well stays undecided and is refused with the reason, never used
with a guessed order. Conventions: ``docs/conventions.md``.

The motions fix the orders of a session's views relative to one another only: turning every
view's order alike leaves every motion as it was. Views taken later against a calibration
(``mmv measure``) take the order of the calibration's board instead, from the board pose it
predicts in each view (:func:`order_from_prediction`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import rotation_angles, rotvec_from_matrix

Array = NDArray[np.float64]

# A motion's screw pitch is only defined when it turns; below this angle it is left out.
MIN_PITCH_ANGLE_DEG = 5.0
# An order is taken when its motions agree within the tolerance (median score <= 1) and the
# next best order's do not by this factor.
DECISIVE_RATIO = 3.0


@dataclass(frozen=True)
class OrientationChoice:
    """Per station: the index of the chosen corner order (None: refused) and why refused."""

    chosen: tuple[int | None, ...]
    reasons: tuple[str, ...]


def _screw(R: Array, t: Array) -> tuple[Array, Array]:
    """Rotation angles (rad) and screw pitches (mm) of (..., 3, 3), (..., 3) motions."""
    rotvec = rotvec_from_matrix(R)
    angle = np.linalg.norm(rotvec, axis=-1)
    axis = rotvec / np.maximum(angle, 1e-12)[..., None]
    return angle, np.sum(axis * t, axis=-1)


def motion_screws(T_base_end: Sequence[Array], candidates: Sequence[Sequence[Array]]
                  ) -> tuple[Array, Array, Array, Array, NDArray[np.bool_]]:
    """Rotation angles (rad) and screw pitches (mm) of every end motion i -> j and every
    camera motion (i, a) -> (j, b) between candidate board poses, the invariants that
    ``A X = X B`` keeps equal whatever X is.

    Parameters
    ----------
    T_base_end : n (4, 4) view poses (the end's, or its inverse eye-to-hand).
    candidates : per station its (4, 4) ``T_cam_board`` candidates (k at most).

    Returns
    -------
    angle_A, pitch_A : (n, n). angle_B, pitch_B : (n, k, n, k). exists : (n, k), which
    candidates are real (the rest are padding).
    """
    n = len(T_base_end)
    k = max(len(c) for c in candidates)
    E = np.asarray(T_base_end, float)
    C = np.tile(np.eye(4), (n, k, 1, 1))
    exists = np.zeros((n, k), bool)
    for i, cand in enumerate(candidates):
        C[i, :len(cand)] = cand
        exists[i, :len(cand)] = True
    # End motions i -> j and camera motions (i, a) -> (j, b).
    RA = np.einsum("iba,jbc->ijac", E[:, :3, :3], E[:, :3, :3])
    tA = np.einsum("iba,ijb->ija", E[:, :3, :3], E[None, :, :3, 3] - E[:, None, :3, 3])
    angle_A, pitch_A = _screw(RA, tA)
    Rc, tc = C[..., :3, :3], C[..., :3, 3]
    # optimize: through BLAS, a hundred times faster than einsum's own loops for (n k)^2
    # products (the same to 1e-16).
    RB = np.einsum("iaxy,jbzy->iajbxz", Rc, Rc, optimize=True)
    tB = tc[:, :, None, None, :] - np.einsum("iajbxz,jbz->iajbx", RB, tc, optimize=True)
    angle_B, pitch_B = _screw(RB, tB)
    return angle_A, pitch_A, angle_B, pitch_B, exists


def choose_orientations(T_base_end: Sequence[Array], candidates: Sequence[Sequence[Array]],
                        angle_tolerance_deg: float,
                        pitch_tolerance_mm: float) -> OrientationChoice:
    """Choose each station's board order so that camera and end motions agree.

    Parameters
    ----------
    T_base_end : per station (4, 4) end pose (encoders or robot), base.
    candidates : per station the (4, 4) ``T_cam_board`` of each corner order the pattern
        allows; one candidate means the order is known (it anchors the others).
    angle_tolerance_deg : how far a motion's camera angle may be from its end angle.
    pitch_tolerance_mm : the same for the screw pitch.

    Returns
    -------
    An :class:`OrientationChoice`.
    """
    n = len(T_base_end)
    if n != len(candidates):
        raise ValueError("one list of candidates per station")
    if n == 0:
        return OrientationChoice((), ())
    if max(len(c) for c in candidates) == 1:
        return OrientationChoice(tuple(0 for _ in range(n)), tuple("" for _ in range(n)))
    angle_A, pitch_A, angle_B, pitch_B, exists = motion_screws(T_base_end, candidates)
    score = np.abs(angle_B - angle_A[:, None, :, None]) / np.radians(angle_tolerance_deg)
    turning = (np.minimum(angle_B, angle_A[:, None, :, None]) >
               np.radians(MIN_PITCH_ANGLE_DEG))
    pitch_score = np.abs(pitch_B - pitch_A[:, None, :, None]) / pitch_tolerance_mm
    score = np.where(turning, np.maximum(score, pitch_score), score)
    score = np.where(exists[:, :, None, None] & exists[None, None, :, :], score, np.inf)

    anchors = [i for i in range(n) if exists[i].sum() == 1]
    roots = [anchors] if anchors else [[i] for i in range(n)]
    best: tuple[int, float, dict[int, int], np.ndarray] | None = None
    for root in roots:
        labels, costs = _grow({i: 0 for i in root}, score, exists)
        total = float(sum(costs[j, b] for j, b in labels.items() if np.isfinite(costs[j, b])))
        key = (len(labels), -total)
        if best is None or key > best[:2]:
            best = (len(labels), -total, labels, costs)
    assert best is not None
    labels, costs = best[2], best[3]
    chosen: list[int | None] = []
    reasons: list[str] = []
    for j in range(n):
        if j in labels:
            chosen.append(labels[j])
            reasons.append("")
            continue
        order = np.sort(costs[j][exists[j]])
        chosen.append(None)
        reasons.append(_refusal(order, angle_tolerance_deg))
    return OrientationChoice(tuple(chosen), tuple(reasons))


def _grow(labels: dict[int, int], score: Array,
          exists: NDArray[np.bool_]) -> tuple[dict[int, int], Array]:
    """Label every station the decided ones agree on; returns the labels and last costs."""
    n, k = exists.shape
    labels = dict(labels)
    # A station compared with itself is left out of its median; an impossible pair (a
    # missing order) counts as far off, not as missing.
    finite = np.where(np.isinf(score), 1e12, score)
    has_second = exists.sum(axis=1) > 1
    stations = np.arange(n)
    while True:
        done = np.array(sorted(labels))
        lab = np.array([labels[i] for i in done])
        costs = _median_without_self(finite[done, lab], done)
        costs = np.where(exists, np.nan_to_num(costs, nan=np.inf), np.inf)
        # Every undecided station is judged on the costs of this pass, so all at once.
        order = np.argsort(costs, axis=1)
        first = costs[stations, order[:, 0]]
        second = np.where(has_second, costs[stations, order[:, min(1, k - 1)]], np.inf)
        undecided = np.ones(n, bool)
        undecided[done] = False
        take = undecided & (first <= 1.0) & \
            (second > DECISIVE_RATIO * np.maximum(first, 1.0 / DECISIVE_RATIO))
        if not take.any():
            return labels, costs
        labels.update({int(j): int(order[j, 0]) for j in np.flatnonzero(take)})


def _median_without_self(rows: Array, done: NDArray[np.intp]) -> Array:
    """(n, k) median over the decided stations of ``rows`` (|done|, n, k), each station's own
    row and NaN left out, NaN where nothing is left: ``np.nanmedian``'s value at a tenth of
    its cost (it runs once per pass and root, :func:`choose_orientations`)."""
    m, n, k = rows.shape
    left_out = (done[:, None] == np.arange(n)[None, :])[:, :, None] | np.isnan(rows)
    # What is left out sorts last (inf is above every score) and is not counted.
    ordered = np.sort(np.where(left_out, np.inf, rows), axis=0)
    count = m - left_out.sum(axis=0)  # (n, k)
    j, b = np.ogrid[:n, :k]
    middle = (ordered[np.clip((count - 1) // 2, 0, m - 1), j, b] +
              ordered[np.clip(count // 2, 0, m - 1), j, b]) / 2
    return np.where(count > 0, middle, np.nan)


def _refusal(sorted_costs: Array, angle_tolerance_deg: float) -> str:
    if not len(sorted_costs) or not np.isfinite(sorted_costs[0]):
        return ("symmetric board: no other station to compare this view's motions with, so "
                "its corner order is unknown")
    if sorted_costs[0] > 1.0:
        return ("symmetric board: under every corner order the camera motions to the other "
                f"stations disagree with the end motions (best by {sorted_costs[0]:.1f}x the "
                f"tolerance of {angle_tolerance_deg:g} deg); check this station's pose and image")
    return ("symmetric board: two corner orders agree with the end motions about equally well "
            f"({sorted_costs[0]:.2f} and {sorted_costs[1]:.2f} of the tolerance), so its corner "
            "order is unknown; use a board with one odd and one even count, or a ChArUco board")


def board_turns(inner_corners: tuple[int, int]) -> list[NDArray[np.int64]]:
    """The in-plane turns that map a chessboard's pattern onto itself, identity first.

    A half turn does when the counts are both even or both odd, a quarter turn when the grid
    is square with even counts (the corner squares are then all of one colour,
    docs/conventions.md, "Board corners"). Each is a permutation ``perm``: under the turned
    order, corner ``k`` is the corner that had id ``perm[k]`` (``q_turned = q[perm]``).
    """
    cols, rows = inner_corners
    idx = np.arange(cols * rows).reshape(rows, cols)
    turns = [idx]
    if (cols + rows) % 2 == 0:
        turns.append(idx[::-1, ::-1])
    if cols == rows and cols % 2 == 0:
        turns += [np.rot90(idx, 1), np.rot90(idx, 3)]
    return [t.ravel() for t in turns]


# A symmetric board's order is taken from a predicted board pose when the nearest order is
# within this angle of it. The orders are 90 deg (a square grid's) or 180 deg apart, so the
# next is then at least 70 deg off: the choice is unambiguous whenever the prediction is
# better than that, and a prediction worse than 20 deg (a board turned since the
# calibration, an X of another rig) is not one to name corners by.
PREDICTED_ORDER_TOLERANCE_DEG = 20.0


def order_from_prediction(T_cam_board: Sequence[Array],
                          T_cam_board_predicted: Array) -> tuple[int | None, str]:
    """Which of a view's corner orders a predicted board pose picks.

    Parameters
    ----------
    T_cam_board : per order the pattern allows, the (4, 4) board pose it gives (PnP under it).
    T_cam_board_predicted : (4, 4) the board pose predicted in this view (from the
        calibration's board pose, X and the view's reading).

    Returns
    -------
    (index, reason): the order whose board rotation is nearest the prediction's, or None with
    why when even that one is more than ``PREDICTED_ORDER_TOLERANCE_DEG`` off. Rotations
    only: a turn of the board about its centre leaves the centre where it was, so the
    translation cannot tell the orders apart, and the rotation is the part of the
    prediction that a wrong translation of X or of the board does not spoil.
    """
    R = np.asarray(T_cam_board, float)[:, :3, :3]
    R_pred = np.asarray(T_cam_board_predicted, float)[:3, :3]
    angles = np.degrees(rotation_angles(np.swapaxes(R, 1, 2) @ R_pred))
    best = int(np.argmin(angles))
    if angles[best] > PREDICTED_ORDER_TOLERANCE_DEG:
        return None, (f"symmetric board: the board in this view is turned {angles[best]:.0f} "
                      "deg from where the calibration puts it under its nearest corner order "
                      f"(more than {PREDICTED_ORDER_TOLERANCE_DEG:g} deg), so which corner is "
                      "which is unknown; was the board moved since the calibration? Is this "
                      "the calibration of this rig?")
    return best, ""
