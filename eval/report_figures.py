"""The report's figures: matplotlib (Agg) PNGs inlined as ``data:`` URIs, so a page asks
nothing of any network or file. No pyplot state, so pages can be built in threads; the
distance study draws with the same :func:`new_figure` and :func:`png_data_uri`.

The report's axes sit at fixed margins, in inches (:func:`new_figure`'s ``margins_in``): a
layout engine measures every label in a first, hidden draw before the real one, and that
was 45% of the figures' time (0.55 s of the report's 1.3 s of drawing).
"""

from __future__ import annotations

import base64
import io
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.handeye import GroupVerdict
from mmv.eval.report_residuals import StationResidual, coverage

if TYPE_CHECKING:
    from mmv.eval.report_measure import MeasureOutcome

Array = NDArray[np.float64]
# Methods drawn in the point-to-plane histogram.
HISTOGRAM_METHODS = 4
# (left, bottom, right, top) inches between the figure's edges and its axes: room for the
# tick labels and the axis label on the left and below, and for the title above.
MARGINS_IN = (0.75, 0.5, 0.15, 0.3)


def new_figure(width_in: float = 7.0, height_in: float = 3.2,
               margins_in: tuple[float, float, float, float] | None = None):
    """A matplotlib figure (no pyplot, no display) of the report's size, inches.

    ``margins_in`` (left, bottom, right, top), inches, places the axes of ``add_subplot``
    there with no layout engine; None lays the figure out with matplotlib's constrained
    layout (a legend outside the axes needs it), at the price of a second draw.
    """
    from matplotlib.figure import Figure

    if margins_in is None:
        return Figure(figsize=(width_in, height_in), dpi=110, layout="constrained")
    fig = Figure(figsize=(width_in, height_in), dpi=110)
    left, bottom, right, top = margins_in
    fig.subplots_adjust(left=left / width_in, bottom=bottom / height_in,
                        right=1 - right / width_in, top=1 - top / height_in)
    return fig


def _title(ax, text: str) -> None:
    """A 2-D axes' title, at its top. Placed there explicitly, it spares matplotlib measuring
    every tick label to find what might stand above the axes (nothing does in these figures):
    a fifth of a figure's time, for the same pixels."""
    ax.set_title(text, fontsize=10, y=1.0)


