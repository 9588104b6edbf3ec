"""One synthetic session in memory: the simulator's capture protocol, without files.

:func:`synthesize` runs the capture protocol of docs/method.md (or, with
``SimConfig(arm=True)``, the arm protocol of :mod:`mmv.sim.arm`) on a
:class:`~mmv.sim.world.Scene` and returns a :class:`SyntheticSession`: the dataset (the record
``dataset.json`` holds, and the :class:`~mmv.formats.dataset.Dataset` it describes), its
images, the truth (the record ``truth.json`` holds), and :meth:`SyntheticSession.session`, the
:class:`mmv.session.Session` of it, made without a file.
:func:`mmv.sim.writer.simulate_session` writes one to disk; the studies and the benchmarks
solve it in memory. Same config (and generator), same session, bit for bit.

A view is one of three kinds, in decreasing realism and cost:

- rendered images, detected when the Session is made (the default);
- board poses (``SimConfig.poses_only``): the pose a camera would measure, PnP on the true
  corners plus ``corner_noise_px`` Gaussian noise (the true pose when that noise is 0);
- corners (``synthesize(config, corners=True)``): those noisy corners themselves, as a perfect
  detector would give them, with their PnP pose; hundreds of times faster than rendering, with
  the same noise model, and optionally :class:`Outliers`. The dataset record gives such a view
  as its board pose (the format has no field for corners), so written to disk it is a board
  pose dataset.

Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.board_pose import board_pose_from_corners
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.errors import InputError
from mmv.formats.dataset import Dataset, Station
from mmv.formats.limits import ANGULAR_PRECISION_DEG
from mmv.formats.records import camera_json, pose_json
from mmv.pipeline import Observation
from mmv.session import Session
from mmv.sim.arm_protocol import ArmProtocol, arm_platform_json
from mmv.sim.pantilt import PanTiltProtocol
from mmv.sim.render import Occluder
from mmv.sim.world import Scene, SimConfig

if TYPE_CHECKING:
    from mmv.session import Session

Array = NDArray[np.float64]

# What a Session made in memory names as its dataset's folder (in messages and image paths).
SIMULATED_ROOT = Path("<simulated>")


@dataclass(frozen=True)
class Outliers:
    """Faults injected into a corner session, drawn after the stations, in this order.

    slip : in one group in five (at least one), the camera slips by U(0.2, 0.5) deg of pitch,
        either sign, against the encoder, from station 1 or 2 to the group's end: the view is
        taken from the slipped pose, the dataset reads the encoder's.
    hidden : this many stations (over all groups) show only part of the board: a random 40-60 %
        of its corners.
    blurred : this many other stations have ``blur_px`` corner noise instead of the config's.
    blur_px : their corner noise, px.
    """

    slip: bool = False
    hidden: int = 0
    blurred: int = 0
    blur_px: float = 1.0


@dataclass(frozen=True, eq=False)
class SyntheticView:
    """One station as simulated: where it is in the dataset, its truth, what the camera gave.

    Attributes
    ----------
    where : its field path, ``"groups[2].stations[1]"`` (``measure[0]...`` for a measure
        triple).
    T_view_true : (4, 4) the protocol's true view pose, ``T_base_end`` (eye-to-hand
        ``T_end_base``), mm; the bound's truth (:func:`mmv.calibration.crb.hand_eye_crb`).
    T_cam_board_true : (4, 4) the board pose the camera truly saw, mm (a slip moves it off
        ``T_view_true``'s).
    outliers : the kinds injected here (:class:`Outliers`): ``"slip"``, ``"hidden"``,
        ``"blurred"``.
    q_px : (M, 2) corner views only: the corners as observed, id order, px; else None.
    ids : (M,) their board corner ids; None with ``q_px``.
    pnp_rms_px : their PnP residual RMS, px; None with ``q_px``.
    """

    where: str
    T_view_true: Array
    T_cam_board_true: Array
    outliers: tuple[str, ...] = ()
    q_px: Array | None = None
    ids: NDArray[np.int64] | None = None
    pnp_rms_px: float | None = None


@dataclass(frozen=True, eq=False)
class SyntheticSession:
    """A simulated session in memory: what :func:`mmv.sim.writer.simulate_session` writes.

    Attributes
    ----------
    config : the session's settings.
    views : what its views are: ``"images"``, ``"poses"`` or ``"corners"`` (the module's
        docstring).
    scene : its camera, true X and board pose.
    dataset_json : ``dataset.json``'s record (docs/formats.md, ``mmv-dataset/1``); image
        paths relative to the dataset's folder.
    truth_json : ``truth.json``'s record (:func:`mmv.sim.writer.simulate_session` gives its
        layout).
    images : the 8-bit (H, W) images by their paths in ``dataset_json``: station images and
        ``intrinsics_images``, in that order; empty when no view is rendered.
    groups, measure : per group (measure triple), per station, the view and its truth.
    depths : with ``config.scene``, each measure image's depth map (camera z, mm, per pixel;
        truth.json names their files, :func:`depth_map_path`).
    dataset : the :class:`Dataset` ``dataset_json`` describes, its folder
        :data:`SIMULATED_ROOT`; what reading the written folder gives, except that it also
        takes an exact platform (``encoder_resolution_deg`` 0), which a file may not state.
    """

    config: SimConfig
    views: str
    scene: Scene
    dataset_json: dict
    truth_json: dict
    images: dict[str, NDArray[np.uint8]]
    groups: tuple[tuple[SyntheticView, ...], ...]
    measure: tuple[tuple[SyntheticView, ...], ...]
    dataset: Dataset
    # The scene views' depth maps by image path (mmv.sim.scenes): camera z, mm, per pixel.
    depths: dict[str, NDArray[np.float32]] = field(default_factory=dict)

    def session(self, detector: str = DEFAULT_DETECTOR, workers: int = 2) -> Session:
        """The :class:`mmv.session.Session` of this dataset, made without a file.

        Rendered images are detected as :meth:`Session.open` detects a folder's (``detector``
        and ``workers`` as its), board poses taken as they are; corner views become the
        observations directly, without the pipeline's view checks (a perfect detector's).
        """
        if self.views != "corners":
            paths = {self.dataset.root / name: image for name, image in self.images.items()}
            return Session.open(self.dataset, detector, workers, images=paths)

        observations = tuple(
            tuple(Observation(st, self.dataset.view_pose(st), st.board_pose, v.q_px,
                              v.pnp_rms_px, ids=v.ids,
                              p_board_mm=self.dataset.board.corners_mm(v.ids))
                  for st, v in zip(stations, views))
            for stations, views in zip(self.dataset.groups, self.groups))
        return Session(self.dataset, self.dataset.camera, None, observations)


def capture_protocol(config: SimConfig, scene: Scene, rng: np.random.Generator):
    """The session's station drawer: pan/tilt triples, or arm groups (:mod:`mmv.sim.arm`)."""
    if config.arm:
        return ArmProtocol(config, scene, rng)
    return PanTiltProtocol(config, scene, rng)



