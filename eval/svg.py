"""Plots as hand-written inline SVG: axes with "nice" ticks, labels, legends, a few marks.

The report's figures (:mod:`~mmv.eval.report_figures`) and the distance study's plots. The
pages inline the markup, so a figure costs string formatting alone: no plotting library to
import (matplotlib's import alone took 0.66 s of the report's 2 s) and no raster to encode. Its
root names the SVG namespace, so a figure is an SVG document on its own too (a notebook's
``IPython.display.SVG``). Coordinates are CSS pixels of the figure's ``viewBox``; the page
scales the figure to its column. Every text is escaped here, so callers pass plain strings. A
figure with nothing to draw says so (:func:`placeholder`) rather than failing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# matplotlib's default colour cycle ("tab10"), which the pages' figures have always used.
CYCLE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
# Colour maps as (position, (r, g, b)) anchors, linear between them: matplotlib's coolwarm
# (diverging, white at the middle) and Blues.
COOLWARM = ((0.0, (59, 76, 192)), (0.5, (221, 221, 221)), (1.0, (180, 4, 38)))
BLUES = ((0.0, (247, 251, 255)), (0.5, (107, 174, 214)), (1.0, (8, 48, 107)))
FONT_PX = 12
SMALL_PX = 10
TITLE_PX = 13
# Pixels a legend's row takes above the axes (:meth:`Axes.legend`).
LEGEND_ROOM = 18
# Mean advance of a sans-serif glyph, in font sizes: enough to size a legend's box.
GLYPH_WIDTH = 0.6
# HTML places an inline <svg> in this namespace by itself, but a figure read on its own (an
# .svg file, IPython.display.SVG in a notebook, an XML parser) is SVG only when its root says so.
NAMESPACE = "http://www.w3.org/2000/svg"


def nice_step(span: float, count: int = 5) -> float:
    """The step of 1, 2, 2.5 or 5 times a power of ten that cuts ``span`` into about
    ``count`` parts (``span`` > 0)."""
    raw = span / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * power >= raw * (1 - 1e-9))


def nice_ticks(lo: float, hi: float, count: int = 5) -> Array:
    """Ticks at multiples of :func:`nice_step` from at or below ``lo`` to at or above ``hi``:
    an axis limited to the first and last covers the data and starts and ends on a label.

    An empty span (``lo == hi``) is widened around its value, so that a constant series still
    gets an axis.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"ticks of a non-finite range ({lo}, {hi})")
    lo, hi = min(lo, hi), max(lo, hi)
    if hi == lo:
        half = 0.5 * abs(lo) if lo else 0.5
        lo, hi = lo - half, hi + half
    step = nice_step(hi - lo, count)
    first = math.floor(lo / step + 1e-9)
    last = math.ceil(hi / step - 1e-9)
    # Rounded to the step's digits, so that 6 * 5e-6 is 3e-5 and not a bit below it.
    return np.round(np.arange(first, last + 1) * step, 1 - math.floor(math.log10(step)))


def ticks_within(lo: float, hi: float, count: int = 5) -> Array:
    """Nice ticks that lie inside ``[lo, hi]`` (for an axis whose limits are fixed, such as
    an image's)."""
    ticks = nice_ticks(lo, hi, count)
    slack = 1e-9 * (hi - lo)
    return ticks[(ticks >= lo - slack) & (ticks <= hi + slack)]


def log_ticks(lo: float, hi: float) -> Array:
    """Powers of ten from at or below ``lo`` to at or above ``hi`` (both > 0)."""
    if not (lo > 0 and hi > 0 and math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"log ticks of ({lo}, {hi}): both must be finite and positive")
    first = math.floor(math.log10(min(lo, hi)) + 1e-9)
    last = max(math.ceil(math.log10(max(lo, hi)) - 1e-9), first + 1)
    return 10.0 ** np.arange(first, last + 1)


def tick_label(value: float, step: float) -> str:
    """``value`` with as many decimals as ``step`` needs (2.5 needs one), no ``-0``."""
    decimals = 0
    while decimals < 12 and abs(step * 10**decimals - round(step * 10**decimals)) > 1e-6:
        decimals += 1
    text = f"{value:.{decimals}f}"
    return text.lstrip("-") if float(text) == 0 else text


def log_label(value: float) -> str:
    """A power of ten as a plain number when short (0.01, 100), else as ``1e-5``."""
    exponent = round(math.log10(value))
    return f"{value:g}" if -3 <= exponent <= 4 else f"1e{exponent}"


