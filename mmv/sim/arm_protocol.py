"""The arm capture protocol on the simulator: stations over the whole roll circle, the
robot's pose noise (part of it correlated with the pose), and the dataset's ``platform``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mmv.calibration.geometry import homogeneous, invert, matrix_from_rotvec
from mmv.errors import InputError
from mmv.formats.records import pose_json
from mmv.sim.arm import (
    AIM_SPREAD,
    EXACT_PRECISION,
    PRECISION_PER_NOISE,
    camera_in_board,
    perturbed_pose,
)
from mmv.sim.world import Array, Scene, SimConfig


@dataclass(frozen=True, eq=False)
class ArmStation:
    """One arm station: the true flange pose, the robot's noisy report, and the view.

    Attributes
    ----------
    T_base_end : (4, 4) true flange pose, mm.
    T_base_end_reported : (4, 4) what the robot reports (``end_pose`` in the dataset), mm.
    T_cam_board : (4, 4) true board pose in the camera, mm.
    tilt_deg : angle of the viewing direction from the board's normal, degrees.
    azimuth_deg : direction of that tilt, from the board's x axis towards its y, degrees.
    roll_deg : camera roll about its optical axis, from having its x along the board's x as
        seen along the viewing direction, degrees in [-180, 180).
    """

    T_base_end: Array
    T_base_end_reported: Array
    T_cam_board: Array
    tilt_deg: float
    azimuth_deg: float
    roll_deg: float
    T_view: Array  # the scene's pose of this view: T_base_end, or T_end_base eye-to-hand

    def T_base_end_true(self) -> Array:
        """The pose the scene renders this view from (``Scene.T_cam_board``'s argument)."""
        return self.T_view

    def dataset_json(self) -> dict:
        """The station's record in dataset.json: the pose as the robot reports it."""
        return {"end_pose": pose_json(self.T_base_end_reported)}

    def truth_json(self) -> dict:
        """The station's record in truth.json: its true poses."""
        return {"T_base_end": pose_json(self.T_base_end),
                "T_cam_board": pose_json(self.T_cam_board),
                "tilt_deg": self.tilt_deg, "azimuth_deg": self.azimuth_deg,
                "roll_deg": self.roll_deg}


@dataclass(frozen=True)
class PoseCorrelatedError:
    """The part of a robot's pose error that depends on the pose: a rotation ``w = B u`` (in
    the end frame, rad) and a translation ``e = A u`` (base, mm), linear in the flange's
    offset ``u = (t - centre) / radius`` from the workspace's centre, ``radius`` its extent.
    A and B are drawn once per session with entries of std ``sqrt(share)`` times the noise, so
    at the workspace's edge this part has about the share of the noise's variance on each
    axis; inside it, less. Like a miscalibrated arm's, the error of nearby poses is alike.
    """

    A_mm: Array
    B_rad: Array
    centre_mm: Array
    radius_mm: float

    @classmethod
    def draw(cls, config: SimConfig, centre_mm: Array, radius_mm: float) -> PoseCorrelatedError:
        """The session's pose-correlated error, drawn on its own random stream."""
        # A stream of its own: sessions without this error keep every view they had.
        rng = np.random.default_rng([config.seed, 991])
        k = np.sqrt(config.arm_correlated_noise)
        return cls(k * config.arm_translation_noise_mm * rng.standard_normal((3, 3)),
                   k * np.radians(config.arm_rotation_noise_deg) * rng.standard_normal((3, 3)),
                   np.asarray(centre_mm, float), float(radius_mm))

    def apply(self, T: Array) -> Array:
        """(4, 4) ``T`` with this error: ``R @ Exp(B u)``, ``t + A u``."""
        u = (T[:3, 3] - self.centre_mm) / self.radius_mm
        return homogeneous(T[:3, :3] @ matrix_from_rotvec(self.B_rad @ u),
                           T[:3, 3] + self.A_mm @ u)


@dataclass
class ArmProtocol:
    """Draws the stations of an arm session (the counterpart of the pan/tilt protocol)."""

    config: SimConfig
    scene: Scene
    rng: np.random.Generator
    correlated: PoseCorrelatedError | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        cfg, scene = self.config, self.scene
        if cfg.arm_correlated_noise > 0:
            # The workspace: the flange of the straight view at the board's centre, and the
            # reach of the tilted views around it.
            T_cb = invert(camera_in_board(0.0, 0.0, 0.0, scene.centre_board_mm, cfg.distance_mm))
            T_view = scene.T_base_board @ invert(T_cb) @ invert(scene.X)
            centre = (invert(T_view) if cfg.eye_to_hand else T_view)[:3, 3]
            radius = cfg.distance_mm * max(np.sin(np.radians(cfg.arm_tilt_deg)), 0.1)
            self.correlated = PoseCorrelatedError.draw(cfg, centre, radius)

    def view(self) -> tuple[Array, float, float, float]:
        """``T_cam_board`` and (tilt, azimuth, roll) in degrees of a view with the plate in
        the image. Tilt is uniform over the cap of directions (uniform cosine), azimuth over
        the circle, roll over ``arm_roll_range_deg`` centred on 0."""
        cfg, scene, rng = self.config, self.scene, self.rng
        x0, x1, y0, y1 = scene.pattern_mm
        spread = AIM_SPREAD * np.array([x1 - x0, y1 - y0])
        for _ in range(2000):
            tilt = np.arccos(rng.uniform(np.cos(np.radians(cfg.arm_tilt_deg)), 1.0))
            azimuth = rng.uniform(0.0, 2 * np.pi)
            half = np.radians(cfg.arm_roll_range_deg) / 2
            roll = rng.uniform(-half, half)
            aim = scene.centre_board_mm + np.r_[rng.uniform(-1, 1, 2) * spread, 0.0]
            T_cb = invert(camera_in_board(tilt, azimuth, roll, aim, cfg.distance_mm))
            if scene.visible_pose(T_cb):
                return (T_cb, float(np.degrees(tilt)), float(np.degrees(azimuth)),
                        float(np.degrees(roll)))
        raise InputError("simulator: the board does not fit in the image from these views; "
                         "use a larger distance, a smaller board or less tilt")

    def station(self) -> ArmStation:
        """The next station: a view drawn over the roll circle, and the end pose that gives it."""
        cfg, scene = self.config, self.scene
        T_cb, tilt, azimuth, roll = self.view()
        # Eye-in-hand: T_base_end = T_base_board inv(T_cam_board) inv(T_end_cam). Eye-to-hand
        # swaps the roles of base and end: the scene's X is T_base_cam, its board pose
        # T_end_board, and the same chain gives T_end_base.
        T_view = scene.T_base_board @ invert(T_cb) @ invert(scene.X)
        T_base_end = invert(T_view) if cfg.eye_to_hand else T_view
        independent = np.sqrt(1.0 - cfg.arm_correlated_noise)
        reported = perturbed_pose(T_base_end, independent * cfg.arm_translation_noise_mm,
                                  independent * cfg.arm_rotation_noise_deg, self.rng)
        if self.correlated is not None:
            reported = self.correlated.apply(reported)
        return ArmStation(T_base_end, reported, T_cb, tilt, azimuth, roll, T_view)

    def triple(self) -> list[ArmStation]:
        """A group of three stations, each an independent view (so consecutive rolls often
        differ by more than 90 degrees)."""
        return [self.station() for _ in range(3)]


def arm_platform_json(config: SimConfig) -> dict:
    """The dataset's ``platform`` of an arm session: the robot's precision (docs/formats.md).

    ``rotation_precision_deg`` (the screening's delta) is ``PRECISION_PER_NOISE`` times the
    rotation noise; ``translation_precision_mm`` (the refinement's per-axis prior) is the
    translation noise. Both are ``EXACT_PRECISION`` for an exact robot (they must be > 0).
    """
    rot = PRECISION_PER_NOISE * config.arm_rotation_noise_deg or EXACT_PRECISION
    return {"rotation_precision_deg": rot,
            "translation_precision_mm": config.arm_translation_noise_mm or EXACT_PRECISION}
