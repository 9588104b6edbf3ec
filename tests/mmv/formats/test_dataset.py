"""Every bad input of `mmv calibrate` is one clear InputError/GeometryError naming the field."""

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mmv.calibration.geometry import T_base_end_from_angles, rotation_error_rad
from mmv.calibration.opencv_handeye import OPENCV_METHODS
from mmv.errors import GeometryError, InputError
from mmv.formats.dataset import load_dataset, read_image
from mmv.formats.records import pose_from_json
from mmv.pipeline import rejected_views
from mmv.session import calibrate_dataset
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    root = tmp_path_factory.mktemp("rendered")
    simulate_session(SimConfig(groups=2, measure_triples=0, seed=21), root)
    return root


@pytest.fixture
def session(rendered, tmp_path):
    dst = tmp_path / "session"
    shutil.copytree(rendered, dst)
    return dst


def _edit(folder, fn):
    path = folder / "dataset.json"
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def test_missing_folder_and_manifest(tmp_path):
    with pytest.raises(InputError, match="dataset folder not found"):
        load_dataset(tmp_path / "nope")
    with pytest.raises(InputError, match=r"dataset manifest \(dataset.json\) not found"):
        load_dataset(tmp_path)


def test_malformed_json(session):
    (session / "dataset.json").write_text('{"format": "mmv-dataset/1", "board": ')
    with pytest.raises(InputError, match="malformed JSON at line 1"):
        load_dataset(session)


