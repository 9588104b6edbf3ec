"""The report's scene section (``mmv report --scene``): a measure group's scene points as the
camera saw them and from above, coloured by depth, and their depth sigma against depth, as
inline SVG (:mod:`mmv.eval.svg`), beside the match statistics."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import invert
from mmv.eval import svg
from mmv.eval.report_figures import HALF, MARGINS, image_axes

Array = NDArray[np.float64]


def _depth_colours(depth: Array) -> tuple[list[str], float, float]:
    lo, hi = float(np.percentile(depth, 2)), float(np.percentile(depth, 98))
    hi = hi if hi > lo else lo + 1.0
    return svg.colours(np.clip(depth, lo, hi), lo, hi, svg.COOLWARM), lo, hi


def _dots(fig: svg.Figure, x: Array, y: Array, colours: list[str]) -> None:
    fig.add(*(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="1.6" fill="{c}"/>'
              for a, b, c in zip(x, y, colours)))


def _by_depth(fig: svg.Figure, ax: svg.Axes, x: Array, y: Array, depth: Array,
              title: str) -> str:
    """Points at data (x, y) of ``ax``, coloured by depth, a colour bar on the right, and
    the title: the figure's markup."""
    colours, lo, hi = _depth_colours(depth)
    _dots(fig, ax.px(x), ax.py(y), colours)
    left, top, w, h = ax.box
    svg.colorbar(fig, (left + w + 12, top + 0.15 * h, 12, 0.7 * h), lo, hi, svg.COOLWARM,
                 "depth (mm)")
    ax.title(title)
    return fig.svg()


def plot_scene_camera(sp, image_size: tuple[int, int]) -> str:
    """The points where the group's first view saw them, coloured by depth."""
    title = f"Scene points of group {sp.index}, as the first view saw them"
    if not len(sp.xyz_mm):
        return svg.placeholder(*HALF, title, "no scene point")
    fig = svg.Figure(*HALF, title)
    ax = image_axes(fig, image_size, (MARGINS[0], MARGINS[1], 95, MARGINS[3]))
    return _by_depth(fig, ax, sp.pixel[:, 0], sp.pixel[:, 1], sp.depth_mm, title)


def plot_scene_above(sp) -> str:
    """The points from above: the first camera's x (right) against its z (depth), mm."""
    title = f"Scene points of group {sp.index}, from above"
    if not len(sp.xyz_mm):
        return svg.placeholder(*HALF, title, "no scene point")
    T = invert(sp.T_base_cam[0])
    p = sp.xyz_mm @ T[:3, :3].T + T[:3, 3]
    x, z = p[:, 0], p[:, 2]
    fig = svg.Figure(*HALF, title)
    xt, zt = svg.nice_ticks(float(x.min()), float(x.max())), \
        svg.nice_ticks(0.0, float(z.max()))
    left, bottom, right, top = MARGINS
    ax = fig.axes((left, top, HALF[0] - left - right - 80, HALF[1] - top - bottom),
                  (float(xt[0]), float(xt[-1])), (float(zt[0]), float(zt[-1])))
    ax.frame()
    ax.xticks(xt)
    ax.yticks(zt)
    ax.xlabel("x, the first camera's right (mm)")
    ax.ylabel("z, its depth (mm)")
    return _by_depth(fig, ax, x, z, sp.depth_mm, title)


def plot_sigma_against_depth(sp) -> str:
    """Each point's depth sigma against its depth: motion stereo's sigma grows as the
    depth's square over the baseline."""
    title = f"Depth sigma against depth, group {sp.index}"
    if not len(sp.xyz_mm):
        return svg.placeholder(*HALF, title, "no scene point")
    fig = svg.Figure(*HALF, title)
    dt = svg.nice_ticks(0.0, float(sp.depth_mm.max()))
    st = svg.nice_ticks(0.0, float(sp.depth_sigma_mm.max()))
    left, bottom, right, top = MARGINS
    ax = fig.axes((left, top, HALF[0] - left - right, HALF[1] - top - bottom),
                  (float(dt[0]), float(dt[-1])), (float(st[0]), float(st[-1])))
    ax.frame()
    ax.xticks(dt, grid=True)
    ax.yticks(st, grid=True)
    ax.xlabel("depth along the first view's axis (mm)")
    ax.ylabel("depth sigma (mm)")
    _dots(fig, ax.px(sp.depth_mm), ax.py(sp.depth_sigma_mm), [svg.CYCLE[0]] * len(sp.depth_mm))
    ax.title(title)
    return fig.svg()


def scene_section(scenes, image_size: tuple[int, int]) -> dict | None:
    """The page's scene records: a row of match statistics per group, and the figures of
    the first group with points."""
    if not scenes:
        return None
    head = ["group", "points", "features (per view)", "matched in 3+", "refused by a 3rd",
            "dropped: residuals", "dropped: depth sigma", "feature noise (px)",
            "depth median (mm)", "sigma median (mm)", "planes", "time (s)"]
    rows = []
    for sp in scenes:
        n = len(sp.xyz_mm)
        planes = "-" if sp.shape is None else str(len(sp.shape.planes))
        rows.append([str(sp.index), str(n), "/".join(str(f) for f in sp.features),
                     str(sp.matched), str(sp.refused_third_view),
                     str(sp.dropped_reprojection), str(sp.dropped_sigma),
                     f"{sp.feature_sigma_px:.3f}" if np.isfinite(sp.feature_sigma_px) else "-",
                     f"{np.median(sp.depth_mm):.0f}" if n else "-",
                     f"{np.median(sp.depth_sigma_mm):.1f}" if n else "-", planes,
                     f"{sp.seconds:.2f}"])
    shown = next((sp for sp in scenes if len(sp.xyz_mm)), scenes[0])
    return {"head": head, "rows": rows,
            "figures": {"camera": plot_scene_camera(shown, image_size),
                        "above": plot_scene_above(shown),
                        "sigma": plot_sigma_against_depth(shown)}}
