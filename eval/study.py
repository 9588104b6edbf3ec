"""The distance study: the paper's Table 3 (sec. 2), reproduced numerically in simulation.

The paper shows that the farther the board, the larger the hand-eye error caused by the
platform's angle errors, and that larger rotations shrink it (docs/method.md, "The distance
effect"). Its closed-form error expressions rest on a formal inverse, so this study measures
the effect instead: for boards of 25, 30 and 55 mm squares at 0.4-1.4 m and motions of 5, 10
and 20 deg, many simulated sessions of the capture protocol (7 groups, encoder quantisation,
motion error, corner noise; the corners are drawn directly rather than rendered and detected,
which is hundreds of times faster and keeps the same noise model), solved by bm, lm and refine
(when the pipeline has it). Cells where the board cannot stay in view are marked so.

    mmv study distance -o study.html [--sessions N]
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import rotation_error_rad
from mmv.errors import InputError, MmvError
from mmv.eval import svg
from mmv.eval.pool import process_pool

Array = NDArray[np.float64]

SQUARES_MM = (25.0, 30.0, 55.0)
DISTANCES_MM = (400.0, 500.0, 600.0, 650.0, 700.0, 800.0, 1000.0, 1200.0, 1300.0, 1400.0)
ANGLES_DEG = (5.0, 10.0, 20.0)
STUDY_METHODS = ("bm", "lm", "refine")
# A default that finishes in a few minutes on two cores: the linear methods take milliseconds
# per session, the joint refinement seconds, so refine runs on one session of each cell.
DEFAULT_SESSIONS = 40
DEFAULT_REFINE_SESSIONS = 1

# The paper's measured Table 3 (docs/method.md): square mm, distance mm, theta_B1 deg, theta_B2 deg,
# translation error mm; theta_A = 10.008 deg throughout.
PAPER_TABLE3 = (
    (25.0, 500.0, 10.0683, 10.0026, 1.7157),
    (25.0, 650.0, 10.0355, 10.0026, 2.1081),
    (30.0, 600.0, 9.9695, 10.0683, 2.8914),
    (30.0, 700.0, 9.8363, 10.0355, 6.7729),
    (55.0, 1000.0, 9.9695, 9.9861, 14.5529),
    (55.0, 1300.0, 9.8864, 9.9364, 27.4724),
)
PAPER_ANGLE_DEG = 10.0


@dataclass(frozen=True)
class StudyCell:
    """One point of the grid: board square (mm), distance at the home pose (mm), motion (deg)."""

    square_mm: float
    distance_mm: float
    angle_deg: float


@dataclass(frozen=True)
class MethodErrors:
    """One method's errors against the truth over a cell's sessions.

    ``translation_mm`` and ``rotation_deg`` are (S,) with NaN where the method failed (bm when
    the screening keeps no group); ``attempted`` is how many sessions it was run on.
    """

    method: str
    translation_mm: Array
    rotation_deg: Array
    attempted: int

    @property
    def failures(self) -> int:
        """Sessions where the method gave no result."""
        return int(np.isnan(self.translation_mm).sum())

    def median(self, what: str = "translation_mm") -> float:
        """Median of ``what`` over the sessions with a result; NaN when none has."""
        v = getattr(self, what)
        return float(np.nanmedian(v)) if np.isfinite(v).any() else float("nan")

    def percentile(self, q: float, what: str = "translation_mm") -> float:
        """The ``q``-th percentile of ``what`` over the sessions with a result; NaN when none
        has."""
        v = getattr(self, what)
        return float(np.nanpercentile(v, q)) if np.isfinite(v).any() else float("nan")


@dataclass(frozen=True)
class CellResult:
    """What a cell gave. ``theta_B_deg`` is the median camera angle of each motion of a group,
    ``theta_spread_deg`` the standard deviation of theta_B - theta_A over every motion."""

    cell: StudyCell
    feasible: bool
    reason: str
    sessions: int
    theta_A_deg: float
    theta_B_deg: tuple[float, float]
    theta_spread_deg: float
    methods: tuple[MethodErrors, ...] = field(default=())

    def errors(self, method: str) -> MethodErrors | None:
        """The errors of ``method`` in this cell; None when it was not run."""
        return next((m for m in self.methods if m.method == method), None)


@dataclass(frozen=True)
class DistanceStudy:
    """The whole study and how it was run."""

    cells: tuple[CellResult, ...]
    methods: tuple[str, ...]
    sessions: int
    refine_sessions: int
    groups: int
    corner_noise_px: float
    encoder_resolution_deg: float
    motion_error_deg: float
    seconds: float

    @property
    def n_sessions(self) -> int:
        """Sessions simulated over every cell."""
        return sum(c.sessions for c in self.cells)

    def cell(self, square_mm: float, distance_mm: float, angle_deg: float) -> CellResult | None:
        """The cell of these settings; None when the study has no such cell."""
        return next((c for c in self.cells if c.cell == StudyCell(square_mm, distance_mm,
                                                                 angle_deg)), None)


def available_methods(methods: Sequence[str] = STUDY_METHODS) -> tuple[str, ...]:
    """``methods``, each checked against the registry (an unknown name is an InputError)."""
    from mmv.calibration.methods import method

    return tuple(method(m).name for m in methods)


def _config(cell: StudyCell, seed: int, groups: int, corner_noise_px: float,
            encoder_resolution_deg: float, motion_error_deg: float):
    from mmv.sim.world import SimConfig

    return SimConfig(groups=groups, alpha_deg=cell.angle_deg, beta_deg=cell.angle_deg,
                     distance_mm=cell.distance_mm, square_mm=cell.square_mm,
                     inner_corners=(6, 6), measure_triples=0, poses_only=True,
                     corner_noise_px=corner_noise_px,
                     encoder_resolution_deg=encoder_resolution_deg,
                     motion_error_deg=motion_error_deg, seed=seed)


def run_cell(cell: StudyCell, seeds: Sequence[int], methods: Sequence[str],
             refine_sessions: int, groups: int = 7, corner_noise_px: float = 0.1,
             encoder_resolution_deg: float = 0.036,
             motion_error_deg: float = 0.01) -> CellResult:
    """Every session of one cell, solved by every method (refine on the first few).

    The sessions are corner sessions (:func:`mmv.sim.synthetic.synthesize` with ``corners``):
    the true corners plus noise, then PnP, instead of rendered and detected images.
    """
    from mmv.calibration.handeye import screen_group
    from mmv.sim.synthetic import synthesize

    errors = {m: ([], []) for m in methods}
    attempted = dict.fromkeys(methods, 0)
    dev, theta_a, theta_b = [], [], []
    for i, seed in enumerate(seeds):
        config = _config(cell, seed, groups, corner_noise_px, encoder_resolution_deg,
                         motion_error_deg)
        try:
            synthetic = synthesize(config, corners=True)
        except InputError as e:
            if i == 0:
                return CellResult(cell, False, str(e), 0, float("nan"),
                                  (float("nan"), float("nan")), float("nan"))
            raise
        scene, session = synthetic.scene, synthetic.session()
        for v in (screen_group(g) for g in session.groups):
            theta_a += list(v.theta_A_deg)
            theta_b.append(v.theta_B_deg)
            dev += [b - a for a, b in zip(v.theta_A_deg, v.theta_B_deg)]
        for method in methods:
            if method == "refine" and i >= refine_sessions:
                continue
            attempted[method] += 1
            try:
                res = session.solve(method)
            except MmvError:
                errors[method][0].append(np.nan)
                errors[method][1].append(np.nan)
                continue
            errors[method][0].append(float(np.linalg.norm(res.X[:3, 3] - scene.X[:3, 3])))
            errors[method][1].append(float(np.degrees(
                rotation_error_rad(res.X[:3, :3], scene.X[:3, :3]))))
    med_b = np.median(np.array(theta_b), axis=0)
    return CellResult(
        cell, True, "", len(seeds), float(np.median(theta_a)),
        (float(med_b[0]), float(med_b[1])), float(np.std(dev)),
        tuple(MethodErrors(m, np.array(errors[m][0]), np.array(errors[m][1]), attempted[m])
              for m in methods if attempted[m] > 0))


def _run_cell_job(job: tuple) -> CellResult:
    return run_cell(*job)


def _stderr_progress(done: int, total: int) -> None:
    print(f"\rcells {done}/{total}", end="\n" if done == total else "", file=sys.stderr,
          flush=True)


def distance_study(*, squares_mm: Sequence[float] = SQUARES_MM,
                   distances_mm: Sequence[float] = DISTANCES_MM,
                   angles_deg: Sequence[float] = ANGLES_DEG, sessions: int = DEFAULT_SESSIONS,
                   refine_sessions: int | None = None,
                   methods: Sequence[str] = STUDY_METHODS, groups: int = 7,
                   corner_noise_px: float = 0.1, encoder_resolution_deg: float = 0.036,
                   motion_error_deg: float = 0.01, workers: int = 2, seed: int = 0,
                   progress: Callable[[int, int], None] | None = _stderr_progress
                   ) -> DistanceStudy:
    """Run the grid of cells on ``workers`` processes.

    Parameters
    ----------
    squares_mm, distances_mm, angles_deg : the grid (mm, mm at the home pose, deg per motion).
    sessions : simulated sessions per cell.
    refine_sessions : of those, how many refine also solves; default
        ``min(sessions, DEFAULT_REFINE_SESSIONS)``.
    methods : solved where the pipeline has them (:func:`available_methods`).
    groups, corner_noise_px, encoder_resolution_deg, motion_error_deg : the session model.
    workers : processes; 1 runs in this process.
    seed : the seeds of cell k are ``seed + 100000 k + (0..sessions-1)``.
    progress : callable(done, total) after each cell; None for silence.
    """
    if sessions < 1:
        raise InputError(f"--sessions must be at least 1, got {sessions}")
    methods = available_methods(methods)
    if not methods:
        raise InputError("the distance study needs at least one method")
    refine_sessions = min(sessions, DEFAULT_REFINE_SESSIONS) if refine_sessions is None \
        else min(refine_sessions, sessions)
    cells = [StudyCell(float(s), float(d), float(a)) for s in squares_mm
             for d in distances_mm for a in angles_deg]
    jobs = [(c, [seed + 100000 * k + i for i in range(sessions)], methods, refine_sessions,
             groups, corner_noise_px, encoder_resolution_deg, motion_error_deg)
            for k, c in enumerate(cells)]
    t0 = time.perf_counter()
    results = []
    if workers <= 1:
        for job in jobs:
            results.append(_run_cell_job(job))
            if progress:
                progress(len(results), len(jobs))
    else:
        with process_pool(workers) as pool:
            for r in pool.map(_run_cell_job, jobs):
                results.append(r)
                if progress:
                    progress(len(results), len(jobs))
    return DistanceStudy(tuple(results), methods, sessions, refine_sessions, groups,
                         corner_noise_px, encoder_resolution_deg, motion_error_deg,
                         time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------
# The page

# matplotlib's "-", "--", ":" and "-." as SVG dash arrays.
_METHOD_DASH = {"bm": "", "lm": "6 3", "refine": "1.5 2.5"}
_DASHES = ("", "6 3", "1.5 2.5", "6 2 1.5 2")
_SQUARE_COLOUR = {25.0: "#1f77b4", 30.0: "#2ca02c", 55.0: "#d62728"}
# Paper rows whose star names the square in the legend (one per square).
_PAPER_LABELLED = {(25.0, 500.0), (30.0, 600.0), (55.0, 1000.0)}
PANEL = (240, 250)  # one angle's axes, pixels
MARGINS = (72, 50, 20, 40)  # left, bottom, right, top
GAP = 30


def _plot_errors(study: DistanceStudy, what: str, label: str) -> str:
    """The median error against the distance, one panel per motion angle, log scale, with
    the paper's measured row (stars) beside the 10 deg panel."""
    angles = sorted({c.cell.angle_deg for c in study.cells})
    squares = sorted({c.cell.square_mm for c in study.cells})
    lines: dict[float, list] = {a: [] for a in angles}
    for angle in angles:
        for square in squares:
            cells = sorted((c for c in study.cells if c.feasible and c.cell.square_mm == square
                            and c.cell.angle_deg == angle), key=lambda c: c.cell.distance_mm)
            for method in study.methods:
                pts = [(c.cell.distance_mm / 1000, c.errors(method).median(what)) for c in cells
                       if c.errors(method) is not None]
                pts = [p for p in pts if np.isfinite(p[1]) and p[1] > 0]
                if pts:
                    lines[angle].append((f"{square:g} mm, {method}",
                                         _SQUARE_COLOUR.get(square, "#000"),
                                         _METHOD_DASH.get(method, _DASHES[3]), pts))
    paper = what == "translation_mm" and PAPER_ANGLE_DEG in angles
    stars = [(d / 1000, e, s, (s, d) in _PAPER_LABELLED) for s, d, _, _, e in PAPER_TABLE3
             if paper]
    xs = [p[0] for ls in lines.values() for *_, pts in ls for p in pts] + [s[0] for s in stars]
    ys = [p[1] for ls in lines.values() for *_, pts in ls for p in pts] + [s[1] for s in stars]
    entries = list({e[0]: svg.LegendEntry(e[0], e[1], "line", e[2])
                    for ls in lines.values() for e in ls}.values())
    entries += [svg.LegendEntry(f"paper, {s:g} mm", _SQUARE_COLOUR.get(s, "#000"), "*")
                for _, _, s, named in stars if named]
    width = MARGINS[0] + len(angles) * (PANEL[0] + GAP) + 14 + svg.legend_width(entries)
    if not ys:
        return svg.placeholder(max(width, 400), PANEL[1] + 90, label, "no finite error")
    fig = svg.Figure(width, MARGINS[3] + PANEL[1] + MARGINS[1], f"{label} against distance")
    xt = svg.nice_ticks(min(xs), max(xs), 4)
    yt = svg.log_ticks(min(ys), max(ys))
    for i, angle in enumerate(angles):
        ax = fig.axes((MARGINS[0] + i * (PANEL[0] + GAP), MARGINS[3], *PANEL),
                      (xt[0], xt[-1]), (yt[0], yt[-1]), ylog=True)
        left, top, w, _ = ax.box
        for y in (d * m for d in yt[:-1] for m in range(2, 10)):  # the log scale's minor grid
            fig.add(svg.line(left, float(ax.py(y)), left + w, float(ax.py(y)), "#000", 1,
                             ' stroke-opacity="0.06"'))
        ax.xticks(xt, grid=True)
        ax.yticks(yt, None if i == 0 else [""] * len(yt), grid=True)
        for _, colour, dash, pts in lines[angle]:
            ax.series(*zip(*pts), colour, dash=dash, size=4)
        if angle == PAPER_ANGLE_DEG:
            for d, e, s, _ in stars:
                fig.add(svg.marker(float(ax.px(d)), float(ax.py(e)), "*",
                                   _SQUARE_COLOUR.get(s, "#000"), 13))
        ax.frame()
        ax.title(f"motions of {angle:g} deg")
        ax.xlabel("board distance (m)")
        if i == 0:
            ax.ylabel(label, 52)
    fig.add(svg.legend_column(entries, width - svg.legend_width(entries) - 4, MARGINS[3]))
    return fig.svg()


