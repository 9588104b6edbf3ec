"""The ``mmv`` command line. Each command parses, calls the library, writes, and stays short."""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import click

from mmv.calibration.methods import METHOD_NAMES
from mmv.errors import InputError, MmvError

# mmv's linear algebra is small (a few hundred unknowns at most): BLAS threads only contend
# for the cores, and on a busy 2-core machine they made one SVD of refine's Jacobian take
# 0.5 s instead of 5 ms (calibrate 8.7 s instead of 2.0 s). Set before numpy is imported;
# a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def reports_errors(fn):
    """Turn an :class:`MmvError` into one line on stderr and exit status 2."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except MmvError as e:
            click.echo(f"mmv: error: {e}", err=True)
            sys.exit(2)
    return wrapper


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


@click.group()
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
@click.option("--groups", default=7, show_default=True, help="Calibration groups.")
@click.option("--alpha", "alpha_deg", default=10.0, show_default=True, help="Pitch step, deg.")
@click.option("--beta", "beta_deg", default=10.0, show_default=True, help="Yaw step, deg.")
@click.option("--distance", "distance_mm", default=600.0, show_default=True,
              help="Board distance from the camera at the home pose (arm: of every view), mm.")
@click.option("--board", "board", default="6x6", show_default=True, metavar="COLSxROWS",
              callback=inner_corners_option, help="Chessboard inner corners COLSxROWS.")
@click.option("--board-type", type=click.Choice(["chessboard", "charuco"]),
              default="chessboard", show_default=True, help="The board's kind.")
@click.option("--charuco", "squares", default=None, metavar="SXxSY",
              callback=charuco_squares_option,
              help="ChArUco board of SXxSY squares (not inner corners; docs/formats.md 'squares'), "
                   "OpenCV's layout; implies --board-type charuco.  [default: 5x7]")
@click.option("--square", "square_mm", default=30.0, show_default=True, help="Square, mm.")
@click.option("--marker", "marker_mm", type=float, default=None,
              help="ChArUco marker side, mm.  [default: 0.7 x --square]")
@click.option("--dictionary", default=None,
              help="ChArUco ArUco dictionary (OpenCV's name).  [default: DICT_5X5_100]")
@click.option("--board-roll", "board_roll_deg", default=0.0, show_default=True,
              help="Pan/tilt: the board mounted rolled about its normal by this, deg.")
@click.option("--occlusion", default=0.0, show_default=True,
              help="Fraction of stations (0..1) whose board is partly hidden by occluders.")
@click.option("--occluders", default=1, show_default=True,
              help="With --occlusion: occluders in each hidden station.")
@click.option("--arm", is_flag=True,
              help="A 6-DOF arm session: eye-in-hand camera on a flange, the board on the "
                   "table, end_pose stations with the robot's pose noise.")
@click.option("--eye-to-hand", is_flag=True,
              help="With --arm: the camera fixed above the table and the board on the flange "
                   "(X = T_base_cam).")
@click.option("--arm-tilt", "arm_tilt_deg", default=30.0, show_default=True,
              help="With --arm: largest tilt of the view from the board's normal, deg.")
@click.option("--arm-roll-range", "arm_roll_range_deg", default=360.0, show_default=True,
              help="With --arm: camera roll about its axis, uniform over this range, deg.")
@click.option("--arm-translation-noise", "arm_translation_noise_mm", default=0.1,
              show_default=True, help="With --arm: robot pose noise, std per axis, mm.")
@click.option("--arm-rotation-noise", "arm_rotation_noise_deg", default=0.02,
              show_default=True, help="With --arm: robot pose noise, std per axis, deg.")
@click.option("--arm-correlated-noise", "arm_correlated_noise", default=0.0,
              show_default=True,
              help="With --arm: share (0..1) of the robot's pose noise that is a smooth "
                   "function of the pose, as a miscalibrated arm's is.")
@click.option("--encoder-resolution", "encoder_resolution_deg", default=0.036,
              show_default=True, help="Encoder resolution, deg per count (0: exact).")
@click.option("--motion-error", "motion_error_deg", default=0.01, show_default=True,
              help="Std of the true angle about the commanded one, deg.")
@click.option("--image-noise", default=2.0, show_default=True,
              help="Sensor noise std, grey levels of 255.")
@click.option("--blur", "blur_px", default=0.7, show_default=True, help="Optical blur, px.")
@click.option("--poses-only", is_flag=True,
              help="Write board poses (PnP on noisy corners) instead of images.")
@click.option("--corner-noise", "corner_noise_px", default=0.1, show_default=True,
              help="With --poses-only: corner noise std, px.")
@click.option("--measure", "measure_triples", default=1, show_default=True,
              help="Measure triples for mmv measure.")
@click.option("--intrinsics-images", default=0, show_default=True,
              help="Also render this many views for intrinsics calibration.")
@click.option("--no-camera", is_flag=True,
              help="Leave the intrinsics out of dataset.json (needs --intrinsics-images).")
@click.option("--seed", default=0, show_default=True, help="Random seed: same seed, same bytes.")
@click.pass_context
@reports_errors
def simulate(ctx: click.Context, out_dir: Path, board: tuple[int, int], no_camera: bool,
             **options) -> None:
    """Simulate a bionic-eye (or, with --arm, a robot arm's) capture session into OUT_DIR
    (dataset.json and truth.json)."""
    from mmv.simulator import simulate_session

    config = _simulate_config(ctx, board, no_camera, options)
    with click.progressbar(length=1, label="rendering", file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)
        simulate_session(config, out_dir, progress=None if config.poses_only else progress)
    click.echo(f"wrote {out_dir / 'dataset.json'} and {out_dir / 'truth.json'}")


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
                               "(--arm-tilt, --arm-roll-range) and robot noise")
    else:
        refuse(_ARM_ONLY, "options of --arm sessions")
    if not options["occlusion"]:
        refuse(["occluders"], "needs --occlusion (the fraction of stations to hide)")
    return SimConfig(inner_corners=board, write_camera=not no_camera, **options)


@main.command()
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default="calibration.json", show_default=True)
@click.option("--method", default="refine", show_default=True,
              type=click.Choice(METHOD_NAMES))
@click.option("--group", type=int, default=None, help="For cm: the group to use.")
@click.option("--cross-validate", "cross_validate_k", type=click.IntRange(min=2), default=None,
              help="With refine: K-fold cross-validation over the groups (end-pose datasets: "
                   "also the leave-one-station-out prediction).")
@click.option("--leave-one-out", is_flag=True,
              help="Predict each station from X solved without it (any method), px.")
@click.option("--detector", default="sb", show_default=True,
              type=click.Choice(["sb", "classic", "saddle"]))
@click.option("--workers", default=2, show_default=True, help="Threads for corner detection.")
@reports_errors
def calibrate(dataset_dir: Path, output: Path, method: str, group: int | None, detector: str,
              workers: int, cross_validate_k: int | None, leave_one_out: bool) -> None:
    """Hand-eye calibration of DATASET_DIR; writes the calibration file."""
    from mmv.calibration.methods import method as registered
    from mmv.dataset import load_dataset
    from mmv.files import write_json_atomic
    from mmv.results import calibration_json
    from mmv.session import calibrate_dataset
    from mmv.summary import format_calibration

    if cross_validate_k is not None and not registered(method).has_covariance:
        raise InputError(f"--cross-validate needs --method refine, got --method {method}")
    dataset = load_dataset(dataset_dir)
    run = calibrate_dataset(dataset, method, group, detector, workers, cross_validate_k,
                            leave_one_out)
    click.echo(format_calibration(run, dataset))
    write_json_atomic(output, calibration_json(run, dataset.notes, dataset.setup))
    click.echo(f"wrote {output}")


@main.command()
@click.argument("calibration", type=click.Path(path_type=Path))
@click.argument("truth", type=click.Path(path_type=Path))
@reports_errors
def compare(calibration: Path, truth: Path) -> None:
    """Print a calibration beside the simulator's truth.json, with the errors."""
    from mmv.dataset import load_json
    from mmv.results import X_from_json, load_calibration
    from mmv.summary import format_comparison

    cal = load_calibration(calibration)
    X_true = X_from_json(load_json(truth, "truth file").get("hand_eye", {}))
    click.echo(format_comparison(cal.X, X_true, cal.method))


# Commands that live in their own modules, so that each stays short and owns its imports.
_COMMAND_MODULES = {
    "mmv.cli_measure": ("measure",),
    "mmv.cli_hardware": ("sim_device", "platform", "capture"),
    "mmv.cli_report": ("report", "study"),
    "mmv.cli_interop": ("import_", "export"),
}


def _register_commands() -> None:
    import importlib

    for module_name, names in _COMMAND_MODULES.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name != module_name:
                raise
            continue
        for name in names:
            cmd = getattr(module, name, None)
            if cmd is not None:
                main.add_command(cmd)


_register_commands()
