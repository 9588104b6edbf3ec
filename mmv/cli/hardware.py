"""``mmv sim-device``, ``mmv platform`` and ``mmv capture``: a simulated unit, manual control
of a rig, and the capture protocol.

:mod:`mmv.cli.main` registers :data:`sim_device`, :data:`platform` and :data:`capture`.
Angles are in degrees.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from mmv.cli.common import MmvCommand, MmvGroup, session_option
from mmv.cli.output import Output, quiet_option
from mmv.errors import MmvError

# Timeouts and speeds: a positive number of seconds or deg/s (NaN and inf are refused for
# every flag, mmv.cli.common.MmvCommand).
_POSITIVE = click.FloatRange(min=0, min_open=True)
F = TypeVar("F", bound=Callable[..., Any])

if TYPE_CHECKING:
    from mmv.capture import CaptureSummary, PlanOptions
    from mmv.hardware.platform import PlatformState
    from mmv.hardware.ptu import PtuPlatform

_Progress = Callable[[int, int], None]


@click.command("sim-device", cls=MmvCommand)
@click.option(
    "--resolution-deg",
    type=_POSITIVE,
    default=0.036,
    show_default=True,
    help="Degrees per encoder count (the reference platform's 0.036 deg).",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the motion error.")
@click.option(
    "--motion-error-deg",
    type=click.FloatRange(min=0),
    default=0.0,
    show_default=True,
    help="Standard deviation of where a move truly ends around the commanded angle, deg.",
)
@click.option(
    "--speed-deg-s", type=_POSITIVE, default=60.0, show_default=True, help="Axis speed, deg/s."
)
@click.option(
    "--run-s",
    type=click.FloatRange(min=0),
    default=None,
    help="Stop after this many seconds (default: run until Ctrl-C).",
)
def sim_device(
    resolution_deg: float,
    seed: int,
    motion_error_deg: float,
    speed_deg_s: float,
    run_s: float | None,
) -> None:
    """Start a simulated PTU on a pseudo-terminal and print its port path."""
    from mmv.hardware.sim_unit import SimPtuUnit

    with SimPtuUnit(
        seed=seed,
        resolution_deg=resolution_deg,
        speed_deg_s=speed_deg_s,
        motion_error_deg=motion_error_deg,
    ) as unit:
        stop_s = None if run_s is None else time.monotonic() + run_s
        try:
            # The path alone on stdout, so that scripts can read it; the chatter goes to stderr.
            click.echo(unit.port)
            click.echo("simulated PTU running; Ctrl-C to stop", err=True)
            while stop_s is None or time.monotonic() < stop_s:
                time.sleep(0.05)
        except KeyboardInterrupt:
            click.echo("stopped", err=True)


# The unit's connection. Accepted before the subcommand (`mmv platform --port P status`) and
# after it (`mmv platform status --port P`); a value after it wins.
_UNIT_DEFAULTS: dict[str, Any] = {
    "port": None, "baud": 9600, "timeout_s": 1.0, "move_timeout_s": 60.0
}


def _unit_options(command: F) -> F:
    """``--port``, ``--baud``, ``--timeout-s``, ``--move-timeout-s``, all defaulting to None
    so that :func:`_unit_settings` can tell which were given where."""
    options = [
        click.option("--port", default=None,
                     help="Serial device, pty path or pyserial URL of the unit.  [required]"),
        click.option("--baud", type=click.IntRange(min=1), default=None,
                     help="Baud rate of the serial line.  [default: 9600, the unit's factory "
                          "setting]"),
        click.option("--timeout-s", type=_POSITIVE, default=None,
                     help="Wait for one reply, s.  [default: 1.0]"),
        click.option("--move-timeout-s", type=_POSITIVE, default=None,
                     help="Wait for a move, s.  [default: 60.0]"),
    ]
    for option in reversed(options):
        command = option(command)
    return command


@click.group("platform", cls=MmvGroup)
@_unit_options
@click.pass_context
def platform(ctx: click.Context, **unit: Any) -> None:
    """Manual control of a pan/tilt unit (FLIR / Directed Perception PTU dialect).

    The connection options may come before or after the subcommand.
    """
    ctx.obj = unit


def _unit_settings(ctx: click.Context, given: dict[str, Any]) -> dict[str, Any]:
    settings = dict(_UNIT_DEFAULTS)
    for source in (ctx.obj or {}, given):
        settings.update({k: v for k, v in source.items() if v is not None})
    if settings["port"] is None:
        raise click.UsageError("--port is needed (before or after the subcommand), e.g. "
                               "mmv platform status --port /dev/ttyUSB0")
    return settings


def _open(settings: dict[str, Any]) -> PtuPlatform:
    # Imported here so that `mmv --help` does not load pyserial.
    from mmv.hardware.ptu import PtuPlatform

    return PtuPlatform(
        settings["port"], baudrate=settings["baud"], timeout_s=settings["timeout_s"],
        move_timeout_s=settings["move_timeout_s"]
    )


def _echo_state(state: PlatformState) -> None:
    click.echo(f"pitch {state.pitch_deg:.4f} deg, yaw {state.yaw_deg:.4f} deg")


@platform.command("status")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@_unit_options
@click.pass_context
def status(ctx: click.Context, as_json: bool, **unit_options: Any) -> None:
    """Print the encoder angles, the limits and the resolution."""
    settings = _unit_settings(ctx, unit_options)
    with _open(settings) as unit:
        state, limits, resolution = unit.read_state(), unit.limits, unit.resolution
    record = {
        "port": settings["port"],
        "baud": settings["baud"],
        "pitch_deg": state.pitch_deg,
        "yaw_deg": state.yaw_deg,
        "limits_deg": {
            "pitch": [limits.pitch_min_deg, limits.pitch_max_deg],
            "yaw": [limits.yaw_min_deg, limits.yaw_max_deg],
        },
        "resolution_deg": {"pitch": resolution.pitch_deg_per_count,
                           "yaw": resolution.yaw_deg_per_count},
    }
    if as_json:
        click.echo(json.dumps(record))
        return
    _echo_state(state)
    click.echo(
        f"limits: pitch [{limits.pitch_min_deg:g}, {limits.pitch_max_deg:g}] deg, "
        f"yaw [{limits.yaw_min_deg:g}, {limits.yaw_max_deg:g}] deg"
    )
    click.echo(f"resolution: pitch {resolution.pitch_deg_per_count:g}, "
               f"yaw {resolution.yaw_deg_per_count:g} deg/count")


@platform.command("goto")
@click.option("--pitch", "pitch_deg", type=float, required=True, help="Target pitch, deg.")
@click.option("--yaw", "yaw_deg", type=float, required=True, help="Target yaw, deg.")
@_unit_options
@click.pass_context
def goto(ctx: click.Context, pitch_deg: float, yaw_deg: float, **unit_options: Any) -> None:
    """Move to (pitch, yaw) and return when the move is done; print the encoder angles."""
    with _open(_unit_settings(ctx, unit_options)) as unit:
        unit.move_to(pitch_deg, yaw_deg, wait=True)
        state = unit.read_state()
    _echo_state(state)


@platform.command("home")
@_unit_options
@click.pass_context
def home(ctx: click.Context, **unit_options: Any) -> None:
    """Move to the home position (encoder zero) and wait until there."""
    with _open(_unit_settings(ctx, unit_options)) as unit:
        unit.home()
        state = unit.read_state()
    _echo_state(state)


# Options that make the plan (and, with --simulate, the rig): stored in OUT_DIR, so they
# cannot be given again with --resume.
_PLAN_OPTIONS = ("groups", "alpha_deg", "beta_deg", "range_deg", "seed", "measure",
                 "both_directions")
_RIG_OPTIONS = ("board", "square_mm", "distance_mm", "motion_error_deg", "image_noise")


@click.command("capture", cls=MmvCommand)
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--port", help="Serial device, pty path or pyserial URL of the unit.")
@click.option("--baud", type=click.IntRange(min=1), default=9600, show_default=True,
              help="Baud rate of the unit's serial line (9600: its factory setting).")
@click.option("--camera", help="OpenCV camera: device index, video or image-sequence file, URL.")
@click.option(
    "--intrinsics",
    type=click.Path(exists=True, path_type=Path),
    help="The camera's intrinsics: a calibration.json, a dataset folder or its dataset.json, "
         "an OpenCV FileStorage YAML/XML or a ROS camera_info YAML.",
)
@click.option(
    "--simulate", is_flag=True, help="Capture from a simulated unit and camera; writes truth.json."
)
@click.option("--resume", is_flag=True, help="Continue the interrupted capture in OUT_DIR.")
@click.option("--groups", default=7, show_default=True, help="Calibration groups.")
@session_option("alpha_deg")
@session_option("beta_deg")
@click.option(
    "--range-deg",
    default=15.0,
    show_default=True,
    help="Every station stays within +-this of home on both axes, deg (and in the limits).",
)
@click.option("--measure", default=0, show_default=True, help="Measure triples after the groups.")
@click.option("--both-directions", is_flag=True,
              help="Every other triple steps the other way (-alpha, -beta), so each joint is "
                   "reached from both sides: what backlash and --kinematics need.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of the start poses (and rig).")
@click.option(
    "--settle-frames",
    default=5,
    type=click.IntRange(min=0),
    show_default=True,
    help="Camera frames dropped after each move, so the image is not stale.",
)
@click.option("--settle-s", default=0.0, show_default=True, type=click.FloatRange(min=0),
              help="Pause after each move, s.")
@session_option("board", help="Inner corners COLSxROWS.")
@session_option("square_mm")
@session_option("distance_mm", help="With --simulate: board distance at the home pose, mm.")
@session_option("motion_error_deg", help="With --simulate: std of where a move truly ends, deg.")
@session_option("image_noise", help="With --simulate: sensor noise std, grey levels of 255.")
@click.option(
    "--timeout-s", type=_POSITIVE, default=1.0, show_default=True, help="Wait for one reply, s."
)
@click.option(
    "--move-timeout-s", type=_POSITIVE, default=60.0, show_default=True, help="Wait for a move, s."
)
@quiet_option
@click.pass_context
def capture(ctx: click.Context, out_dir: Path, simulate: bool, resume: bool, quiet: bool,
            **o: Any) -> None:
    """Run the capture protocol into OUT_DIR (dataset.json and images/), saved as it goes.

    Either --port, --camera and --intrinsics (a real rig), or --simulate.
    """
    _check_capture_options(ctx, simulate, resume, o)
    from mmv.capture import PlanOptions

    plan = None if resume else PlanOptions(**{name: o[name] for name in _PLAN_OPTIONS})
    out = Output(quiet)
    with out.progress("capturing") as progress:
        try:
            summary = (
                _capture_simulated(out_dir, plan, o, progress)
                if simulate
                else _capture_real(out_dir, plan, o, progress)
            )
        except KeyboardInterrupt:
            raise MmvError(
                f"interrupted; {out_dir} holds a valid dataset of what was captured, "
                "continue it with --resume"
            ) from None
    out.say(f"captured {summary.captured} stations ({summary.done} of {summary.total}) "
            f"into {out_dir / 'dataset.json'}")


def _check_capture_options(
    ctx: click.Context, simulate: bool, resume: bool, options: dict[str, Any]
) -> None:
    given = {
        name
        for name in options
        if ctx.get_parameter_source(name) != click.core.ParameterSource.DEFAULT
    }
    real = {"port", "camera", "intrinsics"} & {k for k, v in options.items() if v is not None}
    if simulate and real:
        raise click.UsageError(f"--simulate takes no {', '.join(sorted(real))}")
    if not simulate:
        needed = {"port", "camera"} | (set() if resume else {"intrinsics"})
        missing = sorted(needed - real)
        if missing:
            raise click.UsageError(
                f"a real capture needs --{', --'.join(missing)} (or use --simulate)"
            )
    if resume:
        stored = [p.opts[0] for p in ctx.command.params if p.name in given
                  and p.name in _PLAN_OPTIONS + _RIG_OPTIONS]
        if stored:
            raise click.UsageError(
                f"--resume continues the plan stored in OUT_DIR; drop {', '.join(stored)}"
            )


def _capture_simulated(
    out_dir: Path, plan: PlanOptions | None, o: dict[str, Any], progress: _Progress
) -> CaptureSummary:
    from mmv.sim.camera import SimRig, capture_simulated
    from mmv.sim.world import SimConfig

    rig = None
    if plan is not None:
        scene = SimConfig(
            seed=o["seed"],
            distance_mm=o["distance_mm"],
            inner_corners=o["board"],
            square_mm=o["square_mm"],
            motion_error_deg=o["motion_error_deg"],
            image_noise=o["image_noise"],
        )
        rig = SimRig(scene)
    return capture_simulated(
        out_dir, rig=rig, options=plan, timeout_s=o["timeout_s"], progress=progress
    )


def _capture_real(
    out_dir: Path, plan: PlanOptions | None, o: dict[str, Any], progress: _Progress
) -> CaptureSummary:
    from mmv.calibration.boards import Board
    from mmv.capture import check_camera_size, plan_capture, run_capture, start_capture
    from mmv.formats.camera_files import read_intrinsics
    from mmv.hardware.camera import OpenCvCamera, capture_source
    from mmv.hardware.ptu import PtuPlatform

    # Read before the ports open, so a bad intrinsics file costs nothing.
    new = None if plan is None else (plan, read_intrinsics(o["intrinsics"]))
    with (
        PtuPlatform(
            o["port"], baudrate=o["baud"], timeout_s=o["timeout_s"],
            move_timeout_s=o["move_timeout_s"]
        ) as unit,
        OpenCvCamera(capture_source(o["camera"]), flush_frames=o["settle_frames"]) as camera,
    ):
        if new is not None:
            check_camera_size(camera, new[1])
            start_capture(
                out_dir,
                plan_capture(unit.limits, unit.resolution, new[0]),
                new[1],
                Board(o["board"], o["square_mm"]),
                unit.resolution,
            )
        return run_capture(out_dir, unit, camera, settle_s=o["settle_s"], progress=progress)
