"""Fixtures of the hardware tests: a simulated PTU on a real pty, and the opt-in ``--port``."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
import serial

from mmv.hardware.ptu import PtuPlatform
from mmv.hardware.sim_unit import SimPtuUnit

# Fast enough that moves cost milliseconds. A reply the tests wait for comes in milliseconds
# too, but on a loaded machine may take far longer: the timeout only guards against a hang
# (a test that wants a timeout sets its own, short one: no reply ever comes there).
FAST_SPEED_DEG_S = 1e4
REPLY_TIMEOUT_S = 5.0


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--port",
        default=None,
        help="serial port of a real PTU; runs the real-hardware tests, which move the unit",
    )


@pytest.fixture
def real_port(request: pytest.FixtureRequest) -> str:
    port = request.config.getoption("--port")
    if port is None:
        pytest.skip("real hardware tests need --port")
    return port


@pytest.fixture
def make_sim() -> Iterator[Callable[..., SimPtuUnit]]:
    """Build simulated units (fast unless told otherwise); all are closed after the test."""
    units: list[SimPtuUnit] = []

    def make(**options: Any) -> SimPtuUnit:
        options.setdefault("speed_deg_s", FAST_SPEED_DEG_S)
        units.append(SimPtuUnit(**options))
        return units[-1]

    yield make
    for unit in units:
        unit.close()


@pytest.fixture
def open_raw() -> Iterator[Callable[[SimPtuUnit], serial.Serial]]:
    """Open a unit's port with plain pyserial, as a terminal would; closed after the test."""
    ports: list[serial.Serial] = []

    def open_port(unit: SimPtuUnit) -> serial.Serial:
        ports.append(serial.serial_for_url(unit.port, timeout=REPLY_TIMEOUT_S))
        return ports[-1]

    yield open_port
    for port in ports:
        port.close()


@pytest.fixture
def sim(make_sim: Callable[..., SimPtuUnit]) -> SimPtuUnit:
    return make_sim(seed=20240607)


@pytest.fixture
def ptu(sim: SimPtuUnit) -> Iterator[PtuPlatform]:
    with PtuPlatform(sim.port, timeout_s=REPLY_TIMEOUT_S, move_timeout_s=5.0) as driver:
        yield driver
