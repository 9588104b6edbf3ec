"""``mmv platform`` and ``mmv sim-device`` through click's runner, and one real process."""

from __future__ import annotations

import json
import select
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.cli.hardware import capture, platform, sim_device
from mmv.formats.dataset import load_dataset
from mmv.hardware.sim_unit import SimPtuUnit

# Replies come in milliseconds; the timeouts only guard against a hang on a loaded machine.
TIMEOUT_ARGS = ["--timeout-s", "5", "--move-timeout-s", "30"]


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


@pytest.mark.parametrize("command", [["status", "--json"], ["goto", "--pitch", "1.8",
                                                                "--yaw", "3.6"], ["home"]])
def test_port_and_baud_after_the_subcommand(sim: SimPtuUnit, command, monkeypatch) -> None:
    import serial

    opened = []
    real = serial.serial_for_url

    def spy(url, *args, **kwargs):
        opened.append(kwargs.get("baudrate"))
        return real(url, *args, **kwargs)

    monkeypatch.setattr(serial, "serial_for_url", spy)
    result = CliRunner().invoke(platform, [*command, "--port", sim.port, "--baud", "115200",
                                           *TIMEOUT_ARGS])
    assert result.exit_code == 0, result.output
    assert opened == [115200]  # the baud rate reaches the serial driver
    if command[0] == "status":
        record = json.loads(result.stdout)
        assert record["port"] == sim.port and record["baud"] == 115200


def test_options_after_the_subcommand_win(sim: SimPtuUnit) -> None:
    result = CliRunner().invoke(platform, ["--port", "/nonexistent/tty", "--baud", "4800",
                                           "status", "--json", "--port", sim.port])
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["port"] == sim.port and record["baud"] == 4800


def test_no_port_anywhere_is_a_usage_error() -> None:
    result = CliRunner().invoke(platform, ["status"])
    assert result.exit_code == 2
    assert "--port is needed" in result.stderr


def test_a_missing_port_is_one_line_and_exit_2(tmp_path) -> None:
    result = _platform(str(tmp_path / "ttyNONE"), "status")
    assert result.exit_code == 2
    assert result.stderr.startswith("mmv: error: cannot open PTU port")
    assert result.stderr.count("\n") == 1