@pytest.mark.parametrize("edit,match", [
    (lambda d: d.pop("board"), r"dataset.json: board: missing"),
    (lambda d: d["board"].pop("square_mm"), r"board.square_mm: missing"),
    (lambda d: d["board"].update(square_mm="30"), r"board.square_mm: must be a number"),
    (lambda d: d["board"].update(inner_corners=[6]), r"board.inner_corners: must be"),
    (lambda d: d["groups"][1]["stations"][2].pop("yaw_deg"),
     r"groups\[1\].stations\[2\].yaw_deg: missing"),
    (lambda d: d["groups"][0]["stations"].pop(), r"groups\[0\].stations: needs at least 3"),
    (lambda d: d["camera"].update(K=[[1, 0], [0, 1]]), r"camera.K: must be a 3x3"),
    (lambda d: d["camera"].update(dist=[0, 0, 0]), r"camera.dist: must hold 4, 5, 8"),
    (lambda d: d.pop("camera"), r"camera: missing, and no intrinsics_images"),
    (lambda d: d.pop("format"), r"format: missing or not a string"),
    (lambda d: d.update(format="mmv-dataset/2"), r"unknown version 'mmv-dataset/2'"),
    (lambda d: d.update(format="mmv-calibration/1"), r"is not a mmv-dataset file"),
    (lambda d: d["groups"][0]["stations"][0].update(image="../../etc/passwd"),
     r"groups\[0\].stations\[0\].image: path '../../etc/passwd' leaves the dataset folder"),
    (lambda d: d["groups"][0]["stations"][0].update(image="/etc/passwd"),
     r"leaves the dataset folder"),
    (lambda d: d["groups"][0]["stations"][1].update(
        board_pose={"R": [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "t_mm": [0, 0, 1]}, image=None)
     or d["groups"][0]["stations"][1].pop("image"),
     r"board_pose.R: must be a rotation matrix"),
])
def test_malformed_manifest_names_the_field(session, edit, match):
    _edit(session, edit)
    with pytest.raises(InputError, match=match):
        load_dataset(session)


def test_missing_and_unreadable_images(session):
    (session / "images/g00_s1.png").unlink()
    with pytest.raises(InputError, match=r"groups\[0\].stations\[1\].image: .* not found"):
        calibrate_dataset(load_dataset(session))
    (session / "images/g00_s1.png").write_bytes(b"not a png at all")
    with pytest.raises(InputError, match=r"stations\[1\].image: .* not a readable image"):
        calibrate_dataset(load_dataset(session))


def test_image_of_another_size(session):
    import cv2

    cv2.imwrite(str(session / "images/g01_s0.png"), np.zeros((480, 640), np.uint8))
    with pytest.raises(InputError, match=r"is 640x480 but the camera is 720x576"):
        calibrate_dataset(load_dataset(session))


def test_wrong_board_size(session):
    _edit(session, lambda d: d["board"].update(inner_corners=[7, 6]))
    with pytest.raises(InputError, match=r"board of 7x6 inner corners was not found in any of "
                                         r"6 images"):
        calibrate_dataset(load_dataset(session))


def test_failed_detection_drops_the_group_and_goes_on(session):
    import cv2

    cv2.imwrite(str(session / "images/g00_s2.png"), np.full((576, 720), 90, np.uint8))
    run = calibrate_dataset(load_dataset(session), "lm")
    v0, v1 = run.result.verdicts
    assert not v0.kept and "station 2: board of 6x6 inner corners not found" in v0.reason
    assert run.result.used_groups == (1,)
    assert v1.theta_B_deg is not None


def test_every_group_screened_out(tmp_path):
    simulate_session(SimConfig(groups=2, poses_only=True, motion_error_deg=0.5, seed=2),
                     tmp_path)
    with pytest.raises(GeometryError, match=r"every group was screened out.*try method lm"):
        calibrate_dataset(load_dataset(tmp_path), "bm")
    assert calibrate_dataset(load_dataset(tmp_path), "lm").result.used_groups == (0, 1)


def test_too_few_groups(session):
    _edit(session, lambda d: d.update(groups=[]))
    with pytest.raises(GeometryError, match="no calibration groups"):
        calibrate_dataset(load_dataset(session))


def test_unknown_method(session):
    with pytest.raises(InputError, match="unknown method 'magic'"):
        calibrate_dataset(load_dataset(session), "magic")


def test_end_pose_stations_and_long_groups(tmp_path):
    """A 6-DOF arm: end_pose stations, groups of four, screening from rotation_precision_deg."""
    from mmv.calibration.geometry import homogeneous, invert, matrix_from_rotvec
    from mmv.formats.records import pose_json
    from mmv.sim.world import paper_hand_eye

    X = paper_hand_eye()
    T_base_board = homogeneous(matrix_from_rotvec([0.1, 0.2, 0.0]), [400.0, 50.0, 300.0])
    rng = np.random.default_rng(8)
    groups = []
    for _ in range(3):
        stations = []
        while len(stations) < 4:
            T_be = homogeneous(matrix_from_rotvec(rng.normal(0, 0.3, 3)), rng.normal(0, 80, 3))
            if (invert(X) @ invert(T_be) @ T_base_board)[2, 3] <= 0:
                continue  # the board behind the camera: no view of it (and refused)
            stations.append({"end_pose": pose_json(T_be),
                             "board_pose": pose_json(invert(X) @ invert(T_be) @ T_base_board)})
        groups.append({"stations": stations})
    dataset = {"format": "mmv-dataset/1",
               "camera": {"image_size": [720, 576], "K": [[570, 0, 359.5], [0, 570, 287.5],
                                                          [0, 0, 1]], "dist": [0, 0, 0, 0, 0]},
               "board": {"inner_corners": [6, 6], "square_mm": 30.0},
               "platform": {"rotation_precision_deg": 0.01},
               "groups": groups}
    (tmp_path / "dataset.json").write_text(json.dumps(dataset))
    ds = load_dataset(tmp_path)
    assert ds.precision_deg == 0.01
    for method in ("bm", "lm", "park"):
        run = calibrate_dataset(ds, method)
        np.testing.assert_allclose(run.result.X, X, atol=1e-9)
        assert all(len(v.theta_A_deg) == 3 for v in run.result.verdicts)
    # The robot translates: t_A is not zero, and the translation term must use it.
    assert calibrate_dataset(ds, "bm").result.used_groups == (0, 1, 2)


def test_intrinsics_from_images(tmp_path):
    simulate_session(SimConfig(groups=2, measure_triples=0, intrinsics_images=8,
                               write_camera=False, seed=5), tmp_path)
    ds = load_dataset(tmp_path)
    assert ds.camera is None and len(ds.intrinsics_images) == 8
    run = calibrate_dataset(ds, "lm")
    assert run.intrinsics is not None and len(run.intrinsics.per_view_rms_px) == 8
    assert max(run.intrinsics.per_view_rms_px) < 0.3
    # Eight views of a 6x6 board pin the centre down well and the image edges less (the
    # board rarely reaches them): bound where the two models put the same rays over the
    # image's central 80%, as measured over seeds 5-10 (at most 1.7 px there).
    from mmv.calibration.camera import project, undistort_exact

    truth = SimConfig().camera()
    uu, vv = np.meshgrid(np.linspace(72, 648, 9), np.linspace(58, 518, 9))
    rays = undistort_exact(np.stack([uu.ravel(), vv.ravel()], 1), truth)
    q_est = project(np.c_[rays, np.ones(len(rays))], run.camera)
    assert np.abs(q_est - np.stack([uu.ravel(), vv.ravel()], 1)).max() < 2.5
    np.testing.assert_allclose(run.camera.K, truth.K, rtol=0.005)


# Rotations as real files hold them (issue 9, item 5): rounding is projected onto SO(3) with
# a note; beyond INPUT_TOLERANCE (1e-3) the file is refused with the size of the error.

@pytest.fixture(scope="module")
def poses_only(tmp_path_factory):
    root = tmp_path_factory.mktemp("poses_only")
    simulate_session(SimConfig(groups=3, poses_only=True, measure_triples=0, seed=5), root)
    return root


@pytest.fixture
def poses_session(poses_only, tmp_path):
    dst = tmp_path / "poses"
    shutil.copytree(poses_only, dst)
    return dst


def _nudge(station, key, by):
    station[key]["R"][0][1] += by


def _orthonormality(T):
    return np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max()


def test_a_rotation_off_by_rounding_is_projected_with_a_note(poses_session):
    _edit(poses_session, lambda d: _nudge(d["groups"][1]["stations"][2], "board_pose", 2e-5))
    ds = load_dataset(poses_session)
    assert ds.notes == ("groups[1].stations[2].board_pose.R: off orthonormal by 2.0e-05, "
                        "projected onto SO(3)",)
    assert _orthonormality(ds.groups[1][2].board_pose) < 1e-12
    assert np.linalg.det(ds.groups[1][2].board_pose[:3, :3]) == pytest.approx(1.0, abs=1e-12)


def test_exact_rotations_give_no_notes(poses_session):
    assert load_dataset(poses_session).notes == ()


def test_many_rounded_rotations_give_one_line_with_the_worst(poses_session):
    def four_digits(d):
        for g in d["groups"]:
            for s in g["stations"]:
                s["board_pose"]["R"] = np.round(s["board_pose"]["R"], 4).tolist()
        _nudge(d["groups"][2]["stations"][0], "board_pose", 4e-4)

    _edit(poses_session, four_digits)
    ds = load_dataset(poses_session)
    assert len(ds.notes) == 1
    assert re.fullmatch(r"9 rotations off orthonormal by rounding, projected onto SO\(3\); "
                        r"the worst groups\[2\]\.stations\[0\]\.board_pose\.R: [34]\.\de-04",
                        ds.notes[0]), ds.notes[0]
    assert max(_orthonormality(s.board_pose) for g in ds.groups for s in g) < 1e-12


def test_end_pose_rounding_is_projected_too(poses_session):
    def end_pose(d):
        s = d["groups"][0]["stations"][1]
        p, y = np.radians([s.pop("pitch_deg"), s.pop("yaw_deg")])
        R = np.round(T_base_end_from_angles(p, y)[:3, :3], 5)
        s["end_pose"] = {"R": R.tolist(), "t_mm": [0, 0, 0]}
        d["platform"]["rotation_precision_deg"] = 0.01

    _edit(poses_session, end_pose)
    ds = load_dataset(poses_session)
    assert ds.notes and ds.notes[0].startswith("groups[0].stations[1].end_pose.R: off "
                                               "orthonormal by ")
    assert _orthonormality(ds.groups[0][1].end_pose) < 1e-12


@pytest.mark.parametrize("by,match", [
    (2e-3, r"groups\[0\].stations\[1\].board_pose.R: must be a rotation matrix, but max "
           r"\|R'R - I\| is 2.0e-03 \(rounding up to 0.001 is projected onto SO\(3\)\)"),
    (0.5, r"board_pose.R: must be a rotation matrix, but max \|R'R - I\| is 5.0e-01"),
])
def test_a_rotation_off_beyond_rounding_is_refused_with_its_error(poses_session, by, match):
    _edit(poses_session, lambda d: _nudge(d["groups"][0]["stations"][1], "board_pose", by))
    with pytest.raises(InputError, match=match):
        load_dataset(poses_session)


def test_a_reflection_is_refused_with_its_determinant(poses_session):
    def mirror(d):
        R = d["groups"][0]["stations"][0]["board_pose"]["R"]
        R[2] = [-v for v in R[2]]

    _edit(poses_session, mirror)
    with pytest.raises(InputError, match=r"groups\[0\].stations\[0\].board_pose.R: must be a "
                                         r"rotation matrix, got a reflection \(det -1.000\)"):
        load_dataset(poses_session)


def test_notes_reach_the_summary_and_calibration_json(poses_session, tmp_path):
    from click.testing import CliRunner

    from mmv.cli import main

    _edit(poses_session, lambda d: _nudge(d["groups"][1]["stations"][2], "board_pose", 2e-5))
    out = tmp_path / "c.json"
    r = CliRunner().invoke(main, ["calibrate", str(poses_session), "--method", "lm",
                                  "-o", str(out)])
    assert r.exit_code == 0, r.output
    note = "groups[1].stations[2].board_pose.R: off orthonormal by 2.0e-05, projected onto SO(3)"
    assert f"\nNote: {note}\n" in r.output
    assert json.loads(out.read_text())["notes"] == [note]


# Images as real cameras and tools write them (issue 9, item 5).

def _ramp(h, w):
    """(h, w, 3) uint8 BGR with different channels, so a wrong grey conversion shows."""
    y, x = np.mgrid[0:h, 0:w]
    return np.dstack([(x * 7) % 256, (y * 5) % 256, (x + y) % 256]).astype(np.uint8)


@pytest.mark.parametrize("name,make,size", [
    ("grey.png", lambda bgr: cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), (576, 720)),
    ("bgr.png", lambda bgr: bgr, (1080, 1920)),
    ("bgra.png", lambda bgr: cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA), (23, 37)),
    ("grey.jpg", lambda bgr: cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), (480, 640)),
    ("bgr.jpg", lambda bgr: bgr, (480, 640)),
])
def test_eight_bit_images_of_any_kind_and_size_read_as_grey(tmp_path, name, make, size):
    bgr = _ramp(*size)
    path = tmp_path / name
    assert cv2.imwrite(str(path), make(bgr))
    image = read_image(path, "groups[0].stations[0]")
    assert image.dtype == np.uint8 and image.shape == size
    if name.endswith(".png"):  # lossless: OpenCV's grey of the colours (its decoder rounds
        # its own way, within one level of cvtColor)
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(int)
        assert np.abs(image.astype(int) - grey).max() <= 1


