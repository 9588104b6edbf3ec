"""The capture protocol of docs/method.md against any platform and camera, written as it goes.

A capture is planned once (:func:`plan_capture`), started in a folder (:func:`start_capture`,
which writes a manifest with no groups yet) and run (:func:`run_capture`), station by station.
Every image and every manifest update is written to a temporary file and renamed, so the
folder holds a valid dataset (docs/formats.md, ``mmv-dataset/1``) at every moment: ``groups`` and
``measure`` list only complete triples, and the extra field ``capture_state`` (ignored by
readers) keeps the plan and the stations of the triple in progress. Running again on the same
folder continues exactly where the last run stopped, towards the same planned stations.

Angles are in degrees (this is an interface); conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.errors import HardwareError, InputError
from mmv.formats.dataset import DATASET_FORMAT, load_dataset
from mmv.formats.files import read_json, refuse_existing, write_bytes_atomic, write_json_atomic
from mmv.formats.records import camera_json
from mmv.hardware.camera import Camera
from mmv.hardware.platform import Limits, Platform, Resolution

CAPTURE_STATE_FORMAT = "mmv-capture/1"
MANIFEST = "dataset.json"

# One triple of commanded stations: s0 (start), s1 (+alpha pitch), s2 (then +beta yaw);
# each (pitch_deg, yaw_deg).
Triple = tuple[tuple[float, float], ...]

# Decimals kept of a commanded angle: counts times the resolution leaves float noise in the
# 16th digit (10.008000000000001), which would only make the manifest harder to read.
_ANGLE_DECIMALS = 10


class CaptureStopped(HardwareError):
    """A capture ended early; the folder holds a valid dataset of what was captured.

    Attributes
    ----------
    done : int
        Stations captured (by every run so far) when it stopped.
    total : int
        Stations planned.
    """

    def __init__(self, message: str, done: int, total: int) -> None:
        super().__init__(message)
        self.done = done
        self.total = total


@dataclass(frozen=True)
class PlanOptions:
    """What the user asks of a capture.

    Parameters
    ----------
    groups : int
        Calibration groups (the paper uses 7).
    alpha_deg, beta_deg : float
        Pitch step s0 -> s1 and yaw step s1 -> s2, deg (the paper uses 10).
    range_deg : float
        Every station stays within +-range_deg of home on both axes (and inside the unit's
        limits), deg: the region where the board stays in view.
    seed : int
        Seed of the start poses; the same seed, limits and resolution give the same plan.
    measure : int
        Measure triples (same motions) after the groups, for ``mmv measure``.
    both_directions : bool
        Every other triple makes its two steps the other way (-alpha pitch, then -beta yaw),
        so that each joint reaches its readings from both sides as often: what backlash and
        the head's kinematics (``mmv calibrate --kinematics``) need to be seen.
    """

    groups: int = 7
    alpha_deg: float = 10.0
    beta_deg: float = 10.0
    range_deg: float = 15.0
    seed: int = 0
    measure: int = 0
    both_directions: bool = False

    def __post_init__(self) -> None:
        checks = [
            (self.groups >= 0, f"groups must be 0 or more, got {self.groups}"),
            (self.measure >= 0, f"measure must be 0 or more, got {self.measure}"),
            (self.groups + self.measure > 0, "nothing to capture: groups and measure are 0"),
            (0 < self.alpha_deg < math.inf, f"alpha must be positive and finite, got "
                                            f"{self.alpha_deg} deg"),
            (0 < self.beta_deg < math.inf, f"beta must be positive and finite, got "
                                           f"{self.beta_deg} deg"),
            (0 < self.range_deg < math.inf, f"range must be positive and finite, got "
                                            f"{self.range_deg} deg"),
            (self.seed >= 0, f"seed must be 0 or more, got {self.seed}"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(f"capture: {message}")


@dataclass(frozen=True)
class PlannedStation:
    """One station of a plan: where it belongs and the commanded angles, deg."""

    kind: str  # "groups" or "measure", the manifest list it ends up in
    index: int  # triple within that list
    station: int  # 0, 1, 2
    pitch_deg: float
    yaw_deg: float

    @property
    def image(self) -> str:
        """The image path relative to the dataset folder (the simulator's naming)."""
        letter = "g" if self.kind == "groups" else "m"
        return f"images/{letter}{self.index:02d}_s{self.station}.png"


@dataclass(frozen=True)
class CapturePlan:
    """The commanded stations of a capture, fixed before the first move.

    Parameters
    ----------
    options : PlanOptions
        What it was planned from.
    groups, measure : tuple of Triple
        Commanded (pitch_deg, yaw_deg) of the three stations of each triple, deg, whole counts
        of the unit (what the controller servos to).
    """

    options: PlanOptions
    groups: tuple[Triple, ...]
    measure: tuple[Triple, ...]

    def stations(self) -> list[PlannedStation]:
        """Every station in capture order: the groups, then the measure triples."""
        return [
            PlannedStation(kind, i, s, pitch, yaw)
            for kind, triples in (("groups", self.groups), ("measure", self.measure))
            for i, triple in enumerate(triples)
            for s, (pitch, yaw) in enumerate(triple)
        ]

    def to_json(self) -> dict:
        """The plan as ``capture_state`` records it (docs/formats.md)."""
        o = self.options
        return {
            "groups_planned": o.groups,
            "alpha_deg": o.alpha_deg,
            "beta_deg": o.beta_deg,
            "range_deg": o.range_deg,
            "seed": o.seed,
            "measure_planned": o.measure,
            **({"both_directions": True} if o.both_directions else {}),
            "groups": [[list(st) for st in t] for t in self.groups],
            "measure": [[list(st) for st in t] for t in self.measure],
        }

    @classmethod
    def from_json(cls, obj: Any, path: Path) -> CapturePlan:
        """Read the plan stored in a manifest.

        Raises
        ------
        mmv.errors.InputError
            The plan is missing fields or its triples are not 3 x (pitch, yaw) numbers.
        """
        field = "capture_state.plan"
        try:
            options = PlanOptions(
                groups=int(obj["groups_planned"]),
                alpha_deg=float(obj["alpha_deg"]),
                beta_deg=float(obj["beta_deg"]),
                range_deg=float(obj["range_deg"]),
                seed=int(obj["seed"]),
                measure=int(obj["measure_planned"]),
                both_directions=obj.get("both_directions", False) is True,
            )
            triples = {key: tuple(_triple(t) for t in obj[key]) for key in ("groups", "measure")}
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{path}: {field}: malformed ({exc!r})") from None
        if len(triples["groups"]) != options.groups or len(triples["measure"]) != options.measure:
            raise InputError(f"{path}: {field}: the triples do not match the planned counts")
        return cls(options, triples["groups"], triples["measure"])


def _triple(value: Any) -> Triple:
    stations = tuple((float(p), float(y)) for p, y in value)
    if len(stations) != 3 or not all(map(math.isfinite, np.ravel(stations))):
        raise ValueError(f"a triple is three finite (pitch, yaw) pairs, got {value!r}")
    return stations


def plan_capture(
    limits: Limits,
    resolution: Resolution,
    options: PlanOptions,
    *,
    accept: Callable[[Triple], bool] | None = None,
    who: str = "capture",
) -> CapturePlan:
    """Start poses spread over the workspace, and the triples of docs/method.md from them.

    The one triple protocol of mmv: ``mmv capture`` plans with it against a unit, and the
    simulator (:class:`mmv.sim.pantilt.PanTiltProtocol`) against its simulated head. The
    start poses are the points of a scrambled Halton sequence (:func:`halton_points`) over
    the starts that keep the whole triple inside the limits and +-range_deg: a
    low-discrepancy sequence covers the region evenly for any number of groups, where
    independent uniform draws clump. With ``both_directions`` every other triple makes its
    steps the other way. Angles are whole encoder counts, steps included, so
    every group of a plan makes the same motion (alpha 10 deg at 0.036 deg/count is 278
    counts, 10.008 deg); a resolution of 0 (exact encoders) plans in continuous angles.

    Parameters
    ----------
    limits, resolution : the unit's, deg and deg per count.
    options : PlanOptions
    accept : callable, optional
        Told a candidate triple, says whether to use it (the simulator: whether the board
        stays in view); rejected ones are skipped.
    who : the name an error starts with.

    Raises
    ------
    mmv.errors.InputError
        The range and limits leave no room for the steps, or ``accept`` refused too many.
    """
    pitch = _Axis.of(who, "pitch", limits.pitch_min_deg, limits.pitch_max_deg,
                     resolution.pitch_deg_per_count, options.alpha_deg, options.range_deg)
    yaw = _Axis.of(who, "yaw", limits.yaw_min_deg, limits.yaw_max_deg,
                   resolution.yaw_deg_per_count, options.beta_deg, options.range_deg)
    wanted = options.groups + options.measure
    triples: list[Triple] = []
    # Generous: a range where the board leaves the view for most starts should still plan,
    # but a hopeless one must end with a message rather than loop.
    max_draws = 200 * wanted
    points = halton_points(options.seed)
    for _ in range(max_draws):
        if len(triples) == wanted:
            break
        u_pitch, u_yaw = next(points)
        p0, y0 = pitch.start(u_pitch), yaw.start(u_yaw)
        positions = ((p0, y0), (p0 + pitch.step, y0), (p0 + pitch.step, y0 + yaw.step))
        if options.both_directions and len(triples) % 2:
            # The other way round: from the far corner, -alpha pitch, then -beta yaw.
            p1, y1 = p0 + pitch.step, y0 + yaw.step
            positions = ((p1, y1), (p0, y1), (p0, y0))
        triple = tuple((pitch.angle_deg(p), yaw.angle_deg(y)) for p, y in positions)
        if accept is None or accept(triple):
            triples.append(triple)
    if len(triples) < wanted:
        raise InputError(
            f"{who}: the board does not stay in view for these motions: only {len(triples)} "
            f"of {wanted} start poses in {max_draws} tries keep the board in view; use a "
            "smaller range, smaller steps or a farther board"
        )
    return CapturePlan(
        options, tuple(triples[: options.groups]), tuple(triples[options.groups :])
    )


@dataclass(frozen=True)
class _Axis:
    """Where one axis may start a triple: positions ``first..last`` and the ``step``, in
    encoder counts (``per_count_deg`` each), or in degrees for exact encoders (0)."""

    first: float
    last: float
    step: float
    per_count_deg: float

    @classmethod
    def of(cls, who: str, axis: str, low_deg: float, high_deg: float, per_count_deg: float,
           step_deg: float, range_deg: float) -> _Axis:
        """The starts that keep start and start + step inside the limits and +-range_deg."""
        low_deg, high_deg = max(low_deg, -range_deg), min(high_deg, range_deg)
        low: float
        high: float
        step: float
        if per_count_deg > 0:
            low = math.ceil(low_deg / per_count_deg - 1e-9)
            high = math.floor(high_deg / per_count_deg + 1e-9)
            step = round(step_deg / per_count_deg)
        else:
            low, high, step = low_deg, high_deg, step_deg
        if high - step < low:
            raise InputError(
                f"{who}: a {axis} step of {step_deg:g} deg does not fit in [{low_deg:g}, "
                f"{high_deg:g}] deg (the range within the unit's limits); use a larger range "
                "or a smaller step"
            )
        return cls(low, high - step, step, per_count_deg)

    def start(self, u: float) -> float:
        """The start position at ``u`` in [0, 1): a whole count, or an angle."""
        if self.per_count_deg > 0:
            return self.first + int(u * (self.last - self.first + 1))
        return self.first + u * (self.last - self.first)

    def angle_deg(self, position: float) -> float:
        """A position as the commanded angle, deg."""
        if self.per_count_deg > 0:
            return round(position * self.per_count_deg, _ANGLE_DECIMALS)
        return float(position)


# Digits of each base's radical inverse: as many as a double resolves below 1 (2^52, 3^32).
_HALTON_DIGITS = {2: 52, 3: 32}


def halton_points(seed: int) -> Iterator[tuple[float, float]]:
    """The points of a scrambled two-dimensional Halton sequence in [0, 1)^2, endless.

    Bases 2 and 3, each digit position of each base's radical inverse put through its own
    random permutation of the digits (random digit scrambling, Matousek 1998), drawn from
    ``seed``: the points keep the sequence's even cover while one seed's differ from
    another's. Written here rather than taken from ``scipy.stats.qmc``, whose import costs
    ``mmv simulate`` and ``mmv capture`` 2 s for a dozen points.
    """
    rng = np.random.default_rng([seed, 7207])
    permutations = {b: [rng.permutation(b) for _ in range(n)] for b, n in _HALTON_DIGITS.items()}
    index = 0
    while True:
        yield (_radical_inverse(index, 2, permutations[2]),
               _radical_inverse(index, 3, permutations[3]))
        index += 1


def _radical_inverse(index: int, base: int, permutations: list[NDArray[np.int64]]) -> float:
    value, scale = 0.0, 1.0 / base
    for permutation in permutations:
        value += float(permutation[index % base]) * scale
        index //= base
        scale /= base
    return value


def refuse_captured(out_dir: Path) -> None:
    """Raise an InputError if ``out_dir`` already holds a dataset: a new capture never
    overwrites one (an interrupted capture is resumed instead)."""
    refuse_existing(out_dir, (MANIFEST,), "a dataset",
                    "resume it (--resume) or choose another folder")


def start_capture(
    out_dir: Path,
    plan: CapturePlan,
    camera: CameraModel,
    board: Board,
    resolution: Resolution,
) -> None:
    """Create ``out_dir/dataset.json`` for a planned capture, with no stations yet.

    ``platform.encoder_resolution_deg`` (the screening's delta) is the coarser of the two
    axes' resolutions: the bound has to hold for both readings of a motion.

    Raises
    ------
    mmv.errors.InputError
        ``out_dir`` already holds a dataset (continue it with :func:`run_capture`).
    """
    out_dir = Path(out_dir)
    refuse_captured(out_dir)
    manifest: dict[str, Any] = {
        "format": DATASET_FORMAT,
        "camera": camera_json(camera),
        "board": {"inner_corners": list(board.inner_corners), "square_mm": board.square_mm},
        "platform": {
            "encoder_resolution_deg": max(resolution.pitch_deg_per_count,
                                          resolution.yaw_deg_per_count),
            "encoder_resolution_pitch_deg": resolution.pitch_deg_per_count,
            "encoder_resolution_yaw_deg": resolution.yaw_deg_per_count,
        },
        "groups": [],
    }
    if plan.measure:
        manifest["measure"] = []
    manifest["capture_state"] = {
        "format": CAPTURE_STATE_FORMAT,
        "plan": plan.to_json(),
        "partial": None,
        "complete": False,
    }
    write_json_atomic(out_dir / MANIFEST, manifest)


@dataclass(frozen=True)
class CaptureSummary:
    """What a run of :func:`run_capture` did.

    Parameters
    ----------
    out_dir : the dataset folder.
    captured : stations captured by this run.
    done, total : stations captured by all runs so far, and planned.
    """

    out_dir: Path
    captured: int
    done: int
    total: int

    @property
    def complete(self) -> bool:
        """Whether every planned station was captured."""
        return self.done == self.total


def read_capture_plan(out_dir: Path) -> CapturePlan:
    """The plan stored in a started capture's manifest.

    Raises
    ------
    mmv.errors.InputError
        No manifest, or not one a capture wrote.
    """
    return _State.load(Path(out_dir)).plan


def run_capture(
    out_dir: Path,
    platform: Platform,
    camera: Camera,
    *,
    settle_s: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
    on_station: Callable[[PlannedStation], None] | None = None,
) -> CaptureSummary:
    """Capture the stations of a started capture that are not on disk yet.

    Per station: move and wait until the move is done, wait ``settle_s`` for the mechanics to
    stop ringing, drop the camera's stale frames (``flush``), grab one image, read the
    encoders; write the image, then the manifest.

    Parameters
    ----------
    out_dir : a folder :func:`start_capture` (or an earlier, stopped run) wrote.
    platform, camera : the rig.
    settle_s : float
        Pause after each move, s.
    progress : callable(done, total), optional
        Called once before the first move and after each station, in stations.
    on_station : callable(PlannedStation), optional
        Called after a station's image is written and before the manifest records it (the
        simulated rig writes its truth there, so truth is never behind the manifest).

    Raises
    ------
    CaptureStopped
        The platform, the camera or the disk failed; the folder keeps a valid dataset of the
        stations before, and running again continues from there.
    mmv.errors.InputError
        No capture in ``out_dir``, the unit's resolution differs from the one recorded, or
        the camera's images are not the size of the intrinsics.
    """
    out_dir = Path(out_dir)
    state = _State.load(out_dir)
    _check_resolution(state, platform.resolution)
    planned = state.plan.stations()
    start = state.done()
    if progress:
        progress(start, len(planned))
    # The sign each joint last moved in (yaw, pitch): unknown until it moves in this run.
    approach: list[int | None] = [None, None]
    for n, station in enumerate(planned[start:], start):
        try:
            record = _capture_station(out_dir, state, station, platform, camera, settle_s,
                                      approach)
            if on_station:
                on_station(station)
            state.add(record, station)
            write_json_atomic(out_dir / MANIFEST, state.manifest)
        except (HardwareError, OSError) as exc:
            raise CaptureStopped(
                f"capture stopped at {station.kind}[{station.index}] station {station.station} "
                f"({n} of {len(planned)} stations done; {out_dir} holds a valid dataset of "
                f"{len(state.manifest['groups'])} complete groups, resume to finish): {exc}",
                n,
                len(planned),
            ) from exc
        if progress:
            progress(n + 1, len(planned))
    return CaptureSummary(out_dir, len(planned) - start, len(planned), len(planned))


def _capture_station(
    out_dir: Path,
    state: _State,
    station: PlannedStation,
    platform: Platform,
    camera: Camera,
    settle_s: float,
    approach: list[int | None],
) -> dict:
    # Which side each joint reaches its reading from (docs/formats.md, "approach"), for
    # backlash: the sign of its move here, or of its last move when it stays.
    before = platform.read_state()
    for k, (target, now) in enumerate(((station.yaw_deg, before.yaw_deg),
                                       (station.pitch_deg, before.pitch_deg))):
        if target != now:
            approach[k] = 1 if target > now else -1
    platform.move_to(station.pitch_deg, station.yaw_deg, wait=True)
    if settle_s > 0:
        time.sleep(settle_s)
    camera.flush()
    image = camera.grab()
    encoders = platform.read_state()
    state.check_image(image)
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise InputError(f"could not encode the image of {station.image} as PNG")
    write_bytes_atomic(out_dir / station.image, png.tobytes())
    return {
        "pitch_deg": encoders.pitch_deg,
        "yaw_deg": encoders.yaw_deg,
        "commanded_pitch_deg": station.pitch_deg,
        "commanded_yaw_deg": station.yaw_deg,
        "image": station.image,
        **({"approach": list(approach)} if None not in approach else {}),
    }


def _check_resolution(state: _State, resolution: Resolution) -> None:
    recorded = state.manifest["platform"]
    for axis, now_deg in (("pitch", resolution.pitch_deg_per_count),
                          ("yaw", resolution.yaw_deg_per_count)):
        then_deg = recorded.get(f"encoder_resolution_{axis}_deg")
        if then_deg is not None and not math.isclose(then_deg, now_deg, rel_tol=1e-9):
            raise InputError(
                f"{state.path}: platform.encoder_resolution_{axis}_deg: the capture was "
                f"started at {then_deg:g} deg/count, the unit now reports {now_deg:g}; "
                "a capture continues on the unit it started on"
            )


@dataclass
class _State:
    """A started capture's manifest, and where in its plan it stands."""

    path: Path
    manifest: dict
    plan: CapturePlan

    @classmethod
    def load(cls, out_dir: Path) -> _State:
        path = out_dir / MANIFEST
        # Through the dataset reader first: a capture only continues a valid dataset.
        load_dataset(out_dir)
        manifest = read_json(path, "dataset manifest (dataset.json)")
        capture_state = manifest.get("capture_state")
        if not isinstance(capture_state, dict) or "plan" not in capture_state:
            raise InputError(
                f"{path}: capture_state: missing; this dataset was not written by mmv capture"
            )
        plan = CapturePlan.from_json(capture_state["plan"], path)
        _check_partial(capture_state.get("partial"), path)
        state = cls(path, manifest, plan)
        expected = [(len(plan.groups), "groups"), (len(plan.measure), "measure")]
        for planned, key in expected:
            if len(manifest.get(key, [])) > planned:
                raise InputError(f"{path}: {key}: more triples than the plan holds")
        return state

    def done(self) -> int:
        complete = 3 * (len(self.manifest["groups"]) + len(self.manifest.get("measure", [])))
        partial = self.manifest["capture_state"]["partial"]
        return complete + (len(partial["stations"]) if partial else 0)

    def check_image(self, image: NDArray[np.uint8]) -> None:
        width, height = self.manifest["camera"]["image_size"]
        if image.shape[:2] != (height, width):
            raise InputError(
                f"the camera gives {image.shape[1]}x{image.shape[0]} images but the "
                f"intrinsics in {self.path} are for {width}x{height}"
            )

    def add(self, record: dict, station: PlannedStation) -> None:
        """Record a station: in the partial triple, or, as its third, completing it."""
        capture_state = self.manifest["capture_state"]
        partial = capture_state["partial"] or {
            "kind": station.kind, "index": station.index, "stations": []
        }
        partial["stations"].append(record)
        if len(partial["stations"]) == 3:
            self.manifest.setdefault(station.kind, []).append({"stations": partial["stations"]})
            capture_state["partial"] = None
        else:
            capture_state["partial"] = partial
        capture_state["complete"] = self.done() == len(self.plan.stations())


def _check_partial(partial: Any, path: Path) -> None:
    """InputError unless ``capture_state.partial`` is null or the partial triple a capture
    writes: ``kind``, ``index`` and up to two stations of encoder angles and an image."""
    field = "capture_state.partial"
    if partial is None:
        return
    if not isinstance(partial, dict):
        raise InputError(f"{path}: {field}: must be null or an object, got "
                         f"{type(partial).__name__}")
    if partial.get("kind") not in ("groups", "measure"):
        raise InputError(f"{path}: {field}.kind: must be 'groups' or 'measure'")
    index = partial.get("index")
    if not isinstance(index, int) or isinstance(index, bool) or index < 0:
        raise InputError(f"{path}: {field}.index: must be an integer >= 0")
    stations = partial.get("stations")
    if not isinstance(stations, list) or len(stations) > 2:
        raise InputError(f"{path}: {field}.stations: must be a list of at most 2 stations")
    for i, station in enumerate(stations):
        where = f"{path}: {field}.stations[{i}]"
        if not isinstance(station, dict):
            raise InputError(f"{where}: must be an object, got {type(station).__name__}")
        for key in ("pitch_deg", "yaw_deg"):
            v = station.get(key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"{where}.{key}: must be a finite number")
        if not isinstance(station.get("image"), str):
            raise InputError(f"{where}.image: must be a path string")


def check_camera_size(camera: Camera, intrinsics: CameraModel) -> None:
    """InputError when ``camera`` reports a frame size other than ``intrinsics``'; asked before
    a capture writes anything, so that a mismatch leaves no dataset a rerun would refuse (a
    camera that cannot tell is checked on its first image, :func:`run_capture`)."""
    size = camera.frame_size()
    width, height = intrinsics.image_size
    if size is not None and tuple(size) != (width, height):
        raise InputError(f"the camera gives {size[0]}x{size[1]} images but the intrinsics "
                         f"are for {width}x{height}")