def test_sim_device_prints_its_port() -> None:
    result = CliRunner().invoke(sim_device, ["--seed", "3", "--run-s", "0.05"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("/dev/")


HANG_GUARD_S = 300.0


def test_sim_device_as_a_process_until_ctrl_c() -> None:
    code = "from mmv.cli.hardware import sim_device; sim_device()"
    # A shell starts background jobs with SIGINT ignored, and a child inherits that: give it
    # the default back, or Ctrl-C never reaches it when the tests run in the background.
    process = subprocess.Popen(
        [sys.executable, "-c", code, "--seed", "5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        # Guards against a hang only, never a measure of speed: a loaded CI machine once took
        # more than 10 s to see the process out.
        ready, _, _ = select.select([process.stdout], [], [], HANG_GUARD_S)
        assert ready, "sim-device printed no port"
        port = process.stdout.readline().strip()
        result = _platform(port, "goto", "--pitch", "1.8", "--yaw", "3.6")
        assert result.exit_code == 0, result.output
        status = json.loads(_platform(port, "status", "--json").stdout)
        assert (status["pitch_deg"], status["yaw_deg"]) == pytest.approx((1.8, 3.6), abs=1e-9)
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=HANG_GUARD_S) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


# mmv capture.

FAST_SIM = ["--timeout-s", "5"]


def _capture(*args: str):
    return CliRunner().invoke(capture, [*args])


def _intrinsics(folder: Path) -> Path:
    """A dataset folder holding only the camera, as --intrinsics takes it."""
    folder.mkdir()
    (folder / "dataset.json").write_text(json.dumps({
        "format": "mmv-dataset/1",
        "camera": {"image_size": [720, 576], "K": [[570, 0, 359.5], [0, 570, 287.5], [0, 0, 1]],
                   "dist": [-0.25, 0.1, 0, 0, 0]},
        "board": {"inner_corners": [6, 6], "square_mm": 30.0},
        "groups": [],
    }))
    return folder


def _image_sequence(folder: Path, count: int, size: tuple[int, int] = (720, 576)) -> str:
    """``count`` grey images an OpenCV VideoCapture plays as a camera."""
    folder.mkdir()
    for i in range(count):
        cv2.imwrite(str(folder / f"img_{i:03d}.png"), np.full(size[::-1], 40 * i, np.uint8))
    return str(folder / "img_%03d.png")


def test_capture_simulate_then_calibrate(tmp_path: Path) -> None:
    out = tmp_path / "cap"
    result = _capture(str(out), "--simulate", "--groups", "2", "--seed", "2", *FAST_SIM)
    assert result.exit_code == 0, result.output
    assert "captured 6 stations (6 of 6)" in result.stdout
    assert "capturing" in result.stderr  # the progress bar
    assert (out / "truth.json").is_file()
    calibration = tmp_path / "calibration.json"
    result = CliRunner().invoke(
        main, ["calibrate", str(out), "--method", "lm", "-o", str(calibration)]
    )
    assert result.exit_code == 0, result.output
    result = CliRunner().invoke(main, ["compare", str(calibration), str(out / "truth.json")])
    assert result.exit_code == 0, result.output
    assert "Error: rotation" in result.stdout


def test_capture_simulate_interrupted_then_resumed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mmv.sim.camera import SimulatedCamera

    out = tmp_path / "cap"
    original = SimulatedCamera.grab
    grabs = {"n": 0}

    def ctrl_c_at_the_fifth(self):
        grabs["n"] += 1
        if grabs["n"] == 5:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(SimulatedCamera, "grab", ctrl_c_at_the_fifth)
    result = _capture(str(out), "--simulate", "--groups", "2", "--seed", "8", *FAST_SIM)
    assert result.exit_code == 2
    assert result.stderr.splitlines()[-1].startswith("mmv: error: interrupted; ")
    assert "continue it with --resume" in result.stderr
    assert len(load_dataset(out).groups) == 1
    monkeypatch.undo()

    result = _capture(str(out), "--simulate", "--resume", *FAST_SIM)
    assert result.exit_code == 0, result.output
    assert "captured 2 stations (6 of 6)" in result.stdout
    assert len(load_dataset(out).groups) == 2


def test_capture_resume_refuses_plan_options(tmp_path: Path) -> None:
    result = _capture(str(tmp_path), "--simulate", "--resume", "--groups", "3", "--alpha", "5")
    assert result.exit_code == 2
    assert "--resume continues the plan stored in OUT_DIR; drop --groups, --alpha-deg" \
        in result.stderr


def test_capture_into_a_dataset_is_refused(tmp_path: Path) -> None:
    _intrinsics(tmp_path / "ds")
    result = _capture(str(tmp_path / "ds"), "--simulate", "--groups", "1", *FAST_SIM)
    assert result.exit_code == 2
    assert "already holds a dataset (dataset.json); resume it (--resume)" in result.stderr
    assert result.stderr.count("\n") == 1
    assert not (tmp_path / "ds" / "truth.json").exists()


def test_capture_option_combinations(tmp_path: Path) -> None:
    result = _capture(str(tmp_path), "--simulate", "--port", "/dev/null")
    assert result.exit_code == 2 and "--simulate takes no port" in result.stderr
    result = _capture(str(tmp_path), "--port", "/dev/null", "--camera", "0")
    assert result.exit_code == 2 and "a real capture needs --intrinsics" in result.stderr


def test_capture_from_a_port_and_a_camera(tmp_path: Path, sim: SimPtuUnit, monkeypatch) -> None:
    import serial

    bauds = []
    real = serial.serial_for_url
    monkeypatch.setattr(serial, "serial_for_url",
                        lambda url, *a, **k: bauds.append(k.get("baudrate")) or real(url, *a, **k))
    out = tmp_path / "cap"
    camera = _image_sequence(tmp_path / "frames", 3)
    result = _capture(
        str(out), "--port", sim.port, "--baud", "19200", "--camera", camera,
        "--intrinsics", str(_intrinsics(tmp_path / "intrinsics")),
        "--groups", "1", "--settle-frames", "0", *TIMEOUT_ARGS,
    )
    assert result.exit_code == 0, result.output
    assert bauds == [19200]
    # Progress in a pipe: one whole line per station.
    assert [line for line in result.stderr.splitlines() if line.startswith("capturing")] == \
        [f"capturing {k}/3" for k in range(4)]
    dataset = load_dataset(out)
    assert len(dataset.groups) == 1
    last = dataset.groups[0][2]
    assert (last.pitch_deg, last.yaw_deg) == pytest.approx(sim.true_angles_deg(), abs=1e-9)
    assert dataset.camera is not None and dataset.camera.image_size == (720, 576)


def test_capture_stops_cleanly_when_the_camera_ends(tmp_path: Path, sim: SimPtuUnit) -> None:
    out = tmp_path / "cap"
    camera = _image_sequence(tmp_path / "frames", 2)
    args = ["--port", sim.port, "--camera", camera, "--settle-frames", "0", *TIMEOUT_ARGS]
    result = _capture(
        str(out), *args, "--intrinsics", str(_intrinsics(tmp_path / "intrinsics")),
        "--groups", "1",
    )
    assert result.exit_code == 2
    last_line = result.stderr.splitlines()[-1]
    assert last_line.startswith("mmv: error: capture stopped at groups[0] station 2 (2 of 3")
    assert "gave no image" in last_line
    assert len(load_dataset(out).groups) == 0
    # A camera that works again finishes the capture.
    camera = _image_sequence(tmp_path / "more", 1)
    result = _capture(str(out), "--resume", "--port", sim.port, "--camera", camera,
                      "--settle-frames", "0", *TIMEOUT_ARGS)
    assert result.exit_code == 0, result.output
    assert len(load_dataset(out).groups) == 1


def test_capture_refuses_a_camera_of_another_size(tmp_path: Path, sim: SimPtuUnit) -> None:
    camera = _image_sequence(tmp_path / "frames", 1, size=(640, 480))
    result = _capture(
        str(tmp_path / "cap"), "--port", sim.port, "--camera", camera,
        "--intrinsics", str(_intrinsics(tmp_path / "intrinsics")), "--settle-frames", "0",
        *TIMEOUT_ARGS,
    )
    assert result.exit_code == 2
    assert "camera gives 640x480 images but the intrinsics" in result.stderr
    # Asked before anything is written: a rerun with the right camera is not refused.
    assert not (tmp_path / "cap" / "dataset.json").exists()


def test_capture_refuses_an_intrinsics_file_of_another_kind(tmp_path: Path) -> None:
    other = tmp_path / "other.json"
    other.write_text('{"format": "mmv-measurement/1"}')
    result = _capture(str(tmp_path / "cap"), "--port", "/dev/null", "--camera", "0",
                      "--intrinsics", str(other))
    assert result.exit_code == 2
    assert "--intrinsics takes a calibration.json or a dataset" in result.stderr


def test_capture_simulate_as_a_process(tmp_path: Path) -> None:
    process = subprocess.run(
        [sys.executable, "-c", "from mmv.cli import main; main()", "capture",
         str(tmp_path / "cap"), "--simulate", "--groups", "1"],
        capture_output=True, text=True, timeout=300,
    )
    assert process.returncode == 0, process.stderr
    assert len(load_dataset(tmp_path / "cap").groups) == 1
