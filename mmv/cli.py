"""The ``mmv`` command line. Each command parses, calls the library, writes, and stays short."""

from __future__ import annotations

import math
import os
import sys
import warnings
from pathlib import Path
from typing import NoReturn

import click

from mmv.calibration.methods import METHOD_NAMES
from mmv.cli_output import (
    Output,
    StdoutFailure,
    is_stdout,
    json_option,
    quiet_option,
    renamed_option,
    silence_stdout,
    stdout_failure,
)
from mmv.errors import InputError, MmvError, ParameterError
from mmv.limits import MAX_SIM_GROUPS, MAX_SIM_INTRINSICS_IMAGES, MAX_SIM_OCCLUDERS

# mmv's linear algebra is small (a few hundred unknowns at most): BLAS threads only contend
# for the cores, and on a busy 2-core machine they made one SVD of refine's Jacobian take
# 0.5 s instead of 5 ms (calibrate 8.7 s instead of 2.0 s). Set before numpy is imported;
# a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def fail(message: str) -> NoReturn:
    """The one way a command fails: ``mmv: error: MESSAGE`` as one line on stderr, status 2."""
    click.echo(f"mmv: error: {' '.join(str(message).split())}", err=True)
    sys.exit(2)


# The library's parameters that the CLI's flags set, for its errors (ParameterError).
FLAGS_OF_PARAMETERS = {"k": "--cross-validate", "group": "--group"}


def cli_message(e: MmvError) -> str:
    """An error's message as the CLI's user knows the arguments: by their flags."""
    if isinstance(e, ParameterError) and e.parameter in FLAGS_OF_PARAMETERS:
        return e.for_flag(FLAGS_OF_PARAMETERS[e.parameter])
    return str(e)