def png_data_uri(fig) -> str:
    """A figure as a ``data:image/png;base64,...`` URI."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    # zlib's fastest level: a seventh of the figures' time, for PNGs 1.5% larger.
    fig.savefig(buf, format="png", metadata={"Software": None},
                pil_kwargs={"compress_level": 1})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def plot_screening(verdicts: Sequence[GroupVerdict], delta_deg: float) -> str:
    """theta_B - theta_A per motion against the +- 2 delta band (paper sec. 3.1)."""
    n_motions = sum(len(v.theta_A_deg) for v in verdicts)
    rotate = n_motions > 14
    fig = new_figure(7.0, 3.0, (0.9, 0.65 if rotate else 0.35, 0.15, 0.3))
    ax = fig.add_subplot()
    ax.axhspan(-2 * delta_deg, 2 * delta_deg, color="#cfe8cf", label=f"+-2 delta = "
               f"+-{2 * delta_deg:.3f} deg")
    labels, x = [], 0
    for v in verdicts:
        for k, a in enumerate(v.theta_A_deg):
            labels.append(f"g{v.index} m{k + 1}")
            if v.theta_B_deg is not None:
                d = v.theta_B_deg[k] - a
                inside = abs(d) < 2 * delta_deg
                ax.plot(x, d, "o" if inside else "x", color="#1a7f37" if inside else "#c62828",
                        ms=7, mew=2)
            x += 1
    ax.axhline(0, color="0.4", lw=0.8)
    ax.set_xticks(range(len(labels)), labels, rotation=60 if rotate else 0, fontsize=8)
    ax.set_ylabel("theta_B - theta_A (deg)")
    _title(ax, "Screening: camera angle minus end angle, per motion")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return png_data_uri(fig)


def plot_board_3d(m, square_mm: float) -> str:
    """Triangulated corners (base frame) with their TLS plane."""
    # The 3-D axes draw their labels inside their box; the colorbar's label needs the right.
    fig = new_figure(5.0, 4.2, (0.0, 0.05, 0.65, 0.3))
    ax = fig.add_subplot(projection="3d")
    p = m.points_base_mm
    ok = ~np.isnan(p).any(axis=1)
    d = m.metrics.plane_distance_mm
    sc = ax.scatter(p[ok, 0], p[ok, 1], p[ok, 2], c=d[ok], cmap="coolwarm", s=18,
                    depthshade=False)
    n, c = m.metrics.plane_normal, m.metrics.plane_point_mm
    u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    rel = p[ok] - c
    su, sv = rel @ u, rel @ v
    gu, gv = np.meshgrid(np.linspace(su.min() - square_mm / 2, su.max() + square_mm / 2, 8),
                         np.linspace(sv.min() - square_mm / 2, sv.max() + square_mm / 2, 8))
    plane = c + gu[..., None] * u + gv[..., None] * v
    ax.plot_surface(plane[..., 0], plane[..., 1], plane[..., 2], alpha=0.25, color="#4c72b0",
                    linewidth=0)
    ax.set_xlabel("x (mm)", fontsize=8)
    ax.set_ylabel("y (mm)", fontsize=8)
    ax.set_zlabel("z (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.1, label="to plane (mm)")
    ax.set_title("Corners in base with the TLS plane", fontsize=10)
    return png_data_uri(fig)


def plot_plane_histogram(by_method: dict[str, Array]) -> str:
    """Histogram of signed point-to-plane distances, per method."""
    fig = new_figure(5.0, 3.2, MARGINS_IN)
    ax = fig.add_subplot()
    allv = np.concatenate([v for v in by_method.values()])
    bins = np.linspace(allv.min(), allv.max(), 21) if np.ptp(allv) > 0 else 10
    for i, (method, d) in enumerate(by_method.items()):
        ax.hist(d, bins=bins, histtype="step" if i else "stepfilled", lw=1.5,
                alpha=1.0 if i else 0.5, label=method)
    ax.set_xlabel("signed distance to the TLS plane (mm)")
    ax.set_ylabel("corners")
    _title(ax, "Point-to-plane distances")
    ax.legend(fontsize=8)
    return png_data_uri(fig)


def plot_residual_bars(residuals: Sequence[StationResidual]) -> str:
    """Per-station RMS: predicted from the encoders and X, beside PnP's own fit."""
    rotate = len(residuals) > 12
    fig = new_figure(7.0, 3.0, (0.75, 0.75 if rotate else 0.35, 0.15, 0.3))
    ax = fig.add_subplot()
    x = np.arange(len(residuals))
    ax.bar(x - 0.2, [r.rms_px for r in residuals], 0.4, label="predicted from encoders and X")
    ax.bar(x + 0.2, [r.pnp_rms_px if r.pnp_rms_px is not None else 0.0 for r in residuals],
           0.4, label="PnP fit of the station")
    ax.set_xticks(x, [f"g{r.group}s{r.station}" for r in residuals],
                  rotation=60 if rotate else 0, fontsize=8)
    ax.set_ylabel("RMS (px)")
    _title(ax, "Reprojection RMS per station")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return png_data_uri(fig)