@pytest.mark.parametrize("full_scale", [65535, 4095, 1023])
def test_sixteen_bit_png_is_scaled_by_its_bit_depth(tmp_path, full_scale):
    grey8 = cv2.cvtColor(_ramp(48, 64), cv2.COLOR_BGR2GRAY)
    grey16 = np.round(grey8 * (full_scale / 255.0)).astype(np.uint16)
    grey16[0, 0] = full_scale
    path = tmp_path / "grey16.png"
    assert cv2.imwrite(str(path), grey16)
    image = read_image(path, "groups[0].stations[0]")
    assert image.dtype == np.uint8 and image.shape == (48, 64)
    assert np.abs(image[1:].astype(int) - grey8[1:]).max() <= 1
    assert image[0, 0] == 255


def test_sixteen_bit_colour_png_reads_as_grey(tmp_path):
    bgra16 = cv2.cvtColor(_ramp(30, 40), cv2.COLOR_BGR2BGRA).astype(np.uint16) * 257
    path = tmp_path / "bgra16.png"
    assert cv2.imwrite(str(path), bgra16)
    image = read_image(path, "x")
    assert image.dtype == np.uint8 and image.shape == (30, 40)
    assert np.abs(image.astype(int) - cv2.cvtColor(_ramp(30, 40), cv2.COLOR_BGR2GRAY)).max() <= 1


