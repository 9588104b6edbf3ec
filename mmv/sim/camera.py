"""A simulated rig: the simulated PTU on a real pty, and a camera that renders what it shows.

``mmv capture --simulate`` runs the real capture loop (:mod:`mmv.capture`) and the real driver
(:class:`~mmv.hardware.ptu.PtuPlatform`) against it. The camera asks the unit where it truly
points (``SimPtuUnit.true_angles_deg``), not what its encoders say, and renders the
simulator's :class:`~mmv.sim.world.Scene` from there, so the dataset carries the same
encoder error a real one does. ``truth.json`` beside the dataset has the layout
:func:`mmv.sim.writer.simulate_session` writes, plus the true angles keyed by image and the rig
it was made with (so a resumed capture rebuilds the same scene). It lives in ``mmv/`` because
``hardware/`` must not know the simulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board
from mmv.calibration.geometry import T_base_end_from_angles
from mmv.capture import (
    CapturePlan,
    CaptureSummary,
    PlannedStation,
    PlanOptions,
    plan_capture,
    read_capture_plan,
    refuse_captured,
    run_capture,
    start_capture,
)
from mmv.errors import InputError
from mmv.formats.files import read_json, write_json_atomic
from mmv.formats.records import camera_json, pose_json
from mmv.hardware.camera import Camera
from mmv.hardware.sim_unit import SimPtuUnit
from mmv.sim.pantilt import board_in_view
from mmv.sim.world import Scene, SimConfig

TRUTH = "truth.json"
TRUTH_FORMAT = "mmv-truth/1"


class SimulatedCamera(Camera):
    """Renders the scene at the unit's true angles, one noisy image per :meth:`grab`.

    Parameters
    ----------
    scene : Scene
        The board, camera and hand-eye X.
    unit : SimPtuUnit
        Where the module truly points.
    seed : int or sequence of int
        Seed of the sensor noise.
    """

    def __init__(self, scene: Scene, unit: SimPtuUnit, *, seed: int | list[int]) -> None:
        self._scene = scene
        self._unit = unit
        self._rng = np.random.default_rng(seed)
        self._last_true_deg = (float("nan"), float("nan"))

    @property
    def last_true_deg(self) -> tuple[float, float]:
        """(pitch_deg, yaw_deg) the last image was rendered at, deg; NaN before any."""
        return self._last_true_deg

    def grab(self) -> NDArray[np.uint8]:
        """A (H, W) grey image of the board at the unit's true angles now."""
        pitch_deg, yaw_deg = self._unit.true_angles_deg()
        self._last_true_deg = (pitch_deg, yaw_deg)
        return self._scene.render(
            T_base_end_from_angles(np.radians(pitch_deg), np.radians(yaw_deg)), self._rng)

    def flush(self) -> None:
        """Nothing is buffered: every grab renders the present."""

    def close(self) -> None:
        """Nothing to release."""


@dataclass(frozen=True)
class SimRig:
    """The simulated rig of ``mmv capture --simulate``.

    Parameters
    ----------
    scene : SimConfig
        The scene (camera, board, distance, hand-eye, image noise), the encoder resolution
        and the motion error, as for :func:`mmv.sim.writer.simulate_session`; its ``groups``,
        steps and ``seed``-driven start poses are not used (the capture plans its own), its
        ``seed`` seeds the unit's motion error and the sensor noise.
    speed_deg_s : float
        The simulated unit's axis speed, deg/s.
    """

    scene: SimConfig = SimConfig()
    speed_deg_s: float = 600.0

    def to_json(self) -> dict:
        """The rig as truth.json records it, to rebuild it on ``--resume``."""
        return {"scene": asdict(self.scene), "speed_deg_s": self.speed_deg_s}

    @classmethod
    def from_json(cls, obj: Any, path: Path) -> SimRig:
        """Read the rig back from ``truth.json``."""
        try:
            scene = {k: _tuples(v) for k, v in obj["scene"].items()}
            return cls(SimConfig(**scene), float(obj["speed_deg_s"]))
        except (KeyError, TypeError, AttributeError, ValueError, OverflowError) as exc:
            if isinstance(exc, InputError):  # SimConfig's own check, naming the field
                raise InputError(f"{path}: rig.scene: {exc}") from None
            raise InputError(f"{path}: rig: malformed ({exc!r})") from None


