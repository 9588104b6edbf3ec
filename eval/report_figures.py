"""The report's figures as inline SVG (:mod:`mmv.eval.svg`), so a page asks nothing of any
network or file and its figures cost string formatting alone: drawn in the one process, when
the page is rendered, in milliseconds.

Every figure keeps what a reader reads off it (axes with ticks and labels, a title, a legend);
one with nothing to draw (no finite value) is a placeholder that says so.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mmv.eval import svg
from mmv.eval.report_data import MeasureOutcome, MotionCheck, StationResidual
from mmv.eval.report_residuals import coverage

Array = NDArray[np.float64]
# Methods drawn in the point-to-plane histogram.
HISTOGRAM_METHODS = 4
# Figure sizes, CSS pixels: a full-width figure, and one of two side by side.
WIDE = (770, 330)
HALF = (560, 460)
# (left, bottom, right, top) pixels between a figure's edges and its axes: room for the tick
# labels and the axis name on the left and below, and for the title above.
MARGINS = (72, 50, 15, 30)
# Category labels slant when there are more than this many.
SLANT_OVER = 12
SLANT_ROOM = 40
# The 3-D view: matplotlib's default azimuth and elevation, degrees.
VIEW_AZIMUTH_DEG, VIEW_ELEVATION_DEG = -60.0, 30.0
# The unit box's edges that carry each axis's ticks in that view: x and y along the bottom
# edges nearest the viewer, z up the left one.
TICK_EDGES = (((0, 0, 0), (1, 0, 0)), ((1, 0, 0), (1, 1, 0)), ((0, 0, 0), (0, 0, 1)))
GREEN, RED, GREY = "#1a7f37", "#c62828", "#666"


def _axes(fig: svg.Figure, margins: tuple[float, float, float, float],
          xlim: tuple[float, float], ylim: tuple[float, float], **kw) -> svg.Axes:
    left, bottom, right, top = margins
    return fig.axes((left, top, fig.width - left - right, fig.height - top - bottom),
                    xlim, ylim, **kw)


def _categories(ax: svg.Axes, labels: Sequence[str], slant: bool) -> None:
    ax.xticks(np.arange(len(labels)), labels, rotate=slant)


def plot_screening(motions: Sequence[MotionCheck], delta_deg: float) -> str:
    """theta_B - theta_A per motion against the +- 2 delta band (paper sec. 3.1); a motion
    without a camera angle (a view not used) keeps its place on the axis, unmarked."""
    title = "Screening: camera angle minus end angle, per motion"
    labels = [f"g{m.group} m{m.stations[1]}" for m in motions]
    points = [(i, m.theta_B_deg - m.theta_A_deg) for i, m in enumerate(motions)
              if np.isfinite(m.theta_B_deg - m.theta_A_deg)]
    if not labels:
        return svg.placeholder(*WIDE, title, "no motion to screen")
    band = 2 * delta_deg
    slant = len(labels) > SLANT_OVER
    fig = svg.Figure(WIDE[0], WIDE[1] + (SLANT_ROOM if slant else 0), title)
    d = [p[1] for p in points]
    ticks = svg.nice_ticks(min([-band, *d]), max([band, *d]))
    margins = (MARGINS[0] + 8, 35 + (SLANT_ROOM if slant else 0), MARGINS[2],
               MARGINS[3] + svg.LEGEND_ROOM)
    ax = _axes(fig, margins, (-0.5, len(labels) - 0.5), (ticks[0], ticks[-1]))
    left, _, w, _ = ax.box
    fig.add(svg.rect(left, float(ax.py(band)), w, float(ax.py(-band) - ax.py(band)),
                     "#cfe8cf"))
    ax.yticks(ticks, grid=True)
    fig.add(svg.line(left, float(ax.py(0)), left + w, float(ax.py(0)), GREY, 0.8))
    for x, dv in points:
        inside = abs(dv) < band
        fig.add(svg.marker(float(ax.px(x)), float(ax.py(dv)), "o" if inside else "x",
                           GREEN if inside else RED))
    ax.frame()
    _categories(ax, labels, slant)
    ax.ylabel("theta_B - theta_A (deg)", 52)
    fig.title(title, ax.box[0] + ax.box[2] / 2)
    ax.legend([svg.LegendEntry(f"+-2 delta = +-{band:.3f} deg", "#cfe8cf"),
               svg.LegendEntry("inside: kept", GREEN, "o"),
               svg.LegendEntry("outside", RED, "x")])
    return fig.svg()


def _view() -> tuple[Array, Array, Array]:
    """Screen right, screen up and towards the viewer, as unit vectors of the unit cube."""
    az, el = np.radians(VIEW_AZIMUTH_DEG), np.radians(VIEW_ELEVATION_DEG)
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
    return right, up, np.cross(right, up)


def plot_board_3d(m, square_mm: float) -> str:
    """Triangulated corners (base frame) with their TLS plane, in a fixed orthographic view
    of the box that holds them (each axis scaled to the box, as matplotlib's 3-D axes do)."""
    title = "Corners in base with the TLS plane"
    p = m.points_base_mm
    d = m.metrics.plane_distance_mm
    ok = np.isfinite(p).all(axis=1) & np.isfinite(d)
    if not ok.any():
        return svg.placeholder(*HALF, title, "no corner triangulated")
    p, d = p[ok], d[ok]
    n, c = m.metrics.plane_normal, m.metrics.plane_point_mm
    u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    su, sv = (p - c) @ u, (p - c) @ v
    plane = np.array([c + a * u + b * v for a, b in (
        (su.min() - square_mm / 2, sv.min() - square_mm / 2),
        (su.max() + square_mm / 2, sv.min() - square_mm / 2),
        (su.max() + square_mm / 2, sv.max() + square_mm / 2),
        (su.min() - square_mm / 2, sv.max() + square_mm / 2))])
    held = np.vstack([p, plane])
    ticks = [svg.nice_ticks(held[:, k].min(), held[:, k].max(), 4) for k in range(3)]
    lo = np.array([t[0] for t in ticks])
    span = np.array([t[-1] - t[0] for t in ticks])
    right, up, toward = _view()
    fig = svg.Figure(*HALF, title)
    cx, cy, scale = 245.0, 245.0, 190.0

    def screen(q: Array) -> tuple[Array, Array]:
        unit = (np.atleast_2d(q) - lo) / span - 0.5
        return cx + scale * unit @ right, cy - scale * unit @ up

    _box(fig, screen, lo, span, ticks, (cx, cy))
    px, py = screen(plane)
    fig.add(f'<polygon points="{" ".join(f"{a:.1f},{b:.1f}" for a, b in zip(px, py))}" '
            'fill="#4c72b0" fill-opacity="0.25"/>')
    lim = float(np.max(np.abs(d))) or 1.0
    sx, sy = screen(p)
    order = np.argsort((p - lo) / span @ toward)  # far ones first, near ones over them
    for i, colour in zip(order, svg.colours(d[order], -lim, lim, svg.COOLWARM)):
        fig.add(f'<circle cx="{sx[i]:.1f}" cy="{sy[i]:.1f}" r="3" fill="{colour}" '
                'stroke="#333" stroke-width="0.4"/>')
    svg.colorbar(fig, (HALF[0] - 85, 90, 14, 260), -lim, lim, svg.COOLWARM, "to plane (mm)")
    fig.title(title)
    return fig.svg()


def _box(fig: svg.Figure, screen, lo: Array, span: Array, ticks: list[Array],
         centre: tuple[float, float]) -> None:
    """The 3-D view's box from ``lo`` to ``lo + span`` (mm; the edges at its far corner
    dashed) and each axis's ``ticks``, labels and name along :data:`TICK_EDGES`, set off
    from the box's ``centre`` pixel; ``screen`` maps (N, 3) mm to pixel columns and rows."""
    cx, cy = centre
    toward = _view()[2]
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    bx, by = screen(lo + corners * span)
    hidden = int(np.argmin((corners - 0.5) @ toward))  # the corner farthest from the viewer
    for a in range(8):
        for b in range(a + 1, 8):
            if np.abs(corners[a] - corners[b]).sum() == 1:
                back = hidden in (a, b)
                fig.add(svg.line(bx[a], by[a], bx[b], by[b], "#bbb" if back else "#888", 0.8,
                                 ' stroke-dasharray="3 3"' if back else ""))
    names = ("x (mm)", "y (mm)", "z (mm)")
    for k, (start, end) in enumerate(TICK_EDGES):
        ex, ey = screen(lo + np.array([start, end], float) * span)
        along = np.array([ex[1] - ex[0], ey[1] - ey[0]]) / np.hypot(ex[1] - ex[0], ey[1] - ey[0])
        # y's edge starts where x's ends: its first label would sit on x's last.
        for t in ticks[k][1:] if k == 1 else ticks[k]:
            q0 = np.array(start, float)
            q0[k] = (t - lo[k]) / span[k]
            x0, y0 = screen(lo + q0 * span)
            out = _outwards(np.array([x0[0] - cx, y0[0] - cy]), along)
            step = float(ticks[k][1] - ticks[k][0])
            fig.add(svg.line(x0[0], y0[0], x0[0] + 5 * out[0], y0[0] + 5 * out[1]),
                    svg.text(x0[0] + 9 * out[0], y0[0] + 9 * out[1],
                             svg.tick_label(t, step), size=svg.SMALL_PX,
                             anchor=_anchor(out), baseline="central"))
        mid = (np.array(start) + np.array(end)) / 2
        x0, y0 = screen(lo + mid * span)
        out = _outwards(np.array([x0[0] - cx, y0[0] - cy]), along)
        fig.add(svg.text(x0[0] + 42 * out[0], y0[0] + 42 * out[1], names[k],
                         anchor=_anchor(out), baseline="central"))


def _outwards(radial: Array, along: Array) -> Array:
    """The unit screen direction away from the box's centre and square to its edge
    (``along``, unit), where an edge's tick labels go."""
    out = radial - (radial @ along) * along
    return out / (np.linalg.norm(out) or 1.0)


def _anchor(out: Array) -> str:
    """The text anchor of a label set off from its point in the screen direction ``out``."""
    return "end" if out[0] < -0.5 else "start" if out[0] > 0.5 else "middle"


def _steps(edges: Array, counts: Array) -> tuple[Array, Array]:
    """A histogram's outline: x and y of the step line from the first edge to the last."""
    return np.repeat(edges, 2), np.concatenate([[0.0], np.repeat(counts, 2), [0.0]])


def plot_plane_histogram(by_method: dict[str, Array]) -> str:
    """Histogram of signed point-to-plane distances, per method."""
    title = "Point-to-plane distances"
    finite = {k: np.asarray(v, float)[np.isfinite(v)] for k, v in by_method.items()}
    finite = {k: v for k, v in finite.items() if v.size}
    if not finite:
        return svg.placeholder(*HALF[:1], 350, title, "no finite distance")
    allv = np.concatenate(list(finite.values()))
    edges = np.linspace(allv.min(), allv.max(), 21) if np.ptp(allv) > 0 else \
        np.linspace(allv[0] - 0.5, allv[0] + 0.5, 11)
    counts = {k: np.histogram(v, edges)[0].astype(float) for k, v in finite.items()}
    fig = svg.Figure(HALF[0], 350, title)
    xt = svg.nice_ticks(edges[0], edges[-1])
    yt = svg.nice_ticks(0, max(float(c.max()) for c in counts.values()))
    ax = _axes(fig, (*MARGINS[:3], MARGINS[3] + svg.LEGEND_ROOM), (xt[0], xt[-1]),
               (0.0, yt[-1]))
    entries = []
    for i, (method, cnt) in enumerate(counts.items()):
        colour = svg.CYCLE[i % len(svg.CYCLE)]
        x, y = _steps(edges, cnt)
        if i == 0:
            pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(ax.px(x), ax.py(y)))
            fig.add(f'<polygon points="{pts}" fill="{colour}" fill-opacity="0.5" '
                    f'stroke="{colour}" stroke-width="1.5"/>')
        else:
            fig.add(svg.polyline(ax.px(x), ax.py(y), colour))
        entries.append(svg.LegendEntry(method, colour, "patch" if i == 0 else "line"))
    ax.frame()
    ax.xticks(xt)
    ax.yticks(yt)
    ax.xlabel("signed distance to the TLS plane (mm)")
    ax.ylabel("corners")
    fig.title(title, ax.box[0] + ax.box[2] / 2)
    ax.legend(entries)
    return fig.svg()


