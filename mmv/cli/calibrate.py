"""``mmv calibrate`` and ``mmv compare``: a dataset's hand-eye calibration, and a calibration
beside a truth or a published X."""

from __future__ import annotations

from pathlib import Path

import click

from mmv.calibration.methods import METHOD_NAMES
from mmv.cli.common import MmvCommand, detector_option
from mmv.cli.output import Output, is_stdout, json_option, quiet_option
from mmv.errors import InputError


@click.command(cls=MmvCommand)
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
              default="calibration.json", show_default=True,
              help="The calibration file ('-': stdout).")
@click.option("--method", default="refine", show_default=True,
              type=click.Choice(METHOD_NAMES))
@click.option("--group", type=int, default=None, help="For cm: the group to use.")
@click.option("--cross-validate", "cross_validate_k", type=click.IntRange(min=2), default=None,
              help="With refine: K-fold cross-validation over the groups (end-pose datasets: "
                   "also the leave-one-station-out prediction).")
@click.option("--leave-one-out", is_flag=True,
              help="Predict each station from X solved without it (any method), px.")
@click.option("--kinematics", is_flag=True,
              help="With refine on pan/tilt stations: fit the head's axes (offset, skew), "
                   "encoder scales and, where stations record their approach, backlash "
                   "with X, and keep them where the data ask for them.")
@detector_option
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Threads for corner detection.")
@json_option
@quiet_option
def calibrate(dataset_dir: Path, output: Path, method: str, group: int | None, detector: str,
              workers: int, cross_validate_k: int | None, leave_one_out: bool,
              kinematics: bool, as_json: bool, quiet: bool) -> None:
    """Hand-eye calibration of DATASET_DIR; writes the calibration file (with --json, prints
    it too)."""
    from mmv.calibration.methods import method as registered
    from mmv.formats.calibration_file import calibration_json
    from mmv.formats.dataset import load_dataset
    from mmv.formats.files import check_output, write_json_atomic
    from mmv.session import calibrate_dataset
    from mmv.summary import format_calibration

    if kinematics and method != "refine":
        raise InputError(f"--kinematics fits the head with refine, got --method {method}")
    if cross_validate_k is not None and not registered(method).has_covariance:
        raise InputError(f"--cross-validate needs --method refine, got --method {method}")
    dataset = load_dataset(dataset_dir)
    if not is_stdout(output):
        check_output(output, "-o", dataset.files)
    out = Output(quiet, stdout_taken=as_json or is_stdout(output))
    notes: list[str] = []

    def warn(text: str) -> None:
        notes.append(text)
        out.warn(text)

    run = calibrate_dataset(dataset, method, group, detector, workers, cross_validate_k,
                            leave_one_out, warn, kinematics)
    out.say(format_calibration(run, dataset))
    record = calibration_json(run, (*dataset.notes, *notes), dataset.setup, dataset)
    if not is_stdout(output):
        write_json_atomic(output, record)
        out.say(f"wrote {output}")
    if as_json or is_stdout(output):
        out.result(record)


@click.command(cls=MmvCommand)
@click.argument("calibration", type=click.Path(path_type=Path))
@click.argument("truth", type=click.Path(path_type=Path), required=False)
@click.option("--reference", type=click.Path(path_type=Path), default=None, metavar="FILE",
              help="A published X instead of TRUTH: an mmv calibration, a ViSP vpPoseVector "
                   "YAML (e.g. ViSP's eMc), a 4x4 matrix as text, or a JSON {R, t}.")
# Spelled out rather than imported from mmv.formats.importer, so that `mmv --help` loads no format
# module; tests/mmv/test_compare.py checks that they agree.
@click.option("--units", default="m", show_default=True, type=click.Choice(("m", "mm")),
              help="Unit of --reference's translation, where the file names none.")
@click.option("--pose-layout", default="row-major", show_default=True,
              type=click.Choice(("row-major", "column-major")),
              help="How --reference's matrix (or JSON R) is laid out.")
@json_option
@quiet_option
def compare(calibration: Path, truth: Path | None, reference: Path | None, units: str,
            pose_layout: str, as_json: bool, quiet: bool) -> None:
    """Print a calibration beside the simulator's TRUTH (truth.json), or beside a published
    X (--reference FILE), with the errors."""
    from mmv.formats.calibration_file import comparison_json, load_calibration
    from mmv.formats.truth import load_truth
    from mmv.summary import format_comparison

    if (truth is None) == (reference is None):
        raise click.UsageError("give TRUTH (a simulator's truth.json) or --reference FILE "
                               "(one)")
    if reference is None and (units, pose_layout) != ("m", "row-major"):
        raise click.UsageError("--units and --pose-layout are for --reference FILE")
    cal = load_calibration(calibration)
    out = Output(quiet, stdout_taken=as_json)
    if truth is not None:
        X_ref, label = load_truth(truth).X, "Truth"
    else:
        assert reference is not None  # one of the two, checked above
        from mmv.formats.importer import read_reference

        ref = read_reference(reference, units, pose_layout)
        if ref.setup is not None and ref.setup != cal.setup:
            from mmv.formats.setups import hand_eye_frames

            raise InputError(f"--reference {reference}: an {ref.setup} calibration (X = "
                             f"T_{hand_eye_frames(ref.setup)[0]}_cam), but {calibration} is "
                             f"{cal.setup} (X = T_{cal.hand_eye_frames[0]}_cam)")
        for note in ref.notes:
            out.say(f"Note: {reference.name}: {note}")
        X_ref, label = ref.X, f"Reference ({ref.kind}, {reference})"
    out.say(format_comparison(cal.X, X_ref, cal.method, cal.hand_eye_frames, label))
    if as_json:
        out.result(comparison_json(cal, X_ref, reference))