def test_float_images_are_refused_by_name(tmp_path):
    path = tmp_path / "float.tiff"
    assert cv2.imwrite(str(path), np.full((8, 8), 0.5, np.float32))
    with pytest.raises(InputError, match=r"groups\[0\].stations\[1\].image: .* holds float32 "
                                         r"pixels; mmv reads 8-bit and 16-bit images"):
        read_image(path, "groups[0].stations[1]")


def test_a_session_saved_as_16_bit_bgra_calibrates_as_its_grey_original(session):
    before = calibrate_dataset(load_dataset(session), "lm").result.X
    for png in (session / "images").glob("*.png"):
        grey = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(png), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGRA).astype(np.uint16) * 257)
    np.testing.assert_allclose(calibrate_dataset(load_dataset(session), "lm").result.X, before,
                               atol=1e-9)


@pytest.fixture(scope="module")
def arm_with_a_blank_view(tmp_path_factory):
    """An arm session of four groups of three stations, each with one view that shows no
    board: no group is complete, eight views are usable."""
    out = tmp_path_factory.mktemp("arm_blank")
    simulate_session(SimConfig(arm=True, groups=4, measure_triples=0, seed=5), out)
    for g in range(4):
        cv2.imwrite(str(out / f"images/g{g:02d}_s{g % 3}.png"), np.full((576, 720), 90, np.uint8))
    return out