class MmvCommand(click.Command):
    """A command whose every failure is :func:`fail`'s one line: an :class:`MmvError`, a
    usage error (click's three lines become one) or an abort.

    Python warnings (numpy's, OpenCV's through Python) are held while the command runs: shown
    after its output when it succeeds, and dropped when it fails, so that the error line is the
    only line a failure prints on stderr.
    """

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        """Run the command; every failure one ``mmv: error:`` line, exit status 2."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        with warnings.catch_warnings(record=True) as held:
            try:
                try:
                    rv = super().main(args, prog_name, complete_var, False, **extra)
                    # What is still buffered fails here, not in Python's flush at exit.
                    if sys.stdout is not None:
                        sys.stdout.flush()
                except OSError as e:
                    reason = stdout_failure(e)
                    if reason is None:
                        raise
                    raise StdoutFailure(reason) from None
            except StdoutFailure as e:
                # One line and status 1, and nothing more from Python's flush at exit.
                silence_stdout()
                click.echo(f"mmv: error: {e}", err=True)
                sys.exit(1)
            except click.exceptions.NoArgsIsHelpError as e:
                # A group named without its command: the help is what was asked for.
                click.echo(e.format_message())
                sys.exit(0)
            except click.ClickException as e:
                fail(e.format_message())
            except click.Abort:
                fail("interrupted")
            except MmvError as e:
                fail(cli_message(e))
        for w in held:
            click.echo(warnings.formatwarning(w.message, w.category, w.filename, w.lineno),
                       err=True, nl=False)
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx: click.Context):
        """Refuse NaN and inf for every float flag, by name, then run the command."""
        # One rule for every number a flag gives: NaN and inf mean nothing to any of them
        # (a pitch, a step, a timeout, a noise level), so they are refused here, by flag,
        # before the command runs; ranges are each option's type or the library's checks.
        for param in self.params:
            value = ctx.params.get(param.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise click.BadParameter(f"must be a finite number, got {value}", ctx, param)
        return super().invoke(ctx)


class MmvGroup(MmvCommand, click.Group):
    """A group of :class:`MmvCommand`, with one error line for its own usage errors too."""

    command_class = MmvCommand
    group_class = type  # subgroups are MmvGroups


def _int_pair(value: str, shape: str, example: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected {shape}, e.g. {example}") from None
    return a, b


def inner_corners_option(ctx: click.Context, param: click.Parameter,
                         value: str | None) -> tuple[int, int] | None:
    """Click callback: ``COLSxROWS`` inner corners as (columns, rows), or None."""
    return None if value is None else _int_pair(value, "COLSxROWS", "6x6")


def charuco_squares_option(ctx: click.Context, param: click.Parameter,
                           value: str | None) -> tuple[int, int] | None:
    """Click callback: ``SXxSY`` ChArUco squares as (squares_x, squares_y), or None."""
    return None if value is None else _int_pair(value, "SXxSY squares", "5x7")


# The choices and the default are calibration.corners.DETECTORS and DEFAULT_DETECTOR, spelled
# out so that --help loads no OpenCV (tests/mmv/test_cli_detector.py ties them).
DETECTORS = ("sb", "classic", "saddle")
DEFAULT_DETECTOR = "saddle"


def detector_option(command):
    """``--detector``: which chessboard corner search, and what each is for."""
    return click.option(
        "--detector", default=DEFAULT_DETECTOR, show_default=True,
        type=click.Choice(DETECTORS),
        help="Chessboard corner search. saddle: the classic corners refined to the image's "
             "saddle points, checked against the classic corners and falling back to sb where "
             "a check fails; the most accurate and the fastest (0.034 px RMS on the simulator "
             "against sb's 0.040 px, at a sixth of its time; in measure it predicts a triple's "
             "later views from the first): use it. sb: OpenCV's sector-based "
             "findChessboardCornersSB, the more accurate of OpenCV's two, under the same "
             "checks: to compare with it, or where saddle refuses many views. classic: "
             "findChessboardCorners with cornerSubPix alone, as OpenCV's calibration sample "
             "and ViSP detect: to compare with those tools. ChArUco boards always use "
             "OpenCV's CharucoDetector.")(command)


# Commands that live in their own modules, so that each stays short and owns its imports:
# by name, the module and attribute that define them. A module is imported when its command
# runs or --help lists it, not for every command (the rest of mmv calibrate's imports cost
# 5-7 ms beside its own, which stand beside its corner detection).
_LAZY_COMMANDS = {
    "measure": ("mmv.cli_measure", "measure"),
    "sim-device": ("mmv.cli_hardware", "sim_device"),
    "platform": ("mmv.cli_hardware", "platform"),
    "capture": ("mmv.cli_hardware", "capture"),
    "report": ("mmv.cli_report", "report"),
    "study": ("mmv.cli_report", "study"),
    "import": ("mmv.cli_interop", "import_"),
    "export": ("mmv.cli_interop", "export"),
}


def _lazy_command(name: str) -> click.Command | None:
    """The command ``name`` of :data:`_LAZY_COMMANDS`, its module imported; None where that
    module is not installed."""
    import importlib

    module_name, attribute = _LAZY_COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name != module_name:
            raise
        return None
    return getattr(module, attribute, None)


def all_commands() -> dict[str, click.Command]:
    """Every command of ``mmv`` by name, the lazy ones loaded: for what walks them all (the
    tests of every flag)."""
    commands = {name: main.get_command(click.Context(main), name)
                for name in main.list_commands(click.Context(main))}
    return {name: cmd for name, cmd in commands.items() if cmd is not None}


class _MmvMain(MmvGroup):
    """mmv's own group: its commands in :data:`_LAZY_COMMANDS` load when first named."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(_LAZY_COMMANDS))

    def resolve_command(self, ctx: click.Context, args: list[str]):
        """click's, with every command's name (loaded or not) among the suggestions for a
        mistyped one: click offers only the commands it has loaded."""
        try:
            return super().resolve_command(ctx, args)
        except click.exceptions.NoSuchCommand as e:
            raise click.exceptions.NoSuchCommand(
                e.command_name, possibilities=self.list_commands(ctx), ctx=ctx) from None

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in _LAZY_COMMANDS and cmd_name not in self.commands:
            command = _lazy_command(cmd_name)
            if command is None:
                return None
            self.add_command(command, cmd_name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=_MmvMain)
@click.version_option(package_name="mmv")
def main() -> None:
    """mmv: hand-eye calibration and monocular motion stereo for pan/tilt camera platforms."""


# Options that only one kind of session uses: naming one for the other kind is a mistake.
_PAN_TILT_ONLY = ("alpha_deg", "beta_deg", "encoder_resolution_deg", "motion_error_deg",
                  "board_roll_deg")
_ARM_ONLY = ("arm_tilt_deg", "arm_roll_range_deg", "arm_translation_noise_mm",
             "arm_rotation_noise_deg", "arm_correlated_noise", "eye_to_hand")
_CHARUCO_ONLY = ("marker_mm", "dictionary")


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--groups", default=7, show_default=True,
              type=click.IntRange(0, MAX_SIM_GROUPS), help="Calibration groups.")
@renamed_option("--alpha-deg", "--alpha", "alpha_deg",
                default=10.0, show_default=True, help="Pitch step, deg.")
@renamed_option("--beta-deg", "--beta", "beta_deg",
                default=10.0, show_default=True, help="Yaw step, deg.")
@renamed_option("--distance-mm", "--distance", "distance_mm",
                default=600.0, show_default=True,
                help="Board distance from the camera at the home pose (arm: of every view), mm.")
