"""``mmv report`` and ``mmv study distance``: the evaluation pages.

:mod:`mmv.cli.main` registers :data:`report` and :data:`study`. The work is in
:mod:`mmv.eval.report` (printed by :mod:`mmv.eval.pdf`) and :mod:`mmv.eval.study`; these
commands parse, call and write.
"""

from __future__ import annotations

from pathlib import Path

import click

from mmv.cli.common import MmvCommand, MmvGroup, detector_option
from mmv.cli.output import Output, is_stdout, quiet_option


@click.command(cls=MmvCommand)
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
              default="report.html", show_default=True, help="The page ('-': stdout).")
@click.option("--calibration", "calibration_path", default=None,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Report on this calibration.json instead of choosing a method's result.")
@click.option("--methods", default=None,
              help="Comma-separated methods (default: all; the first that succeeds is chosen).")
@click.option("--pdf", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also print the page to this PDF (needs Chromium).")
@click.option("--scene", is_flag=True,
              help="Also measure what the measure groups' views show (as mmv measure "
                   "--scene) and show the cloud, its sigma against depth and the matches.")
@detector_option
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Threads for corner detection.")
@quiet_option
def report(dataset_dir: Path, output: Path, calibration_path: Path | None, methods: str | None,
           pdf: Path | None, scene: bool, detector: str, workers: int, quiet: bool) -> None:
    """Write a self-contained HTML report of DATASET_DIR's calibration (every method).

    When every method fails, the page (which shows why) is written and the exit status is 1.
    """
    from mmv.eval.pdf import pdf_of_page, require_chromium
    from mmv.eval.report import collect_report
    from mmv.eval.report_page import render_report
    from mmv.formats.dataset import load_dataset
    from mmv.formats.files import check_output, write_files_atomic

    if pdf is not None and is_stdout(output):
        raise click.UsageError("--pdf prints the page from its file; give -o FILE, not -o -")
    inputs = [*load_dataset(dataset_dir).files, *([calibration_path] if calibration_path else [])]
    if not is_stdout(output):
        check_output(output, "-o", inputs)
    if pdf is not None:
        check_output(pdf, "--pdf", [*inputs, output])
        require_chromium(pdf)  # before the work, not after it
    out = Output(quiet, stdout_taken=is_stdout(output))
    data = collect_report(dataset_dir, calibration_path,
                          None if methods is None else methods.split(","),
                          detector=detector, workers=workers, scene=scene)
    for warning in data.warnings:
        out.warn(warning)
    page = render_report(data)
    if pdf is None:
        out.write(output, page)
    else:
        # Printed before either file is written, then both written together: a Chromium
        # that fails leaves the page as it was, not replaced by one without its PDF.
        write_files_atomic([(output, page.encode("utf-8")), (pdf, pdf_of_page(page, pdf))])
    out.say(f"wrote {output} ({len(page) / 1024:.0f} KiB)")
    if pdf is not None:
        out.say(f"wrote {pdf}")
    if not any(oc.ok for oc in data.outcomes):
        # The page is written: it is the diagnosis (the screening, every method's failure).
        # The status says there is no calibration: 1, a command that ran to its end without
        # its result; 2 is a refusal, which writes nothing.
        failures = "; ".join(f"{oc.method}: {oc.failure}" for oc in data.outcomes)
        page_name = "the page" if is_stdout(output) else output
        click.echo(" ".join(f"mmv: error: every method failed ({failures}); {page_name} "
                            "shows why".split()), err=True)
        click.get_current_context().exit(1)


@click.group(cls=MmvGroup)
def study() -> None:
    """Simulated studies of the method (the paper's experiments)."""


@study.command()
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
              default="study.html", show_default=True, help="The page ('-': stdout).")
@click.option("--sessions", default=None, type=click.IntRange(min=1),
              help="Simulated sessions per cell (default: the study's default size).")
@click.option("--refine-sessions", default=None, type=click.IntRange(min=0),
              help="Of those, how many also run refine (it is the slow one).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Processes.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="First seed.")
@quiet_option
def distance(output: Path, sessions: int | None, refine_sessions: int | None, workers: int,
             seed: int, quiet: bool) -> None:
    """The paper's Table 3 in simulation: hand-eye error against board distance."""
    from mmv.eval.study import DEFAULT_SESSIONS, distance_study, render_distance_study
    from mmv.formats.files import check_output

    if not is_stdout(output):
        check_output(output, "-o")
    out = Output(quiet, stdout_taken=is_stdout(output))
    with out.progress("cells") as progress:
        result = distance_study(sessions=sessions or DEFAULT_SESSIONS,
                                refine_sessions=refine_sessions, workers=workers, seed=seed,
                                progress=progress)
    out.write(output, render_distance_study(result))
    out.say(f"wrote {output} ({result.seconds:.0f} s, {result.n_sessions} sessions)")
