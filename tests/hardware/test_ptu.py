"""The PTU driver against the simulated unit over a real pty."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from mmv.errors import HardwareError, HardwareTimeout, InputError
from mmv.hardware.platform import Limits, PlatformState, Resolution
from mmv.hardware.ptu import PtuPlatform
from mmv.hardware.sim_unit import SimPtuUnit

MakeSim = Callable[..., SimPtuUnit]
# Replies come in milliseconds; this guards against a hang on a loaded machine (tests that
# want a timeout set a short one of their own).
TIMEOUT_S = 5.0


def _driver(unit: SimPtuUnit, **options: float) -> PtuPlatform:
    return PtuPlatform(unit.port, **{"timeout_s": TIMEOUT_S, "move_timeout_s": 5.0, **options})


def test_opening_a_unit_at_power_up_turns_echo_and_verbose_off(
    sim: SimPtuUnit, ptu: PtuPlatform
) -> None:
    # The fixture's unit starts verbose, echoing, with a banner waiting on the port.
    assert sim.received_commands()[:2] == ["ED", "FT"]
    assert ptu.resolution == Resolution(pitch_deg_per_count=0.036, yaw_deg_per_count=0.036)
    assert ptu.limits == Limits(
        pitch_min_deg=-45.0, pitch_max_deg=45.0, yaw_min_deg=-90.0, yaw_max_deg=90.0
    )
    assert ptu.read_state() == PlatformState(pitch_deg=0.0, yaw_deg=0.0)


def test_opening_a_unit_already_set_up(sim: SimPtuUnit) -> None:
    with _driver(sim):
        pass
    with _driver(sim) as again:
        assert again.read_state() == PlatformState(pitch_deg=0.0, yaw_deg=0.0)


def test_move_reads_back_exactly_without_motion_error(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    ptu.move_to(10.008, -5.004)
    state = ptu.read_state()
    assert (state.pitch_deg, state.yaw_deg) == pytest.approx((10.008, -5.004), abs=1e-9)
    assert sim.true_angles_deg() == pytest.approx((10.008, -5.004), abs=1e-9)
    assert sim.received_commands()[-5:] == ["TP278", "PP-139", "A", "TP", "PP"]


def test_move_without_waiting_then_wait(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    ptu.move_to(-3.6, 36.0, wait=False)
    assert sim.received_commands()[-1] == "PP1000"
    ptu.wait()
    assert sim.true_angles_deg() == pytest.approx((-3.6, 36.0), abs=1e-9)


def test_home_is_position_zero(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    ptu.move_to(20.0, 20.0)
    ptu.home()
    assert ptu.read_state() == PlatformState(pitch_deg=0.0, yaw_deg=0.0)
    assert sim.received_commands()[-5:-2] == ["TP0", "PP0", "A"]


def test_encoders_report_the_true_angle_quantised(make_sim: MakeSim) -> None:
    unit = make_sim(seed=3, motion_error_deg=0.05)
    with _driver(unit) as ptu:
        ptu.move_to(10.008, 10.008)
        state = ptu.read_state()
    pitch_deg, yaw_deg = unit.true_angles_deg()
    assert abs(state.pitch_deg - pitch_deg) <= 0.018 + 1e-12
    assert abs(state.yaw_deg - yaw_deg) <= 0.018 + 1e-12


def test_a_garbled_reply_is_retried(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    sim.garble_next()
    ptu.move_to(1.8, 0.0)
    assert sim.received_commands()[-4:] == ["TP50", "TP50", "PP0", "A"]
    assert sim.true_angles_deg() == pytest.approx((1.8, 0.0), abs=1e-9)


def test_garbage_every_time_is_a_hardware_error(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    sim.garble_next(3)
    with pytest.raises(HardwareError, match=r"no valid reply to 'TP' in 3 attempts.*not ASCII"):
        ptu.read_state()


def test_a_dropped_reply_is_retried(sim: SimPtuUnit) -> None:
    # The dropped reply costs one timeout; the retried one must come within another.
    with _driver(sim, timeout_s=1.0) as ptu:
        sim.drop_next()
        assert ptu.read_state() == PlatformState(pitch_deg=0.0, yaw_deg=0.0)
    assert sim.received_commands()[-3:] == ["TP", "TP", "PP"]


def test_no_reply_is_a_timeout(sim: SimPtuUnit) -> None:
    with _driver(sim, retries=1, timeout_s=0.2) as ptu:  # waits for a reply that never comes
        sim.drop_next(2)
        with pytest.raises(
            HardwareTimeout, match=r"did not answer 'TP' \(2 attempts, 0.2 s each\)"
        ):
            ptu.read_state()


def test_an_error_reply_names_the_command_and_the_message(
    sim: SimPtuUnit, ptu: PtuPlatform
) -> None:
    sim.error_next("Illegal Tilt position argument")
    with pytest.raises(
        HardwareError, match="refused 'TP36': Illegal Tilt position argument"
    ) as info:
        ptu.move_to(1.296, 0.0)
    assert not isinstance(info.value, HardwareTimeout)
    # Refused, not retried: the unit answered.
    assert sim.received_commands()[-1] == "TP36"


def test_a_move_beyond_a_limit_sends_nothing(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    sent = sim.received_commands()
    with pytest.raises(InputError, match=r"target pitch 46 deg is outside .* \[-45, 45\] deg"):
        ptu.move_to(46.0, 0.0)
    with pytest.raises(InputError, match=r"target yaw -90.1 deg is outside .* nothing was sent"):
        ptu.move_to(0.0, -90.1)
    assert sim.received_commands() == sent


def test_the_limit_is_checked_on_the_counts_sent(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    # 45.01 deg rounds to 1250 counts = 45 deg, which the unit accepts.
    ptu.move_to(45.01, 0.0)
    assert ptu.read_state().pitch_deg == pytest.approx(45.0, abs=1e-9)


def test_the_port_vanishing_is_a_clear_hardware_error(sim: SimPtuUnit, ptu: PtuPlatform) -> None:
    sim.vanish()
    with pytest.raises(HardwareError, match="went away during 'TP'"):
        ptu.read_state()


def test_a_missing_port_is_a_hardware_error(tmp_path) -> None:
    with pytest.raises(HardwareError, match="cannot open PTU port"):
        PtuPlatform(str(tmp_path / "no-such-tty"), timeout_s=TIMEOUT_S)


def test_a_port_that_is_no_ptu_fails_cleanly() -> None:
    # loop:// sends our bytes straight back: an echo and never a reply.
    with pytest.raises(HardwareError, match="'ED'"):
        PtuPlatform("loop://", timeout_s=0.05, retries=0)


def test_bad_settings_are_input_errors() -> None:
    with pytest.raises(InputError, match="timeouts must be positive"):
        PtuPlatform("loop://", timeout_s=0.0)
    with pytest.raises(InputError, match="retries must be 0 or more"):
        PtuPlatform("loop://", retries=-1)