def colours(values: ArrayLike, lo: float, hi: float,
            anchors: Sequence[tuple[float, tuple[int, int, int]]]) -> list[str]:
    """Hex colours of ``values`` on the map ``anchors`` over ``[lo, hi]`` (clipped)."""
    v = np.asarray(values, float)
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.full(v.shape, 0.5)
    pos = [a[0] for a in anchors]
    rgb = np.stack([np.interp(t, pos, [a[1][c] for a in anchors]) for c in range(3)], -1)
    return ["#" + "".join(f"{round(c):02x}" for c in row) for row in rgb.reshape(-1, 3)]


def _n(v: float) -> str:
    """A coordinate, to a tenth of a pixel."""
    text = f"{v:.1f}"
    return text[:-2] if text.endswith(".0") else text


def text(x: float, y: float, s: str, *, size: float = FONT_PX, anchor: str = "middle",
         rotate: float = 0.0, baseline: str = "auto") -> str:
    """One escaped ``<text>`` at pixel ``(x, y)``, rotated by ``rotate`` degrees about it."""
    extra = f' transform="rotate({_n(rotate)} {_n(x)} {_n(y)})"' if rotate else ""
    extra += f' dominant-baseline="{baseline}"' if baseline != "auto" else ""
    return (f'<text x="{_n(x)}" y="{_n(y)}" font-size="{_n(size)}" '
            f'text-anchor="{anchor}"{extra}>{escape(s)}</text>')


def line(x0: float, y0: float, x1: float, y1: float, colour: str = "#444",
         width: float = 1.0, extra: str = "") -> str:
    """A ``<line>`` between two pixels."""
    return (f'<line x1="{_n(x0)}" y1="{_n(y0)}" x2="{_n(x1)}" y2="{_n(y1)}" '
            f'stroke="{colour}" stroke-width="{_n(width)}"{extra}/>')


def rect(x: float, y: float, w: float, h: float, fill: str, extra: str = "") -> str:
    """A ``<rect>`` in pixels (``w``, ``h`` may be negative: it is normalised)."""
    x, w = (x + w, -w) if w < 0 else (x, w)
    y, h = (y + h, -h) if h < 0 else (y, h)
    return f'<rect x="{_n(x)}" y="{_n(y)}" width="{_n(w)}" height="{_n(h)}" fill="{fill}"{extra}/>'


def polyline(x: ArrayLike, y: ArrayLike, colour: str, width: float = 1.5,
             extra: str = "") -> str:
    """A ``<polyline>`` through pixels."""
    pts = " ".join(f"{_n(a)},{_n(b)}" for a, b in zip(np.ravel(x), np.ravel(y)))
    return (f'<polyline points="{pts}" fill="none" stroke="{colour}" '
            f'stroke-width="{_n(width)}"{extra}/>')


def marker(x: float, y: float, kind: str, colour: str, size: float = 7.0) -> str:
    """A marker centred on a pixel: ``o`` (disc), ``x`` (cross), ``.`` (dot), ``*`` (star)."""
    r = size / 2
    if kind == "x":
        return (f'<path d="M{_n(x - r)},{_n(y - r)}L{_n(x + r)},{_n(y + r)}'
                f'M{_n(x - r)},{_n(y + r)}L{_n(x + r)},{_n(y - r)}" stroke="{colour}" '
                f'stroke-width="2"/>')
    if kind == "*":
        angles = np.pi / 2 + np.arange(10) * np.pi / 5
        radii = np.where(np.arange(10) % 2, 0.45 * r, r)
        pts = " ".join(f"{_n(x + q * math.cos(a))},{_n(y - q * math.sin(a))}"
                       for a, q in zip(angles, radii))
        return f'<polygon points="{pts}" fill="{colour}" stroke="#000" stroke-width="0.7"/>'
    return f'<circle cx="{_n(x)}" cy="{_n(y)}" r="{_n(r if kind == "o" else r / 2)}" ' \
           f'fill="{colour}"/>'


@dataclass(frozen=True)
class LegendEntry:
    """One legend row: ``kind`` is a marker kind (:func:`marker`), ``"line"`` (with
    ``dash``) or ``"patch"`` (a filled square)."""

    label: str
    colour: str
    kind: str = "patch"
    dash: str = ""


def _legend_item(e: LegendEntry, left: float, y: float, size: float) -> str:
    """One legend entry, its swatch's left edge at ``left``, centred on row ``y``."""
    if e.kind == "patch":
        swatch = rect(left, y - size / 2, 16, size, e.colour)
    elif e.kind == "line":
        dash = f' stroke-dasharray="{e.dash}"' if e.dash else ""
        swatch = line(left, y, left + 16, y, e.colour, 1.5, dash)
    else:
        swatch = marker(left + 8, y, e.kind, e.colour, 6)
    return swatch + text(left + 20, y, e.label, size=size, anchor="start", baseline="central")


