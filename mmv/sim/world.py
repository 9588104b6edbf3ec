"""A virtual bionic eye or robot arm: kinematics, hand-eye, a fixed board, encoders, a camera.

The simulator is the product's ground truth: users try mmv on it, tests and benchmarks replay
it. :class:`SimConfig` says what a session is; one :class:`Scene` holds what does not change
during it (camera, X, board pose) and renders what the camera sees. The capture protocols
that move through it are :mod:`mmv.sim.pantilt` and :mod:`mmv.sim.arm_protocol`; the session
is made in memory by :func:`mmv.sim.synthetic.synthesize` and written as a dataset
(docs/formats.md, ``mmv-dataset/1``) with ``truth.json`` by :mod:`mmv.sim.writer`. The board is
a chessboard or a ChArUco board in OpenCV's layout (docs/formats.md, "Boards"), optionally
partly hidden by occluders. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board, opencv_charuco_board
from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.geometry import (
    T_base_end_from_angles,
    T_base_end_from_joints,
    homogeneous,
    invert,
    project_to_so3,
    rot_z,
)
from mmv.errors import InputError
from mmv.formats.limits import (
    MAX_AXIS_OFFSET_MM,
    MAX_AXIS_SKEW_DEG,
    MAX_BACKLASH_DEG,
    MAX_ENCODER_SCALE_PPM,
    MAX_SIM_GROUPS,
    MAX_SIM_INTRINSICS_IMAGES,
    MAX_SIM_OCCLUDERS,
    MAX_TRANSLATION_MM,
    SQUARE_MM,
)
from mmv.sim.arm import arm_hand_eye, arm_T_base_board
from mmv.sim.render import Occluder, PlateTexture, RayMap, render_plate
from mmv.sim.scenes import SCENES, TEXTURES, SceneRenderer, Surface, build_scene, vec3

Array = NDArray[np.float64]

# The paper's T_1 result (its BM calibration), orthonormalised: the default true hand-eye.
PAPER_T1_R = np.array(
    [[-0.9989, 0.0243, 0.0215], [-0.0256, -0.9422, -0.3318], [0.0130, -0.3322, 0.9417]]
)
PAPER_T1_T_MM = np.array([1.4672, -27.5838, 40.3345])

DEFAULT_K = [[570.0, 0.0, 359.5], [0.0, 570.0, 287.5], [0.0, 0.0, 1.0]]
DEFAULT_DIST = [-0.25, 0.1, 0.0, 0.0, 0.0]

# ChArUco defaults when a config names none (docs/formats.md, "Boards").
DEFAULT_CHARUCO_SQUARES = (5, 7)
DEFAULT_DICTIONARY = "DICT_5X5_100"
DEFAULT_MARKER_FRACTION = 0.7  # marker side / square side

# The ChArUco texture's resolution: whole pixels per square put every square edge on a pixel
# edge, so nearest-texel sampling draws the chessboard part exactly; 200 px per square (about
# 7 px/mm at 30 mm squares) keeps the markers' cells within 1/400 of a square of their place.
TEXTURE_PX_PER_SQUARE = 200
# The plate's grey levels (albedo) for black and white print, and the background's.
BLACK, WHITE, BACKGROUND = 0.08, 0.92, 0.35


def paper_hand_eye() -> Array:
    """(4, 4) ``T_end_cam``: the paper's T_1, projected onto SO(3)."""
    return homogeneous(project_to_so3(PAPER_T1_R), PAPER_T1_T_MM)