def synthesize(config: SimConfig, *, corners: bool = False, outliers: Outliers | None = None,
               rng: np.random.Generator | None = None,
               progress: Callable[[int, int], None] | None = None,
               on_image: Callable[[str, NDArray[np.uint8]], None] | None = None
               ) -> SyntheticSession:
    """Run the capture protocol on the simulator, in memory.

    Parameters
    ----------
    config : the session.
    corners : draw each view's corners directly instead of rendering it (or, with
        ``poses_only``, instead of giving its board pose only); see the module's docstring.
    outliers : faults to inject into a corner session (``corners=True`` only).
    rng : the generator of the stations and the corner noise; default
        ``numpy.random.default_rng(config.seed)``, which :func:`mmv.sim.writer.simulate_session`
        uses. The images' sensor noise and the occluders have streams of their own, seeded
        by ``config.seed``.
    progress : optional callable(done, total) for long renders.
    on_image : optional callable(name, image), called with each image as soon as it is made,
        in order, from a second thread: the simulator writes it there while the next one
        renders.
    """
    if not corners and outliers is not None:
        raise InputError("simulator: outliers are injected into corner sessions; pass "
                         "corners=True")
    if corners and (config.occlusion or config.intrinsics_images):
        raise InputError("simulator: a corner session renders no image; occlusion and "
                         "intrinsics_images need rendered images")
    if outliers is not None and outliers.slip and config.arm:
        raise InputError("simulator: a slip is of a pan/tilt unit's pitch encoder; an arm "
                         "session has none")
    rng = np.random.default_rng(config.seed) if rng is None else rng
    scene = Scene(config)
    proto = capture_protocol(config, scene, rng)
    groups = [proto.triple() for _ in range(config.groups)]
    triples = [proto.triple() for _ in range(config.measure_triples)]
    faults = _draw_outliers(groups, outliers, rng) if outliers is not None else {}
    render_rng = np.random.default_rng([config.seed, 1])
    # Its own stream, so that occlusion hides parts of the same session, not another one.
    occlusion_rng = np.random.default_rng([config.seed, 2])

    todo = [("g", gi, si, st) for gi, g in enumerate(groups) for si, st in enumerate(g)]
    todo += [("m", ti, si, st) for ti, t in enumerate(triples) for si, st in enumerate(t)]
    total = len(todo) + config.intrinsics_images
    records: dict[tuple[str, int], list[dict]] = {}
    truths: dict[tuple[str, int], list[dict]] = {}
    views: dict[tuple[str, int], list[SyntheticView]] = {}
    intrinsics_truth, intrinsics_names = [], []
    images: dict[str, NDArray[np.uint8]] = {}
    depths: dict[str, NDArray[np.float32]] = {}
    with _Exposures(scene, render_rng, images, on_image) as exposures:
        for n, (kind, gi, si, st) in enumerate(todo):
            rec = st.dataset_json()
            true_rec = st.truth_json()
            T_view = st.T_base_end_true()
            where = f"{'groups' if kind == 'g' else 'measure'}[{gi}].stations[{si}]"
            view = SyntheticView(where, T_view, scene.T_cam_board(T_view))
            if corners:
                fault = faults.get((gi, si)) if kind == "g" else None
                view, T_observed = _corner_view(scene, view, st, fault, outliers, rng)
                rec["board_pose"] = pose_json(T_observed)
                if outliers is not None:
                    true_rec["outliers"] = list(view.outliers)
                    if fault is not None and "slip" in fault[0]:
                        true_rec["slip_pitch_deg"] = fault[1]
            elif config.poses_only:
                rec["board_pose"] = pose_json(_observed_pose(scene, T_view, rng))
            else:
                occluders: tuple[Occluder, ...] = ()
                if config.occlusion:
                    if occlusion_rng.uniform() < config.occlusion:
                        occluders = scene.draw_occluders(occlusion_rng)
                    true_rec["occluders"] = [o.json() for o in occluders]
                    true_rec["hidden_ids"] = [int(i) for i in scene.hidden_ids(occluders)]
                name = f"images/{kind}{gi:02d}_s{si}.png"
                if kind == "m" and config.scene is not None:
                    optical, depths[name] = scene.scene_image(T_view)
                    exposures.expose_optical(name, optical)
                else:
                    exposures.expose(name, view.T_cam_board_true, occluders)
                rec["image"] = name
            records.setdefault((kind, gi), []).append(rec)
            truths.setdefault((kind, gi), []).append(true_rec)
            views.setdefault((kind, gi), []).append(view)
            if progress:
                progress(n + 1, total)
        for i in range(config.intrinsics_images):
            T = _random_intrinsics_pose(scene, rng)
            name = f"intrinsics/{i:03d}.png"
            exposures.expose(name, T)
            intrinsics_names.append(name)
            intrinsics_truth.append(pose_json(T))
            if progress:
                progress(len(todo) + i + 1, total)

    dataset = _dataset_json(config, scene, intrinsics_names,
                            [records[("g", i)] for i in range(len(groups))],
                            [records[("m", i)] for i in range(len(triples))])
    truth = _truth_json(config, scene, [truths[("g", i)] for i in range(len(groups))],
                        [truths[("m", i)] for i in range(len(triples))], intrinsics_truth)
    group_views = tuple(tuple(views[("g", i)]) for i in range(len(groups)))
    measure_views = tuple(tuple(views[("m", i)]) for i in range(len(triples)))
    views_kind = "corners" if corners else "poses" if config.poses_only else "images"
    if config.scene is not None and not corners:
        truth["scene"] = {"name": config.scene, "texture": config.scene_texture,
                          "distance_mm": config.scene_distance_mm or config.distance_mm,
                          "surfaces": [s.json() for s in scene.scene_surfaces()],
                          "depth_maps": {name: depth_map_path(name) for name in depths}}
    return SyntheticSession(config, views_kind, scene, dataset, truth, images, group_views,
                            measure_views, _dataset(config, scene, dataset), depths)


