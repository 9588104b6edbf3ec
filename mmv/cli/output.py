"""How the commands talk to a terminal and to a script.

- A command's result (``--json``, or a file written with ``-o -``) is the only thing on
  stdout; the human summary and the progress then go to stderr.
- ``-q/--quiet`` silences the summary and the progress; warnings and errors still print.
- Progress is a bar on a terminal and whole lines (``label 3/12``, one per step) in a pipe
  or a log file, so that a log reads line by line.
"""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TextIO, cast

import click

STDOUT = "-"  # the file name that means stdout, for every command's -o

Progress = Callable[[int, int], None]


def quiet_option(command: Callable) -> Callable:
    """``-q/--quiet``: no summary and no progress."""
    return click.option("-q", "--quiet", is_flag=True,
                        help="Print no summary and no progress (warnings and errors still "
                             "print).")(command)


def json_option(command: Callable) -> Callable:
    """``--json``: the result as one JSON object on stdout."""
    return click.option("--json", "as_json", is_flag=True,
                        help="Print the result as one JSON object on stdout; the summary "
                             "and progress go to stderr.")(command)


def echo_result(text: str, nl: bool = True) -> None:
    """A command's result on stdout; EBADF (:func:`stdout_failure`) when stdout is closed
    (``>&-``): Python then has no stdout, and click would drop the text without a word."""
    import errno

    if sys.stdout is None:
        raise StdoutFailure(stdout_failure(OSError(errno.EBADF, "stdout is closed")))
    echo_stdout(text, nl=nl)


def echo_stdout(text: str, nl: bool = True) -> None:
    """``click.echo`` to stdout, a failed write (:func:`stdout_failure`) raised as a
    :class:`StdoutFailure` (and only such a write: an OSError elsewhere is not stdout's)."""
    try:
        click.echo(text, nl=nl)
    except OSError as e:
        reason = stdout_failure(e)
        if reason is None:
            raise
        raise StdoutFailure(reason) from None


def stdout_failure(e: BaseException) -> str | None:
    """What went wrong with stdout, in words, when ``e`` is a failed write to it (a closed
    pipe, a closed descriptor, a full disk); None for any other error."""
    import errno

    if not isinstance(e, OSError) or e.filename is not None:
        return None
    reasons = {errno.EPIPE: "the reading end of the pipe closed",
               errno.EBADF: "stdout is closed", errno.ENOSPC: "no space left on the device",
               errno.EDQUOT: "the disk quota is exceeded", errno.EIO: "an input/output error"}
    reason = reasons.get(e.errno) if e.errno is not None else None
    return None if reason is None else f"could not write to stdout: {reason}"


class StdoutFailure(Exception):
    """A write to stdout failed (:func:`stdout_failure`'s reason): raised in place of the
    OSError so that click's own handler, which exits 1 without a word on a closed pipe,
    does not take it."""


def silence_stdout() -> None:
    """Point stdout at /dev/null, so that Python's own flush at exit (of what a failed write
    left in the buffer) prints nothing more."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):
        pass


def is_stdout(path: Path | str | None) -> bool:
    """Whether an ``-o`` value names stdout (``-``)."""
    return path is not None and str(path) == STDOUT


@dataclass
class Output:
    """Where a command's human text goes.

    quiet : print no summary and no progress.
    stdout_taken : stdout carries the result (``--json`` or ``-o -``), so the summary goes to
        stderr.
    stream : the stream of the progress (stderr; a test may give its own).
    """

    quiet: bool = False
    stdout_taken: bool = False
    stream: IO[str] | None = None

    def say(self, text: str) -> None:
        """A line of the human summary."""
        if self.quiet:
            return
        if self.stdout_taken:
            click.echo(text, err=True)
        else:
            echo_stdout(text)

    def note(self, text: str) -> None:
        """Where a file went: always stderr, beside the progress."""
        if not self.quiet:
            click.echo(text, err=True)

    def warn(self, text: str) -> None:
        """A warning: stderr, even with ``--quiet``."""
        click.echo(f"mmv: warning: {text}", err=True)

    def result(self, record: Any) -> None:
        """The result as one JSON object on stdout."""
        echo_result(json.dumps(record, indent=2, allow_nan=False))

    def write(self, path: Path | str, data: bytes | str) -> None:
        """Write a command's output file atomically, or to stdout for ``-`` (a text file)."""
        from mmv.formats.files import write_bytes_atomic

        if is_stdout(path):
            text = data.decode("utf-8") if isinstance(data, bytes) else data
            echo_result(text, nl=not text.endswith("\n"))
            return
        write_bytes_atomic(Path(path), data.encode("utf-8") if isinstance(data, str) else data)

    @contextlib.contextmanager
    def progress(self, label: str) -> Iterator[Progress]:
        """A callable ``(done, total)``: a bar on a terminal, a line per step elsewhere."""
        stream = self.stream if self.stream is not None else sys.stderr
        if self.quiet:
            yield lambda done, total: None
            return
        if _isatty(stream):
            with contextlib.ExitStack() as stack:
                bar: Any = None

                def update(done: int, total: int) -> None:
                    nonlocal bar
                    # Opened on the first step, so that a failure before it is the only line.
                    if bar is None:
                        bar = stack.enter_context(
                            click.progressbar(length=total, label=label,
                                              file=cast(TextIO, stream)))
                    bar.length = total
                    bar.update(done - bar.pos)

                yield update
            return
        last: list[tuple[int, int]] = []

        def line(done: int, total: int) -> None:
            if last and last[-1] == (done, total):
                return
            last.append((done, total))
            click.echo(f"{label} {done}/{total}", file=stream)

        yield line


def _isatty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class AliasedOption(click.Option):
    """An option whose old spellings (``hidden_aliases``) still parse but are left out of
    ``--help``: a rename to a unit-suffixed name that does not break old scripts."""

    def __init__(self, *args: Any, hidden_aliases: tuple[str, ...] = (), **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.hidden_aliases = tuple(hidden_aliases)

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        """Click's help line, without the hidden old spellings."""
        shown = self.opts
        self.opts = [o for o in shown if o not in self.hidden_aliases]
        try:
            return super().get_help_record(ctx)
        finally:
            self.opts = shown


def renamed_option(new: str, old: str, name: str, **kwargs: Any) -> Callable:
    """``click.option`` under the name ``new``, still accepting ``old`` (hidden in --help)."""
    return click.option(new, old, name, cls=AliasedOption, hidden_aliases=(old,), **kwargs)