def _plot_failures(study: DistanceStudy) -> str:
    """The share of sessions whose bm screening kept no group, against the distance."""
    title = "bm: sessions whose screening keeps no group"
    lines = []
    for square in sorted({c.cell.square_mm for c in study.cells}):
        for angle, dash in zip(sorted({c.cell.angle_deg for c in study.cells}), _DASHES):
            cells = sorted((c for c in study.cells if c.feasible and c.cell.square_mm == square
                            and c.cell.angle_deg == angle and c.errors("bm") is not None),
                           key=lambda c: c.cell.distance_mm)
            if cells:
                lines.append((f"{square:g} mm, {angle:g} deg", _SQUARE_COLOUR.get(square, "#000"),
                              dash, [c.cell.distance_mm / 1000 for c in cells],
                              [100 * c.errors("bm").failures / c.errors("bm").attempted
                               for c in cells]))
    if not lines:
        return svg.placeholder(700, 330, title, "no cell ran bm")
    entries = [svg.LegendEntry(name, colour, "line", dash) for name, colour, dash, *_ in lines]
    width = 560 + svg.legend_width(entries) + 20
    fig = svg.Figure(width, 330, title)
    xt = svg.nice_ticks(min(min(ln[3]) for ln in lines), max(max(ln[3]) for ln in lines))
    yt = svg.nice_ticks(0.0, max(max(max(ln[4]) for ln in lines), 1.0))
    ax = fig.axes((MARGINS[0], MARGINS[3], 560 - MARGINS[0] - MARGINS[2],
                   330 - MARGINS[3] - MARGINS[1]), (xt[0], xt[-1]), (yt[0], yt[-1]))
    ax.xticks(xt, grid=True)
    ax.yticks(yt, grid=True)
    for _, colour, dash, x, y in lines:
        ax.series(x, y, colour, dash=dash, size=4)
    ax.frame()
    ax.title(title)
    ax.xlabel("board distance (m)")
    ax.ylabel("sessions (%)")
    fig.add(svg.legend_column(entries, 570, MARGINS[3]))
    return fig.svg()


