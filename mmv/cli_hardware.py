"""``mmv sim-device`` and ``mmv platform``: a simulated unit and manual control of a rig.

``mmv.cli`` registers :data:`sim_device` and :data:`platform`. Angles are in degrees.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import click

from mmv.errors import MmvError

if TYPE_CHECKING:
    from mmv.hardware.platform import PlatformState
    from mmv.hardware.ptu import PtuPlatform

F = TypeVar("F", bound=Callable[..., Any])


class _MmvFailure(click.ClickException):
    """An :class:`MmvError` shown as one line on stderr, exit status 2."""

    exit_code = 2


def _one_line_errors(command: F) -> F:
    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except MmvError as exc:
            raise _MmvFailure(str(exc)) from exc

    return wrapper  # type: ignore[return-value]


@click.command("sim-device")
@click.option(
    "--resolution-deg",
    type=float,
    default=0.036,
    show_default=True,
    help="Degrees per encoder count (the reference platform's 0.036 deg).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the motion error.")
@click.option(
    "--motion-error-deg",
    type=float,
    default=0.0,
    show_default=True,
    help="Standard deviation of where a move truly ends around the commanded angle, deg.",
)
@click.option(
    "--speed-deg-s", type=float, default=60.0, show_default=True, help="Axis speed, deg/s."
)
@click.option(
    "--run-s",
    type=float,
    default=None,
    help="Stop after this many seconds (default: run until Ctrl-C).",
)
@_one_line_errors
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


@click.group("platform")
@click.option("--port", required=True, help="Serial device, pty path or pyserial URL of the unit.")
@click.option(
    "--timeout-s", type=float, default=1.0, show_default=True, help="Wait for one reply, s."
)
@click.option(
    "--move-timeout-s", type=float, default=60.0, show_default=True, help="Wait for a move, s."
)
@click.pass_context
def platform(ctx: click.Context, port: str, timeout_s: float, move_timeout_s: float) -> None:
    """Manual control of a pan/tilt unit (FLIR / Directed Perception PTU dialect)."""
    ctx.obj = {"port": port, "timeout_s": timeout_s, "move_timeout_s": move_timeout_s}


def _open(ctx: click.Context) -> PtuPlatform:
    # Imported here so that `mmv --help` does not load pyserial.
    from mmv.hardware.ptu import PtuPlatform

    return PtuPlatform(
        ctx.obj["port"], timeout_s=ctx.obj["timeout_s"], move_timeout_s=ctx.obj["move_timeout_s"]
    )


def _echo_state(state: PlatformState) -> None:
    click.echo(f"pitch {state.pitch_deg:.4f} deg, yaw {state.yaw_deg:.4f} deg")


@platform.command("status")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.pass_context
@_one_line_errors
def status(ctx: click.Context, as_json: bool) -> None:
    """Print the encoder angles, the limits and the resolution."""
    with _open(ctx) as unit:
        state, limits, resolution = unit.read_state(), unit.limits, unit.resolution
    record = {
        "port": ctx.obj["port"],
        "pitch_deg": state.pitch_deg,
        "yaw_deg": state.yaw_deg,
        "limits_deg": {
            "pitch": [limits.pitch_min_deg, limits.pitch_max_deg],
            "yaw": [limits.yaw_min_deg, limits.yaw_max_deg],
        },
        "resolution_deg": {"pitch": resolution.pitch_deg, "yaw": resolution.yaw_deg},
    }
    if as_json:
        click.echo(json.dumps(record))
        return
    _echo_state(state)
    click.echo(
        f"limits: pitch [{limits.pitch_min_deg:g}, {limits.pitch_max_deg:g}] deg, "
        f"yaw [{limits.yaw_min_deg:g}, {limits.yaw_max_deg:g}] deg"
    )
    click.echo(f"resolution: pitch {resolution.pitch_deg:g}, yaw {resolution.yaw_deg:g} deg/count")


@platform.command("goto")
@click.option("--pitch", "pitch_deg", type=float, required=True, help="Target pitch, deg.")
@click.option("--yaw", "yaw_deg", type=float, required=True, help="Target yaw, deg.")
@click.pass_context
@_one_line_errors
def goto(ctx: click.Context, pitch_deg: float, yaw_deg: float) -> None:
    """Move to (pitch, yaw) and return when the move is done; print the encoder angles."""
    with _open(ctx) as unit:
        unit.move_to(pitch_deg, yaw_deg, wait=True)
        state = unit.read_state()
    _echo_state(state)


@platform.command("home")
@click.pass_context
@_one_line_errors
def home(ctx: click.Context) -> None:
    """Move to the home position (encoder zero) and wait until there."""
    with _open(ctx) as unit:
        unit.home()
        state = unit.read_state()
    _echo_state(state)
