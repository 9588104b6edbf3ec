"""Issue 13, case by case: no traceback, no silent wrong answer, no lost file.

Each test names the case of the issue it holds. The generated cases are in test_fuzz.py,
the full disk and the failing device in test_faults.py.
"""

from __future__ import annotations

import copy
import errno
import json
import os
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.checks import check_corner_noise, check_result_plausible
from mmv.calibration.geometry import homogeneous, rot_x
from mmv.cli import main
from mmv.errors import GeometryError, InputError
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset, read_image
from mmv.formats.files import check_output, read_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

from .cli_rules import assert_refused_or_fine


@pytest.fixture(scope="module")
def poses(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rel") / "poses"
    simulate_session(SimConfig(groups=4, poses_only=True, seed=21), root)
    assert CliRunner().invoke(main, ["calibrate", str(root), "--method", "park", "-o",
                                     str(root / "calibration.json")]).exit_code == 0
    return root


@pytest.fixture
def ws(poses: Path, tmp_path: Path) -> Path:
    """A copy of the dataset to break."""
    shutil.copytree(poses, tmp_path / "d")
    return tmp_path / "d"


def _edit(root: Path, name: str, fn) -> None:
    doc = json.loads((root / name).read_text())
    fn(doc)
    (root / name).write_text(json.dumps(doc))


def _calibrate(ws: Path, *extra: str) -> list[str]:
    return ["calibrate", str(ws), "--method", "park", "-o", str(ws / "out.json"), *extra]


# Silent wrong answers.

def test_identical_stations_are_refused_by_every_opencv_method(ws: Path) -> None:
    def same(doc):
        s0 = doc["groups"][0]["stations"][0]
        for g in doc["groups"]:
            g["stations"] = [copy.deepcopy(s0) for _ in g["stations"]]
    _edit(ws, "dataset.json", same)
    for method in ("tsai", "horaud", "park", "daniilidis", "andreff", "shah", "lm"):
        r = assert_refused_or_fine(["calibrate", str(ws), "--method", method, "-o",
                                    str(ws / "out.json")], ws, must_fail=True)
        assert "degenerate" in r.stderr or "same axis" in r.stderr or "turn" in r.stderr


def test_board_pose_behind_the_camera_is_refused(ws: Path) -> None:
    _edit(ws, "dataset.json",
          lambda d: d["groups"][1]["stations"][2]["board_pose"]["t_mm"].__setitem__(2, -600.0))
    r = assert_refused_or_fine(_calibrate(ws), ws, must_fail=True)
    assert "groups[1].stations[2].board_pose.t_mm" in r.stderr and "behind" in r.stderr


def test_a_pitch_of_1e9_is_refused_by_name(ws: Path) -> None:
    _edit(ws, "dataset.json",
          lambda d: d["groups"][0]["stations"][1].__setitem__("pitch_deg", 1e9))
    for method in ("lm", "park"):
        r = assert_refused_or_fine(["calibrate", str(ws), "--method", method, "-o",
                                    str(ws / "o.json")], ws, must_fail=True)
        assert "groups[0].stations[1].pitch_deg" in r.stderr


def _stations(poses: Path):
    ds = load_dataset(poses)
    return ds, [s.T_base_end for g in ds.groups for s in g], \
        [s.board_pose for g in ds.groups for s in g]


def test_plausibility_refuses_an_X_the_stations_disagree_with(poses: Path) -> None:
    ds, views, boards = _stations(poses)
    X = load_calibration(poses / "calibration.json").X
    check_result_plausible(X, views, boards, "park")  # the right X passes
    wrong = X @ homogeneous(rot_x(np.radians(174.8)), [0, 0, 96.0])
    with pytest.raises(GeometryError, match="behind the camera|too few stations"):
        check_result_plausible(wrong, views, boards, "park")


def test_plausibility_refuses_when_too_few_stations_agree(poses: Path) -> None:
    # Images swapped between stations: only one group's stations fit X.
    ds, views, boards = _stations(poses)
    X = load_calibration(poses / "calibration.json").X
    swapped = boards[:3] + [boards[i + 1 if i % 3 != 2 else i - 2]
                            for i in range(3, len(boards))]
    with pytest.raises(GeometryError, match="too few stations"):
        check_result_plausible(X, views, swapped, "refine")


def test_corner_noise_far_above_the_pnp_residual_is_refused() -> None:
    check_corner_noise(0.2, 0.1, "refine")
    with pytest.raises(GeometryError, match="far above"):
        check_corner_noise(5.0, 0.1, "refine")
    with pytest.raises(GeometryError, match="did not converge"):
        check_corner_noise(float("nan"), 0.1, "refine")


# Data loss and unsafe output.

@pytest.mark.parametrize("target", ["dataset", "calibration", "image"])
def test_an_output_that_is_an_input_is_refused(ws: Path, target: str) -> None:
    path = {"dataset": ws / "dataset.json", "calibration": ws / "calibration.json",
            "image": ws / "dataset.json"}[target]
    cmds = {"dataset": ["calibrate", str(ws), "--method", "park", "-o", str(path)],
            "calibration": ["measure", str(ws), "--calibration", str(path), "-o", str(path)],
            "image": ["report", str(ws), "-o", str(path), "--methods", "park"]}
    r = assert_refused_or_fine(cmds[target], ws, must_fail=True)
    assert "an input of this command" in r.stderr


def test_the_same_file_under_another_name_is_refused(ws: Path, tmp_path: Path) -> None:
    os.link(ws / "dataset.json", tmp_path / "alias.json")
    with pytest.raises(InputError, match="an input"):
        check_output(tmp_path / "alias.json", "-o", [ws / "dataset.json"])


@pytest.mark.parametrize("kind", ["fifo", "symlink", "device", "folder"])
def test_a_target_that_is_not_a_regular_file_is_refused(ws: Path, tmp_path: Path,
                                                        kind: str) -> None:
    target = tmp_path / "target"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "symlink":
        (tmp_path / "elsewhere.json").write_text("keep")
        target.symlink_to(tmp_path / "elsewhere.json")
    elif kind == "folder":
        target.mkdir()
    else:
        target = Path("/dev/null")
    mode = os.lstat(target).st_mode
    r = assert_refused_or_fine(_calibrate(ws)[:-1] + [str(target)], ws, must_fail=True)
    assert str(target) in r.stderr
    assert os.lstat(target).st_mode == mode
    if kind == "symlink":
        assert (tmp_path / "elsewhere.json").read_text() == "keep"


@pytest.mark.parametrize("target,why", [
    ("/proc/mmv-x.json", "cannot write"),
    ("/sys/mmv-x.json", "cannot write"),
    ("{tmp}/file/below.json", "is a file, not a folder"),
    ("{tmp}/" + "n" * 300 + ".json", "too long"),
])
def test_unwritable_targets_are_refused_before_any_work(ws: Path, tmp_path: Path,
                                                        target: str, why: str) -> None:
    (tmp_path / "file").write_text("")
    target = target.replace("{tmp}", str(tmp_path))
    r = assert_refused_or_fine(_calibrate(ws)[:-1] + [target], ws, must_fail=True)
    assert why in r.stderr


def test_an_empty_output_name_is_refused() -> None:
    with pytest.raises(InputError, match="empty"):
        check_output("", "-o")


def test_simulate_refuses_an_existing_dataset_without_force(ws: Path) -> None:
    before = (ws / "dataset.json").read_bytes()
    r = assert_refused_or_fine(["simulate", str(ws), "--poses-only"], ws, must_fail=True)
    assert "--force" in r.stderr and (ws / "dataset.json").read_bytes() == before
    r = CliRunner().invoke(main, ["simulate", str(ws), "--poses-only", "--force"])
    assert r.exit_code == 0, r.output


def test_simulate_into_proc_is_one_line(tmp_path: Path) -> None:
    assert_refused_or_fine(["simulate", "/proc/mmv-simx", "--poses-only"], tmp_path,
                           must_fail=True)


# Tracebacks: the dataset reader.

@pytest.mark.parametrize("image,why", [
    ("n" * 300 + ".png", "too long"),
    ("a\0b.png", "NUL"),
    ("loop/x.png", "cannot be resolved|not found|symbolic link"),
])
def test_bad_image_paths_are_named(ws: Path, image: str, why: str) -> None:
    (ws / "loop").symlink_to(ws / "loop")

    def put(d):
        st = d["groups"][0]["stations"][0]
        del st["board_pose"]
        st["image"] = image
    _edit(ws, "dataset.json", put)
    r = assert_refused_or_fine(_calibrate(ws), ws, must_fail=True)
    assert "groups[0].stations[0]" in r.stderr


def test_a_long_dataset_path_and_a_nul_byte(tmp_path: Path) -> None:
    assert_refused_or_fine(["calibrate", "d" * 5000], tmp_path, must_fail=True)
    with pytest.raises(InputError, match="NUL"):
        load_dataset(Path("a\0b"))


def test_a_dataset_symlink_loop(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "dataset.json").symlink_to(tmp_path / "d" / "dataset.json")
    with pytest.raises(InputError, match="symbolic link loop"):
        load_dataset(tmp_path / "d")


@pytest.mark.parametrize("field,value,why", [
    (("groups", 0, "stations", 0, "yaw_deg"), "1" + "0" * 400, "finite"),
    (("camera", "dist"), [0, "x", 0, 0, 0], "4, 5, 8, 12 or 14 numbers"),
    (("camera", "dist"), [1e300, 0, 0, 0, 0], "no lens"),
    (("camera", "K"), [[570, 0, 360], [0, 570, 288], [0, 1, 1]], "camera matrix"),
    (("camera", "image_size"), [20000000, 576], "width, height"),
])
def test_dataset_fields_are_checked(ws: Path, field, value, why: str) -> None:
    def put(d):
        target = d
        for k in field[:-1]:
            target = target[k]
        target[field[-1]] = json.loads(value) if isinstance(value, str) else value
    _edit(ws, "dataset.json", put)
    with pytest.raises(InputError, match=why):
        load_dataset(ws)


def test_square_1e_300_is_refused_by_name(ws: Path) -> None:
    _edit(ws, "dataset.json", lambda d: d["board"].__setitem__("square_mm", 1e-300))
    r = assert_refused_or_fine(_calibrate(ws), ws, must_fail=True)
    assert "board.square_mm" in r.stderr


@pytest.mark.parametrize("text,why", [
    ("[" * 100000 + "]" * 100000, "nested too deeply"),
    ('{"a": ' + "1" * 5000 + "}", "malformed JSON"),
    ("\xff\xfe", "UTF-8"),
    ('{"a": 1', "malformed JSON at line 1"),
    ("[1, 2]", "top level must be a JSON object"),
])
def test_every_json_reader_names_the_file(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "f.json"
    path.write_bytes(text.encode("latin-1") if text.startswith("\xff") else text.encode())
    with pytest.raises(InputError, match=why):
        read_json(path, "a file")
    (tmp_path / "dataset.json").write_bytes(path.read_bytes())
    for args in (["calibrate", str(tmp_path)], ["export", str(path), "--format", "tf"],
                 ["compare", str(path), str(path)]):
        assert_refused_or_fine(args + (["-o", str(tmp_path / "o.json")]
                                       if args[0] == "calibrate" else []), tmp_path,
                               must_fail=True)


# Optional calibration fields.

@pytest.mark.parametrize("key,value", [
    ("hand_eye_covariance", "big"),
    ("hand_eye_covariance", [[1.0] * 5] * 6),
    ("hand_eye_covariance", [[float("nan")] * 6] * 6),
    ("hand_eye_covariance", [[-1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]),
    ("corner_sigma_px", float("nan")),
    ("corner_sigma_px", float("inf")),
    ("used_groups", 3),
    ("hand_eye_sigma", {"rotation_deg": "0.1", "translation_mm": [0.1] * 3}),
])
def test_optional_calibration_fields_are_checked(poses: Path, tmp_path: Path, key: str,
                                                 value) -> None:
    shutil.copy(poses / "calibration.json", tmp_path / "c.json")
    _edit(tmp_path, "c.json", lambda d: d.__setitem__(key, value))
    with pytest.raises(InputError, match=key):
        load_calibration(tmp_path / "c.json")


@pytest.mark.parametrize("hand_eye", [
    {"R": [["1", 0, 0], [0, 1, 0], [0, 0, 1]], "t_mm": [0, 0, 0]},
    {"R": [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]], "t_mm": [0, 0, 0]},
    {"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
    "none",
])
def test_truth_fields_are_checked(poses: Path, tmp_path: Path, hand_eye) -> None:
    shutil.copytree(poses, tmp_path / "d")
    _edit(tmp_path / "d", "truth.json", lambda d: d.__setitem__("hand_eye", hand_eye))
    r = assert_refused_or_fine(["compare", str(tmp_path / "d" / "calibration.json"),
                                str(tmp_path / "d" / "truth.json")], tmp_path, must_fail=True)
    assert "truth.json" in r.stderr and "hand_eye" in r.stderr


# Smaller.

def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk
            + struct.pack(">I", zlib.crc32(chunk)))


def test_an_image_header_is_checked_before_decoding(tmp_path: Path) -> None:
    path = tmp_path / "huge.png"
    path.write_bytes(_png_header(20000, 20000) + b"\0" * 1000)
    with pytest.raises(InputError, match="is 20000x20000 but the camera is 720x576"):
        read_image(path, "groups[0].stations[0]", (720, 576))
    path.write_bytes(_png_header(100000, 100000))
    with pytest.raises(InputError, match="beyond any camera"):
        read_image(path, "intrinsics_images[0]")


def test_a_device_reply_with_an_exponent_is_that_number() -> None:
    from mmv.hardware import ptu_protocol as proto

    assert proto.float_from_reply(proto.parse_reply(b"* 1e-300\r\n")) == 1e-300
    with pytest.raises(proto.GarbledReply):
        proto.int_from_reply(proto.parse_reply(b"* 1e3\r\n"))


def test_a_write_that_fails_leaves_nothing(tmp_path: Path, monkeypatch) -> None:
    import mmv.formats.files as files

    def full(fd, data):
        os.write(fd, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    target = tmp_path / "t.json"
    target.write_text("old")
    monkeypatch.setattr(files, "_write_fully", full)
    with pytest.raises(files.OutputError, match="No space left"):
        files.write_json_atomic(target, {"a": 1})
    assert target.read_text() == "old" and sorted(os.listdir(tmp_path)) == ["t.json"]


def test_a_broken_png_is_one_line_with_libpngs_reason(tmp_path: Path, capfd) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", np.zeros((576, 720), np.uint8))
    data = bytearray(buf.tobytes())
    i = data.find(b"IDAT")
    data[i + 4 + struct.unpack(">I", data[i - 4:i])[0]] ^= 0xFF  # the IDAT CRC
    path = tmp_path / "bad.png"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"not a readable image \(libpng error: IDAT: CRC"):
        read_image(path, "groups[0].stations[0]", (720, 576))
    assert "libpng" not in capfd.readouterr().err


def test_images_read_on_threads_leave_stderr_where_it_was(tmp_path: Path, capfd) -> None:
    # Each read sends fd 2 to a temporary file while libpng runs; two threads doing that on
    # their own once left the process's stderr in one of those files for good.
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    ok, buf = cv2.imencode(".png", np.zeros((576, 720), np.uint8))
    data = bytearray(buf.tobytes())
    i = data.find(b"IDAT")
    data[i + 4 + struct.unpack(">I", data[i - 4:i])[0]] ^= 0xFF  # the IDAT CRC
    good, bad = tmp_path / "good.png", tmp_path / "bad.png"
    good.write_bytes(buf.tobytes())
    bad.write_bytes(bytes(data))
    fd2 = os.fstat(2)

    def read(path: Path) -> str:
        try:
            read_image(path, "groups[0].stations[0]", (720, 576))
        except InputError as e:
            return str(e)
        return ""

    with ThreadPoolExecutor(max_workers=4) as pool:
        said = list(pool.map(read, [good, bad] * 40))
    assert (os.fstat(2).st_ino, os.fstat(2).st_dev) == (fd2.st_ino, fd2.st_dev)
    assert all("libpng error: IDAT: CRC" in m for m in said[1::2]) and not any(said[::2])
    os.write(2, b"still here\n")
    assert "still here" in capfd.readouterr().err


def test_warnings_wait_for_success_and_vanish_on_failure() -> None:
    import warnings

    import click

    from mmv.cli.common import MmvCommand

    @click.command(cls=MmvCommand)
    @click.option("--fail", is_flag=True)
    def noisy(fail: bool) -> None:
        warnings.warn("invalid value encountered", RuntimeWarning, stacklevel=1)
        if fail:
            raise GeometryError("the motions are degenerate")
        click.echo("done")

    r = CliRunner().invoke(noisy, ["--fail"])
    assert r.exit_code == 2 and r.stderr == "mmv: error: the motions are degenerate\n"
    r = CliRunner().invoke(noisy, [])
    assert r.exit_code == 0 and r.stdout == "done\n" and "RuntimeWarning" in r.stderr


def test_usage_errors_are_one_line() -> None:
    for args in (["calibrate"], ["calibrate", "x", "--method", "nope"], ["nope"],
                 ["platform", "--port", "x", "nope"], ["capture", "x"]):
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 2, args
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("mmv: error: "), r.stderr


# Capture and the simulated unit.

@pytest.fixture(scope="module")
def stopped_capture(tmp_path_factory) -> Path:
    """A simulated capture stopped after four stations (one group and one partial)."""
    import mmv.formats.files as files

    out = tmp_path_factory.mktemp("cap") / "c"
    real, calls = files._write_fully, []

    def stop_later(fd, data):
        calls.append(1)
        if len(calls) > 14:  # 2 to start, 3 a station: the fifth station fails
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    files._write_fully = stop_later
    try:
        r = CliRunner().invoke(main, ["capture", str(out), "--simulate", "--groups", "2",
                                      "--timeout-s", "5"])
    finally:
        files._write_fully = real
    assert r.exit_code == 2 and "capture stopped" in r.stderr, r.output
    assert json.loads((out / "dataset.json").read_text())["capture_state"]["partial"]
    return out


@pytest.mark.parametrize("partial,why", [
    ("group 1", "must be null or an object"),
    ({"kind": "groups", "index": 1, "stations": [1, 2]}, r"stations\[0\]: must be an object"),
    ({"kind": "groups", "index": "1", "stations": []}, "index"),
    ({"kind": "groups", "index": 1, "stations": [{"pitch_deg": "0", "yaw_deg": 0,
                                                  "image": "x.png"}]}, "pitch_deg"),
])
def test_resume_checks_capture_state(stopped_capture: Path, tmp_path: Path, partial,
                                     why: str) -> None:
    work = tmp_path / "c"
    shutil.copytree(stopped_capture, work)
    _edit(work, "dataset.json", lambda d: d["capture_state"].__setitem__("partial", partial))
    r = assert_refused_or_fine(["capture", str(work), "--resume", "--simulate",
                                "--timeout-s", "5"], tmp_path, must_fail=True)
    assert "capture_state.partial" in r.stderr
    import re
    assert re.search(why, r.stderr), r.stderr


def test_resume_checks_the_camera_size(stopped_capture: Path, tmp_path: Path) -> None:
    work = tmp_path / "c"
    shutil.copytree(stopped_capture, work)
    _edit(work, "dataset.json", lambda d: d["camera"].__setitem__("image_size", ["720", 576]))
    r = assert_refused_or_fine(["capture", str(work), "--resume", "--simulate"], tmp_path,
                               must_fail=True)
    assert "camera.image_size" in r.stderr


def test_capture_with_an_infinite_range_leaves_nothing(tmp_path: Path) -> None:
    for flag in ("--alpha", "--range-deg"):
        r = assert_refused_or_fine(["capture", str(tmp_path / "c"), "--simulate", flag, "inf"],
                                   tmp_path, must_fail=True)
        assert flag in r.stderr
    assert not (tmp_path / "c").exists()


def test_the_simulated_unit_refuses_nan() -> None:
    from mmv.hardware.sim_unit import SimPtuUnit

    for kwargs in ({"speed_deg_s": float("nan")}, {"resolution_deg": float("nan")},
                   {"motion_error_deg": float("inf")}):
        with pytest.raises(InputError, match="simulated PTU needs"):
            SimPtuUnit(seed=0, **kwargs)


def test_a_resolution_reply_beyond_any_unit_is_refused(monkeypatch) -> None:
    from mmv.errors import HardwareError
    from mmv.hardware import ptu_protocol as proto
    from mmv.hardware.ptu import PtuPlatform
    from mmv.hardware.sim_unit import SimPtuUnit

    monkeypatch.setattr(proto, "float_from_reply", lambda reply: 1e-300)
    with SimPtuUnit(seed=0) as unit, pytest.raises(HardwareError, match="resolution of 1e-300"):
        PtuPlatform(unit.port, timeout_s=5.0)


# Rendered data: refine's failures.

@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rel-img") / "d"
    simulate_session(SimConfig(groups=3, measure_triples=1, seed=23), root)
    return root


def test_refine_on_identical_stations_blames_no_other_method(rendered: Path,
                                                             tmp_path: Path) -> None:
    work = tmp_path / "d"
    shutil.copytree(rendered, work)

    def same(d):
        s0 = d["groups"][0]["stations"][0]
        for g in d["groups"]:
            g["stations"] = [copy.deepcopy(s0) for _ in g["stations"]]
    _edit(work, "dataset.json", same)
    r = assert_refused_or_fine(["calibrate", str(work), "-o", str(work / "c.json")], work,
                               must_fail=True)
    assert "refine" in r.stderr and "andreff" not in r.stderr.lower()


def test_images_swapped_between_stations_give_no_file(rendered: Path, tmp_path: Path) -> None:
    work = tmp_path / "d"
    shutil.copytree(rendered, work)

    def swap(d):
        for g in d["groups"][1:]:
            st = g["stations"]
            images = [s["image"] for s in st]
            for s, image in zip(st, images[1:] + images[:1]):
                s["image"] = image
    _edit(work, "dataset.json", swap)
    for method in ("refine", "lm", "park"):
        r = assert_refused_or_fine(["calibrate", str(work), "--method", method, "-o",
                                    str(work / "c.json")], work)
        if r.exit_code == 0:
            # Only a method that left the swapped groups out may give an answer.
            used = json.loads((work / "c.json").read_text())["used_groups"]
            assert used == [0], (method, used)
            (work / "c.json").unlink()


def test_simulate_refuses_a_corner_noise_no_camera_has(tmp_path: Path) -> None:
    # 1e9 px made PnP on the noisy corners fail inside OpenCV (a traceback).
    r = assert_refused_or_fine(["simulate", str(tmp_path / "s"), "--poses-only",
                                "--corner-noise", "1e9"], tmp_path, must_fail=True)
    assert "corner_noise_px" in r.stderr


def test_measure_with_black_images_writes_nothing(rendered: Path, tmp_path: Path) -> None:
    import cv2

    pytest.importorskip("open3d")

    work = tmp_path / "d"
    shutil.copytree(rendered, work)
    assert CliRunner().invoke(main, ["calibrate", str(work), "--method", "park", "-o",
                                     str(tmp_path / "c.json")]).exit_code == 0
    doc = json.loads((work / "dataset.json").read_text())
    for s in doc["measure"][0]["stations"]:
        cv2.imwrite(str(work / s["image"]), np.zeros((576, 720), np.uint8))
    out, ply = tmp_path / "m.json", tmp_path / "m.ply"
    out.write_text("an earlier measurement")
    r = assert_refused_or_fine(["measure", str(work), "--calibration", str(tmp_path / "c.json"),
                                "-o", str(out), "--ply", str(ply)], tmp_path, must_fail=True)
    assert "not found in any of 3 images" in r.stderr
    assert out.read_text() == "an earlier measurement" and not ply.exists()


def test_a_bad_ply_name_is_refused_before_any_work(rendered: Path, tmp_path: Path) -> None:
    assert CliRunner().invoke(main, ["calibrate", str(rendered), "--method", "park", "-o",
                                     str(tmp_path / "c.json")]).exit_code == 0
    out = tmp_path / "m.json"
    out.write_text("an earlier measurement")
    r = assert_refused_or_fine(["measure", str(rendered), "--calibration",
                                str(tmp_path / "c.json"), "-o", str(out), "--ply",
                                str(tmp_path / "m.txt")], tmp_path, must_fail=True)
    assert "must end in .ply" in r.stderr and out.read_text() == "an earlier measurement"


def test_a_ply_under_proc_is_refused_before_any_work(ws: Path, tmp_path: Path) -> None:
    r = assert_refused_or_fine(["measure", str(ws), "--calibration",
                                str(ws / "calibration.json"), "-o", str(tmp_path / "m.json"),
                                "--ply", "/proc/mmv-x.ply"], tmp_path, must_fail=True)
    assert "--ply /proc/mmv-x.ply: cannot write" in r.stderr


def test_files_written_together_change_none_when_one_fails(tmp_path: Path) -> None:
    import mmv.formats.files as files

    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "b").mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        files.write_files_atomic([(tmp_path / "a.json", b"new a"), (tmp_path / "b", b"x")])
    assert (tmp_path / "a.json").read_text() == "old a"
    assert sorted(os.listdir(tmp_path)) == ["a.json", "b"]


def test_truth_corners_are_checked(poses: Path, tmp_path: Path) -> None:
    from mmv.formats.truth import load_truth

    shutil.copy(poses / "truth.json", tmp_path / "truth.json")
    _edit(tmp_path, "truth.json",
          lambda d: d.__setitem__("corners_base_mm", [["1", "2", "3"]] * 36))
    with pytest.raises(InputError, match="corners_base_mm"):
        load_truth(tmp_path / "truth.json")


def test_the_report_on_identical_stations_chooses_no_method(ws: Path, tmp_path: Path) -> None:
    # tsai's identity was reported as the answer; now every method refuses these motions.
    def same(doc):
        s0 = doc["groups"][0]["stations"][0]
        for g in doc["groups"]:
            g["stations"] = [copy.deepcopy(s0) for _ in g["stations"]]
    _edit(ws, "dataset.json", same)
    from mmv.eval.report import collect_report

    data = collect_report(ws, methods=["tsai", "horaud", "park", "lm"])
    assert not any(o.ok for o in data.outcomes)