def render_distance_study(study: DistanceStudy) -> str:
    """The study's HTML page (``templates/study.html.j2``): the paper-layout table, the full
    grid, and the plots."""
    from mmv.eval.pages import Cell, fmt, render_page

    methods = study.methods
    head = ["squares (mm)", "distance (m)", "theta_B1 (deg)", "theta_B2 (deg)"] + \
        [f"dp_m {m} (mm)" for m in methods] + \
        ["paper theta_B1", "paper theta_B2", "paper dp_m (mm)"]
    rows = []
    for s, d, b1, b2, e in PAPER_TABLE3:
        c = study.cell(s, d, PAPER_ANGLE_DEG)
        if c is None or not c.feasible:
            sim = ["-", "-"] + ["-"] * len(methods)
        else:
            sim = [fmt(c.theta_B_deg[0]), fmt(c.theta_B_deg[1])] + \
                [fmt(c.errors(m).median() if c.errors(m) else None, 3) for m in methods]
        rows.append([f"{s:g}", f"{d / 1000:g}"] + sim + [f"{b1:.4f}", f"{b2:.4f}", f"{e:.4f}"])

    full_head = ["squares (mm)", "distance (m)", "motion (deg)", "sessions",
                 "sd theta_B - theta_A (deg)"]
    for m in methods:
        full_head += [f"{m} dp_m (mm)", f"{m} rot (deg)", f"{m} failed"]
    full_rows = []
    for c in study.cells:
        row = [f"{c.cell.square_mm:g}", f"{c.cell.distance_mm / 1000:g}",
               f"{c.cell.angle_deg:g}"]
        if not c.feasible:
            full_rows.append(row + [Cell("board does not stay in view",
                                         colspan=len(full_head) - 3)])
            continue
        row += [c.sessions, fmt(c.theta_spread_deg)]
        for m in methods:
            e = c.errors(m)
            if e is None:
                row += ["-"] * 3
            else:
                row += [fmt(e.median(), 3), fmt(e.median("rotation_deg"), 4),
                        f"{e.failures}/{e.attempted}"]
        full_rows.append(row)
    plots = {"translation": _plot_errors(study, "translation_mm", "translation error dp_m (mm)"),
             "rotation": _plot_errors(study, "rotation_deg", "rotation error (deg)"),
             "failures": _plot_failures(study) if "bm" in methods else None}
    return render_page("study.html.j2", study=study, paper_angle_deg=PAPER_ANGLE_DEG,
                       paper=(head, rows), grid=(full_head, full_rows), plots=plots)
