"""Generated bad inputs (issue 13): every file reader and every command's options.

Each case runs a command through click's runner and holds it to the one rule: it succeeds
(exit 0), or it exits 2 with exactly one line ``mmv: error: ...`` on stderr and no traceback,
and no file in the workspace changed. Hypothesis draws the file mutations, derandomized (the
same cases on every run) and a fixed number of them; the option cases are listed in full.

How many inputs were tried: ``pytest tests/mmv/test_fuzz.py -q`` ends with a line
``mmv fuzz: N inputs tried`` (tests/conftest.py prints the count the cases below keep).
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmv.cli import main
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

from .cli_rules import assert_refused_or_fine

FUZZ = settings(max_examples=120, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

# Values a field should never hold, beside the ones hypothesis makes up.
NASTY = [None, True, "", "x" * 300, "a\0b", "NaN", -1, 0, 10**400, 1e308, -1e308, [], {},
         [[[]]], [1, 2], {"R": 1}, "../../etc/passwd", "/abs/path.png", 1e-300]
# What JSON's parser takes beyond the standard, and Python's float spellings.
SPECIAL_FLOATS = [float("nan"), float("inf"), float("-inf")]


def _count(request: pytest.FixtureRequest, n: int = 1) -> None:
    # A plain attribute of the run's config: tests/conftest.py prints it at the end.
    request.config.mmv_fuzz_inputs = getattr(request.config, "mmv_fuzz_inputs", 0) + n


@pytest.fixture(scope="module")
def poses(tmp_path_factory) -> Path:
    """A small dataset of board poses (fast to solve) and its park calibration."""
    root = tmp_path_factory.mktemp("fuzz") / "poses"
    simulate_session(SimConfig(groups=4, poses_only=True, seed=13), root)
    result = CliRunner().invoke(main, ["calibrate", str(root), "--method", "park",
                                       "-o", str(root / "calibration.json")])
    assert result.exit_code == 0, result.output
    return root


def _paths(obj, prefix=()) -> list[tuple]:
    """Every path (keys and indices) into a JSON document, the root excluded."""
    out = []
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) \
        if isinstance(obj, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_paths(v, prefix + (k,)))
    return out


values = st.one_of(st.sampled_from(NASTY), st.sampled_from(SPECIAL_FLOATS),
                   st.integers(), st.floats(), st.text(max_size=8))


@st.composite
def mutations(draw, doc: dict):
    """A copy of ``doc`` with one field replaced by a bad value, deleted, or wrapped."""
    doc = copy.deepcopy(doc)
    path = draw(st.sampled_from(_paths(doc)))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    how = draw(st.sampled_from(["replace", "replace", "delete", "wrap"]))
    if how == "delete" and isinstance(parent, dict):
        del parent[path[-1]]
    elif how == "wrap":
        parent[path[-1]] = [parent[path[-1]]]
    else:
        parent[path[-1]] = draw(values)
    return doc


def _work_copy(src: Path, dst: Path, name: str, text: str) -> Path:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    (dst / name).write_text(text)
    return dst


def test_fuzz_dataset_manifest(poses: Path, tmp_path: Path, request) -> None:
    doc = json.loads((poses / "dataset.json").read_text())

    @FUZZ
    @given(mutated=mutations(doc))
    def case(mutated):
        _count(request)
        work = _work_copy(poses, tmp_path / "ws", "dataset.json", json.dumps(mutated))
        assert_refused_or_fine(["calibrate", str(work), "--method", "park",
                                "-o", str(work / "out" / "c.json")], work)

    case()


def test_fuzz_dataset_bytes(poses: Path, tmp_path: Path, request) -> None:
    data = (poses / "dataset.json").read_bytes()

    @FUZZ
    @given(cut=st.integers(0, len(data)), junk=st.binary(max_size=4),
           at=st.integers(0, len(data)))
    def case(cut, junk, at):
        _count(request)
        broken = (data[:at] + junk + data[at:])[:cut]
        work = _work_copy(poses, tmp_path / "ws", "dataset.json", "")
        (work / "dataset.json").write_bytes(broken)
        assert_refused_or_fine(["calibrate", str(work), "--method", "park",
                                "-o", str(work / "c.json")], work)

    case()


def test_fuzz_calibration_file(poses: Path, tmp_path: Path, request) -> None:
    doc = json.loads((poses / "calibration.json").read_text())
    # Give it the optional fields of a refine calibration, so that they are fuzzed too.
    doc["hand_eye_covariance"] = [[1e-4 if i == j else 0.0 for j in range(6)] for i in range(6)]
    doc["hand_eye_sigma"] = {"rotation_deg": [0.01] * 3, "translation_mm": [0.1] * 3}
    doc["corner_sigma_px"] = 0.1

    @FUZZ
    @given(mutated=mutations(doc))
    def case(mutated):
        _count(request)
        work = _work_copy(poses, tmp_path / "ws", "calibration.json", json.dumps(mutated))
        assert_refused_or_fine(["export", str(work / "calibration.json"), "--format", "ros"],
                               work)
        assert_refused_or_fine(["compare", str(work / "calibration.json"),
                                str(work / "truth.json")], work)

    case()


def test_fuzz_truth_file(poses: Path, tmp_path: Path, request) -> None:
    doc = json.loads((poses / "truth.json").read_text())
    doc = {"format": doc["format"], "hand_eye": doc["hand_eye"]}

    @settings(FUZZ, max_examples=40)
    @given(mutated=mutations(doc))
    def case(mutated):
        _count(request)
        work = _work_copy(poses, tmp_path / "ws", "truth.json", json.dumps(mutated))
        assert_refused_or_fine(["compare", str(work / "calibration.json"),
                                str(work / "truth.json")], work)

    case()


# Options: every flag of every command with values it must refuse. The other arguments are
# valid (or, where the command would start real work, point at nothing it can use), so that
# the flag under test is what fails.
BAD_FLOATS = ["nan", "inf", "-inf", "1e400", "abc", ""]
BAD_INTS = ["abc", "1.5", "", "nan"]
NEGATIVE = ["-1", "-0.5"]


def _commands(ws: Path) -> dict[str, list[str]]:
    """Per command, valid arguments to which a bad flag is added."""
    d = str(ws / "poses")
    return {
        "simulate": ["simulate", str(ws / "new")],
        "calibrate": ["calibrate", d, "-o", str(ws / "out.json")],
        "measure": ["measure", d, "--calibration", f"{d}/calibration.json",
                    "-o", str(ws / "m.json")],
        "report": ["report", d, "-o", str(ws / "r.html")],
        "study distance": ["study", "distance", "-o", str(ws / "s.html")],
        "export": ["export", f"{d}/calibration.json", "--format", "tf"],
        "import": ["import", str(ws / "imp"), "--images", "none*.png", "--poses", "none.csv",
                   "--pose-format", "csv-quat", "--board", "6x6", "--square", "30",
                   "--intrinsics", f"{d}/dataset.json"],
        "sim-device": ["sim-device", "--run-s", "0"],
        "platform": ["platform", "--port", str(ws / "no-port")],
        "capture": ["capture", str(ws / "cap"), "--simulate"],
    }


def _option_cases() -> list[tuple[str, str, str]]:
    """(command, flag, value): each flag of each command with each value it must refuse."""
    import click

    from mmv.cli.hardware import platform

    cases = []
    for name in _commands(Path("/ws")):
        cmd = main
        for part in name.split():
            cmd = cmd.get_command(click.Context(cmd), part) if isinstance(cmd, click.Group) \
                else cmd
        params = list(cmd.params)
        if name == "platform":
            # The group's own flags, and each subcommand's, after a valid subcommand name.
            params += [(sub, p) for sub, c in platform.commands.items() for p in c.params]
        for p in params:
            sub, p = p if isinstance(p, tuple) else ("", p)
            if not isinstance(p, click.Option) or p.is_flag or p.name == "help":
                continue
            flag = p.opts[0] if not sub else f"{sub} {p.opts[0]}"
            if isinstance(p.type, click.types.FloatParamType):
                bad = BAD_FLOATS + (NEGATIVE if _nonnegative(p) else [])
            elif isinstance(p.type, click.types.IntParamType):
                bad = BAD_INTS + (NEGATIVE[:1] if _nonnegative(p) else [])
            elif isinstance(p.type, click.Choice):
                bad = ["no-such-choice"]
            elif p.callback is not None:  # COLSxROWS, SXxSY
                bad = ["6", "axb", "6x"]
            else:
                continue
            cases += [(name, flag, v) for v in bad]
    return cases


def _nonnegative(p) -> bool:
    """Whether the option's type says a negative value is nonsense."""
    low = getattr(p.type, "min", None)
    return low is not None and low >= 0