@pytest.mark.parametrize("method", OPENCV_METHODS)
def test_opencv_methods_use_every_view_with_the_board_found(arm_with_a_blank_view, method):
    run = calibrate_dataset(load_dataset(arm_with_a_blank_view), method)
    truth = json.loads((arm_with_a_blank_view / "truth.json").read_text())
    X_true = pose_from_json(truth["hand_eye"])
    assert np.degrees(rotation_error_rad(run.result.X[:3, :3], X_true[:3, :3])) < 1.0
    assert np.linalg.norm(run.result.X[:3, 3] - X_true[:3, 3]) < 10.0
    assert [v.image for v in rejected_views(run.observations)] == [
        "g00_s0.png", "g01_s1.png", "g02_s2.png", "g03_s0.png"]
    assert run.result.used_groups == (0, 1, 2, 3)


def test_the_papers_methods_still_need_whole_groups(arm_with_a_blank_view):
    with pytest.raises(GeometryError, match="lm needs at least one group with the board found "
                                            "in all its stations"):
        calibrate_dataset(load_dataset(arm_with_a_blank_view), "lm")


IDEAL_KINEMATICS = {"joints": [
    {"name": "yaw", "reading": "yaw_deg", "axis": [0, 1, 0], "point_mm": [0, 0, 0]},
    {"name": "pitch", "reading": "pitch_deg", "axis": [2, 0, 0], "point_mm": [0, 0, 0]}]}


def test_the_ideal_heads_kinematics_reads_as_without_them(tmp_path):
    import copy
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(Path(__file__).resolve().parents[3] / "data" / "regression", root)
    raw = json.loads((root / "dataset.json").read_text())
    raw["platform"]["kinematics"] = copy.deepcopy(IDEAL_KINEMATICS)
    (root / "dataset.json").write_text(json.dumps(raw))
    assert load_dataset(root).chain is None  # read as before: the ideal head
    # A datasheet's tolerances on the ideal head stay the priors of --kinematics.
    from mmv.calibration.kinematics import is_ideal, prior_sigma

    # Its joints named otherwise (or not at all) are still the ideal head's.
    raw["platform"]["kinematics"]["joints"][1]["tolerance"] = {"point_mm": 0.5}
    raw["platform"]["kinematics"]["joints"][0]["name"] = "pan"
    del raw["platform"]["kinematics"]["joints"][1]["name"]
    (root / "dataset.json").write_text(json.dumps(raw))
    ds = load_dataset(root)
    assert ds.chain is None and ds.declared is not None and is_ideal(ds.declared)
    assert prior_sigma(ds.declared, "pitch.point_v_mm") == 0.5
    assert prior_sigma(ds.declared, "pitch.axis_v_deg") == 3.0  # the default


