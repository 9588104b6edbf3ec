"""mmv.measure: exact on noise-free corners, near truth on rendered triples, every bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mmv.calibration.boards import Board
from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, matrix_from_rotvec
from mmv.calibration.measurement import measure_triple
from mmv.errors import GeometryError, InputError
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.files import write_json_atomic
from mmv.formats.measurement_file import (
    MEASUREMENT_FORMAT,
    check_ply_name,
    measurement_json,
    ply_bytes,
)
from mmv.measure import measure_dataset
from mmv.sim.world import Scene, SimConfig
from mmv.sim.writer import simulate_session
from mmv.summary import worst_points

REFERENCE = SimConfig(distance_mm=700.0, encoder_resolution_deg=0.0, motion_error_deg=0.0)
BOARD = Board(REFERENCE.inner_corners, REFERENCE.square_mm)
# A triple of the capture protocol (pitch +10 deg, then yaw +10 deg) and a fourth station.
STATIONS_DEG = [(-4.0, -3.0), (6.0, -3.0), (6.0, 7.0), (1.0, 2.0)]

# Rendered images at 0.7 m, encoders of 0.036 deg: the parallax is under a degree, so a
# corner's depth moves by about 1 % of the distance per 0.1 px or 0.01 deg of error. The
# bound, RMS over the 36 corners of a triple, is about twice the worst seen on this seed
# (13.8 mm); seeds 1-3 stay under 15 mm.
RENDERED_RMS_BOUND_MM = 30.0
# The weak depth of this geometry must not hide a wrong calibration: X off by 1 deg and 5 mm.
PERTURBATION = homogeneous(matrix_from_rotvec(np.radians([0.6, -0.6, 0.5])), [3.0, -3.0, 2.5])


def perturbed(X):
    return X @ PERTURBATION


def views(scene, stations_deg):
    T_be = [T_base_end_from_angles(*np.radians(a)) for a in stations_deg]
    return [scene.corners_px(T) for T in T_be], T_be


def write_calibration(path: Path, X, camera: dict, method: str = "truth") -> Path:
    """A ``mmv-calibration/1`` file holding a given X, as mmv calibrate would write it."""
    write_json_atomic(path, {
        "format": "mmv-calibration/1", "method": method,
        "hand_eye": {"R": X[:3, :3].tolist(), "t_mm": X[:3, 3].tolist()},
        "camera": camera, "groups": []})
    return path


def rms_up_to_symmetry(points_mm: np.ndarray, true_mm: np.ndarray, side: int = 6) -> float:
    """RMS distance, mm, of measured corners to the truth's, in the labelling of the square
    board's four turns that fits best: without the board's pose in the calibration, which
    corner of a symmetric board is corner 0 is a convention (the truth's is the
    simulator's), and the points are the same points under any of them."""
    ids = np.arange(side * side).reshape(side, side)
    return min(float(np.sqrt(np.mean(np.sum((points_mm[np.rot90(ids, k).ravel()] - true_mm) ** 2,
                                              axis=1))))
               for k in range(4))


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One group and two measure triples, rendered, with a calibration holding the true X."""
    root = tmp_path_factory.mktemp("session")
    config = SimConfig(groups=1, measure_triples=2, distance_mm=700.0, seed=11)
    truth = simulate_session(config, root)
    X = np.array(config.true_hand_eye())
    write_calibration(root / "true.json", X, truth["camera"])
    return root, truth


def copy_session(session, tmp_path) -> Path:
    root = tmp_path / "copy"
    shutil.copytree(session[0], root)
    return root


def edit_manifest(root: Path, edit) -> None:
    path = root / "dataset.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def blank_image(root: Path, rel: str) -> None:
    h, w = 576, 720
    cv2.imwrite(str(root / rel), np.full((h, w), 128, np.uint8))


def run_measure(root: Path, calibration: Path | None = None, **kwargs):
    cal = load_calibration(calibration or root / "true.json")
    return measure_dataset(load_dataset(root), cal, ransac_seed=0, **kwargs)


# --- the library on exact corners --------------------------------------------------------


@pytest.mark.parametrize("n_views", [2, 3, 4])
def test_noise_free_views_give_truth(n_views):
    scene = Scene(REFERENCE)
    q, T_be = views(scene, STATIONS_DEG[:n_views])
    m = measure_triple(q, T_be, scene.X, scene.camera, BOARD, ransac_seed=0)
    assert np.abs(m.points_base_mm - scene.corners_base).max() < 1e-6
    assert m.reprojection_rms_px.max() < 1e-6
    for value in (m.metrics.M_max_mm, m.metrics.D_max_mm, m.ransac.D_max_mm):
        assert value < 1e-6
    assert m.ransac.n_inliers == 36
    assert m.ransac.angle_to_tls_deg < 1e-6
    # The parallax of a 10 deg turn about the module centre, with |t_X| ~ 49 mm, at 0.7 m.
    assert np.all((m.max_ray_angle_deg > 0.5) & (m.max_ray_angle_deg < 2.0))


def test_perturbed_X_degrades_metrics_on_exact_corners():
    scene = Scene(REFERENCE)
    q, T_be = views(scene, STATIONS_DEG[:3])
    good = measure_triple(q, T_be, scene.X, scene.camera, BOARD, ransac_seed=0)
    bad = measure_triple(q, T_be, perturbed(scene.X), scene.camera, BOARD, ransac_seed=0)
    assert good.metrics.M_mean_mm < 1e-6
    assert bad.metrics.M_mean_mm > 0.1
    assert bad.reprojection_rms_px.mean() > 0.1


def test_views_too_close_say_the_ray_angle():
    scene = Scene(REFERENCE)
    q, T_be = views(scene, [(0.0, 0.0), (0.02, 0.0), (0.02, 0.02)])
    with pytest.raises(GeometryError, match=r"largest ray angle of .* deg"):
        measure_triple(q, T_be, scene.X, scene.camera, BOARD, ransac_seed=0)


def test_one_view_is_not_enough():
    scene = Scene(REFERENCE)
    q, T_be = views(scene, STATIONS_DEG[:1])
    with pytest.raises(GeometryError, match="at least two views"):
        measure_triple(q, T_be, scene.X, scene.camera, BOARD, ransac_seed=0)


# --- the pipeline on rendered sessions ---------------------------------------------------


def test_rendered_triples_near_truth(session):
    root, truth = session
    run = run_measure(root)
    p_true = np.array(truth["corners_base_mm"])
    assert [t.ok for t in run.triples] == [True, True]
    for t in run.triples:
        m = t.measurement
        assert t.views_used == (0, 1, 2) and t.failure == ""
        assert rms_up_to_symmetry(m.points_base_mm, p_true) < RENDERED_RMS_BOUND_MM
        # Corner detection on the rendered images is good to about a tenth of a pixel.
        assert m.reprojection_rms_px.max() < 0.5
    steps = run.timings.steps
    assert steps["corner detection"] <= steps["total"]
    assert 0 < run.detection_share < 1


def test_rendered_triples_degrade_with_a_perturbed_X(session, tmp_path):
    root, truth = session
    X = np.array(json.loads((root / "truth.json").read_text())["config"]["hand_eye"])
    bad = write_calibration(tmp_path / "bad.json", perturbed(X), truth["camera"])
    good_run, bad_run = run_measure(root), run_measure(root, bad)
    for good, worse in zip(good_run.triples, bad_run.triples):
        assert worse.measurement.metrics.M_mean_mm > good.measurement.metrics.M_mean_mm


def test_measurement_json_follows_formats_md(session, tmp_path):
    root, _ = session
    run = run_measure(root)
    out = tmp_path / "measurement.json"
    write_json_atomic(out, measurement_json(run))  # refuses NaN, so this checks it too
    data = json.loads(out.read_text())
    assert data["format"] == MEASUREMENT_FORMAT and data["frame"] == "base"
    assert len(data["triples"]) == 2
    for t, tr in zip(data["triples"], run.triples):
        np.testing.assert_array_equal(t["points_mm"], tr.measurement.points_base_mm)
        assert set(t["metrics"]) == {"M_max_mm", "M_mean_mm", "D_max_mm", "D_mean_mm"}
        assert t["metrics"]["M_mean_mm"] == tr.measurement.metrics.M_mean_mm
        assert len(t["reprojection_rms_px"]) == len(t["max_ray_angle_deg"]) == 36
        assert set(t["ransac_plane"]) >= {"D_max_mm", "D_mean_mm", "n_inliers", "normal"}
        assert t["failure"] == ""


def test_worst_points_are_sorted(session):
    run = run_measure(session[0])
    by_rms = worst_points(run, "rms", 4)
    assert [p.reprojection_rms_px for p in by_rms] == \
        sorted((p.reprojection_rms_px for p in by_rms), reverse=True)
    worst = max(t.measurement.reprojection_rms_px.max() for t in run.triples)
    assert by_rms[0].reprojection_rms_px == worst
    by_M = worst_points(run, "M", 1)[0]
    assert by_M.M_mm == max(t.measurement.metrics.M_max_mm for t in run.triples)
    assert by_M.corner == by_M.row * 6 + by_M.column
    with pytest.raises(InputError, match="by must be"):
        worst_points(run, "D")


def test_ply_holds_the_points(session, tmp_path):
    o3d = pytest.importorskip("open3d")

    run = run_measure(session[0])
    path = tmp_path / "points.ply"
    data, n = ply_bytes(run)
    assert n == 72
    path.write_bytes(data)
    cloud = o3d.io.read_point_cloud(str(path))
    expected = np.concatenate([t.measurement.points_base_mm for t in run.triples])
    np.testing.assert_allclose(np.asarray(cloud.points), expected, atol=1e-9)
    with pytest.raises(InputError, match=r"must end in \.ply"):
        check_ply_name(tmp_path / "points.xyz")


# --- triples that fail: reported, and the others go on -----------------------------------


def test_triple_without_board_is_reported_and_others_go_on(session, tmp_path):
    root = copy_session(session, tmp_path)
    for s in range(3):
        blank_image(root, f"images/m01_s{s}.png")
    run = run_measure(root)
    assert run.triples[0].ok
    failed = run.triples[1]
    assert not failed.ok and failed.measurement is None
    assert "board not found or refused in stations 0, 1, 2" in failed.failure
    entry = measurement_json(run)["triples"][1]
    assert entry["points_mm"] is None and entry["metrics"] is None
    assert "not found" in entry["failure"]


def test_triple_with_board_in_two_views_uses_them(session, tmp_path):
    root = copy_session(session, tmp_path)
    blank_image(root, "images/m01_s2.png")
    run = run_measure(root)
    t = run.triples[1]
    assert t.ok and t.views_used == (0, 1)
    assert t.station_failures[2] and not t.station_failures[0]


def test_triple_whose_views_are_too_close_is_reported(session, tmp_path):
    root = copy_session(session, tmp_path)

    def same_station(data):
        first = data["measure"][1]["stations"][0]
        data["measure"][1]["stations"] = [dict(first) for _ in range(3)]

    edit_manifest(root, same_station)
    run = run_measure(root)
    assert run.triples[0].ok
    assert "ray angle" in run.triples[1].failure


def test_board_in_no_image_at_all(session, tmp_path):
    root = copy_session(session, tmp_path)
    for t in range(2):
        for s in range(3):
            blank_image(root, f"images/m{t:02d}_s{s}.png")
    with pytest.raises(InputError, match="not found in any of 6 images"):
        run_measure(root)


# --- bad input ---------------------------------------------------------------------------


def test_dataset_without_measure_triples(session, tmp_path):
    root = copy_session(session, tmp_path)
    edit_manifest(root, lambda data: data.pop("measure"))
    with pytest.raises(InputError, match="no measure triples"):
        run_measure(root)


def test_board_pose_station_cannot_be_measured(session, tmp_path):
    root = copy_session(session, tmp_path)

    def pose_instead_of_image(data):
        st = data["measure"][0]["stations"][1]
        del st["image"]
        st["board_pose"] = {"R": np.eye(3).tolist(), "t_mm": [0.0, 0.0, 700.0]}

    edit_manifest(root, pose_instead_of_image)
    with pytest.raises(InputError, match=r"measure\[0\]\.stations\[1\]\.image: missing"):
        run_measure(root)


def test_calibration_image_size_must_match_images(session, tmp_path):
    root, truth = session
    camera = dict(truth["camera"], image_size=[640, 480])
    cal = write_calibration(tmp_path / "cal.json", np.eye(4), camera)
    with pytest.raises(InputError, match=r"image_size: 640x480, but measure\[0\]"):
        run_measure(root, cal)


def test_calibration_image_size_must_match_dataset_camera(session, tmp_path):
    # The images still fit the calibration, but dataset.json states another camera.
    root = copy_session(session, tmp_path)
    edit_manifest(root, lambda data: data["camera"].update(image_size=[800, 600]))
    with pytest.raises(InputError, match=r"does not match .* camera.image_size 800x600"):
        run_measure(root)


def test_calibration_K_must_match_dataset_intrinsics(session, tmp_path):
    root, truth = session
    K = np.array(truth["camera"]["K"])
    K[0, 0] += 2.0
    cal = write_calibration(tmp_path / "cal.json", np.eye(4),
                            dict(truth["camera"], K=K.tolist()))
    with pytest.raises(InputError, match=r"camera\.K differs .* by up to 2 px"):
        run_measure(root, cal)


def test_calibration_dist_must_match_dataset_intrinsics(session, tmp_path):
    root, truth = session
    camera = dict(truth["camera"], dist=[-0.2, 0.1, 0.0, 0.0])
    cal = write_calibration(tmp_path / "cal.json", np.eye(4), camera)
    with pytest.raises(InputError, match=r"camera\.dist differs"):
        run_measure(root, cal)


def test_shorter_dist_with_the_same_coefficients_matches(session, tmp_path):
    root, truth = session
    X = np.array(truth["config"]["hand_eye"])
    camera = dict(truth["camera"], dist=truth["camera"]["dist"][:4])  # k3 = 0 left out
    cal = write_calibration(tmp_path / "cal.json", X, camera)
    assert all(t.ok for t in run_measure(root, cal).triples)


def test_missing_calibration_file(tmp_path):
    with pytest.raises(InputError, match="calibration file not found"):
        load_calibration(tmp_path / "nope.json")


def test_calibration_of_unknown_version(session, tmp_path):
    path = tmp_path / "cal.json"
    data = json.loads((session[0] / "true.json").read_text())
    write_json_atomic(path, dict(data, format="mmv-calibration/2"))
    with pytest.raises(InputError, match="unknown version 'mmv-calibration/2'"):
        load_calibration(path)


def test_refine_calibration_gives_each_point_its_ellipsoid():
    """With refine's covariance, every corner gets a 1-sigma ellipsoid, and the true points lie
    within a few sigma along its largest axis (the depth)."""
    data = Path(__file__).resolve().parents[2] / "data" / "regression"
    dataset = load_dataset(data)
    run = measure_dataset(dataset, load_calibration(data / "reference" / "refine.json"))
    m = run.triples[0].measurement
    u = m.uncertainty
    assert u.sources == ("corners", "hand-eye", "encoders")
    assert u.covariance_mm2.shape == (36, 3, 3)
    assert np.all(u.sigma_axes_mm[:, 0] >= u.sigma_axes_mm[:, 1])
    truth = np.array(json.loads((data / "truth.json").read_text())["corners_base_mm"])
    w, v = np.linalg.eigh(u.covariance_mm2)
    along = np.abs(np.einsum("ni,ni->n", m.points_base_mm - truth, v[:, :, -1]))
    assert np.all(along < 4 * np.sqrt(w[:, -1]))
    record = measurement_json(run)["triples"][0]["uncertainty"]
    assert len(record["sigma_axes_mm"]) == 36 and record["sources"][1] == "hand-eye"
    # A calibration without a covariance (bm) still gets the corner and encoder terms.
    run_bm = measure_dataset(dataset, load_calibration(data / "reference" / "bm.json"))
    assert run_bm.triples[0].measurement.uncertainty.sources == ("corners", "encoders")


# --- later views predicted from the first (--detector saddle) -----------------------------


def _observed(root: Path, calibration: Path | None = None):
    from mmv.measure import observe_predicted
    from mmv.pipeline import Timings

    cal = load_calibration(calibration or root / "true.json")
    return observe_predicted(load_dataset(root), cal, Timings())


def test_predicted_views_land_where_the_search_does(session):
    from mmv.pipeline import Timings, observe

    root, truth = session
    predicted = _observed(root)
    dataset = load_dataset(root)
    searched = observe(dataset.measure, dataset, dataset.camera, Timings(), "saddle")
    for p_triple, s_triple in zip(predicted, searched):
        assert [o.detector for o in p_triple] == ["saddle", "predicted", "predicted"]
        for p, s in zip(p_triple, s_triple):
            np.testing.assert_array_equal(p.ids, s.ids)
            # Both are the same saddle fit, started from other corners; the search's order is
            # the detector's, the prediction's the calibration's (the same up to the 6x6
            # board's symmetry): each predicted corner is one the search found.
            gap = np.linalg.norm(p.q_px[:, None] - s.q_px[None], axis=2).min(axis=1)
            assert gap.max() < 1e-2
    run = run_measure(root, detector="saddle")
    p_true = np.array(truth["corners_base_mm"])
    for t in run.triples:
        assert t.views_used == (0, 1, 2)
        assert rms_up_to_symmetry(t.measurement.points_base_mm, p_true) < RENDERED_RMS_BOUND_MM


def test_a_wrong_prediction_falls_back_to_the_search(session, tmp_path):
    root, truth = session
    X = np.array(json.loads((root / "truth.json").read_text())["config"]["hand_eye"])
    # X 1 deg off moves the predicted corners by under 2 px, which the fit still takes (they
    # are the right corners); 10 deg about two axes moves them beyond its tolerance in every
    # later view.
    bad = write_calibration(tmp_path / "bad.json",
                            X @ homogeneous(matrix_from_rotvec(np.radians([10.0, -10.0, 0.0])),
                                            [0.0, 0.0, 0.0]), truth["camera"])
    for triple in _observed(root, bad):
        for o in triple[1:]:
            assert o.q_px is not None and o.detector == "saddle"


def test_predicted_triples_without_a_first_view_are_searched(session, tmp_path):
    root = copy_session(session, tmp_path)
    blank_image(root, "images/m01_s0.png")
    blank_image(root, "images/m00_s2.png")
    run = run_measure(root, detector="saddle")
    assert run.triples[0].views_used == (0, 1)
    assert "not found" in run.triples[0].station_failures[2]
    assert run.triples[1].views_used == (1, 2)
    for t in range(2):
        for s in range(3):
            blank_image(root, f"images/m{t:02d}_s{s}.png")
    with pytest.raises(InputError, match="not found in any of 6 images"):
        run_measure(root, detector="saddle")


@pytest.fixture(scope="module")
def imperfect_head(tmp_path_factory):
    """Two measure triples on a head whose pitch axis misses the yaw axis by 3 mm, 0.5 deg off
    square, encoders 2000 ppm off, with exact encoders otherwise."""
    root = tmp_path_factory.mktemp("imperfect_head")
    config = SimConfig(groups=1, measure_triples=2, distance_mm=700.0, seed=11,
                       axis_offset_mm=3.0, axis_skew_deg=0.5, encoder_scale_ppm=2000.0,
                       encoder_resolution_deg=0.0, motion_error_deg=0.0)
    truth = simulate_session(config, root)
    return root, truth, config


def head_calibration(root: Path, truth: dict, config, path: Path, edit=None) -> Path:
    """A calibration holding the true X and the true head, as --kinematics writes one."""
    raw = json.loads(write_calibration(path, np.array(config.true_hand_eye()),
                                       truth["camera"]).read_text())
    kinematics = json.loads((root / "truth.json").read_text())["kinematics"]
    if edit is not None:
        edit(kinematics)
    raw["kinematics"] = {**kinematics, "estimated": ["axis_offset_mm"], "fixed": [],
                         "model_choice": {"statistic": 40.0, "dof": 4, "p": 1e-8,
                                          "head_chosen": True}}
    path.write_text(json.dumps(raw))
    return path


def test_measure_triangulates_with_the_calibrated_head(imperfect_head, tmp_path):
    root, truth, config = imperfect_head
    ideal = write_calibration(tmp_path / "ideal.json", np.array(config.true_hand_eye()),
                              truth["camera"])
    head = head_calibration(root, truth, config, tmp_path / "head.json")
    p_true = np.array(truth["corners_base_mm"])
    with_head = run_measure(root, head)
    without = run_measure(root, ideal)
    for a, b in zip(with_head.triples, without.triples):
        err_head = rms_up_to_symmetry(a.measurement.points_base_mm, p_true)
        err_ideal = rms_up_to_symmetry(b.measurement.points_base_mm, p_true)
        # The true head with the true X measures as the ideal head does on an ideal one; the
        # ideal head's motions put the points millimetres off.
        assert err_head < RENDERED_RMS_BOUND_MM
        assert err_ideal > 3 * err_head


def test_a_calibrated_head_with_backlash_says_what_stations_without_approach_lose(
        imperfect_head, tmp_path):
    root, truth, config = imperfect_head

    def backlash(kinematics):
        for joint in kinematics["joints"]:
            joint["backlash_deg"] = 0.05

    path = head_calibration(root, truth, config, tmp_path / "backlash.json", backlash)

    def strip(data):
        for group in data["measure"]:
            for station in group["stations"]:
                station.pop("approach", None)

    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    edit_manifest(copy, strip)
    run = run_measure(copy, path)
    assert any("record no approach" in w and "backlash (yaw 0.05 deg, pitch 0.05 deg)" in w
               for w in run.warnings)


def test_a_calibrations_head_is_checked_as_it_is_read(session, tmp_path):
    root, _ = session
    raw = json.loads((root / "true.json").read_text())
    raw["kinematics"] = {"joints": [{"name": "yaw", "axis": [0, 0, 0], "point_mm": [0, 0, 0]}],
                         "model_choice": {"head_chosen": True}}
    path = tmp_path / "head.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(InputError, match=r"kinematics.joints\[0\].axis: must be a direction"):
        run_measure(root, path)
