"""Records of the platform interface."""

from __future__ import annotations

import dataclasses

import pytest

from mmv.hardware.platform import Limits, PlatformState


def test_limits_are_inclusive() -> None:
    limits = Limits(pitch_min_deg=-45, pitch_max_deg=45, yaw_min_deg=-90, yaw_max_deg=90)
    assert limits.contains(45, -90)
    assert not limits.contains(45.01, 0)
    assert not limits.contains(0, -90.01)


def test_records_are_frozen() -> None:
    state = PlatformState(pitch_deg=1.0, yaw_deg=2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.pitch_deg = 3.0  # type: ignore[misc]
