"""``mmv report`` and ``mmv study distance``: the evaluation pages (issue 6).

``mmv.cli`` registers :data:`report` and :data:`study`. The work is in
:mod:`mmv.eval.report` (printed by :mod:`mmv.eval.pdf`) and :mod:`mmv.eval.study`; these
commands parse, call and write.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mmv.cli import reports_errors


@click.command()
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default="report.html", show_default=True)
@click.option("--calibration", "calibration_path", default=None,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Report on this calibration.json instead of choosing a method's result.")
@click.option("--methods", default=None,
              help="Comma-separated methods (default: all; the first that succeeds is chosen).")
@click.option("--pdf", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also print the page to this PDF (needs Chromium).")
@click.option("--detector", default="sb", show_default=True,
              type=click.Choice(["sb", "classic", "saddle"]))
@click.option("--workers", default=2, show_default=True, help="Threads for corner detection.")
@reports_errors
def report(dataset_dir: Path, output: Path, calibration_path: Path | None, methods: str | None,
           pdf: Path | None, detector: str, workers: int) -> None:
    """Write a self-contained HTML report of DATASET_DIR's calibration (every method)."""
    from mmv.eval.pdf import print_pdf
    from mmv.eval.report import build_report
    from mmv.files import write_bytes_atomic

    page = build_report(dataset_dir, calibration_path,
                        None if methods is None else methods.split(","),
                        detector=detector, workers=workers)
    write_bytes_atomic(output, page.encode("utf-8"))
    click.echo(f"wrote {output} ({len(page) / 1024:.0f} KiB)")
    if pdf is not None:
        print_pdf(output, pdf)
        click.echo(f"wrote {pdf}")


@click.group()
def study() -> None:
    """Simulated studies of the method (the paper's experiments)."""


@study.command()
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default="study.html", show_default=True)
@click.option("--sessions", default=None, type=click.IntRange(min=1),
              help="Simulated sessions per cell (default: the study's default size).")
@click.option("--refine-sessions", default=None, type=click.IntRange(min=0),
              help="Of those, how many also run refine (it is the slow one).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Processes.")
@click.option("--seed", default=0, show_default=True, help="First seed.")
@reports_errors
def distance(output: Path, sessions: int | None, refine_sessions: int | None, workers: int,
             seed: int) -> None:
    """The paper's Table 3 in simulation: hand-eye error against board distance."""
    from mmv.eval.study import DEFAULT_SESSIONS, distance_study, render_distance_study
    from mmv.files import write_bytes_atomic

    def progress(done: int, total: int) -> None:
        click.echo(f"\rcells {done}/{total}", nl=done == total, err=True)

    result = distance_study(sessions=sessions or DEFAULT_SESSIONS,
                            refine_sessions=refine_sessions, workers=workers, seed=seed,
                            progress=progress)
    page = render_distance_study(result)
    write_bytes_atomic(output, page.encode("utf-8"))
    click.echo(f"wrote {output} ({result.seconds:.0f} s, {result.n_sessions} sessions)",
               file=sys.stdout)
