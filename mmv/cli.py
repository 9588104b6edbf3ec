"""The ``mmv`` command line. Each command parses, calls the library, writes, and stays short."""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import click

from mmv.errors import MmvError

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


def inner_corners_option(ctx: click.Context, param: click.Parameter,
                         value: str) -> tuple[int, int]:
    """Click callback: ``COLSxROWS`` inner corners as (columns, rows)."""
    try:
        c, r = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected COLSxROWS, e.g. 6x6") from None
    return c, r


@click.group()
@click.version_option(package_name="mmv")
def main() -> None:
    """mmv: hand-eye calibration and monocular motion stereo for pan/tilt camera platforms."""


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--groups", default=7, show_default=True, help="Calibration groups.")
@click.option("--alpha", "alpha_deg", default=10.0, show_default=True, help="Pitch step, deg.")
@click.option("--beta", "beta_deg", default=10.0, show_default=True, help="Yaw step, deg.")
@click.option("--distance", "distance_mm", default=600.0, show_default=True,
              help="Board distance from the camera at the home pose, mm.")
@click.option("--board", "board", default="6x6", show_default=True,
              callback=inner_corners_option, help="Inner corners COLSxROWS.")
@click.option("--square", "square_mm", default=30.0, show_default=True, help="Square, mm.")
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
@reports_errors
def simulate(out_dir: Path, board: tuple[int, int], no_camera: bool, **options) -> None:
    """Simulate a bionic-eye capture session into OUT_DIR (dataset.json and truth.json)."""
    from mmv.simulator import SimConfig, simulate_session

    config = SimConfig(inner_corners=board, write_camera=not no_camera, **options)
    with click.progressbar(length=1, label="rendering", file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)
        simulate_session(config, out_dir, progress=None if config.poses_only else progress)
    click.echo(f"wrote {out_dir / 'dataset.json'} and {out_dir / 'truth.json'}")


@main.command()
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default="calibration.json", show_default=True)
@click.option("--method", default="refine", show_default=True,
              type=click.Choice(["bm", "lm", "cm", "tsai", "park", "horaud", "andreff",
                                 "daniilidis", "refine"]))
@click.option("--group", type=int, default=None, help="For cm: the group to use.")
@click.option("--cross-validate", "cross_validate_k", type=click.IntRange(min=2), default=None,
              help="With refine: K-fold cross-validation over the groups.")
@click.option("--detector", default="sb", show_default=True, type=click.Choice(["sb", "classic"]))
@click.option("--workers", default=2, show_default=True, help="Threads for corner detection.")
@reports_errors
def calibrate(dataset_dir: Path, output: Path, method: str, group: int | None, detector: str,
              workers: int, cross_validate_k: int | None) -> None:
    """Hand-eye calibration of DATASET_DIR; writes the calibration file."""
    from mmv.dataset import load_dataset
    from mmv.files import write_json_atomic
    from mmv.pipeline import calibrate_dataset
    from mmv.results import calibration_json
    from mmv.summary import format_calibration

    dataset = load_dataset(dataset_dir)
    run = calibrate_dataset(dataset, method, group, detector, workers, cross_validate_k)
    click.echo(format_calibration(run, dataset))
    write_json_atomic(output, calibration_json(run, dataset.notes))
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