def depth_map_path(image: str) -> str:
    """Where truth.json's depth map of the scene view ``image`` is, relative to the dataset
    (``truth/depth_<image stem>.npy``: float32, mm, camera z per pixel)."""
    return f"truth/depth_{Path(image).stem}.npy"


def _draw_outliers(groups: list[list], outliers: Outliers, rng: np.random.Generator
                   ) -> dict[tuple[int, int], tuple[tuple[str, ...], float]]:
    """Per faulty calibration station (group, station): its kinds and its slip, deg."""
    slips: dict[tuple[int, int], float] = {}
    if outliers.slip and groups:
        for g in rng.choice(len(groups), max(1, round(len(groups) / 5)), replace=False):
            first, amount = int(rng.integers(1, 3)), float(rng.uniform(0.2, 0.5))
            amount = float(amount * rng.choice([-1.0, 1.0]))
            for s in range(first, len(groups[g])):
                slips[(int(g), s)] = amount
    flat = [(g, s) for g in range(len(groups)) for s in range(len(groups[g]))]
    picked = rng.choice(len(flat), outliers.hidden + outliers.blurred, replace=False)
    hidden = {flat[i] for i in picked[:outliers.hidden]}
    blurred = {flat[i] for i in picked[outliers.hidden:]}
    out = {}
    for key in flat:
        kinds = tuple(k for k, chosen in (("slip", key in slips), ("hidden", key in hidden),
                                          ("blurred", key in blurred)) if chosen)
        if kinds:
            out[key] = (kinds, slips.get(key, 0.0))
    return out


