"""A :class:`~mmv.hardware.platform.Platform` for FLIR / Directed Perception pan-tilt units.

The dialect is in :mod:`mmv.hardware.ptu_protocol`. The port is opened with
``serial.serial_for_url``, so a device path, a pty (the simulated unit) and pyserial URLs such as
``loop://`` or ``socket://host:port`` all work.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import serial

from mmv.errors import HardwareError, HardwareTimeout, InputError
from mmv.hardware import ptu_protocol as proto
from mmv.hardware.platform import Limits, Platform, PlatformState, Resolution

T = TypeVar("T")

# A position or limit a unit reports is within a turn either way.
MAX_REPORTED_DEG = 360.0
# The range of encoder steps a pan/tilt unit may report, arcsec per count (0.001 to 10 deg).
MIN_ARCSEC_PER_COUNT = 3.6
MAX_ARCSEC_PER_COUNT = 36000.0


class _NoReply(Exception):
    """Internal: nothing, or half a line, arrived before the timeout."""


class PtuPlatform(Platform):
    """One eye module driven by a PTU over a serial port.

    Opening puts the unit into the state the driver relies on whatever state it was in
    (verbose and echoing at power-up): it discards what is waiting on the port (the power-up
    banner), sends ``ED`` and ``FT``, then reads the resolution and limits.

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    baudrate : int
        The unit's baud rate (9600 at the factory).
    timeout_s : float
        Longest wait, s, for one reply line.
    move_timeout_s : float
        Longest wait, s, for ``A`` (await) to answer, i.e. for a move to finish.
    retries : int
        How many times a command is sent again after no reply or a garbled one. Every command
        the driver sends is idempotent (absolute positions, queries, await), which is why it
        never uses the offset commands ``PO``/``TO``.

    Raises
    ------
    mmv.errors.HardwareError
        The port cannot be opened, or the unit refuses or garbles the set-up commands.
    mmv.errors.HardwareTimeout
        The unit does not answer.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 9600,
        timeout_s: float = 1.0,
        move_timeout_s: float = 60.0,
        retries: int = 2,
    ) -> None:
        if timeout_s <= 0 or move_timeout_s <= 0:
            raise InputError(f"timeouts must be positive, got {timeout_s} s and {move_timeout_s} s")
        if retries < 0:
            raise InputError(f"retries must be 0 or more, got {retries}")
        self._port_name = port
        self._timeout_s = timeout_s
        self._move_timeout_s = move_timeout_s
        self._retries = retries
        try:
            self._serial = serial.serial_for_url(
                port, baudrate=baudrate, timeout=timeout_s, write_timeout=timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise HardwareError(f"cannot open PTU port {port!r}: {exc}") from exc
        try:
            self._set_up()
        except BaseException:
            self._serial.close()
            raise

    def _set_up(self) -> None:
        self._discard_input()
        self._transact(proto.ECHO_OFF)
        self._transact(proto.TERSE)
        self._arcsec_per_count = {
            axis: self._transact(proto.resolution_command(axis), proto.float_from_reply)
            for axis in (proto.TILT, proto.PAN)
        }
        for axis, arcsec in self._arcsec_per_count.items():
            # A unit's step is a fraction of an arcsecond to a few degrees; anything outside
            # that is a corrupted reply, and would turn every count into nonsense angles.
            if not MIN_ARCSEC_PER_COUNT <= arcsec <= MAX_ARCSEC_PER_COUNT:
                raise HardwareError(
                    f"PTU on {self._port_name!r} reports a resolution of {arcsec} arcsec per "
                    f"{'tilt' if axis == proto.TILT else 'pan'} position; a unit's is "
                    f"{MIN_ARCSEC_PER_COUNT:g} to {MAX_ARCSEC_PER_COUNT:g}"
                )
        self._limit_counts = {
            axis: tuple(
                self._transact(query, proto.int_from_reply) for query in proto.limit_commands(axis)
            )
            for axis in (proto.TILT, proto.PAN)
        }
        for axis, (low, high) in self._limit_counts.items():
            low_deg, high_deg = self._counts_deg(axis, low, "limit"), \
                self._counts_deg(axis, high, "limit")
            if not low_deg <= 0.0 <= high_deg:
                raise HardwareError(
                    f"PTU on {self._port_name!r} reports {_axis_name(axis)} limits "
                    f"[{low_deg:g}, {high_deg:g}] deg, which do not hold its home (0)"
                )

    @property
    def port(self) -> str:
        """The port this driver opened."""
        return self._port_name

    @property
    def resolution(self) -> Resolution:
        """Degrees per count as the unit reported them (``TR``, ``PR``)."""
        return Resolution(pitch_deg_per_count=self._deg(proto.TILT, 1),
                          yaw_deg_per_count=self._deg(proto.PAN, 1))

    @property
    def limits(self) -> Limits:
        """The limits the unit reported (``TN``/``TX``, ``PN``/``PX``), deg."""
        (tilt_min, tilt_max), (pan_min, pan_max) = (
            self._limit_counts[proto.TILT],
            self._limit_counts[proto.PAN],
        )
        return Limits(
            pitch_min_deg=self._deg(proto.TILT, tilt_min),
            pitch_max_deg=self._deg(proto.TILT, tilt_max),
            yaw_min_deg=self._deg(proto.PAN, pan_min),
            yaw_max_deg=self._deg(proto.PAN, pan_max),
        )

    def counts_from_deg(self, pitch_deg: float, yaw_deg: float) -> tuple[int, int]:
        """The (tilt, pan) positions, counts, the unit is sent for a target in deg."""
        return (
            proto.counts_from_deg(pitch_deg, self._arcsec_per_count[proto.TILT]),
            proto.counts_from_deg(yaw_deg, self._arcsec_per_count[proto.PAN]),
        )

    def move_to(self, pitch_deg: float, yaw_deg: float, *, wait: bool = True) -> None:
        """Send ``TP``/``PP`` for the target, deg; with ``wait``, then ``A``.

        The limits are checked on the counts the unit would receive, i.e. after rounding to
        the nearest position, since that is what the unit itself checks.

        Raises
        ------
        mmv.errors.InputError
            The target is outside the limits; nothing was sent. An InputError rather than a
            HardwareError because the unit is fine: the argument is wrong, and repeating it
            against any unit with these limits fails the same way.
        """
        counts = self.counts_from_deg(pitch_deg, yaw_deg)
        for axis, name, value_deg, count in (
            (proto.TILT, "pitch", pitch_deg, counts[0]),
            (proto.PAN, "yaw", yaw_deg, counts[1]),
        ):
            low, high = self._limit_counts[axis]
            if not low <= count <= high:
                raise InputError(
                    f"target {name} {value_deg:g} deg is outside the unit's limits "
                    f"[{self._deg(axis, low):g}, {self._deg(axis, high):g}] deg; nothing was sent"
                )
        self._transact(proto.position_command(proto.TILT, counts[0]))
        self._transact(proto.position_command(proto.PAN, counts[1]))
        if wait:
            self.wait()

    def wait(self) -> None:
        """Send ``A`` and return when the unit answers, i.e. when its moves are done."""
        self._transact(proto.AWAIT, timeout_s=self._move_timeout_s)

    def read_state(self) -> PlatformState:
        """Query ``TP`` and ``PP`` and convert the counts to degrees."""
        tilt, pan = (
            self._transact(proto.position_command(axis), proto.int_from_reply)
            for axis in (proto.TILT, proto.PAN)
        )
        return PlatformState(
            pitch_deg=self._counts_deg(proto.TILT, tilt, "position"),
            yaw_deg=self._counts_deg(proto.PAN, pan, "position"),
        )

    def home(self) -> None:
        """Move to position 0 on both axes and wait (``H`` is halt in this dialect)."""
        self.move_to(0.0, 0.0, wait=True)

    def close(self) -> None:
        """Close the port."""
        self._serial.close()

    def _deg(self, axis: proto.Axis, counts: int) -> float:
        return proto.deg_from_counts(counts, self._arcsec_per_count[axis])

    def _counts_deg(self, axis: proto.Axis, counts: int, what: str) -> float:
        """A count the unit reported, in deg; a HardwareError beyond a turn either way (a
        corrupted reply, which would otherwise overflow or land in the dataset)."""
        try:
            deg = self._deg(axis, counts)
        except OverflowError:
            deg = float("inf")
        if not abs(deg) <= MAX_REPORTED_DEG:
            raise HardwareError(
                f"PTU on {self._port_name!r} reports a {_axis_name(axis)} {what} of {counts} "
                f"counts ({deg:g} deg), beyond a turn: a corrupted reply"
            )
        return deg

    def _transact(
        self,
        command: str,
        value: Callable[[proto.PtuReply], T] | None = None,
        *,
        timeout_s: float | None = None,
    ) -> T | proto.PtuReply:
        """Send ``command``, read its reply, retry on silence or garbage, raise on ``!``."""
        problem = ""
        silent = True
        for attempt in range(self._retries + 1):
            if attempt:
                self._discard_input()
            self._write(command)
            try:
                line = self._read_line(command, timeout_s or self._timeout_s)
                reply = proto.parse_reply(line, command)
                if not reply.ok:
                    raise HardwareError(
                        f"PTU on {self._port_name!r} refused {command!r}: {reply.text}"
                    )
                return reply if value is None else value(reply)
            except _NoReply as exc:
                problem = str(exc)
            except proto.GarbledReply as exc:
                problem, silent = str(exc), False
        attempts = self._retries + 1
        if silent:
            raise HardwareTimeout(
                f"PTU on {self._port_name!r} did not answer {command!r} "
                f"({attempts} attempts, {timeout_s or self._timeout_s:g} s each)"
            )
        raise HardwareError(
            f"PTU on {self._port_name!r} gave no valid reply to {command!r} in {attempts} "
            f"attempts; last: {problem}"
        )

    def _write(self, command: str) -> None:
        try:
            self._serial.write(proto.encode_command(command))
            self._serial.flush()
        except (serial.SerialException, OSError) as exc:
            raise self._vanished(command, exc) from exc

    def _read_line(self, command: str, timeout_s: float) -> bytes:
        try:
            self._serial.timeout = timeout_s
            line = self._serial.read_until(b"\n")
        except (serial.SerialException, OSError) as exc:
            raise self._vanished(command, exc) from exc
        if not line:
            raise _NoReply(f"no reply within {timeout_s:g} s")
        if not line.endswith(b"\n"):
            raise proto.GarbledReply(f"incomplete reply {line!r} after {timeout_s:g} s")
        return line

    def _discard_input(self) -> None:
        # A late reply to the previous attempt, or a banner still coming in, must not be read
        # as the answer to the next command: let the line go quiet briefly, then drop it all.
        time.sleep(min(0.05, self._timeout_s))
        try:
            self._serial.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise self._vanished("(discarding input)", exc) from exc

    def _vanished(self, command: str, exc: BaseException) -> HardwareError:
        return HardwareError(
            f"PTU port {self._port_name!r} went away during {command!r} "
            f"(unplugged or powered off?): {exc}"
        )


def _axis_name(axis: proto.Axis) -> str:
    return "tilt" if axis == proto.TILT else "pan"
