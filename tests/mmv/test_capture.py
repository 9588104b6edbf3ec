"""The capture protocol (mmv.capture) and the simulated rig (mmv.sim.camera), over a real pty."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

import mmv.capture as capture_module
import mmv.formats.files
from mmv.calibration.boards import Board
from mmv.calibration.geometry import axis_angle_from_matrix
from mmv.capture import (
    CapturePlan,
    CaptureStopped,
    PlanOptions,
    plan_capture,
    read_capture_plan,
    run_capture,
    start_capture,
)
from mmv.errors import HardwareError, InputError
from mmv.formats.dataset import load_dataset
from mmv.formats.records import pose_from_json
from mmv.hardware.camera import Camera
from mmv.hardware.platform import Limits, Resolution
from mmv.hardware.ptu import PtuPlatform
from mmv.hardware.sim_unit import SimPtuUnit
from mmv.session import calibrate_dataset
from mmv.sim.camera import SimRig, SimulatedCamera, capture_simulated
from mmv.sim.pantilt import board_in_view
from mmv.sim.world import Scene, SimConfig

FAST_SPEED_DEG_S = 2000.0
REPLY_TIMEOUT_S = 5.0  # guards a hang only: replies come in milliseconds
RESOLUTION = Resolution(pitch_deg_per_count=0.036, yaw_deg_per_count=0.036)
LIMITS = Limits(-45.0, 45.0, -90.0, 90.0)
BOARD = Board((6, 6), 30.0)
# Two groups through the linear least squares of all groups (lm): a sanity bound, not an
# accuracy figure (those come from eval/ and the report).
ROTATION_TOL_DEG = 0.5
TRANSLATION_TOL_MM = 10.0


class BlankCamera(Camera):
    """720x576 black images, instantly: for tests about the protocol, not the pictures."""

    def __init__(self, fail_after: int | None = None, on_grab: Callable[[int], None] | None = None):
        self.grabs = 0
        self._fail_after = fail_after
        self._on_grab = on_grab

    def grab(self) -> NDArray[np.uint8]:
        if self._fail_after is not None and self.grabs >= self._fail_after:
            raise HardwareError("camera unplugged (test)")
        self.grabs += 1
        if self._on_grab:
            self._on_grab(self.grabs)
        return np.zeros((576, 720), np.uint8)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


@pytest.fixture
def make_rig() -> Iterator[Callable[[], tuple[SimPtuUnit, PtuPlatform]]]:
    """Simulated units with a driver each; all closed after the test."""
    opened: list[tuple[SimPtuUnit, PtuPlatform]] = []

    def make() -> tuple[SimPtuUnit, PtuPlatform]:
        unit = SimPtuUnit(seed=7, speed_deg_s=FAST_SPEED_DEG_S, motion_error_deg=0.01)
        opened.append((unit, PtuPlatform(unit.port, timeout_s=REPLY_TIMEOUT_S, retries=0)))
        return opened[-1]

    yield make
    for unit, platform in opened:
        platform.close()
        unit.close()


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene(SimConfig())


def _start(out_dir: Path, options: PlanOptions, accept=None):
    plan = plan_capture(LIMITS, RESOLUTION, options, accept=accept)
    start_capture(out_dir, plan, SimConfig().camera(), BOARD, RESOLUTION)
    return plan


def _planned(plan) -> list[tuple[float, float]]:
    return [(s.pitch_deg, s.yaw_deg) for s in plan.stations()]


def stations_of(manifest: dict) -> list[dict]:
    """Every station recorded in a capture's manifest, in capture order, partial ones last."""
    out = [
        station
        for key in ("groups", "measure")
        for triple in manifest.get(key, [])
        for station in triple["stations"]
    ]
    partial = manifest.get("capture_state", {}).get("partial")
    return out + (list(partial["stations"]) if partial else [])


def _commanded(out_dir: Path) -> list[tuple[float, float]]:
    manifest = json.loads((out_dir / "dataset.json").read_text())
    return [(s["commanded_pitch_deg"], s["commanded_yaw_deg"]) for s in stations_of(manifest)]


# Planning.


