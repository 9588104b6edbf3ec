"""``mmv platform`` and ``mmv sim-device`` through click's runner, and one real process."""

from __future__ import annotations

import json
import select
import signal
import subprocess
import sys
from collections.abc import Iterator

import pytest
from click.testing import CliRunner

from mmv.cli_hardware import platform, sim_device
from mmv.hardware.sim_unit import SimPtuUnit

TIMEOUT_ARGS = ["--timeout-s", "0.2", "--move-timeout-s", "5"]


@pytest.fixture
def sim() -> Iterator[SimPtuUnit]:
    with SimPtuUnit(seed=11, speed_deg_s=1e4) as unit:
        yield unit


def _platform(port: str, *args: str):
    return CliRunner().invoke(platform, ["--port", port, *TIMEOUT_ARGS, *args])


def test_status_json_gives_the_encoder_angles(sim: SimPtuUnit) -> None:
    result = _platform(sim.port, "status", "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert (record["pitch_deg"], record["yaw_deg"]) == (0.0, 0.0)
    assert record["limits_deg"] == {"pitch": [-45.0, 45.0], "yaw": [-90.0, 90.0]}


def test_status_for_people(sim: SimPtuUnit) -> None:
    result = _platform(sim.port, "status")
    assert result.exit_code == 0, result.output
    assert "pitch 0.0000 deg, yaw 0.0000 deg" in result.stdout


def test_goto_returns_when_the_move_is_done(sim: SimPtuUnit) -> None:
    result = _platform(sim.port, "goto", "--pitch", "10.008", "--yaw", "-5.004")
    assert result.exit_code == 0, result.output
    assert "pitch 10.0080 deg, yaw -5.0040 deg" in result.stdout
    assert sim.true_angles_deg() == pytest.approx((10.008, -5.004), abs=1e-9)


def test_goto_outside_the_limits_exits_2_without_moving(sim: SimPtuUnit) -> None:
    result = _platform(sim.port, "goto", "--pitch", "60", "--yaw", "0")
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1
    assert "target pitch 60 deg is outside the unit's limits [-45, 45] deg" in result.stderr
    assert "Traceback" not in result.output
    assert not any(c.startswith(("TP", "PP")) and c[2:] for c in sim.received_commands())


def test_home(sim: SimPtuUnit) -> None:
    assert _platform(sim.port, "goto", "--pitch", "3", "--yaw", "4").exit_code == 0
    result = _platform(sim.port, "home")
    assert result.exit_code == 0, result.output
    assert sim.true_angles_deg() == (0.0, 0.0)


def test_a_missing_port_is_one_line_and_exit_2(tmp_path) -> None:
    result = _platform(str(tmp_path / "ttyNONE"), "status")
    assert result.exit_code == 2
    assert result.stderr.startswith("Error: cannot open PTU port")
    assert result.stderr.count("\n") == 1


def test_sim_device_prints_its_port() -> None:
    result = CliRunner().invoke(sim_device, ["--seed", "3", "--run-s", "0.05"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("/dev/")


def test_sim_device_as_a_process_until_ctrl_c() -> None:
    code = "from mmv.cli_hardware import sim_device; sim_device()"
    process = subprocess.Popen(
        [sys.executable, "-c", code, "--seed", "5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready, _, _ = select.select([process.stdout], [], [], 20.0)
        assert ready, "sim-device printed no port"
        port = process.stdout.readline().strip()
        result = _platform(port, "goto", "--pitch", "1.8", "--yaw", "3.6")
        assert result.exit_code == 0, result.output
        status = json.loads(_platform(port, "status", "--json").stdout)
        assert (status["pitch_deg"], status["yaw_deg"]) == pytest.approx((1.8, 3.6), abs=1e-9)
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