def plot_residual_bars(residuals: Sequence[StationResidual], reading: str = "encoders") -> str:
    """Per-station RMS: predicted from the ``reading`` ("encoders", "end poses") and X,
    beside PnP's own fit."""
    title = "Reprojection RMS per station"
    rms = np.array([r.rms_px for r in residuals], float)
    pnp = np.array([np.nan if r.pnp_rms_px is None else r.pnp_rms_px for r in residuals], float)
    top = float(np.nanmax(np.concatenate([rms, pnp]))) if np.isfinite(rms).any() or \
        np.isfinite(pnp).any() else float("nan")
    if not np.isfinite(top):
        return svg.placeholder(*WIDE, title, "no station's RMS to show")
    slant = len(residuals) > SLANT_OVER
    fig = svg.Figure(WIDE[0], WIDE[1] + (SLANT_ROOM if slant else 0), title)
    yt = svg.nice_ticks(0.0, top if top > 0 else 1.0)
    margins = (MARGINS[0], 35 + (SLANT_ROOM if slant else 0), MARGINS[2],
               MARGINS[3] + svg.LEGEND_ROOM)
    ax = _axes(fig, margins, (-0.5, len(residuals) - 0.5), (0.0, yt[-1]))
    ax.yticks(yt, grid=True)
    series = ((f"predicted from {reading} and X", rms, -0.2, svg.CYCLE[0]),
              ("PnP fit of the station", pnp, 0.2, svg.CYCLE[1]))
    half = float(ax.px(0.2) - ax.px(0.0))
    for _, values, shift, colour in series:
        for i, value in enumerate(values):
            if np.isfinite(value):
                x = float(ax.px(i + shift))
                fig.add(svg.rect(x - half, float(ax.py(value)), 2 * half,
                                 float(ax.py(0.0) - ax.py(value)), colour))
    ax.frame()
    _categories(ax, [f"g{r.group}s{r.station}" for r in residuals], slant)
    ax.ylabel("RMS (px)")
    fig.title(title, ax.box[0] + ax.box[2] / 2)
    ax.legend([svg.LegendEntry(label, colour) for label, _, _, colour in series])
    return fig.svg()


