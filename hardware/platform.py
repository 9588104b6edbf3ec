"""The interface every pan/tilt controller of one eye module offers.

Pitch turns the module about its x axis, yaw about its y axis
(``T_base_end = Rot_y(yaw) @ Rot_x(pitch)``, see ``docs/conventions.md``). Angles are in degrees
here because this is an interface; the encoder readings are what a dataset records.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from types import TracebackType
from typing import TypeVar

# typing.Self needs Python 3.11; mmv supports 3.10.
_D = TypeVar("_D", bound="Device")


@dataclass(frozen=True)
class Limits:
    """The range a unit accepts, inclusive, in degrees.

    Parameters
    ----------
    pitch_min_deg, pitch_max_deg : float
        Pitch (tilt) range, deg.
    yaw_min_deg, yaw_max_deg : float
        Yaw (pan) range, deg.
    """

    pitch_min_deg: float
    pitch_max_deg: float
    yaw_min_deg: float
    yaw_max_deg: float

    def contains(self, pitch_deg: float, yaw_deg: float) -> bool:
        """Whether the target (pitch_deg, yaw_deg), deg, lies inside the limits."""
        return (
            self.pitch_min_deg <= pitch_deg <= self.pitch_max_deg
            and self.yaw_min_deg <= yaw_deg <= self.yaw_max_deg
        )


@dataclass(frozen=True)
class Resolution:
    """The angle one encoder count stands for, per axis."""

    pitch_deg_per_count: float
    yaw_deg_per_count: float


@dataclass(frozen=True)
class PlatformState:
    """One reading of the encoders.

    Parameters
    ----------
    pitch_deg, yaw_deg : float
        Encoder angles, deg: counts times the resolution the unit reports.
    """

    pitch_deg: float
    yaw_deg: float


class Device(abc.ABC):
    """Anything that holds a port or a device: ``close()`` it, or use it in a ``with`` block."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device; calling it twice is harmless."""

    def __enter__(self: _D) -> _D:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Platform(Device):
    """One eye module: a pitch axis and a yaw axis with encoders.

    Implementations refuse a target outside :attr:`limits` before anything reaches the device,
    raise :class:`mmv.errors.HardwareError` when the device fails and
    :class:`mmv.errors.HardwareTimeout` when it does not answer.
    """

    @property
    @abc.abstractmethod
    def limits(self) -> Limits:
        """The range the unit accepts, deg."""

    @property
    @abc.abstractmethod
    def resolution(self) -> Resolution:
        """Degrees per encoder count, per axis."""

    @abc.abstractmethod
    def move_to(self, pitch_deg: float, yaw_deg: float, *, wait: bool = True) -> None:
        """Start a move to the absolute target, deg; with ``wait``, return when it is done.

        Raises
        ------
        mmv.errors.InputError
            The target is outside :attr:`limits`; nothing was sent.
        """

    @abc.abstractmethod
    def wait(self) -> None:
        """Return when every commanded move has finished."""

    @abc.abstractmethod
    def read_state(self) -> PlatformState:
        """Read the encoders."""

    @abc.abstractmethod
    def home(self) -> None:
        """Move to the home position (encoder zero on both axes) and wait until there."""