def test_plan_is_whole_counts_in_range_and_makes_the_protocol_motions() -> None:
    options = PlanOptions(groups=5, measure=2, range_deg=12.0, seed=3)
    plan = plan_capture(LIMITS, RESOLUTION, options)
    assert (len(plan.groups), len(plan.measure)) == (5, 2)
    for s0, s1, s2 in plan.groups + plan.measure:
        assert s1 == pytest.approx((s0[0] + 10.008, s0[1]), abs=1e-9)  # 278 counts of pitch
        assert s2 == pytest.approx((s1[0], s1[1] + 10.008), abs=1e-9)
        for pitch, yaw in (s0, s1, s2):
            assert -12.0 <= pitch <= 12.0 and -12.0 <= yaw <= 12.0
            assert pitch / 0.036 == pytest.approx(round(pitch / 0.036), abs=1e-6)


def test_plan_is_deterministic_given_the_seed_and_spreads_the_starts() -> None:
    options = PlanOptions(groups=7, seed=11)
    plan = plan_capture(LIMITS, RESOLUTION, options)
    assert plan == plan_capture(LIMITS, RESOLUTION, options)
    assert plan != plan_capture(LIMITS, RESOLUTION, PlanOptions(groups=7, seed=12))
    starts = np.array([t[0] for t in plan.groups])
    # Spread: the 7 starts reach into both halves of both axes' start intervals.
    assert len(set(map(tuple, starts))) == 7
    for axis in range(2):
        middle = (starts[:, axis].min() + starts[:, axis].max()) / 2
        assert (starts[:, axis] < middle).any() and (starts[:, axis] > middle).any()


def test_plan_keeps_inside_the_units_limits() -> None:
    limits = Limits(-3.0, 20.0, -5.0, 40.0)
    plan = plan_capture(limits, RESOLUTION, PlanOptions(groups=6, range_deg=30.0))
    for triple in plan.groups:
        for pitch, yaw in triple:
            assert limits.contains(pitch, yaw)


def test_plan_refuses_a_range_too_small_for_the_steps() -> None:
    with pytest.raises(InputError, match="a pitch step of 10 deg does not fit in"):
        plan_capture(LIMITS, RESOLUTION, PlanOptions(range_deg=4.0))