@click.option("--board", "board", default="6x6", show_default=True, metavar="COLSxROWS",
              callback=inner_corners_option, help="Chessboard inner corners COLSxROWS.")
@click.option("--board-type", type=click.Choice(["chessboard", "charuco"]),
              default="chessboard", show_default=True, help="The board's kind.")
@click.option("--charuco", "squares", default=None, metavar="SXxSY",
              callback=charuco_squares_option,
              help="ChArUco board of SXxSY squares (not inner corners; docs/formats.md 'squares'), "
                   "OpenCV's layout; implies --board-type charuco.  [default: 5x7]")
@renamed_option("--square-mm", "--square", "square_mm",
                default=30.0, show_default=True, help="Square, mm.")
@renamed_option("--marker-mm", "--marker", "marker_mm",
                type=float, default=None,
                help="ChArUco marker side, mm.  [default: 0.7 x --square-mm]")
@click.option("--dictionary", default=None,
              help="ChArUco ArUco dictionary (OpenCV's name).  [default: DICT_5X5_100]")
@renamed_option("--board-roll-deg", "--board-roll", "board_roll_deg",
                default=0.0, show_default=True,
                help="Pan/tilt: the board mounted rolled about its normal by this, deg.")
@click.option("--occlusion", default=0.0, show_default=True,
              help="Fraction of stations (0..1) whose board is partly hidden by occluders.")
@click.option("--occluders", default=1, show_default=True,
              type=click.IntRange(1, MAX_SIM_OCCLUDERS),
              help="With --occlusion: occluders in each hidden station.")
@click.option("--arm", is_flag=True,
              help="A 6-DOF arm session: eye-in-hand camera on a flange, the board on the "
                   "table, end_pose stations with the robot's pose noise.")
@click.option("--eye-to-hand", is_flag=True,
              help="With --arm: the camera fixed above the table and the board on the flange "
                   "(X = T_base_cam).")
@renamed_option("--arm-tilt-deg", "--arm-tilt", "arm_tilt_deg",
                default=30.0, show_default=True,
                help="With --arm: largest tilt of the view from the board's normal, deg.")
@renamed_option("--arm-roll-range-deg", "--arm-roll-range", "arm_roll_range_deg",
                default=360.0, show_default=True,
                help="With --arm: camera roll about its axis, uniform over this range, deg.")
@renamed_option("--arm-translation-noise-mm", "--arm-translation-noise", "arm_translation_noise_mm",
                default=0.1, show_default=True,
                help="With --arm: robot pose noise, std per axis, mm.")
@renamed_option("--arm-rotation-noise-deg", "--arm-rotation-noise", "arm_rotation_noise_deg",
                default=0.02, show_default=True,
                help="With --arm: robot pose noise, std per axis, deg.")
@click.option("--arm-correlated-noise", "arm_correlated_noise", default=0.0,
              show_default=True,
              help="With --arm: share (0..1) of the robot's pose noise that is a smooth "
                   "function of the pose, as a miscalibrated arm's is.")
@renamed_option("--encoder-resolution-deg", "--encoder-resolution", "encoder_resolution_deg",
                default=0.036, show_default=True,
                help="Encoder resolution, deg per count (0: exact).")
@renamed_option("--motion-error-deg", "--motion-error", "motion_error_deg",
                default=0.01, show_default=True,
                help="Std of the true angle about the commanded one, deg.")
@click.option("--image-noise", default=2.0, show_default=True,
              help="Sensor noise std, grey levels of 255.")
@renamed_option("--blur-px", "--blur", "blur_px",
                default=0.7, show_default=True, help="Optical blur, px.")
@click.option("--poses-only", is_flag=True,
              help="Write board poses (PnP on noisy corners) instead of images.")
@renamed_option("--corner-noise-px", "--corner-noise", "corner_noise_px",
                default=0.1, show_default=True, help="With --poses-only: corner noise std, px.")
@click.option("--measure", "measure_triples", default=1, show_default=True,
              type=click.IntRange(0, MAX_SIM_GROUPS), help="Measure triples for mmv measure.")
@click.option("--intrinsics-images", default=0, show_default=True,
              type=click.IntRange(0, MAX_SIM_INTRINSICS_IMAGES),
              help="Also render this many views for intrinsics calibration.")
@click.option("--no-camera", is_flag=True,
              help="Leave the intrinsics out of dataset.json (needs --intrinsics-images).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Random seed: same seed, same bytes.")
