"""A simulated PTU on a real pseudo-terminal, so the real driver runs end to end.

The unit speaks the dialect of :mod:`mmv.hardware.ptu_protocol` on the master side of a pty
served by a background thread; :attr:`SimPtuUnit.port` is the slave path a driver opens. Like a
real unit it starts verbose and echoing, moves take time, ``A`` answers when they are done, and
positions beyond its limits are refused. Unlike a real unit it can be told to misbehave
(garbled, dropped or error replies, vanishing) and tells, in-process, where it truly points.

Motion error: each commanded move ends at the commanded angle plus a normal deviation of
``motion_error_deg`` (seeded); the encoders report that true angle rounded to counts, as the
encoders of the paper's platform do (``docs/method.md``, "Screening").
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
from dataclasses import dataclass

import numpy as np

from mmv.errors import InputError
from mmv.hardware import ptu_protocol as proto
from mmv.hardware.platform import Device

BANNER = b"Pan-Tilt Controller (mmv simulated unit), initializing...\r\n"

_AXIS_NAME = {proto.PAN: "Pan", proto.TILT: "Tilt"}
_GARBAGE = b"\x8fQ#\x02~\xfe\r\n"


@dataclass
class _Axis:
    """Motion of one axis: a straight run from start to end angle over [t0, t1] (monotonic s)."""

    min_counts: int
    max_counts: int
    commanded_counts: int = 0
    start_deg: float = 0.0
    end_deg: float = 0.0
    t0_s: float = 0.0
    t1_s: float = 0.0

    def true_deg(self, now_s: float) -> float:
        if now_s >= self.t1_s:
            return self.end_deg
        fraction = (now_s - self.t0_s) / (self.t1_s - self.t0_s)
        return self.start_deg + fraction * (self.end_deg - self.start_deg)


class SimPtuUnit(Device):
    """A PTU simulated on a pty; starts serving at construction.

    Parameters
    ----------
    seed : int
        Seed of the motion error; the same seed and commands give the same true angles.
    resolution_deg : float
        Degrees per count on both axes; reported by ``PR``/``TR`` in arc-seconds, rounded to
        4 decimals as a unit prints it, and that rounded value is what the unit then uses.
        Default: the paper's reference platform, 0.036 deg (129.6 arcsec).
    pitch_limits_deg, yaw_limits_deg : (float, float)
        (min, max) of tilt and pan, deg, rounded to counts.
    speed_deg_s : float
        Angular speed of both axes, deg/s; tests use a large one so moves are quick.
    motion_error_deg : float
        Standard deviation, deg, of where a move truly ends around its commanded angle.
    banner : bool
        Write a power-up banner before the first command, as a real unit does.

    Raises
    ------
    mmv.errors.InputError
        A non-positive resolution or speed, a negative motion error, or empty limits.
    """

    def __init__(
        self,
        *,
        seed: int,
        resolution_deg: float = 0.036,
        pitch_limits_deg: tuple[float, float] = (-45.0, 45.0),
        yaw_limits_deg: tuple[float, float] = (-90.0, 90.0),
        speed_deg_s: float = 60.0,
        motion_error_deg: float = 0.0,
        banner: bool = True,
    ) -> None:
        # Written so that NaN fails too: a NaN speed made the unit stop answering.
        if not (0 < resolution_deg < math.inf and 0 < speed_deg_s < math.inf
                and 0 <= motion_error_deg < math.inf):
            raise InputError(
                f"simulated PTU needs resolution_deg > 0, speed_deg_s > 0 and "
                f"motion_error_deg >= 0; got {resolution_deg}, {speed_deg_s}, {motion_error_deg}"
            )
        self._arcsec = round(resolution_deg * proto.ARCSEC_PER_DEG, 4)
        self._speed_deg_s = speed_deg_s
        self._motion_error_deg = motion_error_deg
        self._rng = np.random.default_rng(seed)
        self._axes: dict[proto.Axis, _Axis] = {}
        for axis, (low_deg, high_deg) in (
            (proto.TILT, pitch_limits_deg),
            (proto.PAN, yaw_limits_deg),
        ):
            low, high = (proto.counts_from_deg(v, self._arcsec) for v in (low_deg, high_deg))
            if not low <= 0 <= high:
                raise InputError(
                    f"simulated PTU {_AXIS_NAME[axis].lower()} limits {low_deg}..{high_deg} deg "
                    "must contain 0 (home)"
                )
            self._axes[axis] = _Axis(min_counts=low, max_counts=high)
        self._echo = True
        self._verbose = True
        self._lock = threading.Lock()
        self._received: list[str] = []
        self._garble = 0
        self._drop = 0
        self._errors: list[str] = []
        self._stop = threading.Event()

        self._master, self._slave = os.openpty()
        # Raw before anyone opens it: otherwise the slave's line discipline would echo the banner
        # back to us and turn CR into LF before the driver sets the port up.
        tty.setraw(self._slave)
        self._port = os.ttyname(self._slave)
        if banner:
            os.write(self._master, BANNER)
        self._thread = threading.Thread(
            target=self._serve, name=f"sim-ptu {self._port}", daemon=True
        )
        self._thread.start()

    @property
    def port(self) -> str:
        """Path of the pty slave: the port a driver opens."""
        return self._port

    # In-process view, for a simulated camera and for tests.

    def true_angles_deg(self) -> tuple[float, float]:
        """Where the unit truly points now: (pitch_deg, yaw_deg), deg."""
        now = time.monotonic()
        with self._lock:
            return self._axes[proto.TILT].true_deg(now), self._axes[proto.PAN].true_deg(now)

    def received_commands(self) -> list[str]:
        """Every command received so far, in order, without delimiters."""
        with self._lock:
            return list(self._received)

    # Faults.

    def garble_next(self, count: int = 1) -> None:
        """Answer the next ``count`` commands with line noise instead of a reply."""
        with self._lock:
            self._garble += count

    def drop_next(self, count: int = 1) -> None:
        """Say nothing to the next ``count`` commands (they are still carried out)."""
        with self._lock:
            self._drop += count

    def error_next(self, message: str) -> None:
        """Refuse the next command with ``! message`` (it is not carried out)."""
        with self._lock:
            self._errors.append(message)

    def vanish(self) -> None:
        """Go away as if unplugged: stop serving and close the pty; the driver's port dies."""
        self.close()

    def close(self) -> None:
        """Stop the serving thread and close both ends of the pty; harmless twice."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join()
        os.close(self._master)
        os.close(self._slave)

    # The unit.

    def _serve(self) -> None:
        pending = b""
        while not self._stop.is_set():
            # A short select timeout is what lets close() stop the thread promptly.
            ready, _, _ = select.select([self._master], [], [], 0.02)
            if not ready:
                continue
            try:
                data = os.read(self._master, 1024)
            except OSError:
                return
            if self._echo:
                os.write(self._master, data)
            pending += data
            *tokens, pending = _split_commands(pending)
            for token in tokens:
                reply = self._handle(token)
                if reply is not None and not self._stop.is_set():
                    os.write(self._master, reply)

    def _handle(self, token: bytes) -> bytes | None:
        command = token.decode("ascii", "replace").upper()
        with self._lock:
            self._received.append(command)
            error = self._errors.pop(0) if self._errors else None
            fault = ""
            if self._garble:
                self._garble, fault = self._garble - 1, "garble"
            elif self._drop:
                self._drop, fault = self._drop - 1, "drop"
        text = f"! {error}" if error is not None else self._execute(command)
        if fault == "garble":
            return _GARBAGE
        if fault == "drop":
            return None
        return text.encode("ascii") + b"\r\n"

    def _execute(self, command: str) -> str:
        """Carry out one command and return the reply line without CR LF."""
        if command == proto.AWAIT:
            self._await_moves()
            return "*"
        if command in ("ED", "EE"):
            self._echo = command == "EE"
            return "*"
        if command in ("FT", "FV"):
            self._verbose = command == "FV"
            return "*"
        if len(command) >= 2 and command[0] in _AXIS_NAME:
            return self._axis_command(command[0], command[1], command[2:])
        return f"! Illegal command: {command}"

    def _axis_command(self, axis: proto.Axis, op: str, argument: str) -> str:
        name = _AXIS_NAME[axis]
        state = self._axes[axis]
        if op in ("P", "O") and argument:
            try:
                counts = int(argument)
            except ValueError:
                return f"! Illegal {name} position argument: {argument}"
            target = counts if op == "P" else state.commanded_counts + counts
            if target > state.max_counts:
                return f"! Maximum allowable {name} position is {state.max_counts}"
            if target < state.min_counts:
                return f"! Minimum allowable {name} position is {state.min_counts}"
            self._start_move(state, target)
            return "*"
        if argument:
            return f"! Illegal command: {axis}{op}{argument}"
        if op in ("P", "O"):
            with self._lock:
                true_deg = state.true_deg(time.monotonic())
            counts = proto.counts_from_deg(true_deg, self._arcsec)
            return self._answer(counts, f"Current {name} position is {counts}")
        if op == "R":
            return self._answer(
                f"{self._arcsec:.4f}", f"{self._arcsec:.4f} seconds arc per {name} position"
            )
        if op == "N":
            return self._answer(state.min_counts, f"Minimum {name} position is {state.min_counts}")
        if op == "X":
            return self._answer(state.max_counts, f"Maximum {name} position is {state.max_counts}")
        return f"! Illegal command: {axis}{op}"

    def _answer(self, terse: object, verbose: str) -> str:
        return f"* {verbose}" if self._verbose else f"* {terse}"

    def _start_move(self, state: _Axis, target_counts: int) -> None:
        end_deg = proto.deg_from_counts(target_counts, self._arcsec)
        if self._motion_error_deg > 0:
            end_deg += float(self._rng.normal(0.0, self._motion_error_deg))
        now = time.monotonic()
        with self._lock:
            start_deg = state.true_deg(now)
            state.commanded_counts = target_counts
            state.start_deg, state.end_deg = start_deg, end_deg
            state.t0_s = now
            state.t1_s = now + abs(end_deg - start_deg) / self._speed_deg_s

    def _await_moves(self) -> None:
        with self._lock:
            done_s = max(axis.t1_s for axis in self._axes.values())
        while not self._stop.is_set():
            left_s = done_s - time.monotonic()
            if left_s <= 0:
                return
            # Sleeping in slices keeps close() prompt during a long move.
            time.sleep(min(left_s, 0.02))


def _split_commands(data: bytes) -> list[bytes]:
    """Split at delimiters (space, CR, LF); the last item is the unfinished rest."""
    parts = data.replace(b"\r", b" ").replace(b"\n", b" ").split(b" ")
    return [p for p in parts[:-1] if p] + [parts[-1]]
