"""A real unit, opt-in with ``pytest tests/hardware --port /dev/ttyUSB0``; it moves slightly."""

from __future__ import annotations

import pytest

from mmv.hardware.ptu import PtuPlatform


def test_real_unit_reports_sane_state(real_port: str) -> None:
    with PtuPlatform(real_port) as ptu:
        limits, state = ptu.limits, ptu.read_state()
        assert limits.contains(state.pitch_deg, state.yaw_deg)
        assert 0 < ptu.resolution.pitch_deg_per_count < 1
        assert 0 < ptu.resolution.yaw_deg_per_count < 1


def test_real_unit_moves_a_few_counts_and_back(real_port: str) -> None:
    with PtuPlatform(real_port) as ptu:
        start = ptu.read_state()
        step_deg = 10 * ptu.resolution.yaw_deg_per_count
        target_yaw_deg = start.yaw_deg + (step_deg if start.yaw_deg <= 0 else -step_deg)
        ptu.move_to(start.pitch_deg, target_yaw_deg)
        assert ptu.read_state().yaw_deg == pytest.approx(target_yaw_deg,
                                                         abs=ptu.resolution.yaw_deg_per_count)
        ptu.move_to(start.pitch_deg, start.yaw_deg)