def test_a_datasets_own_chain_carries_its_readings(tmp_path):
    # A nominal head whose pitch axis misses the yaw axis by 2 mm and whose joints read pan
    # and tilt: every station's pose goes through it, by name or in joint order.
    import copy
    import shutil

    from mmv.calibration.kinematics import head_pose

    root = tmp_path / "ds"
    shutil.copytree(Path(__file__).resolve().parents[3] / "data" / "regression", root)
    raw = json.loads((root / "dataset.json").read_text())
    kinematics = copy.deepcopy(IDEAL_KINEMATICS)
    kinematics["joints"][0]["reading"], kinematics["joints"][1]["reading"] = "pan", "tilt"
    kinematics["joints"][1]["point_mm"] = [0, 0, 2.0]
    kinematics["joints"][1]["tolerance"] = {"point_mm": 0.5, "scale": 0.001}
    raw["platform"]["kinematics"] = kinematics
    for k, group in enumerate(raw["groups"] + raw.get("measure", [])):
        for st in group["stations"]:
            yaw, pitch = st.pop("yaw_deg"), st.pop("pitch_deg")
            st.update({"joints_deg": [yaw, pitch]} if k % 2 else {"pan": yaw, "tilt": pitch})
    (root / "dataset.json").write_text(json.dumps(raw))
    ds = load_dataset(root)
    assert ds.chain is not None and ds.chain.readings == ("pan", "tilt")
    assert dict(ds.chain.joints[1].tolerance) == {"point_mm": 0.5, "scale": 0.001}
    for group in ds.groups:
        for st in group:
            yaw, pitch = (v for _, v in st.readings)
            np.testing.assert_allclose(st.T_base_end, head_pose([2.0, 0, 1, 1, 0, 0],
                                       np.radians([pitch, yaw]), (0, 0)), atol=1e-12)
    # What such a dataset may get wrong, each by its field.
    for change, field in (
            (lambda r: r["groups"][0]["stations"][0].pop("pan"), r"stations\[0\].pan: missing"),
            (lambda r: r["groups"][1]["stations"][0].update(joints_deg=[1.0]),
             r"stations\[0\].joints_deg"),
            (lambda r: r["groups"][0]["stations"][0].update(approach=[1, 1, 1]),
             r"stations\[0\].approach: must be 2 signs"),
            (lambda r: kin(r)["joints"][1].update(reading="pan"), "two joints read the same"),
            (lambda r: kin(r)["joints"][1].update(reading="image"), "station field of its own"),
            (lambda r: kin(r)["joints"][1]["tolerance"].update(point_mm=-1),
             r"tolerance.point_mm: -1"),
            (lambda r: kin(r)["joints"][1]["tolerance"].update(wobble=1), "unknown wobble"),
            (lambda r: r.update(setup="eye_to_hand"), "for a camera on the platform")):
        bad = copy.deepcopy(raw)
        change(bad)
        (root / "dataset.json").write_text(json.dumps(bad))
        with pytest.raises(InputError, match=field):
            load_dataset(root)


def kin(raw):
    return raw["platform"]["kinematics"]


@pytest.mark.parametrize("approach", [[1], [1, 0], [True, -1], "up"])
def test_a_stations_approach_is_two_signs(tmp_path, approach):
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(Path(__file__).resolve().parents[3] / "data" / "regression", root)
    raw = json.loads((root / "dataset.json").read_text())
    assert raw["groups"][0]["stations"][0]["approach"] in ([1, 1], [1, -1], [-1, 1], [-1, -1])
    raw["groups"][0]["stations"][0]["approach"] = approach
    (root / "dataset.json").write_text(json.dumps(raw))
    with pytest.raises(InputError, match=r"groups\[0\].stations\[0\].approach"):
        load_dataset(root)


def test_readings_may_come_in_joint_order(tmp_path):
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(Path(__file__).resolve().parents[3] / "data" / "regression", root)
    before = load_dataset(root)
    raw = json.loads((root / "dataset.json").read_text())
    for group in raw["groups"]:
        for st in group["stations"]:
            st["joints_deg"] = [st.pop("yaw_deg"), st.pop("pitch_deg")]  # yaw, then pitch
    (root / "dataset.json").write_text(json.dumps(raw))
    after = load_dataset(root)
    for g0, g1 in zip(before.groups, after.groups):
        for a, b in zip(g0, g1):
            np.testing.assert_array_equal(a.T_base_end, b.T_base_end)
    raw["groups"][0]["stations"][0]["pitch_deg"] = 1.0
    (root / "dataset.json").write_text(json.dumps(raw))
    with pytest.raises(InputError, match=r"joints_deg: gives the readings pitch_deg"):
        load_dataset(root)
    raw["groups"][0]["stations"][0].pop("pitch_deg")
    raw["groups"][0]["stations"][0]["joints_deg"] = [1.0, 2.0, 3.0]
    (root / "dataset.json").write_text(json.dumps(raw))
    with pytest.raises(InputError, match=r"stations\[0\].joints_deg"):
        load_dataset(root)
