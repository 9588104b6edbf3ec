"""Board corner detection with physical corner ids and checked detections.

Corner ``i`` of every view must be the same board point (docs/formats.md, "Boards"). OpenCV's
chessboard detectors return a grid that may start at any of the board's corners, so the
order is fixed here from the board itself, not from the image axes:

- handedness: a board seen from its front shows its rows and columns turning the way the
  image's u and v do, so a mirrored grid is flipped back;
- colour: corner 0 is the inner corner whose diagonal squares (the outer one and the first
  inner one) are black. A chessboard with one odd and one even count has corner squares of
  both colours, so this leaves one order; a symmetric board (two even counts, two odd counts,
  or square) keeps two or four, returned as ``alternatives`` for the motions to decide
  (:mod:`mmv.calibration.orientation`).

A detection is accepted only when it is self-consistent: its squares alternate in colour,
including the ring of squares just outside the grid (a grid shifted onto the board's edge
fails here), and the saddle-point or sector-based corners agree with the classic detector's
where both ran. The default detector, "saddle", finds the board with the classic detector
(at half the resolution when its squares are large enough) and refines those corners to the
saddle points of the smoothed image (:func:`refine_saddle`); the same refinement starts from
corners predicted by the motion (:func:`detect_predicted`). A failed check falls through to
the next search: the sector-based one ("sb") in a window found by the classic detector, then
over the whole image (``CALIB_CB_EXHAUSTIVE``), then the classic detector with
``cornerSubPix``. ChArUco boards carry their ids in their markers
(``cv2.aruco.CharucoDetector``) and may be partly hidden.
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board, opencv_charuco_board
from mmv.errors import InputError

Array = NDArray[np.float64]
Ids = NDArray[np.int64]

DETECTORS = ("sb", "classic", "saddle")
# The default: as accurate as "sb" or more (bench_calibrate: 0.034 against 0.040 px RMS) at a
# sixth of its time, and falling back to "sb"'s searches where its checks fail.
DEFAULT_DETECTOR = "saddle"
# A square's grey level must differ from the other colour's by this much (of 255) for the
# pattern to be read at all.
MIN_CONTRAST = 12.0
# Share of the squares just outside the grid, per side, that may disagree with the
# chessboard's colours (glare, a frame): a grid shifted onto the edge gets about half wrong.
RING_MISMATCH_SHARE = 0.25
# ... and of the squares inside it.
INNER_MISMATCH_SHARE = 0.1
# A ChArUco view needs this many corners, spanning at least two rows and two columns.
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class CornerDetection:
    """The result of looking for the board in one image.

    Attributes
    ----------
    found : whether the board was found (and passed the checks).
    q_px : (M, 2) corners, pixels, in ascending id order; None when not found.
    ids : (M,) board corner ids of ``q_px`` (all ids for a chessboard); None when not found.
    reason : why not found ("" when found).
    detector : which search found it ("saddle", "sb-window", "sb-exhaustive", "classic",
        "charuco", "predicted").
    alternatives : for a symmetric chessboard, the other id assignments of the same corners
        that the pattern allows (each (M,) ids for the rows of ``q_px``); empty when the
        pattern fixes the order.
    rejected : what each earlier search found and why it was not used.
    """

    found: bool
    q_px: Array | None
    ids: Ids | None = None
    reason: str = ""
    detector: str = ""
    alternatives: tuple[Ids, ...] = field(default=())
    rejected: tuple[str, ...] = field(default=())


def not_found(reason: str, rejected: tuple[str, ...] = ()) -> CornerDetection:
    """A detection that found no board, with why (and what the checks refused on the way)."""
    return CornerDetection(False, None, None, reason, rejected=rejected)


def grid_symmetries(inner_corners: tuple[int, int]) -> list[Ids]:
    """Index permutations that map a row-major grid onto itself (4, or 8 for square grids)."""
    cols, rows = inner_corners
    idx = np.arange(cols * rows).reshape(rows, cols)
    grids = [idx, idx[:, ::-1], idx[::-1, :], idx[::-1, ::-1]]
    if cols == rows:
        grids += [g.T for g in grids]
    return [g.ravel() for g in grids]


def _turns(grid: NDArray, square: bool) -> list[NDArray]:
    """A 2-D array turned in its plane: by 0 and 180 deg, and also 90 and 270 if ``square``."""
    if square:
        return [np.rot90(grid, k) for k in range(4)]
    return [grid, grid[::-1, ::-1]]


def rotations(inner_corners: tuple[int, int]) -> list[Ids]:
    """The grid's in-plane turns as index permutations: 0 and 180 deg (and 90, 270 if square).

    Row ``k`` of ``q[perm]`` is the corner that becomes corner ``k`` after the turn.
    """
    cols, rows = inner_corners
    idx = np.arange(cols * rows).reshape(rows, cols)
    return [g.ravel() for g in _turns(idx, cols == rows)]


def _pad_grid(g: Array) -> Array:
    """(R+2, C+2, 2): the grid extended by one corner on every side, linearly."""
    g = np.concatenate([2 * g[:1] - g[1:2], g, 2 * g[-1:] - g[-2:-1]], axis=0)
    return np.concatenate([2 * g[:, :1] - g[:, 1:2], g, 2 * g[:, -1:] - g[:, -2:-1]], axis=1)


def _sample(grey: Array, q: Array) -> Array:
    """Bilinear grey levels at (..., 2) pixel positions; NaN outside the image."""
    h, w = grey.shape
    u, v = q[..., 0], q[..., 1]
    inside = (u >= 0) & (v >= 0) & (u <= w - 1) & (v <= h - 1)
    uc, vc = np.clip(u, 0, w - 1.001), np.clip(v, 0, h - 1.001)
    iu, iv = np.floor(uc).astype(int), np.floor(vc).astype(int)
    au, av = uc - iu, vc - iv
    val = (grey[iv, iu] * (1 - au) + grey[iv, iu + 1] * au) * (1 - av) + \
        (grey[iv + 1, iu] * (1 - au) + grey[iv + 1, iu + 1] * au) * av
    return np.where(inside, val, np.nan)


def square_levels(grey: NDArray[np.uint8], q_grid: Array) -> Array:
    """(R+1, C+1) mean grey level of each square of the board, NaN where out of the image.

    ``q_grid`` is (R, C, 2) inner corners; square (a, b) lies between corner rows a-1, a and
    corner columns b-1, b, so row 0 and column 0 (and the last ones) are the ring of squares
    just outside the grid. Each square is sampled at its centre and halfway to its corners.
    """
    c = _pad_grid(np.asarray(q_grid, float))
    c00, c01, c10, c11 = c[:-1, :-1], c[:-1, 1:], c[1:, :-1], c[1:, 1:]
    centre = (c00 + c01 + c10 + c11) / 4
    points = [centre] + [(centre + k) / 2 for k in (c00, c01, c10, c11)]
    g = grey.astype(float)
    samples = np.stack([_sample(g, p) for p in points])
    return samples.mean(axis=0)  # NaN where any sample falls outside the image


def check_pattern(levels: Array) -> tuple[str, Array | None]:
    """Whether the squares alternate like a chessboard's; returns (problem, dark mask).

    ``levels`` is (R+1, C+1) from :func:`square_levels`. The dark mask (R+1, C+1) marks the
    squares of the darker parity; the problem is "" when the pattern holds.
    """
    rr, cc = np.indices(levels.shape)
    parity = (rr + cc) % 2
    inner = levels[1:-1, 1:-1]
    inner_par = parity[1:-1, 1:-1]
    ok = ~np.isnan(inner)
    if not ok.any() or not (inner_par[ok] == 0).any() or not (inner_par[ok] == 1).any():
        return "the board's squares are outside the image", None
    m0, m1 = inner[ok & (inner_par == 0)].mean(), inner[ok & (inner_par == 1)].mean()
    if abs(m0 - m1) < MIN_CONTRAST:
        return (f"the squares do not alternate in colour (contrast {abs(m0 - m1):.0f} grey "
                "levels)"), None
    dark_parity = 0 if m0 < m1 else 1
    expected_dark = parity == dark_parity
    is_dark = levels < (m0 + m1) / 2
    known = ~np.isnan(levels)
    wrong = known & (is_dark != expected_dark)
    inner_wrong = wrong[1:-1, 1:-1].sum() / max(ok.sum(), 1)
    if inner_wrong > INNER_MISMATCH_SHARE:
        return f"{100 * inner_wrong:.0f}% of the squares inside the grid have the wrong colour", \
            None
    sides: dict[str, tuple[int | slice, int | slice]] = {
             "first row": (0, slice(None)), "last row": (-1, slice(None)),
             "first column": (slice(None), 0), "last column": (slice(None), -1)}
    for name, where in sides.items():
        n = known[where].sum()
        if n and wrong[where].sum() / n > RING_MISMATCH_SHARE:
            return (f"the squares beyond the grid's {name} are not the board's (the grid is "
                    "shifted onto the board's edge, or the board is larger than given)"), None
    return "", expected_dark


def _handed(g: Array) -> bool:
    """Whether a (R, C, 2) grid's rows and columns turn like the image's u and v."""
    along_row = (g[:, -1] - g[:, 0]).sum(axis=0)
    along_col = (g[-1, :] - g[0, :]).sum(axis=0)
    return float(along_row[0] * along_col[1] - along_row[1] * along_col[0]) > 0


def orient_chessboard(grey: NDArray[np.uint8], q_px: Array,
                      inner_corners: tuple[int, int]) -> tuple[str, Array | None,
                                                                tuple[Ids, ...]]:
    """Put a detected chessboard grid into physical order and check its pattern.

    Parameters
    ----------
    grey : (H, W) 8-bit image.
    q_px : (N, 2) corners in any of the grid's row-major orders (as OpenCV returns them).
    inner_corners : (cols, rows).

    Returns
    -------
    (problem, q, alternatives): ``problem`` is "" when the grid is the board's; ``q`` is (N, 2)
    in corner-id order; ``alternatives`` the other id assignments of ``q``'s rows the pattern
    allows (symmetric boards).
    """
    cols, rows = inner_corners
    q = np.asarray(q_px, float).reshape(rows, cols, 2)
    if not _handed(q):
        q = q[:, ::-1]
    problem, dark = check_pattern(square_levels(grey, q))
    if problem:
        return problem, None, ()
    assert dark is not None  # a pattern without a problem has its colours
    flat = q.reshape(-1, 2)
    # The squares turn with the corners. Square (1, 1) of a turned grid is its first inner
    # one, diagonal to its corner 0 and of the colour of the outer diagonal square (0, 0).
    keep = [perm for perm, dark_turned in zip(rotations(inner_corners),
                                               _turns(dark, cols == rows))
            if dark_turned[1, 1]]
    if not keep:
        return "no corner of the grid has a black diagonal square", None, ()
    q0 = flat[keep[0]]
    # Alternative k: the row of q0 that is corner j under it is inv(keep[0]) o keep[k].
    inv0 = np.argsort(keep[0])
    alternatives = tuple(np.argsort(inv0[perm]) for perm in keep[1:])
    return "", q0, alternatives


def _square_px(q: Array, inner_corners: tuple[int, int]) -> float:
    cols, rows = inner_corners
    g = q.reshape(rows, cols, 2)
    return float(max(np.median(np.linalg.norm(np.diff(g, axis=0), axis=2)),
                     np.median(np.linalg.norm(np.diff(g, axis=1), axis=2))))


def _agree(q_a: Array, q_b: Array, tolerance_px: float) -> float:
    """The largest distance from a corner of ``q_a`` to the nearest one of ``q_b``, px,
    and inf when two corners of ``q_a`` share a nearest one (a shifted grid)."""
    d = np.linalg.norm(q_a[:, None, :] - q_b[None, :, :], axis=2)
    nearest = d.argmin(axis=1)
    if len(np.unique(nearest)) != len(q_a):
        return float("inf")
    return float(d[np.arange(len(q_a)), nearest].max())


# The saddle-point fit's window, as shares of a square's side in pixels: a half-width of
# 0.22 squares (6 px at 28 px squares) keeps the next corner's edges out, and the smoothing
# (a third of the half-width) makes the intensity a quadratic saddle over it.
SADDLE_HALF_SHARE = 0.22
SADDLE_ITERATIONS = 8
# A corner has converged once its last step is below this, px.
SADDLE_STEP_PX = 1e-3


@dataclass(frozen=True)
class SaddleFit:
    """Corners refined as the saddle points of the smoothed image around them.

    Attributes
    ----------
    q_px : (N, 2) float, px
        The refined corners, in the order given.
    converged : (N,) bool
        Each corner's last step was below ``SADDLE_STEP_PX`` and its fit is a saddle (a
        corner of two edges), not a blob or an edge.
    moved_px : (N,) float, px
        Distance from the starting corner.
    """

    q_px: Array
    converged: NDArray[np.bool_]
    moved_px: Array


def refine_saddle(grey: NDArray[np.uint8], q_px: Array, square_px: float) -> SaddleFit:
    """Refine chessboard corners near ``q_px`` to the saddle points of the smoothed image.

    An ideal chessboard corner (two straight edges crossing) blurred by any point-symmetric
    kernel is point-symmetric about the corner, so the least-squares quadratic
    ``a u^2 + b uv + c v^2 + d u + e v + f`` over a symmetric window centred on it has no
    linear part: the saddle point of the fit, where its gradient vanishes, is the corner (the
    saddle-point refinement of ROCHADE, Placht et al., ECCV 2014). The edges' curvature under
    lens distortion is what biases it, little over a window of a fifth of a square. Each
    iteration resamples the window (Gaussian-weighted, bilinear) at the current estimate,
    fits the quadratic and moves to its saddle point.

    Parameters
    ----------
    grey : (H, W) 8-bit image.
    q_px : (N, 2) float, px
        Starting corners within about a third of the window's half-width of the true ones
        (the classic detector's, or a prediction from the motion).
    square_px : float, px
        The board's square side in the image, which sets the window.
    """
    q = np.array(q_px, dtype=np.float64).reshape(-1, 2)
    r = int(np.clip(round(SADDLE_HALF_SHARE * square_px), 2, 8))
    sigma = max(r / 3, 0.8)
    # Smooth only the part of the image the windows can reach.
    h, w = grey.shape
    pad = r + SADDLE_ITERATIONS + int(3 * sigma) + 2
    u0, v0 = np.maximum(np.floor(q.min(axis=0)).astype(int) - pad, 0)
    u1, v1 = np.minimum(np.ceil(q.max(axis=0)).astype(int) + pad + 1, [w, h])
    if u1 <= u0 or v1 <= v0:
        return SaddleFit(q, np.zeros(len(q), bool), np.zeros(len(q)))
    smooth = cv2.GaussianBlur(grey[v0:v1, u0:u1].astype(np.float32), (0, 0), sigma)
    offsets = np.arange(-r, r + 1, dtype=np.float64)
    du, dv = (a.ravel() for a in np.meshgrid(offsets, offsets))
    A = np.column_stack([du * du, du * dv, dv * dv, du, dv, np.ones_like(du)])
    weight = np.exp(-(du**2 + dv**2) / (2.0 * r * r))
    fit = np.linalg.solve(A.T @ (weight[:, None] * A), (weight[:, None] * A).T)  # (6, n)
    start = q.copy()
    step = np.full(len(q), np.inf)
    saddle = np.zeros(len(q), bool)
    origin = np.array([u0, v0], dtype=np.float64)
    for _ in range(SADDLE_ITERATIONS):
        local = q - origin
        map_u = (local[:, :1] + du[None]).astype(np.float32)
        map_v = (local[:, 1:] + dv[None]).astype(np.float32)
        values = cv2.remap(smooth, map_u, map_v, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        a, b, c, d, e, _ = (values @ fit.T).T
        det = 4 * a * c - b * b
        saddle = det < 0
        safe = np.where(saddle, det, -1.0)
        delta = np.column_stack([(b * e - 2 * c * d) / safe, (b * d - 2 * a * e) / safe])
        # A step longer than a pixel leaves the window's quadratic: take a pixel of it.
        length = np.linalg.norm(delta, axis=1)
        delta *= np.minimum(1.0, 1.0 / np.maximum(length, 1e-300))[:, None]
        delta[~saddle] = 0.0
        q += delta
        step = np.where(saddle, length, np.inf)
        if np.all(step < SADDLE_STEP_PX):
            break
    converged = saddle & (step < SADDLE_STEP_PX)
    return SaddleFit(q, converged, np.linalg.norm(q - start, axis=1))


def _saddle_from_rough(grey: NDArray[np.uint8], size: tuple[int, int],
                       rough: Array) -> Array | None:
    """The classic detector's corners refined by :func:`refine_saddle`; None unless every
    corner converged."""
    fit = refine_saddle(grey, rough, _square_px(rough, size))
    return fit.q_px if fit.converged.all() else None


def detect_predicted(image: NDArray[np.uint8], board: Board, q_predicted_px: Array
                     ) -> CornerDetection:
    """A chessboard's corners refined from a prediction (from the motion) instead of searched.

    Parameters
    ----------
    image : (H, W) grey, BGR or BGRA 8-bit image.
    board : the chessboard :class:`~mmv.calibration.boards.Board`.
    q_predicted_px : (N, 2) float, px
        Every corner, in id order (docs/formats.md, "Boards"), where the motion puts it: from
        another view's board pose, X and the encoders. The prediction fixes the order, so a
        symmetric board has no alternatives here.

    Returns
    -------
    A :class:`CornerDetection` with ``detector`` "predicted", found only when the checks of a
    searched detection hold: every corner converged to a saddle point (:func:`refine_saddle`)
    within the tolerance the sector-based corners must meet against the classic ones, the
    squares alternate as the board's (:func:`check_pattern`), the grid is seen from the
    front, and corner 0's diagonal square is black. Otherwise not found, with the reason:
    the caller searches the whole image instead.
    """
    if board.type != "chessboard":
        return not_found("corner prediction is for chessboards")
    grey = to_grey(image)
    size = (int(board.inner_corners[0]), int(board.inner_corners[1]))
    q0 = np.asarray(q_predicted_px, dtype=float).reshape(-1, 2)
    if q0.shape[0] != board.n_corners or not np.all(np.isfinite(q0)):
        return not_found("the prediction does not give every corner")
    square = _square_px(q0, size)
    h, w = grey.shape
    margin = SADDLE_HALF_SHARE * square + 1
    if np.any(q0 < margin) or np.any(q0 > np.array([w - 1, h - 1]) - margin):
        return not_found("the predicted board reaches the image's edge")
    fit = refine_saddle(grey, q0, square)
    tolerance = max(1.5, 0.15 * square)
    if not fit.converged.all() or fit.moved_px.max() > tolerance:
        return not_found(f"the corners are not within {tolerance:.1f} px of the prediction")
    grid = fit.q_px.reshape(size[1], size[0], 2)
    if not _handed(grid):
        return not_found("the predicted grid is mirrored")
    problem, dark = check_pattern(square_levels(grey, grid))
    if problem:
        return not_found(problem)
    assert dark is not None  # a pattern without a problem has its colours
    if not dark[1, 1]:
        return not_found("corner 0 of the prediction has no black diagonal square")
    return CornerDetection(True, fit.q_px, np.arange(board.n_corners), "", "predicted")


# The saddle detector looks for the board at half the resolution first: a quarter of the
# pixels, half the classic detector's time on the reference platform's images (1.3 against
# 2.7 ms), and its corners, within half a pixel of the full-resolution ones there, are only
# where the fit starts: it converges to the same saddle points (to 1e-3 px). Where that
# fails its checks (the half-resolution grid is wrong at a corner in about 1 view of 60), or
# the squares come out smaller than this, px at full resolution, the search starts again at
# full resolution.
ROUGH_SCALE = 0.5
MIN_HALF_SCALE_SQUARE_PX = 16.0


def _classic_rough(grey: NDArray[np.uint8], size: tuple[int, int],
                   scale: float = 1.0) -> Array | None:
    """The classic detector's corners without refinement, px of ``grey``, searched in
    ``grey`` resized by ``scale``; None if not found. ``CALIB_CB_FAST_CHECK`` doubles its
    time where the board is, but saves seconds on an image without one."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | \
        cv2.CALIB_CB_FAST_CHECK
    small = grey if scale == 1.0 else \
        cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    found, rough = cv2.findChessboardCorners(small, size, flags=flags)
    if not found:
        return None
    q = rough.reshape(-1, 2).astype(float)
    # Pixel centres: pixel i of the resized image covers [i, i + 1) / scale of the original.
    return q if scale == 1.0 else (q + 0.5) / scale - 0.5


def _sb_in_window(grey: NDArray[np.uint8], size: tuple[int, int], rough: Array) -> Array | None:
    """The sector-based detector on a window around the board found by the classic one.

    The classic detector finds the board in milliseconds; the sector-based one, which is the
    more accurate, then only searches the board plus 1.6 squares: five times faster on the
    reference platform's 720x576 images than the whole image, for the same corners.
    """
    pad = int(1.6 * _square_px(rough, size)) + 4
    h, w = grey.shape
    u0, v0 = np.maximum(np.floor(rough.min(axis=0)).astype(int) - pad, 0)
    u1, v1 = np.minimum(np.ceil(rough.max(axis=0)).astype(int) + pad + 1, [w, h])
    window = np.ascontiguousarray(grey[v0:v1, u0:u1])
    found, corners = cv2.findChessboardCornersSB(window, size, flags=cv2.CALIB_CB_ACCURACY)
    return corners.reshape(-1, 2).astype(float) + [u0, v0] if found else None


def _classic_refined(grey: NDArray[np.uint8], size: tuple[int, int]) -> Array | None:
    """``findChessboardCorners`` then ``cornerSubPix`` in a window of two thirds of a square
    (at most OpenCV's calibration sample's 23x23 px): a larger window averages more of the
    two edges through the corner, but must not reach the next corner."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, size, flags=flags)
    if not found:
        return None
    half = int(np.clip(_square_px(corners.reshape(-1, 2), size) / 3, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    corners = cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), criteria)
    return corners.reshape(-1, 2).astype(float)


def _detect_chessboard(grey: NDArray[np.uint8], board: Board, detector: str) -> CornerDetection:
    size = (int(board.inner_corners[0]), int(board.inner_corners[1]))
    if detector == "saddle":
        half = _classic_rough(grey, size, ROUGH_SCALE)
        if half is not None and _square_px(half, size) >= MIN_HALF_SCALE_SQUARE_PX:
            quick, _ = _first_accepted(grey, board, half, [
                ("saddle", lambda: _saddle_from_rough(grey, size, half))])
            if quick is not None:
                return quick
        # The half-resolution grid can be wrong at a corner or two (the fit then fails
        # there, or lands on a neighbour's corner): everything again at full resolution.
    # The classic detector's fast pass places the SB window and checks SB's corners; the
    # classic detector alone needs only its own full search below.
    rough = _classic_rough(grey, size) if detector != "classic" else None
    searches = []
    if detector in ("sb", "saddle"):
        if rough is not None:
            if detector == "saddle":
                searches.append(("saddle", lambda: _saddle_from_rough(grey, size, rough)))
            searches.append(("sb-window", lambda: _sb_in_window(grey, size, rough)))
        searches.append(("sb-exhaustive", lambda: _sb_exhaustive(grey, size)))
    searches.append(("classic", lambda: _classic_refined(grey, size)))
    found, rejected = _first_accepted(grey, board, rough, searches)
    if found is not None:
        return found
    c, r = size
    reason = f"board of {c}x{r} inner corners not found"
    if rejected:
        reason += " (" + "; ".join(rejected) + ")"
    return not_found(reason, tuple(rejected))


def glimpse_chessboard(image: NDArray[np.uint8], board: Board) -> bool:
    """Whether the quickest search sees the board: the classic detector with its fast check
    at half resolution, where "saddle" starts (milliseconds where the board is, a tenth of a
    second where it is not). A screen over a set of images, not a detection: a board it
    misses may still be found by the full searches of :func:`detect_corners`, but one it
    sees in no image of a set is rarely in any (a board declared 5x5 in images of a 6x6
    one, on which every full search fails, at a second an image). A ChArUco board, whose
    one search is quick, is always "seen"."""
    if board.type != "chessboard":
        return True
    size = (int(board.inner_corners[0]), int(board.inner_corners[1]))
    return _classic_rough(to_grey(image), size, ROUGH_SCALE) is not None


def _first_accepted(grey: NDArray[np.uint8], board: Board, rough: Array | None,
                    searches: list[tuple[str, Callable[[], Array | None]]]
                    ) -> tuple[CornerDetection | None, list[str]]:
    """The first of ``searches`` whose corners pass the checks (against the classic
    detector's ``rough`` ones, unless it is the classic search), and why each earlier one
    did not."""
    size = (int(board.inner_corners[0]), int(board.inner_corners[1]))
    rejected: list[str] = []
    for name, search in searches:
        q = search()
        if q is None:
            continue
        if rough is not None and name != "classic":
            tolerance = max(1.5, 0.15 * _square_px(rough, size))
            gap = _agree(q, rough, tolerance)
            if gap > tolerance:
                rejected.append(f"{name}: its corners disagree with the classic detector's "
                                f"(by {gap:.1f} px)" if np.isfinite(gap) else
                                f"{name}: its grid is shifted against the classic detector's")
                continue
        problem, q_ordered, alternatives = orient_chessboard(grey, q, board.inner_corners)
        if problem:
            rejected.append(f"{name}: {problem}")
            continue
        return CornerDetection(True, q_ordered, np.arange(board.n_corners), "", name,
                               alternatives, tuple(rejected)), rejected
    return None, rejected


def _sb_exhaustive(grey: NDArray[np.uint8], size: tuple[int, int]) -> Array | None:
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    found, corners = cv2.findChessboardCornersSB(grey, size, flags=flags)
    return corners.reshape(-1, 2).astype(float) if found else None


def _detect_charuco(grey: NDArray[np.uint8], board: Board) -> CornerDetection:
    detector = cv2.aruco.CharucoDetector(opencv_charuco_board(board))
    corners, ids, _, marker_ids = detector.detectBoard(grey)
    if ids is None or len(ids) == 0:
        seen = 0 if marker_ids is None else len(marker_ids)
        return not_found(f"ChArUco board not found ({seen} markers seen)")
    ids = ids.ravel().astype(np.int64)
    q = corners.reshape(-1, 2).astype(float)
    order = np.argsort(ids)
    ids, q = ids[order], q[order]
    cols = board.inner_corners[0]
    if len(ids) < MIN_CHARUCO_CORNERS or len(np.unique(ids % cols)) < 2 or \
            len(np.unique(ids // cols)) < 2:
        return not_found(f"only {len(ids)} ChArUco corners seen, in a line or fewer than "
                         f"{MIN_CHARUCO_CORNERS}")
    return CornerDetection(True, q, ids, "", "charuco")


def detect_corners(image: NDArray[np.uint8], board: Board | tuple[int, int],
                   detector: str = DEFAULT_DETECTOR) -> CornerDetection:
    """Find the board's corners in an 8-bit image, with their physical ids.

    Parameters
    ----------
    image : (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA 8-bit image.
    board : the :class:`~mmv.calibration.boards.Board`, or a chessboard's (cols, rows).
    detector : for chessboards, "saddle" (the classic corners refined to the saddle points
        of the image, :func:`refine_saddle`, with the sector-based searches behind it when its
        checks fail; the default), "sb" (``cv2.findChessboardCornersSB``, sector-based, with
        its own sub-pixel accuracy, six times "saddle"'s time) or "classic"
        (``cv2.findChessboardCorners`` then ``cv2.cornerSubPix``). ChArUco boards use
        ``cv2.aruco.CharucoDetector``.

    Returns
    -------
    A :class:`CornerDetection`; a board not found is a result, not an error.
    """
    if detector not in DETECTORS:
        raise InputError(f"unknown corner detector {detector!r}; choose from {DETECTORS}")
    if not isinstance(board, Board):
        board = Board((int(board[0]), int(board[1])), 1.0)
    grey = to_grey(image)
    if board.type == "charuco":
        return _detect_charuco(grey, board)
    return _detect_chessboard(grey, board, detector)


def to_grey(image: NDArray) -> NDArray[np.uint8]:
    """An 8-bit grey image from 8-bit grey, BGR or BGRA."""
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise InputError(f"images must be grey, BGR or BGRA, got shape {image.shape}")
