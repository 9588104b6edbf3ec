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
        if not self.quiet:
            click.echo(text, err=self.stdout_taken)

    def note(self, text: str) -> None:
        """Where a file went: always stderr, beside the progress."""
        if not self.quiet:
            click.echo(text, err=True)

    def warn(self, text: str) -> None:
        """A warning: stderr, even with ``--quiet``."""
        click.echo(f"mmv: warning: {text}", err=True)

    def result(self, record: Any) -> None:
        """The result as one JSON object on stdout."""
        click.echo(json.dumps(record, indent=2, allow_nan=False))

    def write(self, path: Path | str, data: bytes | str) -> None:
        """Write a command's output file atomically, or to stdout for ``-`` (a text file)."""
        from mmv.files import write_bytes_atomic

        if is_stdout(path):
            text = data.decode("utf-8") if isinstance(data, bytes) else data
            click.echo(text, nl=not text.endswith("\n"))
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
