"""Fault injection (issue 13): a full disk, a read-only target, and a device that fails.

The disk faults replace the one writer's seams (:mod:`mmv.formats.files`): ``_write_fully`` runs out
of space half-way through, ``os.replace`` is refused as on a read-only folder. Every command
that writes must then exit 2 with one ``mmv: error:`` line, print no "wrote", leave an
existing target as it was, and leave no temporary file behind.
"""

from __future__ import annotations

import errno
import math
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

import mmv.formats.files as files
from mmv.cli import main
from mmv.errors import OutputError
from mmv.formats import importer
from mmv.hardware.sim_unit import SimPtuUnit
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

from .cli_rules import assert_refused_or_fine


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A small rendered session with one measure triple, and its park calibration."""
    root = tmp_path_factory.mktemp("faults") / "d"
    simulate_session(SimConfig(groups=3, measure_triples=1, seed=17), root)
    r = CliRunner().invoke(main, ["calibrate", str(root), "--method", "park",
                                  "-o", str(root / "calibration.json")])
    assert r.exit_code == 0, r.output
    # Robot poses of group 0's images, for mmv import.
    rows = ["image,x,y,z,qx,qy,qz,qw"] + [
        f"g00_s{i}.png,0.1,0.{i},0.3,0,0,{math.sin(0.1 * i)!r},{math.cos(0.1 * i)!r}"
        for i in range(3)]
    (root / "poses.csv").write_text("\n".join(rows) + "\n")
    return root


def _disk_full(fd: int, data: bytes) -> None:
    os.write(fd, data[: len(data) // 2])
    raise OSError(errno.ENOSPC, "No space left on device")


def _read_only(src, dst) -> None:
    raise PermissionError(errno.EACCES, "Permission denied")


FAULTS = {"disk full": ("_write_fully", _disk_full), "read-only": ("os.replace", _read_only)}


def _commands(d: Path, out: Path) -> dict[str, list[str]]:
    cal = str(d / "calibration.json")
    return {
        "calibrate": ["calibrate", str(d), "--method", "park", "-o", str(out / "c.json")],
        "measure": ["measure", str(d), "--calibration", cal, "-o", str(out / "m.json")],
        "measure --ply": ["measure", str(d), "--calibration", cal, "-o", str(out / "m.json"),
                          "--ply", str(out / "p.ply")],
        "report": ["report", str(d), "--methods", "park", "-o", str(out / "r.html")],
        "export": ["export", cal, "--format", "urdf", "-o", str(out / "x.urdf")],
        "simulate": ["simulate", str(out / "sim"), "--poses-only", "--groups", "3"],
        "import": ["import", str(out / "imp"), "--images", str(d / "images" / "g00_s*.png"),
                   "--poses", str(d / "poses.csv"), "--pose-format", "csv-quat",
                   "--board", "6x6", "--square", "30", "--intrinsics", str(d / "dataset.json")],
    }


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("command", list(_commands(Path("d"), Path("o"))))
def test_a_failing_disk_is_one_line_and_loses_nothing(rendered: Path, tmp_path: Path,
                                                      monkeypatch, fault: str,
                                                      command: str) -> None:
    if "--ply" in command:
        pytest.importorskip("open3d")
    d = tmp_path / "d"
    shutil.copytree(rendered, d)
    out = tmp_path / "out"
    out.mkdir()
    for name in ("c.json", "m.json", "p.ply", "r.html", "x.urdf"):
        (out / name).write_text("an earlier result")
    name, broken = FAULTS[fault]
    if name == "os.replace":
        monkeypatch.setattr(files.os, "replace", broken)
    else:
        monkeypatch.setattr(files, name, broken)
    result = assert_refused_or_fine(_commands(d, out)[command], tmp_path, must_fail=True)
    assert "wrote" not in result.stdout
    assert "No space left" in result.stderr or "Permission denied" in result.stderr
    monkeypatch.undo()
    assert not [p for p in tmp_path.rglob(".*.tmp")], "a temporary file was left behind"


def test_measure_writes_both_files_or_neither(rendered: Path, tmp_path: Path,
                                             monkeypatch) -> None:
    # The JSON's temporary file goes through, then the disk is full at the cloud's: neither
    # is renamed into place, and nothing is announced as written.
    pytest.importorskip("open3d")
    calls = []
    real = files._write_fully

    def second_fails(fd, data):
        calls.append(len(data))
        if len(calls) == 2:
            _disk_full(fd, data)
        real(fd, data)

    monkeypatch.setattr(files, "_write_fully", second_fails)
    r = CliRunner().invoke(main, ["measure", str(rendered), "--calibration",
                                  str(rendered / "calibration.json"), "-o",
                                  str(tmp_path / "m.json"), "--ply", str(tmp_path / "p.ply")])
    assert r.exit_code == 2, r.output
    assert r.stderr.startswith("mmv: error: ") and r.stderr.count("\n") == 1
    assert "wrote" not in r.stdout
    assert sorted(os.listdir(tmp_path)) == [], "no file, no temporary file"


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("images", ["linked", "copied"])
def test_import_on_a_failing_disk_leaves_its_folder_as_it_was(rendered: Path, tmp_path: Path,
                                                              monkeypatch, fault: str,
                                                              images: str) -> None:
    # Into a folder the user made, holding a file of theirs; the images hard-linked, or
    # copied as from another file system (each copy then goes through the one writer).
    out = tmp_path / "out" / "imp"
    out.mkdir(parents=True)
    (out / "notes.txt").write_text("the rig, 3 May")
    if images == "copied":
        def no_link(src, dst, **kwargs):
            raise OSError(errno.EXDEV, "Invalid cross-device link")

        monkeypatch.setattr(importer.os, "link", no_link)
    name, broken = FAULTS[fault]
    if name == "os.replace":
        monkeypatch.setattr(files.os, "replace", broken)
    else:
        monkeypatch.setattr(files, name, broken)
    result = assert_refused_or_fine(_commands(rendered, tmp_path / "out")["import"], tmp_path,
                                    must_fail=True)
    monkeypatch.undo()
    assert "wrote" not in result.stdout
    assert "No space left" in result.stderr or "Permission denied" in result.stderr
    assert sorted(p.name for p in out.rglob("*")) == ["notes.txt"], "nothing left behind"


def test_import_into_a_new_folder_on_a_full_disk_makes_no_folder(rendered: Path,
                                                                 tmp_path: Path,
                                                                 monkeypatch) -> None:
    monkeypatch.setattr(files, "_write_fully", _disk_full)
    assert_refused_or_fine(_commands(rendered, tmp_path / "out")["import"], tmp_path,
                           must_fail=True)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("earlier", [True, False])
def test_a_refused_second_rename_puts_the_first_file_back(tmp_path: Path, monkeypatch,
                                                          earlier: bool) -> None:
    first, second = tmp_path / "r.html", tmp_path / "r.pdf"
    if earlier:
        first.write_text("an earlier page")
    real = os.replace

    def second_refused(src, dst):
        if Path(dst) == second:
            _read_only(src, dst)
        real(src, dst)

    monkeypatch.setattr(files.os, "replace", second_refused)
    with pytest.raises(OutputError, match=r"r\.pdf: cannot write: Permission denied"):
        files.write_files_atomic([(first, b"the new page"), (second, b"%PDF")])
    monkeypatch.undo()
    assert os.listdir(tmp_path) == (["r.html"] if earlier else [])
    if earlier:
        assert first.read_text() == "an earlier page"


# The device.

@pytest.fixture
def unit():
    with SimPtuUnit(seed=3, speed_deg_s=1e4) as u:
        yield u


def _goto(unit: SimPtuUnit, tmp_path: Path, timeout_s: str = "5"):
    # The timeout guards a hang where replies come (garbled or refusals, in milliseconds);
    # where none comes, a short one is waited out whatever the load.
    return assert_refused_or_fine(["platform", "--port", unit.port, "--timeout-s", timeout_s,
                                   "--move-timeout-s", "30", "goto", "--pitch", "1.8",
                                   "--yaw", "0"], tmp_path, must_fail=True)


def test_a_unit_that_only_garbles_is_one_line(unit: SimPtuUnit, tmp_path: Path) -> None:
    unit.garble_next(1000)
    assert "garbled" in _goto(unit, tmp_path).stderr


def test_a_unit_that_refuses_is_one_line(unit: SimPtuUnit, tmp_path: Path) -> None:
    unit.error_next("Illegal command")
    unit.error_next("Illegal command")
    unit.error_next("Illegal command")
    assert "Illegal command" in _goto(unit, tmp_path).stderr


def test_a_unit_that_goes_silent_is_one_line(unit: SimPtuUnit, tmp_path: Path) -> None:
    unit.drop_next(1000)
    assert "no reply within 0.2 s" in _goto(unit, tmp_path, timeout_s="0.2").stderr


def test_a_unit_that_vanishes_is_one_line(unit: SimPtuUnit, tmp_path: Path) -> None:
    port = unit.port
    unit.vanish()
    r = assert_refused_or_fine(["platform", "--port", port, "--timeout-s", "0.2", "status"],
                               tmp_path, must_fail=True)
    assert port in r.stderr


def test_capture_on_a_full_disk_stops_with_one_line(tmp_path: Path, monkeypatch) -> None:
    calls = []
    real = files._write_fully

    def fills_up(fd, data):
        calls.append(1)
        if len(calls) > 4:
            _disk_full(fd, data)
        real(fd, data)

    monkeypatch.setattr(files, "_write_fully", fills_up)
    r = CliRunner().invoke(main, ["capture", str(tmp_path / "cap"), "--simulate", "--groups",
                                  "1", "--timeout-s", "5"])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("mmv: error: capture stopped") and "No space" in lines[-1]
    assert "Traceback" not in r.output
    monkeypatch.undo()
    assert CliRunner().invoke(main, ["capture", str(tmp_path / "cap"), "--resume",
                                     "--simulate", "--timeout-s", "5"]).exit_code == 0


def test_simulate_leaves_no_truth_without_its_dataset(tmp_path: Path, monkeypatch) -> None:
    real = files._write_fully
    calls = []

    def dataset_fails(fd, data):
        calls.append(1)
        if len(calls) == 2:  # truth.json went through, dataset.json does not
            _disk_full(fd, data)
        real(fd, data)

    monkeypatch.setattr(files, "_write_fully", dataset_fails)
    assert_refused_or_fine(["simulate", str(tmp_path / "s"), "--poses-only"], tmp_path,
                           must_fail=True)
    assert not (tmp_path / "s" / "truth.json").exists()


def test_a_corrupted_position_or_limit_reply_is_a_hardware_error(unit: SimPtuUnit,
                                                                 monkeypatch) -> None:
    from mmv.errors import HardwareError
    from mmv.hardware import ptu_protocol as proto
    from mmv.hardware.ptu import PtuPlatform

    with PtuPlatform(unit.port, timeout_s=5.0) as ptu:
        monkeypatch.setattr(proto, "int_from_reply", lambda reply: 10**400)
        with pytest.raises(HardwareError, match="tilt position of .* beyond a turn"):
            ptu.read_state()
    monkeypatch.setattr(proto, "int_from_reply", lambda reply: 5)  # limits [5, 5] counts
    with pytest.raises(HardwareError, match="do not hold its home"):
        PtuPlatform(unit.port, timeout_s=5.0)