# The largest corner noise a simulated camera may have, px (a sixth of its image).
MAX_CORNER_NOISE_PX = 100.0


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated session. Angles in degrees, lengths in mm."""

    groups: int = 7
    alpha_deg: float = 10.0
    beta_deg: float = 10.0
    distance_mm: float = 600.0
    inner_corners: tuple[int, int] = (6, 6)
    square_mm: float = 30.0
    encoder_resolution_deg: float = 0.036
    motion_error_deg: float = 0.01
    image_noise: float = 2.0
    blur_px: float = 0.7
    corner_noise_px: float = 0.1
    poses_only: bool = False
    measure_triples: int = 1
    intrinsics_images: int = 0
    write_camera: bool = True
    image_size: tuple[int, int] = (720, 576)
    K: tuple = tuple(tuple(r) for r in DEFAULT_K)
    dist: tuple = tuple(DEFAULT_DIST)
    # Pan/tilt: every station within +-range_deg of home on both axes (mmv capture's
    # --range-deg; the extent the start poses of +-12 deg and 10 deg steps reached before).
    range_deg: float = 22.0
    seed: int = 0
    hand_eye: tuple | None = None  # (4, 4) nested tuple; None: the paper's T_1 (arm: ARM_X)
    # The board (docs/formats.md, "Boards"): a chessboard of inner_corners, or a ChArUco board.
    board_type: str = "chessboard"
    squares: tuple[int, int] | None = None  # ChArUco (squares_x, squares_y); None: (5, 7)
    marker_mm: float | None = None  # ChArUco marker side; None: 0.7 * square_mm
    dictionary: str | None = None  # ChArUco dictionary; None: DICT_5X5_100
    board_roll_deg: float = 0.0  # pan/tilt: the board mounted rolled about its normal
    occlusion: float = 0.0  # fraction of stations whose board is partly hidden
    occluders: int = 1  # occluders in each hidden station
    # 6-DOF arm sessions (mmv.sim.arm): eye-in-hand camera on a flange, board fixed in base.
    arm: bool = False
    arm_tilt_deg: float = 30.0  # largest angle of the viewing direction from the board normal
    arm_roll_range_deg: float = 360.0  # camera roll about its axis, uniform over this range
    arm_translation_noise_mm: float = 0.1  # robot pose noise, std per base axis
    arm_rotation_noise_deg: float = 0.02  # robot pose noise, rotation vector std per axis
    arm_correlated_noise: float = 0.0  # share of that noise that is a function of the pose
    # Arm only: the camera fixed in base and the board on the flange (X = T_base_cam).
    eye_to_hand: bool = False
    # Pan/tilt: an imperfect head (docs/formats.md, "Platform kinematics"). The pitch axis
    # misses the yaw axis by axis_offset_mm along their common normal (base z) and is
    # axis_skew_deg off orthogonal to it (turned about base z); each encoder's count is
    # encoder_scale_ppm off its nominal angle (q = (1 + ppm 1e-6) r); each joint's output lags
    # its motor by backlash_deg / 2 against the direction it last moved in.
    axis_offset_mm: float = 0.0
    axis_skew_deg: float = 0.0
    encoder_scale_ppm: float = 0.0
    backlash_deg: float = 0.0
    # Pan/tilt: every other triple steps the other way (mmv.capture.PlanOptions).
    both_directions: bool = False
    # Pan/tilt: the measure triples view a textured scene of known geometry
    # (mmv.sim.scenes.SCENES) instead of the board alone, its depth set by scene_distance_mm
    # (None: distance_mm), its surfaces' texture one of mmv.sim.scenes.TEXTURES.
    scene: str | None = None
    scene_distance_mm: float | None = None
    scene_texture: str = "blobs"

    def __post_init__(self) -> None:
        infinite = [f.name for f in fields(self)
                    if isinstance(getattr(self, f.name), float)
                    and not math.isfinite(getattr(self, f.name))]
        if infinite:
            raise InputError(f"simulator: {infinite[0]} must be finite, got "
                             f"{getattr(self, infinite[0])}")
        checks = [
            (0 <= self.groups <= MAX_SIM_GROUPS, f"groups must be in 0..{MAX_SIM_GROUPS}"),
            (self.seed >= 0, "seed must be >= 0"),
            (self.alpha_deg > 0 and self.beta_deg > 0, "alpha_deg and beta_deg must be > 0"),
            (0 < self.distance_mm <= MAX_TRANSLATION_MM,
             f"distance_mm must be > 0 and at most {MAX_TRANSLATION_MM:g} (1 km)"),
            # The dataset written must read back (mmv.formats.dataset checks the same range).
            (SQUARE_MM.holds(self.square_mm), f"square_mm must be in {SQUARE_MM}"),
            (self.marker_mm is None or SQUARE_MM.holds(self.marker_mm),
             f"marker_mm must be in {SQUARE_MM}"),
            (min(self.inner_corners) >= 2, "inner_corners must be at least 2x2"),
            (self.encoder_resolution_deg >= 0, "encoder_resolution_deg must be >= 0"),
            (self.motion_error_deg >= 0, "motion_error_deg must be >= 0"),
            (self.image_noise >= 0, "image_noise must be >= 0"),
            (self.blur_px >= 0, "blur_px must be >= 0"),
            # Beyond this the noisy corners are no board, and PnP on them has no answer.
            (0 <= self.corner_noise_px <= MAX_CORNER_NOISE_PX,
             f"corner_noise_px must be in 0..{MAX_CORNER_NOISE_PX:g}"),
            (0 <= self.measure_triples <= MAX_SIM_GROUPS,
             f"measure_triples must be in 0..{MAX_SIM_GROUPS}"),
            (self.intrinsics_images == 0 or 3 <= self.intrinsics_images
             <= MAX_SIM_INTRINSICS_IMAGES,
             f"intrinsics_images must be 0 or at least 3 (at most "
             f"{MAX_SIM_INTRINSICS_IMAGES})"),
            (self.write_camera or self.intrinsics_images > 0,
             "without camera intrinsics the dataset needs intrinsics_images"),
            (self.board_type in ("chessboard", "charuco"),
             f"board_type must be chessboard or charuco, got {self.board_type!r}"),
            (self.board_type == "charuco" or (self.squares, self.marker_mm, self.dictionary)
             == (None, None, None), "squares, marker_mm and dictionary are for ChArUco boards"),
            (0.0 <= self.occlusion <= 1.0, "occlusion must be a fraction in 0..1"),
            (1 <= self.occluders <= MAX_SIM_OCCLUDERS,
             f"occluders must be in 1..{MAX_SIM_OCCLUDERS}"),
            (not (self.occlusion and self.poses_only),
             "occlusion hides parts of rendered images; it needs images, not poses_only"),
            (0.0 <= self.arm_tilt_deg <= 75.0, "arm_tilt_deg must be in 0..75"),
            (0.0 < self.arm_roll_range_deg <= 360.0, "arm_roll_range_deg must be in (0, 360]"),
            (self.arm_translation_noise_mm >= 0, "arm_translation_noise_mm must be >= 0"),
            (self.arm_rotation_noise_deg >= 0, "arm_rotation_noise_deg must be >= 0"),
            (0.0 <= self.arm_correlated_noise <= 1.0,
             "arm_correlated_noise must be a share in 0..1"),
            (self.arm or not self.eye_to_hand,
             "eye_to_hand is for arm sessions (the board rides on the flange)"),
            (not (self.arm and self.board_roll_deg),
             "board_roll_deg is for pan/tilt sessions; an arm session rolls the camera "
             "(arm_roll_range_deg)"),
            (not (self.arm and not self.ideal_head),
             "axis_offset_mm, axis_skew_deg, encoder_scale_ppm and backlash_deg are for "
             "pan/tilt heads"),
            (abs(self.axis_offset_mm) <= MAX_AXIS_OFFSET_MM,
             f"axis_offset_mm must be within +-{MAX_AXIS_OFFSET_MM:g}"),
            (abs(self.axis_skew_deg) <= MAX_AXIS_SKEW_DEG,
             f"axis_skew_deg must be within +-{MAX_AXIS_SKEW_DEG:g}"),
            (abs(self.encoder_scale_ppm) <= MAX_ENCODER_SCALE_PPM,
             f"encoder_scale_ppm must be within +-{MAX_ENCODER_SCALE_PPM:g}"),
            (0.0 <= self.backlash_deg <= MAX_BACKLASH_DEG,
             f"backlash_deg must be in 0..{MAX_BACKLASH_DEG:g}"),
            (self.scene is None or self.scene in SCENES,
             f"scene must be one of {', '.join(SCENES)}, got {self.scene!r}"),
            (self.scene_texture in TEXTURES,
             f"scene_texture must be one of {', '.join(TEXTURES)}, got {self.scene_texture!r}"),
            (self.scene is None or not (self.arm or self.poses_only),
             "a scene is rendered in a pan/tilt session's measure images (not arm or "
             "poses_only)"),
            (self.scene_distance_mm is None or 100.0 <= self.scene_distance_mm <= 20_000.0,
             "scene_distance_mm must be in 100..20000"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(f"simulator: {message}")
        try:
            self.board()
        except InputError as e:
            raise InputError(f"simulator: {e}") from None

    def board(self) -> Board:
        """The session's board record (docs/formats.md, "Boards")."""
        if self.board_type == "charuco":
            marker = self.marker_mm if self.marker_mm is not None else \
                DEFAULT_MARKER_FRACTION * self.square_mm
            return Board.charuco(self.squares or DEFAULT_CHARUCO_SQUARES, self.square_mm,
                                 marker, self.dictionary or DEFAULT_DICTIONARY)
        return Board(self.inner_corners, self.square_mm)

    def camera(self) -> CameraModel:
        """The simulated camera's intrinsics."""
        return CameraModel(self.image_size, np.array(self.K), np.array(self.dist))

    @property
    def ideal_head(self) -> bool:
        """Whether the pan/tilt head is the ideal one: axes that meet at right angles, exact
        encoder scales, no backlash."""
        return (self.axis_offset_mm, self.axis_skew_deg, self.encoder_scale_ppm,
                self.backlash_deg) == (0.0, 0.0, 0.0, 0.0)

    @property
    def encoder_scale(self) -> float:
        """The true joint angle per nominal degree of reading: ``q = scale * r``."""
        return 1.0 + 1e-6 * self.encoder_scale_ppm

    def head_joints(self) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        """The true chain as ((axis, point_mm) of yaw, (axis, point_mm) of pitch), base frame
        at zero readings: yaw about ``e_y`` through the origin, pitch about ``e_x`` turned by
        ``axis_skew_deg`` about ``e_z``, through ``(0, 0, axis_offset_mm)``."""
        s = np.radians(self.axis_skew_deg)
        return ((np.array([0.0, 1.0, 0.0]), np.zeros(3)),
                (np.array([np.cos(s), np.sin(s), 0.0]), np.array([0.0, 0.0, self.axis_offset_mm])))

    def T_base_end(self, pitch_deg: float, yaw_deg: float) -> Array:
        """(4, 4) the end pose of the true head at true joint angles, deg."""
        if self.axis_offset_mm == 0.0 and self.axis_skew_deg == 0.0:
            return T_base_end_from_angles(*np.radians((pitch_deg, yaw_deg)))
        (a_yaw, p_yaw), (a_pitch, p_pitch) = self.head_joints()
        return T_base_end_from_joints([a_yaw, a_pitch], [p_yaw, p_pitch],
                                      np.radians([yaw_deg, pitch_deg]))

    def kinematics_json(self) -> dict:
        """The true chain as truth.json records it, in the form of a calibrated one
        (docs/formats.md, "Platform kinematics")."""
        (a_yaw, p_yaw), (a_pitch, p_pitch) = self.head_joints()
        return {"joints": [
            {"name": name, "reading": f"{name}_deg", "axis": [float(v) for v in axis],
             "point_mm": [float(v) for v in point], "scale": self.encoder_scale,
             "zero_offset_deg": 0.0, "backlash_deg": self.backlash_deg}
            for name, axis, point in (("yaw", a_yaw, p_yaw), ("pitch", a_pitch, p_pitch))]}

    def true_hand_eye(self) -> Array:
        """(4, 4) the true ``X = T_end_cam``: ``hand_eye``, else the paper's T_1 (pan/tilt)
        or a typical flange offset (arm, :func:`mmv.sim.arm.arm_hand_eye`)."""
        if self.hand_eye is not None:
            return np.array(self.hand_eye, float)
        if self.arm:
            return arm_hand_eye(self.eye_to_hand)
        return paper_hand_eye()