def _corner_view(scene: Scene, view: SyntheticView, station,
                 fault: tuple[tuple[str, ...], float] | None, outliers: Outliers | None,
                 rng: np.random.Generator) -> tuple[SyntheticView, Array]:
    """The view with its corners drawn (the true corners plus Gaussian noise: all of them,
    or a random 40-60 % when hidden), and their PnP pose, (4, 4) ``T_cam_board``."""
    kinds, slip_deg = fault if fault is not None else ((), 0.0)
    T_view = view.T_view_true
    if "slip" in kinds:
        T_view = scene.config.T_base_end(station.true_deg[0] + slip_deg, station.true_deg[1])
    p_all = scene.corners_board
    sigma = outliers.blur_px if outliers is not None and "blurred" in kinds \
        else scene.config.corner_noise_px
    q = scene.corners_px(T_view) + rng.normal(0.0, 1.0, (len(p_all), 2)) * sigma
    ids = np.arange(len(p_all))
    if "hidden" in kinds:
        ids = np.sort(rng.choice(len(p_all), int(rng.uniform(0.4, 0.6) * len(p_all)),
                                 replace=False))
        q = q[ids]
    pose = board_pose_from_corners(q, p_all[ids], scene.camera)
    return SyntheticView(view.where, view.T_view_true, scene.T_cam_board(T_view), kinds, q,
                         ids, pose.rms_px), pose.T_cam_board