def image_axes(fig: svg.Figure, image_size: tuple[int, int],
                margins: tuple[float, float, float, float]) -> svg.Axes:
    """Axes of the image's pixels, v downwards, at equal scale, centred in the room left."""
    w, h = image_size
    left, bottom, right, top = margins
    room_w, room_h = fig.width - left - right, fig.height - top - bottom
    scale = min(room_w / w, room_h / h)
    box = (left + (room_w - scale * w) / 2, top + (room_h - scale * h) / 2, scale * w, scale * h)
    ax = fig.axes(box, (-0.5, w - 0.5), (-0.5, h - 0.5), yflip=True)
    ax.frame()
    ax.xticks(svg.ticks_within(-0.5, w - 0.5))
    ax.yticks(svg.ticks_within(-0.5, h - 0.5))
    ax.xlabel("u (px)")
    ax.ylabel("v (px)")
    return ax


def _finite_rows(*arrays: Array) -> Array:
    return np.all([np.isfinite(a).all(axis=1) for a in arrays], axis=0)


def plot_quiver(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> str:
    """Residual vectors over the image, magnified so sub-pixel errors show."""
    q = np.concatenate([r.q_px for r in residuals]) if residuals else np.zeros((0, 2))
    d = np.concatenate([r.residual_px for r in residuals]) if residuals else np.zeros((0, 2))
    ok = _finite_rows(q, d)
    if not ok.any():
        return svg.placeholder(*HALF, "Residual vectors", "no finite residual")
    q, d = q[ok], d[ok]
    w, _ = image_size
    typical = float(np.percentile(np.linalg.norm(d, axis=1), 90)) or 1.0
    gain = 0.05 * w / typical
    title = f"Residual vectors x{gain:.0f} (90th pct. {typical:.3f} px)"
    fig = svg.Figure(*HALF, title)
    ax = image_axes(fig, image_size, MARGINS)
    x0, y0 = ax.px(q[:, 0]), ax.py(q[:, 1])
    x1, y1 = ax.px(q[:, 0] + gain * d[:, 0]), ax.py(q[:, 1] + gain * d[:, 1])
    length = np.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / np.maximum(length, 1e-9), (y1 - y0) / np.maximum(length, 1e-9)
    head = np.minimum(4.0, 0.5 * length)
    shafts = "".join(f"M{a:.1f},{b:.1f}L{c:.1f},{e:.1f}" for a, b, c, e in zip(x0, y0, x1, y1))
    heads = "".join(
        f"M{c:.1f},{e:.1f}L{c - k * (dx + 0.5 * dy):.1f},{e - k * (dy - 0.5 * dx):.1f}"
        f"L{c - k * (dx - 0.5 * dy):.1f},{e - k * (dy + 0.5 * dx):.1f}Z"
        for c, e, dx, dy, k in zip(x1, y1, ux, uy, head))
    fig.add(f'<path d="{shafts}" stroke="{RED}" stroke-width="1"/>',
            f'<path d="{heads}" fill="{RED}"/>')
    ax.title(title)
    return fig.svg()


def plot_coverage(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> str:
    """Where in the image the corners fell: counts per cell, with the corners on top."""
    q = np.concatenate([r.q_px for r in residuals]) if residuals else np.zeros((0, 2))
    ok = _finite_rows(q)
    if not ok.any():
        return svg.placeholder(*HALF, "Corner coverage", "no corner")
    w, h = image_size
    counts = coverage(residuals, image_size)
    share = float(np.mean(counts > 0))
    title = f"Corner coverage: {100 * share:.0f}% of {counts.size} cells"
    fig = svg.Figure(*HALF, title)
    ax = image_axes(fig, image_size, (MARGINS[0], MARGINS[1], 95, MARGINS[3]))
    top = float(counts.max()) or 1.0
    xe = ax.px(np.linspace(-0.5, w - 0.5, counts.shape[1] + 1))
    ye = ax.py(np.linspace(-0.5, h - 0.5, counts.shape[0] + 1))
    cells = svg.colours(counts, 0.0, top, svg.BLUES)
    for (i, j), colour in zip(np.ndindex(counts.shape), cells):
        fig.add(svg.rect(xe[j], ye[i], xe[j + 1] - xe[j] + 0.3, ye[i + 1] - ye[i] + 0.3, colour))
    dots = "".join(f"M{a:.1f},{b:.1f}h0" for a, b in zip(ax.px(q[ok, 0]), ax.py(q[ok, 1])))
    fig.add(f'<path d="{dots}" stroke="#333" stroke-width="1.6" stroke-linecap="round"/>')
    ax.frame()
    left, tp, bw, bh = ax.box
    svg.colorbar(fig, (left + bw + 12, tp + 0.15 * bh, 12, 0.7 * bh), 0.0, top, svg.BLUES,
                 "corners per cell")
    ax.title(title)
    return fig.svg()


# One function per section of the page, each drawing that section's figures from its records.

def screening_figures(motions: Sequence[MotionCheck], delta_deg: float) -> dict[str, str]:
    """The screening section's figure, ``plot``."""
    return {"plot": plot_screening(motions, delta_deg)}


def residual_figures(residuals: Sequence[StationResidual], image_size: tuple[int, int],
                     reading: str = "encoders") -> dict[str, str]:
    """The residual section's figures: ``bars``, ``quiver`` and ``coverage``."""
    return {"bars": plot_residual_bars(residuals, reading),
            "quiver": plot_quiver(residuals, image_size),
            "coverage": plot_coverage(residuals, image_size)}


def measurement_figures(measurements: Sequence[MeasureOutcome], chosen_method: str,
                        square_mm: float) -> dict[str, str]:
    """The measurement section's figures, ``board_3d`` (the chosen method's first triple)
    and ``histogram``; none when the chosen method measured no triple."""
    chosen = [m for m in measurements if m.method == chosen_method and m.measurement]
    if not chosen:
        return {}
    by_method: dict[str, list[Array]] = {}
    for m in measurements:
        if m.measurement is not None:
            by_method.setdefault(m.method, []).append(m.measurement.metrics.plane_distance_mm)
    finite = {k: np.concatenate(v)[~np.isnan(np.concatenate(v))] for k, v in by_method.items()}
    # The chosen method first, so its histogram is the filled one, and only a few more:
    # beyond four the outlines hide each other.
    shown = dict([(chosen_method, finite.pop(chosen_method)),
                  *list(finite.items())[:HISTOGRAM_METHODS - 1]])
    return {"board_3d": plot_board_3d(chosen[0].measurement, square_mm),
            "histogram": plot_plane_histogram(shown)}
