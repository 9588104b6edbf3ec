"""What every command of the ``mmv`` command line shares: the one failure line, the command
and group classes that give it, and the options several commands take."""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Callable
from typing import Any, NoReturn

import click

from mmv.cli.output import StdoutFailure, renamed_option, silence_stdout, stdout_failure
from mmv.errors import MmvError, ParameterError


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
# out so that --help loads no OpenCV (tests/mmv/cli/test_cli_detector.py ties them).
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


# The options of a simulated session that `mmv simulate` and `mmv capture --simulate` both
# take: defined once, so that both commands read them alike. Each command words its own
# help where the context differs (capture's apply with --simulate only).
_SESSION_OPTIONS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "alpha_deg": (("--alpha-deg", "--alpha", "alpha_deg"),
                  dict(default=10.0, show_default=True, help="Pitch step, deg.")),
    "beta_deg": (("--beta-deg", "--beta", "beta_deg"),
                 dict(default=10.0, show_default=True, help="Yaw step, deg.")),
    "board": (("--board", "board"),
              dict(default="6x6", show_default=True, metavar="COLSxROWS",
                   callback=inner_corners_option, help="Chessboard inner corners COLSxROWS.")),
    "square_mm": (("--square-mm", "--square", "square_mm"),
                  dict(default=30.0, show_default=True, help="Square, mm.")),
    "distance_mm": (("--distance-mm", "--distance", "distance_mm"),
                    dict(default=600.0, show_default=True,
                         help="Board distance from the camera at the home pose, mm.")),
    "motion_error_deg": (("--motion-error-deg", "--motion-error", "motion_error_deg"),
                         dict(default=0.01, show_default=True,
                              help="Std of the true angle about the commanded one, deg.")),
    "image_noise": (("--image-noise", "image_noise"),
                    dict(default=2.0, show_default=True,
                         help="Sensor noise std, grey levels of 255.")),
}


def session_option(name: str, help: str | None = None) -> Callable:
    """The decorator of one simulated-session option (``_SESSION_OPTIONS``), with the
    command's own ``help`` where it gives one."""
    decls, kwargs = _SESSION_OPTIONS[name]
    if help is not None:
        kwargs = {**kwargs, "help": help}
    if len(decls) == 3:  # (new, old, name): the old spelling still accepted
        return renamed_option(*decls, **kwargs)
    return click.option(*decls, **kwargs)