def _observed_pose(scene: Scene, T_base_end: Array, rng: np.random.Generator) -> Array:
    """``T_cam_board`` as a camera would measure it: PnP on noisy corners (exact if noise 0)."""
    T = scene.T_cam_board(T_base_end)
    sigma = scene.config.corner_noise_px
    if sigma == 0:
        return T

    q = scene.corners_px(T_base_end) + rng.normal(0, sigma, (len(scene.corners_board), 2))
    return board_pose_from_corners(q, scene.corners_board, scene.camera).T_cam_board


def _random_intrinsics_pose(scene: Scene, rng: np.random.Generator) -> Array:
    """A board pose in the camera frame for intrinsics calibration: tilted, anywhere in view."""
    cfg = scene.config
    centre = scene.centre_board_mm
    for _ in range(2000):
        R = matrix_from_rotvec(np.radians(rng.uniform(-25, 25, 3)) * [1, 1, 0.5])
        z = rng.uniform(0.5, 0.9) * cfg.distance_mm
        xy = rng.uniform(-0.35, 0.35, 2) * z
        T = homogeneous(R, np.array([xy[0], xy[1], z]) - R @ centre)
        if scene.visible_pose(T):
            return T
    raise InputError("simulator: could not place the board for intrinsics images")


def _dataset_json(config: SimConfig, scene: Scene, intrinsics_names: list[str],
                  groups: list[list[dict]], measure: list[list[dict]]) -> dict:
    """``dataset.json``'s record, its keys in the order the simulator always wrote them."""
    dataset: dict = {"format": "mmv-dataset/1"}
    if config.arm:
        dataset["setup"] = "eye_to_hand" if config.eye_to_hand else "eye_in_hand"
    if config.write_camera:
        dataset["camera"] = camera_json(scene.camera)
    if config.intrinsics_images:
        dataset["intrinsics_images"] = intrinsics_names
    dataset["board"] = scene.board.json()
    if config.arm:

        dataset["platform"] = arm_platform_json(config)
    else:
        # Exact encoders (0) are written as the finest resolution a file may state: a
        # dataset needs one above 0 (mmv.formats.limits), and 1e-9 deg is exact to any solver.
        dataset["platform"] = {"encoder_resolution_deg": max(config.encoder_resolution_deg,
                                                             ANGULAR_PRECISION_DEG.low),
                               "motion_error_deg": config.motion_error_deg}
    dataset["groups"] = [{"stations": g} for g in groups]
    if measure:
        dataset["measure"] = [{"stations": t} for t in measure]
    return dataset


def _truth_json(config: SimConfig, scene: Scene, groups: list[list[dict]],
                measure: list[list[dict]], intrinsics_poses: list[dict]) -> dict:
    truth: dict = {"format": "mmv-truth/1", "hand_eye": pose_json(scene.X)}
    if config.arm:
        truth["setup"] = "eye_to_hand" if config.eye_to_hand else "eye_in_hand"
    truth.update({
        "T_base_board": pose_json(scene.T_base_board),
        "camera": camera_json(scene.camera),
        "corners_base_mm": [[float(v) for v in p] for p in scene.corners_base],
        "groups": groups,
        "measure": measure,
        "intrinsics_board_poses": intrinsics_poses,
        "config": _config_json(config),
    })
    if not config.arm and not config.ideal_head:
        truth["kinematics"] = config.kinematics_json()
    return truth


