"""The simulated unit on its own: what a terminal attached to it would see."""

from __future__ import annotations

import os
import select
from collections.abc import Callable

import pytest
import serial

from mmv.errors import InputError
from mmv.hardware.sim_unit import BANNER, SimPtuUnit

MakeSim = Callable[..., SimPtuUnit]
OpenRaw = Callable[[SimPtuUnit], serial.Serial]


@pytest.fixture
def port(sim: SimPtuUnit, open_raw: OpenRaw) -> serial.Serial:
    return open_raw(sim)


def _say(port: serial.Serial, text: bytes) -> bytes:
    port.write(text)
    return port.read_until(b"\n")


def test_power_up_banner_waits_on_the_port(sim: SimPtuUnit) -> None:
    # Plain os calls: pyserial would discard it on opening.
    fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY)
    try:
        ready, _, _ = select.select([fd], [], [], 2.0)
        assert ready
        assert os.read(fd, len(BANNER)) == BANNER
    finally:
        os.close(fd)


def test_power_up_state_is_verbose_and_echoing(port: serial.Serial) -> None:
    assert _say(port, b"PP ") == b"PP * Current Pan position is 0\r\n"
    assert _say(port, b"TR ") == b"TR * 129.6000 seconds arc per Tilt position\r\n"
    assert _say(port, b"PX ") == b"PX * Maximum Pan position is 2500\r\n"


def test_echo_off_and_terse(port: serial.Serial) -> None:
    assert _say(port, b"ED ") == b"ED *\r\n"
    assert _say(port, b"FT ") == b"*\r\n"
    assert _say(port, b"TN ") == b"* -1250\r\n"
    assert _say(port, b"PR ") == b"* 129.6000\r\n"
    assert _say(port, b"FV ") == b"*\r\n"
    assert _say(port, b"TP ") == b"* Current Tilt position is 0\r\n"


def test_moves_offsets_and_await(port: serial.Serial, sim: SimPtuUnit) -> None:
    assert _say(port, b"ED ") == b"ED *\r\n"
    for command in (b"FT ", b"PP-500 ", b"A ", b"PO1500 ", b"TO-3 ", b"A "):
        assert _say(port, command) == b"*\r\n"
    assert _say(port, b"PP ") == b"* 1000\r\n"
    assert _say(port, b"TP ") == b"* -3\r\n"
    assert sim.true_angles_deg() == pytest.approx((-0.108, 36.0), abs=1e-9)


def test_limits_are_refused_with_the_manuals_wording(port: serial.Serial) -> None:
    _say(port, b"ED ")
    assert _say(port, b"PP3200 ") == b"! Maximum allowable Pan position is 2500\r\n"
    assert _say(port, b"TP-1251 ") == b"! Minimum allowable Tilt position is -1250\r\n"
    assert _say(port, b"XY ") == b"! Illegal command: XY\r\n"


def test_moves_take_time(make_sim: MakeSim, open_raw: OpenRaw) -> None:
    unit = make_sim(seed=1, speed_deg_s=1.0)
    assert _say(open_raw(unit), b"PP1000 ") == b"PP1000 *\r\n"
    # A 36 deg move at 1 deg/s has barely begun when the reply is in.
    assert unit.true_angles_deg()[1] < 30.0


def test_motion_error_is_seeded_and_the_encoder_quantises_the_true_angle(
    make_sim: MakeSim, open_raw: OpenRaw
) -> None:
    resolution_deg = 0.036
    finals = []
    for _ in range(2):
        unit = make_sim(seed=7, motion_error_deg=0.05)
        raw = open_raw(unit)
        assert _say(raw, b"ED ") == b"ED *\r\n"
        for command in (b"FT ", b"TP278 ", b"PP-139 ", b"A "):
            assert _say(raw, command) == b"*\r\n"
        true = unit.true_angles_deg()
        counts = [int(_say(raw, q)[2:]) for q in (b"TP ", b"PP ")]
        for angle_deg, count in zip(true, counts):
            assert abs(count * resolution_deg - angle_deg) <= resolution_deg / 2 + 1e-12
        assert true != pytest.approx((278 * resolution_deg, -139 * resolution_deg), abs=1e-6)
        finals.append(true)
    assert finals[0] == finals[1]


def test_bad_configuration_is_refused() -> None:
    with pytest.raises(InputError, match="resolution_deg > 0"):
        SimPtuUnit(seed=1, resolution_deg=0.0)
    with pytest.raises(InputError, match="limits .* must contain 0"):
        SimPtuUnit(seed=1, pitch_limits_deg=(5.0, 10.0))