def _label_width(e: LegendEntry, size: float) -> float:
    return 20 + GLYPH_WIDTH * size * len(e.label)


def legend(entries: Sequence[LegendEntry], x: float, y: float, *,
           size: float = SMALL_PX) -> str:
    """A legend in one row whose right end is at pixel ``x``, centred on row ``y``: above the
    axes, where it hides no data."""
    out, right = [], x
    for e in reversed(entries):
        left = right - _label_width(e, size)
        out.append(_legend_item(e, left, y, size))
        right = left - 16
    return "".join(out)


def legend_column(entries: Sequence[LegendEntry], x: float, y: float, *,
                  size: float = SMALL_PX) -> str:
    """A legend of one entry a row, its top left at pixel ``(x, y)`` (beside the axes, for
    more entries than a row holds)."""
    return "".join(_legend_item(e, x, y + 1.6 * size * (i + 0.5), size)
                   for i, e in enumerate(entries))


def legend_width(entries: Sequence[LegendEntry], size: float = SMALL_PX) -> float:
    """Pixels the widest entry of :func:`legend_column` takes."""
    return max((_label_width(e, size) for e in entries), default=0.0)


class Figure:
    """An SVG canvas of ``width`` by ``height`` pixels; :meth:`svg` is its markup.

    ``label`` is what a screen reader says (``aria-label`` and ``<title>``).
    """

    def __init__(self, width: float, height: float, label: str):
        self.width, self.height, self.label = width, height, label
        self.parts: list[str] = []

    def add(self, *parts: str) -> None:
        """Append markup (already escaped: build it with this module's functions)."""
        self.parts.extend(parts)

    def axes(self, box: tuple[float, float, float, float], xlim: tuple[float, float],
             ylim: tuple[float, float], *, ylog: bool = False,
             yflip: bool = False) -> Axes:
        """Axes over the pixel box ``(left, top, width, height)`` showing ``xlim`` by
        ``ylim`` (``ylog``: log scale; ``yflip``: y grows downwards, as an image's v)."""
        return Axes(self, box, xlim, ylim, ylog, yflip)

    def title(self, s: str, x: float | None = None, y: float = TITLE_PX + 3) -> None:
        """A title, centred on ``x`` (the figure's middle by default)."""
        self.add(text(self.width / 2 if x is None else x, y, s, size=TITLE_PX))

    def svg(self) -> str:
        """The ``<svg>`` element, sized to its pixels and scalable by the page."""
        return (f'<svg xmlns="{NAMESPACE}" class="plot" '
                f'viewBox="0 0 {_n(self.width)} {_n(self.height)}" '
                f'width="{_n(self.width)}" height="{_n(self.height)}" role="img" '
                f'aria-label={quoteattr(self.label)} font-family="DejaVu Sans, Liberation Sans, '
                f'Arial, sans-serif" fill="#1f2328"><title>{escape(self.label)}</title>'
                f'<rect width="100%" height="100%" fill="#fff"/>{"".join(self.parts)}</svg>')