@click.option("--force", is_flag=True, help="Replace a dataset already in OUT_DIR.")
@quiet_option
@click.pass_context
def simulate(ctx: click.Context, out_dir: Path, board: tuple[int, int], no_camera: bool,
             force: bool, quiet: bool, **options) -> None:
    """Simulate a bionic-eye (or, with --arm, a robot arm's) capture session into OUT_DIR
    (dataset.json and truth.json)."""
    from mmv.simulator import refuse_existing, simulate_session

    config = _simulate_config(ctx, board, no_camera, options)
    refuse_existing(out_dir, force)
    out = Output(quiet)
    with out.progress("rendering") as progress:
        simulate_session(config, out_dir, progress=None if config.poses_only else progress)
    out.say(f"wrote {out_dir / 'dataset.json'} and {out_dir / 'truth.json'}")


def _simulate_config(ctx: click.Context, board: tuple[int, int], no_camera: bool,
                     options: dict):
    """The SimConfig of ``mmv simulate``'s options; an option the session would ignore is an
    :class:`InputError` naming it."""
    from click.core import ParameterSource

    from mmv.errors import InputError
    from mmv.simulator import SimConfig

    flags = {p.name: p.opts[0] for p in ctx.command.params}
    given = {n for n in flags if ctx.get_parameter_source(n) is not ParameterSource.DEFAULT}

    def refuse(names, why: str) -> None:
        named = [flags[n] for n in names if n in given]
        if named:
            raise InputError(f"{', '.join(named)}: {why}")

    if options["squares"] is not None and "board_type" in given and \
            options["board_type"] == "chessboard":
        raise InputError("--charuco: gives a ChArUco board's squares; drop --board-type "
                         "chessboard")
    if options["squares"] is not None:
        options["board_type"] = "charuco"
    if options["board_type"] == "charuco":
        refuse(["board"], "a chessboard's inner corners; a ChArUco board's size is "
                          "--charuco SXxSY (squares)")
    else:
        refuse(_CHARUCO_ONLY, "ChArUco options; add --board-type charuco or --charuco SXxSY")
    if options["arm"]:
        refuse(_PAN_TILT_ONLY, "pan/tilt options; an --arm session draws its own views "
                               "(--arm-tilt-deg, --arm-roll-range-deg) and robot noise")
    else:
        refuse(_ARM_ONLY, "options of --arm sessions")
    if not options["occlusion"]:
        refuse(["occluders"], "needs --occlusion (the fraction of stations to hide)")
    return SimConfig(inner_corners=board, write_camera=not no_camera, **options)


@main.command()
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
@detector_option
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Threads for corner detection.")
@json_option
@quiet_option
def calibrate(dataset_dir: Path, output: Path, method: str, group: int | None, detector: str,
              workers: int, cross_validate_k: int | None, leave_one_out: bool, as_json: bool,
              quiet: bool) -> None:
    """Hand-eye calibration of DATASET_DIR; writes the calibration file (with --json, prints
    it too)."""
    from mmv.calibration.methods import method as registered
    from mmv.dataset import load_dataset
    from mmv.files import check_output, write_json_atomic
    from mmv.results import calibration_json
    from mmv.session import calibrate_dataset
    from mmv.summary import format_calibration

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
                            leave_one_out, warn)
    out.say(format_calibration(run, dataset))
    record = calibration_json(run, (*dataset.notes, *notes), dataset.setup, dataset)
    if not is_stdout(output):
        write_json_atomic(output, record)
        out.say(f"wrote {output}")
    if as_json or is_stdout(output):
        out.result(record)


@main.command()
@click.argument("calibration", type=click.Path(path_type=Path))
@click.argument("truth", type=click.Path(path_type=Path), required=False)
@click.option("--reference", type=click.Path(path_type=Path), default=None, metavar="FILE",
              help="A published X instead of TRUTH: an mmv calibration, a ViSP vpPoseVector "
                   "YAML (e.g. ViSP's eMc), a 4x4 matrix as text, or a JSON {R, t}.")
# Spelled out rather than imported from mmv.importer, so that `mmv --help` loads no format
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
    from mmv.results import comparison_json, load_calibration, load_truth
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
        from mmv.importer import read_reference

        ref = read_reference(reference, units, pose_layout)
        if ref.setup is not None and ref.setup != cal.setup:
            from mmv.setups import hand_eye_frames

            raise InputError(f"--reference {reference}: an {ref.setup} calibration (X = "
                             f"T_{hand_eye_frames(ref.setup)[0]}_cam), but {calibration} is "
                             f"{cal.setup} (X = T_{cal.hand_eye_frames[0]}_cam)")
        for note in ref.notes:
            out.say(f"Note: {reference.name}: {note}")
        X_ref, label = ref.X, f"Reference ({ref.kind}, {reference})"
    out.say(format_comparison(cal.X, X_ref, cal.method, cal.hand_eye_frames, label))
    if as_json:
        out.result(comparison_json(cal, X_ref, reference))