def _config_json(config: SimConfig) -> dict:
    """The config as truth.json records it.

    Fields added after ``hand_eye`` (boards, occlusion, arm) are written only when they
    differ from their defaults, so that a session using none of them keeps the truth.json it
    always had, byte for byte (``data/regression``); reading a config back fills them in.
    """
    names = [f.name for f in fields(SimConfig)]
    later = {f.name: f.default for f in fields(SimConfig)[names.index("hand_eye") + 1:]}
    out = asdict(config)
    out["hand_eye"] = [list(r) for r in config.true_hand_eye()]
    out = {k: v for k, v in out.items() if k not in later or v != later[k]}
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in out.items()}


def _dataset(config: SimConfig, scene: Scene, record: dict) -> Dataset:
    """The :class:`Dataset` of ``record`` (as :func:`mmv.formats.dataset.load_dataset` reads it).

    Built from the record's own values, not parsed, so that an exact platform (encoder
    resolution 0, for noise-free tests) is taken too.
    """
    root = SIMULATED_ROOT

    def stations(items: list[dict], field_name: str) -> tuple[tuple[Station, ...], ...]:
        out = []
        for gi, g in enumerate(items):
            group = []
            for si, s in enumerate(g["stations"]):
                end_pose = _pose(s["end_pose"]) if "end_pose" in s else None
                approach = s.get("approach") if end_pose is None else None
                group.append(Station(f"{field_name}[{gi}].stations[{si}]",
                                     s.get("pitch_deg"), s.get("yaw_deg"), end_pose,
                                     root / s["image"] if "image" in s else None,
                                     _pose(s["board_pose"]) if "board_pose" in s else None,
                                     None if approach is None else tuple(approach)))
            out.append(tuple(group))
        return tuple(out)

    platform = record["platform"]
    return Dataset(root, scene.camera if config.write_camera else None,
                   tuple(root / name for name in record.get("intrinsics_images", ())),
                   scene.board, platform.get("encoder_resolution_deg"),
                   platform.get("rotation_precision_deg"),
                   stations(record["groups"], "groups"),
                   stations(record.get("measure", []), "measure"), record,
                   setup=record.get("setup", "eye_in_hand"))


def _pose(record: dict) -> Array:
    """(4, 4) a pose record of :func:`mmv.formats.records.pose_json`."""
    return homogeneous(np.array(record["R"]), np.array(record["t_mm"]))


class _Exposures:
    """Renders images and hands them to one second thread for the sensor and ``on_image``.

    The sensor noise and the simulator's PNG encoding and write take about as long as the
    render; numpy's generator, OpenCV and file writes release the GIL, so they overlap with
    the next render. One thread draws the noise from ``rng`` in the order of the images, so
    they are bit for bit those of doing it all in turn. At most two images wait.
    """

    def __init__(self, scene: Scene, rng: np.random.Generator,
                 images: dict[str, NDArray[np.uint8]],
                 on_image: Callable[[str, NDArray[np.uint8]], None] | None = None) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._scene, self._rng, self._images = scene, rng, images
        self._on_image = on_image
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mmv-exposure")
        self._pending: list = []

    def __enter__(self) -> _Exposures:
        return self

    def __exit__(self, *exc) -> None:
        try:
            if exc[0] is None:
                for future in self._pending:
                    future.result()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def expose(self, name: str, T_cam_board: Array, occluders: tuple[Occluder, ...] = ()
               ) -> None:
        """Render the board posed by ``T_cam_board`` as the 8-bit image ``name``."""
        self.expose_optical(name, self._scene.optical_image(T_cam_board, occluders))

    def expose_optical(self, name: str, optical: Array) -> None:
        """The 8-bit image ``name`` the sensor reads from an image the lens formed."""
        while len(self._pending) >= 2:
            self._pending.pop(0).result()
        self._pending.append(self._pool.submit(self._sense, name, optical))

    def _sense(self, name: str, optical: Array) -> None:
        image = self._images[name] = self._scene.sensor(optical, self._rng)
        if self._on_image is not None:
            self._on_image(name, image)