# Samples per pixel along each axis of a scene view: its textures are smooth at the pixel
# scale (blobs a few pixels across), so 2 x 2 anti-aliases them as 4 x 4 does the board's
# sharp edges, at a quarter of the cost.
SCENE_SUPERSAMPLE = 2


class Scene:
    """What stays fixed in a session: camera, hand-eye X, the board and its pose in ``base``.

    Pan/tilt: the board is placed ``distance_mm`` in front of the camera at the home pose
    (pitch = yaw = 0), facing it, its first row running along the image's +u direction, or
    turned from it by ``board_roll_deg`` about the board's normal (about its centre). Arm: the
    board lies on the table of the base (:func:`mmv.sim.arm.arm_T_base_board`).

    Board frames: a chessboard's origin is its first inner corner (docs/conventions.md); a
    ChArUco board's is its outer corner, corner id i at ``board.corners_mm()[i]`` (OpenCV's
    layout). Either way x runs along the first row, z is the normal pointing away from the
    printed face, and the plate is the pattern plus a one-square white margin.
    """

    def __init__(self, config: SimConfig, supersample: int = 4):
        self.config = config
        self.camera = config.camera()
        self.X = config.true_hand_eye()
        self.board = config.board()
        s = config.square_mm
        if self.board.type == "chessboard":
            cols, rows = config.inner_corners
            self.centre_board_mm = np.array([(cols - 1) * s / 2, (rows - 1) * s / 2, 0.0])
            self.corners_board = self.board.corners_mm()
            self.pattern_mm = (-s, cols * s, -s, rows * s)
            self.plate_mm = (-2 * s, (cols + 1) * s, -2 * s, (rows + 1) * s)
        else:
            sx, sy = self.board.squares
            self.centre_board_mm = np.array([sx * s / 2, sy * s / 2, 0.0])
            self.corners_board = self.board.corners_mm()
            self.pattern_mm = (0.0, sx * s, 0.0, sy * s)
            self.plate_mm = (-s, (sx + 1) * s, -s, (sy + 1) * s)
        if config.arm:
            self.T_base_board = arm_T_base_board(self.centre_board_mm, config.eye_to_hand)
        else:
            R_roll = rot_z(np.radians(config.board_roll_deg))
            T_cam_board_home = homogeneous(R_roll, np.array([0, 0, config.distance_mm]) -
                                           R_roll @ self.centre_board_mm)
            self.T_base_board = T_base_end_from_angles(0.0, 0.0) @ self.X @ T_cam_board_home
        self.corners_base = (self.T_base_board[:3, :3] @ self.corners_board.T).T + \
            self.T_base_board[:3, 3]
        self.rays = RayMap(self.camera, supersample)
        self._texture: NDArray[np.uint8] | None = None
        self._plate: PlateTexture | None = None
        self._scene_renderer: SceneRenderer | None = None

    def board_surface(self) -> Surface:
        """The board's plate as a scene surface (texture "board"), base frame."""
        x0, x1, y0, y1 = self.plate_mm
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        R, t = self.T_base_board[:3, :3], self.T_base_board[:3, 3]
        return Surface("board", vec3(R @ centre + t), vec3(R[:, 0]), vec3(R[:, 1]),
                       ((x1 - x0) / 2, (y1 - y0) / 2), "board", 1.0, 0)

    def scene_surfaces(self) -> tuple[Surface, ...]:
        """The configured scene's surfaces (:func:`mmv.sim.scenes.build_scene`), base frame:
        placed about the camera's home pose."""
        cfg = self.config
        if cfg.scene is None:
            return ()
        distance = cfg.scene_distance_mm or cfg.distance_mm
        T_home = T_base_end_from_angles(0.0, 0.0) @ self.X
        return build_scene(cfg.scene, T_home, distance, float(self.camera.K[0, 0]),
                           cfg.seed, cfg.scene_texture, self.board_surface())

    def scene_image(self, T_base_end: Array) -> tuple[Array, NDArray[np.float32]]:
        """(H, W) grey 0..1 of the scene from the true end pose, blurred by the optics as a
        board view is, and (H, W) its depth map, mm (camera z at each pixel centre)."""
        if self._scene_renderer is None:
            plate = self.plate_texture()
            x0, _, y0, _ = self.plate_mm

            def board_albedo(a_mm: Array, b_mm: Array) -> Array:
                # The surface's coordinates run from its corner (x0, y0) of the plate.
                index = plate.index(a_mm + x0, b_mm + y0, np.ones(a_mm.shape, bool))
                return plate.albedo[np.take(plate.labels, index)]

            self._scene_renderer = SceneRenderer(RayMap(self.camera, SCENE_SUPERSAMPLE),
                                                 self.scene_surfaces(), board_albedo)
        optical, depth = self._scene_renderer.render(invert(T_base_end @ self.X))
        if self.config.blur_px > 0:
            optical = cv2.GaussianBlur(optical, (0, 0), self.config.blur_px)
        return optical, depth

    def T_cam_board(self, T_base_end: Array) -> Array:
        """(4, 4) true ``T_cam_board`` at a true end pose."""
        return invert(self.X) @ invert(T_base_end) @ self.T_base_board

    def corners_px(self, T_base_end: Array) -> Array:
        """(N, 2) true pixel positions of the inner corners at a true end pose."""
        return project_from(self.T_cam_board(T_base_end), self.corners_board, self.camera)

    def board_outline_mm(self) -> Array:
        """(M, 3) points along the board plate's edge (the pattern plus a one-square margin)."""
        x0, x1, y0, y1 = self.plate_mm
        t = np.linspace(0, 1, 25)
        edges = [np.stack([x0 + (x1 - x0) * t, np.full_like(t, y), np.zeros_like(t)], 1)
                 for y in (y0, y1)]
        edges += [np.stack([np.full_like(t, x), y0 + (y1 - y0) * t, np.zeros_like(t)], 1)
                  for x in (x0, x1)]
        return np.concatenate(edges)

    def visible(self, T_base_end: Array, margin_px: float = 12.0) -> bool:
        """Whether the whole board plate is in the image, ``margin_px`` from its border."""
        return self.visible_pose(self.T_cam_board(T_base_end), margin_px)

    def visible_pose(self, T_cb: Array, margin_px: float = 12.0) -> bool:
        """Whether the board plate posed by ``T_cam_board`` is in the image."""
        outline = self.board_outline_mm()
        if np.any((outline @ T_cb[:3, :3].T + T_cb[:3, 3])[:, 2] <= 0):
            return False
        q = project_from(T_cb, outline, self.camera)
        w, h = self.camera.image_size
        return bool(np.all((q >= margin_px) & (q <= [w - 1 - margin_px, h - 1 - margin_px])))

    def hidden_ids(self, occluders: tuple[Occluder, ...]) -> NDArray[np.int64]:
        """Ids of the corners an occluder covers or comes within half a square of.

        Such a corner's neighbourhood is no longer a clean saddle, so a detector should not be
        expected to find it (it may still find some of those nearest the occluder's edge).
        """
        x, y = self.corners_board[:, 0], self.corners_board[:, 1]
        hidden = np.zeros(len(x), bool)
        for occ in occluders:
            hidden |= occ.covers(x, y, self.config.square_mm / 2)
        return np.flatnonzero(hidden)

    def draw_occluders(self, rng: np.random.Generator) -> tuple[Occluder, ...]:
        """``config.occluders`` rectangles over the pattern that hide part of it, not all.

        Each is a bar across the board, 0.6 to 1.2 pattern diagonals long and 0.2 to 0.5 of
        the pattern's shorter side wide, at any angle, centred anywhere on the pattern. Drawn
        again until at least one corner is hidden and at least 30 % of them are not.
        """
        x0, x1, y0, y1 = self.pattern_mm
        diagonal, short = np.hypot(x1 - x0, y1 - y0), min(x1 - x0, y1 - y0)
        n = len(self.corners_board)
        for _ in range(1000):
            occ = tuple(
                Occluder((float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))),
                         (float(rng.uniform(0.6, 1.2) * diagonal),
                          float(rng.uniform(0.2, 0.5) * short)),
                         float(rng.uniform(0.0, 180.0)), float(rng.uniform(0.2, 0.6)))
                for _ in range(self.config.occluders))
            if 1 <= len(self.hidden_ids(occ)) <= 0.7 * n:
                return occ
        raise InputError("simulator: could not place occluders that leave 30 % of the board "
                         "in view; use fewer occluders")

    def charuco_texture(self) -> NDArray[np.uint8]:
        """(squares_y * P, squares_x * P) OpenCV's own image of the ChArUco board, cached.

        ``P = TEXTURE_PX_PER_SQUARE``; board point (x, y) mm lies at texture pixel
        ``(x, y) * P / square_mm - 0.5`` (pixel centres, as ``generateImage`` draws it).
        """
        if self._texture is None:
            sx, sy = self.board.squares
            P = TEXTURE_PX_PER_SQUARE
            self._texture = opencv_charuco_board(self.board).generateImage(
                (sx * P, sy * P), marginSize=0, borderBits=1)
        return self._texture

    def plate_texture(self) -> PlateTexture:
        """The plate as the renderer samples it, cached: a chessboard one texel per square
        (its colour ``(floor(x / s) + floor(y / s))`` even: black), a ChArUco board
        :meth:`charuco_texture`'s texels; both with a one-square white margin."""
        if self._plate is None:
            s = self.config.square_mm
            if self.board.type == "chessboard":
                cols, rows = self.config.inner_corners
                cy, cx = np.mgrid[-2:rows + 1, -2:cols + 1]
                pattern = (cx >= -1) & (cx < cols) & (cy >= -1) & (cy < rows)
                white = ~pattern | ((cx + cy) % 2 == 1)
                self._plate = PlateTexture.from_labels(white.astype(np.uint8),
                                                       np.array([BLACK, WHITE]), -2 * s, 1 / s,
                                                       BACKGROUND)
            else:
                texture = self.charuco_texture()
                levels = np.flatnonzero(np.bincount(texture.ravel(), minlength=256))
                to_label = np.zeros(256, np.uint8)
                to_label[levels] = np.arange(len(levels))
                P = TEXTURE_PX_PER_SQUARE
                # The margin gets its own label: WHITE, not the pattern's white computed.
                plate = np.full((texture.shape[0] + 2 * P, texture.shape[1] + 2 * P),
                                len(levels), np.uint8)
                plate[P:-P, P:-P] = to_label[texture]
                albedo = [*(BLACK + (WHITE - BLACK) * (levels / 255.0)), WHITE]
                self._plate = PlateTexture.from_labels(plate, np.array(albedo), -s, P / s,
                                                       BACKGROUND)
        return self._plate

    def render(self, T_base_end: Array, rng: np.random.Generator,
               occluders: tuple[Occluder, ...] = ()) -> NDArray[np.uint8]:
        """An 8-bit grey image (H, W) of the board seen at a true end pose."""
        return self.render_pose(self.T_cam_board(T_base_end), rng, occluders)

    def render_pose(self, T_cb: Array, rng: np.random.Generator,
                    occluders: tuple[Occluder, ...] = ()) -> NDArray[np.uint8]:
        """An 8-bit grey image (H, W) of the board posed by ``T_cam_board``: the
        :meth:`optical_image` through the :meth:`sensor`."""
        return self.sensor(self.optical_image(T_cb, occluders), rng)

    def window(self, T_cb: Array) -> tuple[int, int, int, int]:
        """``(u0, u1, v0, v1)``: the pixels ``[u0, u1) x [v0, v1)`` the plate posed by
        ``T_cam_board`` may cover (its outline's box and 3 px), within the image."""
        w, h = self.camera.image_size
        q = project_from(T_cb, self.board_outline_mm(), self.camera)
        pad = 3
        return (int(np.clip(np.floor(q[:, 0].min()) - pad, 0, w)),
                int(np.clip(np.ceil(q[:, 0].max()) + pad + 1, 0, w)),
                int(np.clip(np.floor(q[:, 1].min()) - pad, 0, h)),
                int(np.clip(np.ceil(q[:, 1].max()) + pad + 1, 0, h)))

    def optical_image(self, T_cb: Array, occluders: tuple[Occluder, ...] = ()) -> Array:
        """(H, W) grey, 0..1, of the board posed by ``T_cam_board`` as the lens forms it.

        Each pixel integrates SxS samples over its area (anti-aliasing), the lens distortion
        bends the rays exactly as ``project`` does (:mod:`mmv.sim.render`), then a Gaussian
        blur (optics) is applied. ``occluders`` are drawn over the board.
        """
        w, h = self.camera.image_size
        u0, u1, v0, v1 = self.window(T_cb)
        image = np.full((h, w), BACKGROUND)
        if u1 > u0 and v1 > v0:
            image[v0:v1, u0:u1] = render_plate(self.rays, T_cb, self.plate_texture(),
                                               (u0, u1, v0, v1), occluders)
            sigma = self.config.blur_px
            if sigma > 0:
                # The background around the window is uniform, so blurring the window and
                # more than the kernel's reach of background (OpenCV's radius for float
                # images: 4 sigma) is blurring the image.
                reach = int(np.ceil(4 * sigma)) + 2
                a, b = max(v0 - reach, 0), min(v1 + reach, h)
                c, d = max(u0 - reach, 0), min(u1 + reach, w)
                image[a:b, c:d] = cv2.GaussianBlur(image[a:b, c:d], (0, 0), sigma)
        return image

    def sensor(self, optical: Array, rng: np.random.Generator) -> NDArray[np.uint8]:
        """The 8-bit image a sensor reads from an :meth:`optical_image`: Gaussian noise of
        ``image_noise`` grey levels, rounded and clipped to 0..255."""
        image = optical * 255.0 + rng.normal(0.0, self.config.image_noise, optical.shape)
        return np.clip(np.round(image), 0, 255).astype(np.uint8)