def _tuples(value: Any) -> Any:
    """JSON lists back into the nested tuples a frozen SimConfig holds."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def capture_simulated(
    out_dir: Path,
    *,
    rig: SimRig | None = None,
    options: PlanOptions | None = None,
    timeout_s: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
    on_station: Callable[[PlannedStation], None] | None = None,
) -> CaptureSummary:
    """Run (or, given neither ``rig`` nor ``options``, resume) a capture on a simulated rig.

    Parameters
    ----------
    out_dir : Path
        Dataset folder; ``truth.json`` is written beside ``dataset.json``.
    rig, options : SimRig, PlanOptions, optional
        A new capture (defaults where None); both None resumes the capture in ``out_dir``
        with the rig and plan stored there.
    timeout_s : float
        The driver's reply timeout, s.
    progress, on_station : as for :func:`mmv.capture.run_capture`.

    Raises
    ------
    mmv.capture.CaptureStopped, mmv.errors.InputError
        As :func:`mmv.capture.run_capture`; InputError also for a new capture into a folder
        that holds one, or a resume where there is none.
    """
    from mmv.hardware.ptu import PtuPlatform

    out_dir = Path(out_dir)
    resume = rig is None and options is None
    truth = _load_truth(out_dir) if resume else None
    rig = SimRig.from_json(truth["rig"], out_dir / TRUTH) if truth else (rig or SimRig())
    scene = Scene(rig.scene)
    done = _stations_done(truth) if truth else 0
    # A resumed run gets fresh motion errors and sensor noise rather than the first run's again.
    seed = rig.scene.seed
    unit_seed = int(np.random.SeedSequence([seed, done]).generate_state(1)[0])
    with (
        SimPtuUnit(
            seed=unit_seed,
            resolution_deg=rig.scene.encoder_resolution_deg,
            speed_deg_s=rig.speed_deg_s,
            motion_error_deg=rig.scene.motion_error_deg,
        ) as unit,
        PtuPlatform(unit.port, timeout_s=timeout_s) as platform,
        SimulatedCamera(scene, unit, seed=[seed, 1, done]) as camera,
    ):
        if truth is None:
            refuse_captured(out_dir)
            plan = plan_capture(
                platform.limits, platform.resolution, options or PlanOptions(),
                accept=board_in_view(scene),
            )
            # Truth first: a dataset.json on disk always has its truth.json beside it.
            truth = _new_truth(scene, rig)
            write_json_atomic(out_dir / TRUTH, truth)
            start_capture(out_dir, plan, scene.camera, _board(rig), platform.resolution)
        else:
            plan = read_capture_plan(out_dir)

        def record_truth(station: PlannedStation) -> None:
            # Called after the station's image was grabbed, so the camera knows its angles.
            pitch_deg, yaw_deg = camera.last_true_deg
            truth["stations"][station.image] = {
                "true_pitch_deg": pitch_deg, "true_yaw_deg": yaw_deg
            }
            _index_truth(truth, plan)
            write_json_atomic(out_dir / TRUTH, truth)
            if on_station:
                on_station(station)

        return run_capture(out_dir, platform, camera, progress=progress, on_station=record_truth)


def _board(rig: SimRig) -> Board:
    return Board(rig.scene.inner_corners, rig.scene.square_mm)


def _new_truth(scene: Scene, rig: SimRig) -> dict:
    return {
        "format": TRUTH_FORMAT,
        "hand_eye": pose_json(scene.X),
        "T_base_board": pose_json(scene.T_base_board),
        "camera": camera_json(scene.camera),
        "corners_base_mm": [[float(v) for v in p] for p in scene.corners_base],
        "groups": [],
        "measure": [],
        "stations": {},
        "rig": rig.to_json(),
        "config": asdict(scene.config),
    }


def _index_truth(truth: dict, plan: CapturePlan) -> None:
    """Fill ``groups``/``measure`` (simulate_session's layout) with the complete triples."""
    for key in ("groups", "measure"):
        truth[key] = []
        for station_images in _images_by_triple(plan, key):
            if not all(image in truth["stations"] for image in station_images):
                break
            truth[key].append([truth["stations"][image] for image in station_images])


def _images_by_triple(plan: CapturePlan, key: str) -> list[list[str]]:
    triples: dict[int, list[str]] = {}
    for station in plan.stations():
        if station.kind == key:
            triples.setdefault(station.index, []).append(station.image)
    return [triples[i] for i in sorted(triples)]


def _stations_done(truth: dict) -> int:
    return len(truth.get("stations", {}))


def _load_truth(out_dir: Path) -> dict:
    path = out_dir / TRUTH
    truth = read_json(path, "truth of a simulated capture (truth.json)")
    if "rig" not in truth or not isinstance(truth.get("stations"), dict):
        raise InputError(f"{path}: not the truth of mmv capture --simulate (no rig/stations)")
    return truth