OPTION_CASES = _option_cases()


@pytest.fixture(scope="module")
def option_ws(poses: Path, tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("options")
    shutil.copytree(poses, ws / "poses")
    return ws


@pytest.mark.parametrize("command,flag,value", OPTION_CASES,
                         ids=[f"{c}{f}={v!r}" for c, f, v in OPTION_CASES])
def test_fuzz_options(option_ws: Path, command: str, flag: str, value: str, request) -> None:
    _count(request)
    *sub, opt = flag.split()
    args = [*_commands(option_ws)[command], *sub, opt, value]
    if sub == ["goto"]:
        args += [a for a in ("--pitch", "--yaw") if a != opt for a in (a, "0")]
    elif command == "platform":
        args.append("status")  # the group's own flag, before a valid command
    assert_refused_or_fine(args, option_ws, must_fail=True)


def test_every_command_has_option_cases() -> None:
    assert {c for c, _, _ in OPTION_CASES} == set(_commands(Path("/ws")))
    assert len(OPTION_CASES) > 200


ROS_CAMERA_INFO = {
    "image_width": 720, "image_height": 576, "distortion_model": "plumb_bob",
    "camera_matrix": {"rows": 3, "cols": 3,
                      "data": [570.0, 0.0, 359.5, 0.0, 570.0, 287.5, 0.0, 0.0, 1.0]},
    "distortion_coefficients": {"rows": 1, "cols": 5, "data": [-0.25, 0.1, 0.0, 0.0, 0.0]},
}


def test_fuzz_camera_files(tmp_path: Path, request) -> None:
    """A ROS camera_info and an OpenCV FileStorage file, mutated: read_intrinsics gives a
    camera or an InputError naming the file, never another exception."""
    import cv2
    import yaml

    from mmv.errors import InputError
    from mmv.formats.camera_files import opencv_camera_text, read_intrinsics

    camera = read_intrinsics(_write(tmp_path / "ok.yaml", yaml.safe_dump(ROS_CAMERA_INFO)))
    opencv_text = opencv_camera_text(camera)
    assert cv2 is not None

    @FUZZ
    @given(mutated=mutations(ROS_CAMERA_INFO), cut=st.integers(0, len(opencv_text)),
           junk=st.text(max_size=6))
    def case(mutated, cut, junk):
        _count(request, 2)
        for path in (_write(tmp_path / "ros.yaml", yaml.safe_dump(mutated)),
                     _write(tmp_path / "cv.yaml", opencv_text[:cut] + junk)):
            try:
                read_intrinsics(path)
            except InputError as e:
                assert str(path) in str(e)

    case()


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


POSE_FILES = {
    "csv-quat": ("poses.csv", "image,x,y,z,qx,qy,qz,qw\n"
                              "a-1.png,0.1,0.2,0.3,0,0,0,1\n"
                              "a-2.png,0.1,0.2,0.4,0,0.1,0,0.995\n"),
    "csv-matrix": ("poses.csv", "1,0,0,0.1,0,1,0,0.2,0,0,1,0.3,0,0,0,1\n"
                                "1,0,0,0.2,0,1,0,0.2,0,0,1,0.3,0,0,0,1\n"),
    "visp": ("pose_fPe_1.yaml", "rows: 6\ncols: 1\ndata:\n  - [0.1]\n  - [0.2]\n  - [0.3]\n"
                                "  - [0.0]\n  - [0.1]\n  - [0.2]\n"),
}
POSE_JSON = [{"image": "a-1.png", "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0.1, 0.2, 0.3]},
             {"image": "a-2.png", "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0.2, 0.2, 0.3]}]


def test_fuzz_pose_files(tmp_path: Path, request) -> None:
    """mmv import's pose files, mutated: read_poses gives poses or an InputError naming the
    file, never another exception."""
    from mmv.errors import InputError
    from mmv.formats.importer import read_poses

    def check(path: Path, fmt: str) -> None:
        try:
            read_poses([path], fmt, "m")
        except InputError as e:
            assert path.name in str(e)

    @FUZZ
    @given(fmt=st.sampled_from(sorted(POSE_FILES)), at=st.integers(0, 200),
           cut=st.integers(0, 200), junk=st.sampled_from(["", ",", "nan", "1e999", "x", "\n",
                                                          ":", "[", "-", "\0", "9" * 400,
                                                          "1e308", "-1e300", "e300", "&a",
                                                          "*a"]),
           mutated=mutations({"poses": POSE_JSON}))
    def case(fmt, at, cut, junk, mutated):
        _count(request, 2)
        name, text = POSE_FILES[fmt]
        broken = (text[:at] + junk + text[at:])[:len(text) + len(junk) - cut]
        check(_write(tmp_path / name, broken), fmt)
        check(_write(tmp_path / "poses.json", json.dumps(mutated.get("poses"))), "json")

    case()


@st.composite
def alias_yaml(draw) -> str:
    """A vpPoseVector YAML whose values come through anchors and aliases: chains of lists,
    each of ``width`` aliases of the one before (a "YAML bomb" when long), a data that
    points into one, sometimes an alias of the node that holds it."""
    depth, width = draw(st.integers(1, 10)), draw(st.integers(1, 12))
    leaf = draw(st.sampled_from(["1.0", "1e308", "nan", "x", "[]", "{a: 1}"]))
    lines = ["rows: 6", "cols: 1", f"a0: &a0 [{', '.join([leaf] * width)}]"]
    for i in range(1, depth):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    at = draw(st.integers(0, depth - 1))
    tail = draw(st.sampled_from(["", ", 1, 2, 3, 4, 5", ", 0.1, 0.2, 0.3, 0, 0",
                                 ", *d, 1, 2, 3, 4"]))
    lines.append(f"data: &d [*a{at}{tail}]")
    return "\n".join(lines) + "\n"


def test_fuzz_visp_aliases(tmp_path: Path, request) -> None:
    """ViSP pose files of anchors and aliases, up to billions of values in a kilobyte (issue
    24): read_visp_pose gives a pose or an InputError naming the file, never another
    exception, a hang or the memory of the expansion."""
    from mmv.errors import InputError
    from mmv.formats.importer import read_visp_pose

    @settings(FUZZ, max_examples=80)
    @given(text=alias_yaml())
    def case(text):
        _count(request)
        path = _write(tmp_path / "pose_fPe_1.yaml", text)
        try:
            T = read_visp_pose(path)
            assert np.isfinite(T).all()
        except InputError as e:
            assert path.name in str(e) and len(str(e)) < 1000

    case()


PLATFORM = {"encoder_resolution_deg": 0.036, "rotation_precision_deg": 0.06,
            "motion_precision_deg": 0.01, "translation_precision_mm": 0.1}


def test_fuzz_dataset_platform(tmp_path: Path, request) -> None:
    """A dataset's platform figures, mutated, and drawn as any float (issue 24): the dataset
    is refused naming the field, or the refinement's prior it gives is finite and positive."""
    from mmv.errors import InputError
    from mmv.formats.dataset import load_dataset
    from mmv.pipeline import joint_prior

    root = tmp_path / "poses"
    simulate_session(SimConfig(groups=2, poses_only=True, measure_triples=0, seed=13), root)
    doc = json.loads((root / "dataset.json").read_text())

    def check(platform) -> None:
        (root / "dataset.json").write_text(json.dumps({**doc, "platform": platform}))
        try:
            dataset = load_dataset(root)
            assert dataset.precision_deg > 0  # the screening's delta, or its refusal
        except InputError as e:
            assert str(root / "dataset.json") in str(e) and "platform" in str(e)
            return
        prior = joint_prior(dataset)
        figures = np.array([prior.angle_rad, prior.rotation_rad, prior.translation_mm,
                            prior.screen_delta_rad])
        assert np.isfinite(figures).all() and (figures > 0).all(), platform

    @FUZZ
    @given(mutated=mutations({"platform": PLATFORM}),
           field=st.sampled_from(sorted(PLATFORM)),
           value=st.floats(allow_nan=True, allow_infinity=True))
    def case(mutated, field, value):
        _count(request, 2)
        check(mutated.get("platform"))
        check({**PLATFORM, field: value})

    case()


def test_fuzz_repeated_hand_eye(poses: Path, tmp_path: Path, request) -> None:
    """calibration.json's q_xyzw and t_m moved off R and t_mm (issue 24): read within the
    rounding tolerance, refused naming both fields beyond it."""
    from mmv.calibration.geometry import (
        matrix_from_quaternion_xyzw,
        matrix_from_rotvec,
        quaternion_xyzw,
    )
    from mmv.errors import InputError
    from mmv.formats.calibration_file import load_calibration
    from mmv.formats.limits import REPEATED_ROTATION_DEG, REPEATED_TRANSLATION_MM

    doc = json.loads((poses / "calibration.json").read_text())
    q0 = np.array(doc["hand_eye"]["q_xyzw"])

    @FUZZ
    @given(turn=st.floats(0.0, 5 * REPEATED_ROTATION_DEG),
           axis=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
           move=st.floats(-5 * REPEATED_TRANSLATION_MM, 5 * REPEATED_TRANSLATION_MM),
           which=st.integers(0, 2))
    def case(turn, axis, move, which):
        _count(request)
        n = np.linalg.norm(axis)
        if n < 0.1 or min(abs(abs(turn) / REPEATED_ROTATION_DEG - 1),
                          abs(abs(move) / REPEATED_TRANSLATION_MM - 1)) < 0.01:
            return  # a degenerate axis, or too near the tolerance to tell rounding from it
        R = matrix_from_rotvec(np.radians(turn) * np.array(axis) / n) @ \
            matrix_from_quaternion_xyzw(q0)
        hand_eye = {**doc["hand_eye"], "q_xyzw": [float(v) for v in quaternion_xyzw(R)]}
        hand_eye["t_m"] = list(hand_eye["t_m"])
        hand_eye["t_m"][which] += move / 1000.0
        path = tmp_path / "calibration.json"
        path.write_text(json.dumps({**doc, "hand_eye": hand_eye}))
        off = [name for name, ok in (("q_xyzw", turn <= REPEATED_ROTATION_DEG),
                                     ("t_m", abs(move) <= REPEATED_TRANSLATION_MM)) if not ok]
        try:
            load_calibration(path)
            assert not off
        except InputError as e:
            assert off and f"hand_eye.{off[0]}" in str(e)
            assert {"q_xyzw": "hand_eye.R", "t_m": "hand_eye.t_mm"}[off[0]] in str(e)

    case()


def test_fuzz_simulated_capture_truth(tmp_path: Path, request) -> None:
    """The rig stored in a simulated capture's truth.json, mutated: reading it back for
    --resume gives a rig or an InputError naming the file."""
    from mmv.errors import InputError
    from mmv.sim.camera import SimRig

    doc = {"rig": SimRig().to_json()}

    @FUZZ
    @given(mutated=mutations(doc))
    def case(mutated):
        _count(request)
        path = tmp_path / "truth.json"
        try:
            SimRig.from_json(mutated.get("rig"), path)
        except InputError as e:
            assert str(path) in str(e)

    case()


def test_fuzz_images(tmp_path: Path, request) -> None:
    """A station's PNG and JPEG, cut, overwritten or given another size in the header:
    read_image gives an image or an InputError naming the station, never another exception."""
    import cv2
    import numpy as np

    from mmv.errors import InputError
    from mmv.formats.dataset import read_image

    picture = np.random.default_rng(5).integers(0, 255, (576, 720), dtype=np.uint8)
    encoded = {ext: cv2.imencode(ext, picture)[1].tobytes() for ext in (".png", ".jpg")}

    @FUZZ
    @given(ext=st.sampled_from(sorted(encoded)), at=st.integers(0, 400),
           junk=st.binary(min_size=0, max_size=8), cut=st.integers(0, 400))
    def case(ext, at, junk, cut):
        _count(request)
        data = encoded[ext]
        broken = data[:at] + junk + data[at + len(junk):]
        broken = broken[:len(broken) - cut] if cut < len(broken) else b""
        path = _write_bytes(tmp_path / f"s{ext}", broken)
        try:
            image = read_image(path, "groups[0].stations[0]", (720, 576))
            assert image.dtype == np.uint8
        except InputError as e:
            assert "groups[0].stations[0]" in str(e)

    case()


def _write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path