def plot_quiver(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> str:
    """Residual vectors over the image, magnified so sub-pixel errors show."""
    fig = new_figure(5.2, 4.2, MARGINS_IN)
    ax = fig.add_subplot()
    q = np.concatenate([r.q_px for r in residuals])
    d = np.concatenate([r.residual_px for r in residuals])
    w, h = image_size
    typical = float(np.percentile(np.linalg.norm(d, axis=1), 90)) or 1.0
    gain = 0.05 * w / typical
    ax.quiver(q[:, 0], q[:, 1], d[:, 0] * gain, d[:, 1] * gain, angles="xy",
              scale_units="xy", scale=1, width=0.003, color="#c62828")
    ax.add_patch(_rect(w, h))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    _title(ax, f"Residual vectors x{gain:.0f} (90th pct. {typical:.3f} px)")
    return png_data_uri(fig)


def _rect(w: int, h: int):
    from matplotlib.patches import Rectangle

    return Rectangle((-0.5, -0.5), w, h, fill=False, ec="0.3", lw=1)


def plot_coverage(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> str:
    """Where in the image the corners fell: counts per cell, with the corners on top."""
    fig = new_figure(5.2, 4.2, (0.7, 0.5, 0.7, 0.3))
    ax = fig.add_subplot()
    w, h = image_size
    counts = coverage(residuals, image_size)
    im = ax.imshow(counts, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="Blues",
                   interpolation="nearest")
    q = np.concatenate([r.q_px for r in residuals])
    ax.plot(q[:, 0], q[:, 1], ".", ms=1.5, color="#333333")
    share = float(np.mean(counts > 0))
    _title(ax, f"Corner coverage: {100 * share:.0f}% of {counts.size} cells")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.colorbar(im, ax=ax, shrink=0.7, label="corners per cell")
    return png_data_uri(fig)


# One function per section of the page, each drawing that section's figures from its own
# records (small, and picklable), so that collect_report can hand a section to another process
# as soon as its records exist (mmv.eval.report.FigureProcess).

def screening_figures(verdicts: Sequence[GroupVerdict], delta_deg: float) -> dict[str, str]:
    """The screening section's figure, ``plot``."""
    return {"plot": plot_screening(verdicts, delta_deg)}


def residual_figures(residuals: Sequence[StationResidual],
                     image_size: tuple[int, int]) -> dict[str, str]:
    """The residual section's figures: ``bars``, ``quiver`` and ``coverage``."""
    return {"bars": plot_residual_bars(residuals), "quiver": plot_quiver(residuals, image_size),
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


def _import_modules() -> None:
    """What drawing needs, and the modules of the records it is sent (unpickling a record
    imports its class's module: mmv.measure alone is 0.08 s), imported while the first
    process detects corners."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import mpl_toolkits.mplot3d  # noqa: F401

    import mmv.eval.report_measure  # noqa: F401
    import mmv.measure  # noqa: F401


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while a process is started, so that it starts ignoring it (an ignored
    signal stays ignored across exec, and Python then leaves it so).

    Ctrl-C reaches every process of the terminal's group: the first one turns it into one
    line (mmv.cli), and the second would print a traceback of its own. It stops when the
    first one's pool tells it to, or when that process is gone.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may set handlers, and only it receives SIGINT
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class FigureProcess:
    """The page's figures drawn in a second process while this one goes on collecting.

    matplotlib draws in Python, holding the GIL, so a thread would not draw beside the solves;
    a process does, on the second core. It is spawned (:func:`mmv.eval.pool.process_pool`)
    when the collection starts and imports matplotlib while the corners are detected.
    With ``workers`` 1 there is no process and nothing is drawn here: the page draws every
    section itself (:func:`mmv.eval.report_page.render_report`).

    A context manager: leaving it tells the process to stop.
    """

    def __init__(self, workers: int):
        from mmv.eval.pool import process_pool

        self._pool = process_pool(1) if workers > 1 else None
        self._futures: dict = {}
        if self._pool is not None:
            with _sigint_ignored():  # the first submit starts the process
                self._pool.submit(_import_modules)

    @property
    def active(self) -> bool:
        """Whether the figures are drawn in the second process."""
        return self._pool is not None

    def submit(self, section: str, draw, *records) -> None:
        """Start drawing ``section``'s figures, ``draw(*records)`` (a function of this module)."""
        if self._pool is not None:
            self._futures[section] = self._pool.submit(draw, *records)

    def results(self) -> dict[str, dict[str, str]]:
        """Every section submitted, drawn: section -> figure name -> data URI (waits).

        A section whose drawing failed is left out: the page draws it again, and the error
        is raised there, with its traceback, in this process.
        """
        out = {}
        for section, future in self._futures.items():
            try:
                out[section] = future.result()
            except Exception:  # raised again where the page draws the section
                pass
        return out

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            # Not waiting for the process to exit (0.1-0.25 s of matplotlib's teardown): the
            # page is rendered and written meanwhile, and the interpreter joins it at exit.
            self._pool.shutdown(wait=False, cancel_futures=True)