class Axes:
    """A data rectangle of a :class:`Figure`: data coordinates to pixels, ticks, marks."""

    def __init__(self, fig: Figure, box: tuple[float, float, float, float],
                 xlim: tuple[float, float], ylim: tuple[float, float], ylog: bool,
                 yflip: bool):
        self.fig, self.box = fig, box
        self.xlim, self.ylim, self.ylog, self.yflip = xlim, ylim, ylog, yflip

    def px(self, x: ArrayLike) -> Array:
        """Pixel columns of data ``x``."""
        left, _, w, _ = self.box
        return left + (np.asarray(x, float) - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * w

    def py(self, y: ArrayLike) -> Array:
        """Pixel rows of data ``y``."""
        _, top, _, h = self.box
        f = np.log10 if self.ylog else np.asarray
        lo, hi = f(self.ylim[0]), f(self.ylim[1])
        t = (f(np.asarray(y, float)) - lo) / (hi - lo)
        return top + (t if self.yflip else 1 - t) * h

    def frame(self) -> None:
        """The axes' outline."""
        left, top, w, h = self.box
        self.fig.add(rect(left, top, w, h, "none", ' stroke="#444" stroke-width="1"'))

    def xticks(self, ticks: ArrayLike, labels: Sequence[str] | None = None, *,
               rotate: bool = False, grid: bool = False) -> None:
        """Tick marks and labels below the axes at data ``ticks`` (labels: nice-number text
        by default; ``rotate``: slanted, for long category names)."""
        t = np.asarray(ticks, float)
        if labels is None:
            step = float(np.min(np.diff(t))) if len(t) > 1 else 1.0
            labels = [tick_label(v, step) for v in t]
        _, top, _, h = self.box
        bottom = top + h
        for x, s in zip(self.px(t), labels):
            if grid:
                self.fig.add(line(x, top, x, bottom, "#000", 1, ' stroke-opacity="0.12"'))
            self.fig.add(line(x, bottom, x, bottom + 4))
            self.fig.add(text(x + 3, bottom + 8, s, size=SMALL_PX, anchor="end", rotate=-60,
                              baseline="hanging") if rotate else
                         text(x, bottom + 6, s, size=SMALL_PX, baseline="hanging"))

    def yticks(self, ticks: ArrayLike, labels: Sequence[str] | None = None, *,
               grid: bool = False) -> None:
        """Tick marks and labels left of the axes at data ``ticks``."""
        t = np.asarray(ticks, float)
        if labels is None:
            if self.ylog:
                labels = [log_label(v) for v in t]
            else:
                step = float(np.min(np.diff(t))) if len(t) > 1 else 1.0
                labels = [tick_label(v, step) for v in t]
        left, _, w, _ = self.box
        for y, s in zip(self.py(t), labels):
            if grid:
                self.fig.add(line(left, y, left + w, y, "#000", 1, ' stroke-opacity="0.12"'))
            self.fig.add(line(left - 4, y, left, y))
            self.fig.add(text(left - 6, y, s, size=SMALL_PX, anchor="end", baseline="central"))

    def xlabel(self, s: str, offset: float = 28) -> None:
        """The x axis's name, centred below the axes, ``offset`` pixels under them."""
        left, top, w, h = self.box
        self.fig.add(text(left + w / 2, top + h + offset, s))

    def ylabel(self, s: str, offset: float = 44) -> None:
        """The y axis's name, upright along the axes' left, ``offset`` pixels from them."""
        left, top, _, h = self.box
        self.fig.add(text(left - offset, top + h / 2, s, rotate=-90))

    def title(self, s: str) -> None:
        """A title centred over the axes."""
        left, top, w, _ = self.box
        self.fig.add(text(left + w / 2, top - 7, s, size=TITLE_PX))

    def series(self, x: ArrayLike, y: ArrayLike, colour: str, *, dash: str = "",
               kind: str = "o", size: float = 5.0) -> None:
        """A line through data points (``dash``: an SVG dash array, "" solid) with a marker
        of ``kind`` (:func:`marker`) on each."""
        px, py = self.px(x), self.py(y)
        self.fig.add(polyline(px, py, colour, 1.5, f' stroke-dasharray="{dash}"' if dash else ""),
                     *(marker(a, b, kind, colour, size) for a, b in zip(px, py)))

    def legend(self, entries: Sequence[LegendEntry]) -> None:
        """A legend in one row just above the axes, at their right (the figure's top margin
        needs :data:`LEGEND_ROOM` for it below the title)."""
        left, top, w, _ = self.box
        self.fig.add(legend(entries, left + w, top - 9))


def placeholder(width: float, height: float, title: str, message: str) -> str:
    """A figure that only says why it is empty: the page keeps its place and tells why."""
    fig = Figure(width, height, f"{title}: {message}")
    fig.title(title)
    fig.add(rect(10, TITLE_PX + 12, width - 20, height - TITLE_PX - 22, "#f6f8fa",
                 ' stroke="#d0d7de"'),
            text(width / 2, height / 2, message, baseline="central"))
    return fig.svg()


def colorbar(fig: Figure, box: tuple[float, float, float, float], lo: float, hi: float,
             anchors: Sequence[tuple[float, tuple[int, int, int]]], label: str,
             ticks: ArrayLike | None = None) -> None:
    """A vertical colour bar over the pixel ``box`` for values ``lo`` .. ``hi``, with ticks
    and ``label`` on its right."""
    left, top, w, h = box
    steps = 48
    edges = np.linspace(lo, hi, steps + 1)
    for c, b in zip(colours((edges[:-1] + edges[1:]) / 2, lo, hi, anchors), edges[1:]):
        y0 = top + h * (1 - (b - lo) / (hi - lo))
        fig.add(rect(left, y0, w, h / steps + 0.3, c))
    fig.add(rect(left, top, w, h, "none", ' stroke="#444"'))
    t = ticks_within(lo, hi, 5) if ticks is None else np.asarray(ticks, float)
    step = float(np.min(np.diff(t))) if len(t) > 1 else 1.0
    for v in t:
        y = top + h * (1 - (v - lo) / (hi - lo))
        fig.add(line(left + w, y, left + w + 4, y),
                text(left + w + 6, y, tick_label(v, step), size=SMALL_PX, anchor="start",
                     baseline="central"))
    fig.add(text(left + w + 44, top + h / 2, label, rotate=-90))