def test_plan_says_when_the_board_never_stays_in_view() -> None:
    with pytest.raises(InputError, match="keep the board in view"):
        plan_capture(LIMITS, RESOLUTION, PlanOptions(groups=1), accept=lambda triple: False)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"groups": -1}, "groups must be 0 or more"),
        ({"groups": 0}, "nothing to capture"),
        ({"alpha_deg": 0.0}, "alpha must be positive"),
        ({"beta_deg": -1.0}, "beta must be positive"),
        ({"range_deg": 0.0}, "range must be positive"),
        ({"measure": -2}, "measure must be 0 or more"),
    ],
)
def test_plan_options_are_validated(changes: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        PlanOptions(**changes)


# Capturing.


def test_a_capture_records_encoders_commands_and_images(tmp_path: Path, make_rig) -> None:
    unit, platform = make_rig()
    plan = _start(tmp_path, PlanOptions(groups=2, measure=1, seed=1))
    seen: list[tuple[int, int]] = []
    summary = run_capture(
        tmp_path, platform, BlankCamera(), progress=lambda d, t: seen.append((d, t))
    )
    assert (summary.captured, summary.done, summary.total, summary.complete) == (9, 9, 9, True)
    assert seen == [(n, 9) for n in range(10)]
    dataset = load_dataset(tmp_path)
    assert (len(dataset.groups), len(dataset.measure)) == (2, 1)
    assert dataset.encoder_resolution_deg == 0.036
    assert _commanded(tmp_path) == _planned(plan)
    for triple in dataset.groups + dataset.measure:
        for station in triple:
            assert station.image.is_file()
            # The unit ends 0.01 deg (std) off the command; the encoders read counts of that.
            assert station.pitch_deg / 0.036 == pytest.approx(round(station.pitch_deg / 0.036))
    raw = json.loads((tmp_path / "dataset.json").read_text())
    assert raw["capture_state"]["complete"] is True
    assert raw["capture_state"]["partial"] is None


def test_every_write_leaves_a_valid_dataset_and_no_temporary_file(
    tmp_path: Path, make_rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    unit, platform = make_rig()
    _start(tmp_path, PlanOptions(groups=2, seed=2))
    checked: list[int] = []

    def checking(writer):
        def write(path, data):
            writer(path, data)
            assert not list(tmp_path.rglob("*.tmp"))
            dataset = load_dataset(tmp_path)
            manifest = json.loads((tmp_path / "dataset.json").read_text())
            # Only complete groups are listed; the one in progress waits in capture_state.
            assert all(len(g) == 3 for g in dataset.groups)
            partial = manifest["capture_state"]["partial"]
            checked.append(3 * len(dataset.groups) + (len(partial["stations"]) if partial else 0))

        return write

    for name in ("write_json_atomic", "write_bytes_atomic"):
        monkeypatch.setattr(capture_module, name, checking(getattr(capture_module, name)))
    run_capture(tmp_path, platform, BlankCamera())
    # Per station: the image (manifest not yet changed), then the manifest (one more station).
    assert checked == [n for k in range(6) for n in (k, k + 1)]


def test_a_kill_during_a_manifest_write_keeps_the_last_one(
    tmp_path: Path, make_rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    unit, platform = make_rig()
    plan = _start(tmp_path, PlanOptions(groups=2, seed=4))
    calls = {"n": 0}
    original = mmv.formats.files.os.replace

    def dying_replace(src, dst):
        # A kill between writing a temporary file and renaming it.
        calls["n"] += 1
        if calls["n"] == 8:  # the manifest of station 4 (image, manifest, image, ...)
            raise KeyboardInterrupt
        original(src, dst)

    monkeypatch.setattr(mmv.formats.files.os, "replace", dying_replace)
    with pytest.raises(KeyboardInterrupt):
        run_capture(tmp_path, platform, BlankCamera())
    monkeypatch.undo()
    assert not list(tmp_path.rglob("*.tmp"))
    assert len(load_dataset(tmp_path).groups) == 1
    assert len(_commanded(tmp_path)) == 3
    run_capture(tmp_path, platform, BlankCamera())
    assert _commanded(tmp_path) == _planned(plan)


def test_a_camera_failure_stops_with_a_valid_dataset_and_resume_finishes(
    tmp_path: Path, make_rig
) -> None:
    unit, platform = make_rig()
    plan = _start(tmp_path, PlanOptions(groups=2, measure=1, seed=5))
    where = r"capture stopped at groups\[1\] station 1 \(4 of 9 stations done"
    with pytest.raises(CaptureStopped, match=where) as info:
        run_capture(tmp_path, platform, BlankCamera(fail_after=4))
    assert (info.value.done, info.value.total) == (4, 9)
    assert "camera unplugged (test)" in str(info.value)
    assert len(load_dataset(tmp_path).groups) == 1
    assert len(_commanded(tmp_path)) == 4  # the first group and s0 of the second

    seen: list[int] = []
    summary = run_capture(tmp_path, platform, BlankCamera(), progress=lambda d, t: seen.append(d))
    assert (summary.captured, summary.done) == (5, 9)
    assert seen == list(range(4, 10))
    assert _commanded(tmp_path) == _planned(plan)
    assert (len(load_dataset(tmp_path).groups), len(load_dataset(tmp_path).measure)) == (2, 1)
    # Resuming a complete capture does nothing.
    assert run_capture(tmp_path, platform, BlankCamera()).captured == 0


def test_the_port_vanishing_stops_the_capture_and_a_new_unit_resumes_it(
    tmp_path: Path, make_rig, scene: Scene
) -> None:
    options = PlanOptions(groups=2, seed=6)
    unit, platform = make_rig()
    plan = _start(tmp_path, options, accept=board_in_view(scene))

    def vanish_after_fourth(grabs: int) -> None:
        if grabs == 4:
            unit.vanish()

    with pytest.raises(CaptureStopped, match="went away"):
        run_capture(tmp_path, platform, BlankCamera(on_grab=vanish_after_fourth))
    assert len(load_dataset(tmp_path).groups) == 1
    assert len(_commanded(tmp_path)) == 3  # station 4's encoders were never read

    _, new_platform = make_rig()
    run_capture(tmp_path, new_platform, BlankCamera())
    # The same stations an uninterrupted capture plans from these options.
    assert _commanded(tmp_path) == _planned(
        plan_capture(LIMITS, RESOLUTION, options, accept=board_in_view(scene))
    )
    assert read_capture_plan(tmp_path) == plan


def test_a_new_capture_never_overwrites_a_dataset(tmp_path: Path) -> None:
    _start(tmp_path, PlanOptions(groups=1))
    with pytest.raises(InputError, match=r"already holds a dataset \(dataset\.json\); resume it"):
        _start(tmp_path, PlanOptions(groups=1))


def test_resume_needs_a_capture_manifest(tmp_path: Path, make_rig) -> None:
    _, platform = make_rig()
    (tmp_path / "dataset.json").write_text(json.dumps({
        "format": "mmv-dataset/1",
        "camera": {"image_size": [720, 576], "K": [[570, 0, 359.5], [0, 570, 287.5], [0, 0, 1]],
                   "dist": [0, 0, 0, 0, 0]},
        "board": {"inner_corners": [6, 6], "square_mm": 30.0},
        "groups": [],
    }))
    with pytest.raises(InputError, match="capture_state: missing; this dataset was not written"):
        run_capture(tmp_path, platform, BlankCamera())
    with pytest.raises(InputError, match="dataset folder not found"):
        run_capture(tmp_path / "none", platform, BlankCamera())


def test_resume_refuses_a_unit_of_another_resolution(tmp_path: Path, make_rig) -> None:
    _, platform = make_rig()
    plan = plan_capture(LIMITS, RESOLUTION, PlanOptions(groups=1))
    start_capture(tmp_path, plan, SimConfig().camera(), BOARD, Resolution(0.018, 0.036))
    with pytest.raises(InputError, match="encoder_resolution_pitch_deg: the capture was started"):
        run_capture(tmp_path, platform, BlankCamera())


def test_images_of_another_size_than_the_intrinsics_are_refused(tmp_path: Path, make_rig) -> None:
    _, platform = make_rig()
    plan = plan_capture(LIMITS, RESOLUTION, PlanOptions(groups=1))
    camera = SimConfig(image_size=(640, 480)).camera()
    start_capture(tmp_path, plan, camera, BOARD, RESOLUTION)
    with pytest.raises(InputError, match="camera gives 720x576 images but the intrinsics"):
        run_capture(tmp_path, platform, BlankCamera())
    assert len(_commanded(tmp_path)) == 0


# The simulated rig.


def test_the_simulated_camera_renders_the_true_angles(make_rig, scene: Scene) -> None:
    unit, platform = make_rig()
    platform.move_to(5.004, -3.6)
    camera = SimulatedCamera(scene, unit, seed=0)
    image = camera.grab()
    assert image.shape == (576, 720) and image.dtype == np.uint8
    assert camera.last_true_deg == unit.true_angles_deg()
    assert camera.last_true_deg != pytest.approx((5.004, -3.6), abs=1e-6)  # motion error


def test_a_simulated_capture_calibrates_against_its_truth(tmp_path: Path) -> None:
    rig = SimRig(SimConfig(seed=3), speed_deg_s=FAST_SPEED_DEG_S)
    capture_simulated(tmp_path, rig=rig, options=PlanOptions(groups=2, seed=3),
                      timeout_s=REPLY_TIMEOUT_S)
    truth = json.loads((tmp_path / "truth.json").read_text())
    dataset = load_dataset(tmp_path)
    assert len(dataset.groups) == len(truth["groups"]) == 2
    assert set(truth["stations"]) == {s.image.relative_to(tmp_path).as_posix()
                                      for g in dataset.groups for s in g}
    for group, true_group in zip(dataset.groups, truth["groups"]):
        for station, true in zip(group, true_group):
            # Encoders: the true angle rounded to counts, so within half a count.
            assert abs(station.pitch_deg - true["true_pitch_deg"]) <= 0.018 + 1e-9
            assert abs(station.yaw_deg - true["true_yaw_deg"]) <= 0.018 + 1e-9
    X = calibrate_dataset(dataset, "lm", None, "sb", 1).result.X
    X_true = pose_from_json(truth["hand_eye"])
    _, angle = axis_angle_from_matrix(X[:3, :3].T @ X_true[:3, :3])
    assert np.degrees(angle) < ROTATION_TOL_DEG
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < TRANSLATION_TOL_MM
    for key in ("T_base_board", "camera", "corners_base_mm", "rig", "config"):
        assert key in truth


def test_a_simulated_capture_resumes_with_its_stored_rig(tmp_path: Path) -> None:
    rig = SimRig(SimConfig(seed=4, distance_mm=650.0), speed_deg_s=FAST_SPEED_DEG_S)
    options = PlanOptions(groups=2, seed=4)

    def stop_after_two(done: int, total: int) -> None:
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        capture_simulated(tmp_path, rig=rig, options=options, timeout_s=REPLY_TIMEOUT_S,
                          progress=stop_after_two)
    assert len(load_dataset(tmp_path).groups) == 0
    assert len(json.loads((tmp_path / "truth.json").read_text())["stations"]) == 2
    capture_simulated(tmp_path, timeout_s=REPLY_TIMEOUT_S)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert SimRig.from_json(truth["rig"], tmp_path) == rig
    assert len(truth["groups"]) == len(load_dataset(tmp_path).groups) == 2
    expected = plan_capture(LIMITS, RESOLUTION, options,
                            accept=board_in_view(Scene(rig.scene)))
    assert _commanded(tmp_path) == _planned(expected)


def test_resuming_a_simulated_capture_needs_its_truth(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="truth.json: truth of a simulated capture"):
        capture_simulated(tmp_path)


def test_each_station_records_the_side_its_joints_came_from(tmp_path, make_rig):
    # The plan's triples step up in pitch then in yaw, so s1 comes up in pitch and s2 up in
    # yaw; a station records its approach once both joints have moved in this run.
    _start(tmp_path, PlanOptions(groups=2, seed=3))
    _, platform = make_rig()
    run_capture(tmp_path, platform, BlankCamera())
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    for group in manifest["groups"]:
        s0, s1, s2 = group["stations"]
        assert all(set(s.get("approach", [1, -1])) <= {-1, 1} for s in (s0, s1, s2))
        assert s1["approach"][1] == 1 and s2["approach"][0] == 1


def test_a_plan_in_both_directions_steps_every_other_triple_back() -> None:
    options = PlanOptions(groups=6, measure=2, range_deg=12.0, seed=3, both_directions=True)
    plan = plan_capture(LIMITS, RESOLUTION, options)
    for k, (s0, s1, s2) in enumerate(plan.groups + plan.measure):
        sign = -1 if k % 2 else 1
        assert s1 == pytest.approx((s0[0] + sign * 10.008, s0[1]), abs=1e-9)
        assert s2 == pytest.approx((s1[0], s1[1] + sign * 10.008), abs=1e-9)
        for pitch, yaw in (s0, s1, s2):
            assert -12.0 <= pitch <= 12.0 and -12.0 <= yaw <= 12.0
    # Stored and read back with the plan (a resumed capture goes on the same way).
    assert CapturePlan.from_json(plan.to_json(), Path("x")) == plan
    plain = plan_capture(LIMITS, RESOLUTION, replace(options, both_directions=False))
    assert "both_directions" not in plain.to_json()


def test_a_capture_in_both_directions_reaches_each_joint_from_both_sides(tmp_path, make_rig):
    _start(tmp_path, PlanOptions(groups=4, seed=3, both_directions=True))
    _, platform = make_rig()
    run_capture(tmp_path, platform, BlankCamera())
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    for k, group in enumerate(manifest["groups"]):
        _, s1, s2 = group["stations"]
        sign = -1 if k % 2 else 1
        assert s1["approach"][1] == sign and s2["approach"][0] == sign
