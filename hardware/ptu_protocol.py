"""The ASCII dialect of FLIR / Directed Perception pan-tilt units, as pure functions.

Wording follows the PTU-D46 user's manual (v2.14, "Command reference", sec. 4) and the E Series
command reference, which share it:

- A command is a mnemonic, optionally followed by a signed integer, ended by a delimiter; we
  always send a space (``PP1000 ``). ``PP``/``TP`` set or query the absolute pan/tilt position,
  ``PO``/``TO`` an offset from the current one, ``A`` waits until every move is done,
  ``PR``/``TR`` query the resolution in arc-seconds per position, ``PN``/``PX``/``TN``/``TX``
  the minimum and maximum positions, ``ED`` turns the echo of received characters off and
  ``FT`` selects terse feedback.
- A reply is ``*`` for success, with the value after it for a query (``* 100`` terse,
  ``* Current Pan position is 100`` verbose), or ``!`` and a message for an error
  (``! Maximum allowable Pan position is 3090``); a unit ends it with CR LF.
- At power-up a unit is verbose and echoes what it receives, so the echoed command comes
  first on the reply's line (``PP * Current Pan position is 0``).
- ``H`` is *halt* in this dialect, not home, and ``R`` resets (recalibrates by running to the
  limits). Home is position 0, the one the reset establishes, so the driver moves there with
  ``PP0``/``TP0``.

Tilt is pitch, pan is yaw; positive positions are positive angles (``docs/conventions.md``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from mmv.errors import HardwareError

Axis = Literal["P", "T"]
"""``"P"`` pan (yaw) or ``"T"`` tilt (pitch), the first letter of every axis mnemonic."""

PAN: Axis = "P"
TILT: Axis = "T"

DELIMITER = b" "
AWAIT = "A"
ECHO_OFF = "ED"
TERSE = "FT"

ARCSEC_PER_DEG = 3600.0

_MNEMONIC = re.compile(r"[A-Z]{1,2}(-?\d+)?")
# With its exponent: "1e-300" is that number (and refused as a resolution), not 1.
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


class GarbledReply(HardwareError):
    """A reply that is neither ``*`` nor ``!`` (line noise, a banner, half a line)."""


@dataclass(frozen=True)
class PtuReply:
    """One parsed reply line.

    Parameters
    ----------
    ok : bool
        True for ``*``, False for ``!``.
    text : str
        What followed the marker, stripped: the value or message; empty for a bare ``*``.
    """

    ok: bool
    text: str


def encode_command(command: str) -> bytes:
    """Bytes to send for ``command`` (e.g. ``"PP1000"`` -> ``b"PP1000 "``).

    Raises
    ------
    ValueError
        ``command`` is not one mnemonic with an optional integer: a programming error.
    """
    if not _MNEMONIC.fullmatch(command):
        raise ValueError(f"not a PTU command: {command!r}")
    return command.encode("ascii") + DELIMITER


def position_command(axis: Axis, counts: int | None = None) -> str:
    """``PP``/``TP`` query, or ``PP<counts>``/``TP<counts>`` to set an absolute position."""
    return f"{axis}P" if counts is None else f"{axis}P{int(counts)}"


def resolution_command(axis: Axis) -> str:
    """``PR``/``TR``: query arc-seconds per position."""
    return f"{axis}R"


def limit_commands(axis: Axis) -> tuple[str, str]:
    """(minimum, maximum) position queries: ``("PN", "PX")`` or ``("TN", "TX")``."""
    return f"{axis}N", f"{axis}X"


def parse_reply(line: bytes, command: str | None = None) -> PtuReply:
    """Parse one reply line, with or without its CR LF.

    Parameters
    ----------
    line : bytes
        The bytes up to and including the line end.
    command : str, optional
        The command this answers, without delimiter. When given, an echo of it before the
        marker (a unit at power-up) is accepted; any other text there is garbage.

    Raises
    ------
    GarbledReply
        Not ASCII, no marker, or unexpected text before the marker.
    """
    try:
        text = line.decode("ascii").strip("\r\n")
    except UnicodeDecodeError:
        raise GarbledReply(f"garbled reply {line!r}: not ASCII") from None
    if not text.isprintable():
        raise GarbledReply(f"garbled reply {line!r}: control characters")
    markers = [i for i in (text.find("*"), text.find("!")) if i >= 0]
    if not markers:
        raise GarbledReply(f"garbled reply {line!r}: neither '*' nor '!'")
    at = min(markers)
    echo = text[:at].strip()
    if echo and (command is None or echo.upper() != command.upper()):
        raise GarbledReply(f"garbled reply {line!r}: unexpected {echo!r} before the reply")
    return PtuReply(ok=text[at] == "*", text=text[at + 1 :].strip())


def int_from_reply(reply: PtuReply) -> int:
    """The integer a query answered, terse (``100``) or verbose (``Current ... is 100``).

    Raises
    ------
    GarbledReply
        No integer in the reply.
    """
    number = _number_text(reply, "integer")
    if "." in number or "e" in number.lower():
        raise GarbledReply(f"garbled reply {reply.text!r}: no integer")
    return int(number)


def float_from_reply(reply: PtuReply) -> float:
    """The number a query answered (``185.1428 seconds arc per Pan position`` -> 185.1428).

    Raises
    ------
    GarbledReply
        No number in the reply.
    """
    return float(_number_text(reply, "number"))


def _number_text(reply: PtuReply, what: str) -> str:
    # The first number: terse replies hold only it, verbose ones put words around it.
    match = _NUMBER.search(reply.text)
    if match is None:
        raise GarbledReply(f"garbled reply {reply.text!r}: no {what}")
    return match.group()


def deg_from_counts(counts: int, arcsec_per_count: float) -> float:
    """Angle, deg, of a position in counts at the resolution the unit reports, arcsec/count."""
    # Multiplying before dividing keeps e.g. 278 * 129.6 / 3600 at 10.008 to the last digit;
    # rounding to 1e-10 deg (far below any encoder) drops the float tail of -24 counts'
    # -0.8639999999999999 that would otherwise fill the dataset.
    return round(counts * arcsec_per_count / ARCSEC_PER_DEG, 10)


def counts_from_deg(angle_deg: float, arcsec_per_count: float) -> int:
    """Nearest position, counts, to an angle, deg, at ``arcsec_per_count``."""
    return round(angle_deg * ARCSEC_PER_DEG / arcsec_per_count)
