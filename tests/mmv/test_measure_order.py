"""mmv measure against its calibration: a symmetric board's corner order, the robot's pose noise
among the uncertainty's sources, and the warning when the calibration does not fit the views
(issue 24, item 5)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.board_pose import board_pose_from_corners, board_pose_in_other_order
from mmv.calibration.boards import Board
from mmv.calibration.corners import detect_corners
from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, matrix_from_rotvec
from mmv.calibration.measurement import CHECK_RATIO_LIMIT
from mmv.calibration.orientation import (
    PREDICTED_ORDER_TOLERANCE_DEG,
    board_turns,
    order_from_prediction,
)
from mmv.cli import main
from mmv.errors import InputError
from mmv.formats.calibration_file import (
    CalibrationFit,
    calibration_json,
    load_calibration,
    read_calibration_fit,
)
from mmv.formats.dataset import load_dataset
from mmv.formats.files import read_json, write_json_atomic
from mmv.formats.measurement_file import measurement_json
from mmv.formats.records import pose_from_json
from mmv.measure import measure_dataset
from mmv.session import calibrate_dataset
from mmv.sim.world import Scene, SimConfig
from mmv.sim.writer import simulate_session

# The sessions of the issue, small: `mmv simulate --arm`, `--arm --eye-to-hand`, and pan/tilt
# with the board mounted at 90 and 180 deg.
KINDS = {
    "arm": dict(arm=True, groups=3),
    "eye-to-hand": dict(arm=True, eye_to_hand=True, groups=3),
    "roll 90": dict(board_roll_deg=90.0, groups=3),
    "roll 180": dict(board_roll_deg=180.0, groups=3),
}
# Median distance of measured corners to the corners of calibration.json's T_base_board (and
# to the truth), mm. The arm's views triangulate to a few tenths of a mm (0.1 mm, 0.02 deg of
# pose noise); pan/tilt's rays meet at about a degree, so its depth is off by up to tens of mm
# (tests/mmv/test_measure.py) and only the nearest of the board's turns is asserted there.
ARM_AGREEMENT_MM = 2.0


def _corners(T, board):
    p = board.corners_mm()
    return p @ T[:3, :3].T + T[:3, 3]


def _nearest_turn(points, ids, corners, board):
    """The index of the board turn that puts ``corners`` nearest the measured points."""
    turns = board_turns(board.inner_corners)
    return int(np.argmin([np.sqrt(np.mean(np.sum((points - corners[t[ids]]) ** 2, axis=1)))
                          for t in turns]))


def _kabsch(p, q):
    """(4, 4) the rigid T with ``T p = q`` in least squares, (N, 3) each."""
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    U, _, Vt = np.linalg.svd((p - pc).T @ (q - qc))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return homogeneous(R, qc - R @ pc)


@pytest.fixture(scope="module", params=list(KINDS))
def calibrated(request, tmp_path_factory):
    """A session of each kind, calibrated by refine into calibration.json as mmv calibrate
    writes it."""
    root = tmp_path_factory.mktemp(request.param.replace(" ", "_"))
    truth = simulate_session(SimConfig(seed=3, measure_triples=2, **KINDS[request.param]), root)
    dataset = load_dataset(root)
    run = calibrate_dataset(dataset, "refine", workers=1)
    write_json_atomic(root / "calibration.json",
                      calibration_json(run, dataset.notes, dataset.setup, dataset))
    return request.param, root, truth


# --- the board's turns and the choice among them ------------------------------------------


@pytest.mark.parametrize("inner, n_turns", [((6, 6), 4), ((8, 6), 2), ((7, 7), 2),
                                            ((7, 5), 2), ((7, 6), 1)])
def test_the_turns_are_the_orders_the_pattern_allows(inner, n_turns):
    """The detector's alternative orders of a rendered view are exactly the board's turns."""
    config = SimConfig(inner_corners=inner, square_mm=25.0, distance_mm=700.0)
    scene = Scene(config)
    image = scene.render(T_base_end_from_angles(0.0, 0.0), np.random.default_rng(0))
    d = detect_corners(image, config.board(), "saddle")
    assert d.found
    order = np.argsort(d.ids)
    orders = {tuple(d.ids[order])} | {tuple(a[order]) for a in d.alternatives}
    turns = board_turns(inner)
    assert len(turns) == n_turns
    # q_turned = q[perm]: the row that had id perm[k] now has id k.
    assert orders == {tuple(np.argsort(perm)) for perm in turns}
    assert Board(inner, 25.0).symmetric == (n_turns > 1)


def _turned_poses(board):
    scene = Scene(SimConfig(distance_mm=700.0))
    T = scene.T_cam_board(T_base_end_from_angles(0.1, -0.05))
    p = board.corners_mm()
    pose = board_pose_from_corners(scene.corners_px(T_base_end_from_angles(0.1, -0.05)), p,
                                   scene.camera)
    return [pose.T_cam_board if k == 0 else
            board_pose_in_other_order(pose, p[perm], p).T_cam_board
            for k, perm in enumerate(board_turns(board.inner_corners))], T


def test_the_prediction_picks_the_turn_it_is_nearest():
    board = Board((6, 6), 30.0)
    candidates, _ = _turned_poses(board)
    tilt = homogeneous(matrix_from_rotvec(np.radians([3.0, -2.0, 4.0])), [40.0, -25.0, 60.0])
    for k, T in enumerate(candidates):
        # A prediction off by 5 deg and tens of mm (an X off, a robot's noise) still decides.
        assert order_from_prediction(candidates, tilt @ T) == (k, "")


def test_a_prediction_far_from_every_turn_is_refused():
    board = Board((6, 6), 30.0)
    candidates, _ = _turned_poses(board)
    # Half way between two quarter turns: about the board's normal, 45 deg.
    normal = candidates[0][:3, 2]
    turn = homogeneous(matrix_from_rotvec(np.radians(45.0) * normal), [0.0, 0.0, 0.0])
    k, reason = order_from_prediction(candidates, turn @ candidates[0])
    assert k is None
    assert "turned 45 deg from where the calibration puts it" in reason
    assert f"more than {PREDICTED_ORDER_TOLERANCE_DEG:g} deg" in reason


# --- measure follows calibration.json's board ----------------------------------------------


def test_measured_ids_are_the_calibrations_board(calibrated):
    """calibration.json's T_base_board (refine) and measure's points name the same corners; the
    truth does too, under the one turn that takes the calibration's board onto the truth's (a
    board symmetric under it has no other order: the calibration's is the dataset's)."""
    kind, root, truth = calibrated
    dataset = load_dataset(root)
    board = dataset.board
    T_board = pose_from_json(read_json(root / "calibration.json", "x")["T_base_board"])
    cal_corners = _corners(T_board, board)
    true_corners = np.array(truth["corners_base_mm"])
    turns = board_turns(board.inner_corners)
    turn = turns[int(np.argmin([np.abs(cal_corners - true_corners[t]).max() for t in turns]))]
    assert np.abs(cal_corners - true_corners[turn]).max() < 2.0
    runner = CliRunner()
    out = root / "measurement.json"
    result = runner.invoke(main, ["measure", str(root), "--calibration",
                                  str(root / "calibration.json"), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "mmv: warning" not in result.output
    record = json.loads(out.read_text())
    assert record["board"]["corner_order_from"] == "calibration.json's T_base_board"
    assert record["warnings"] == []
    for triple in record["triples"]:
        p, ids = np.array(triple["points_mm"]), np.array(triple["ids"])
        assert _nearest_turn(p, ids, cal_corners, board) == 0
        assert _nearest_turn(p, ids, true_corners[turn], board) == 0
        if kind in ("arm", "eye-to-hand"):
            assert np.median(np.linalg.norm(p - cal_corners[ids], axis=1)) < ARM_AGREEMENT_MM
            assert np.median(np.linalg.norm(p - true_corners[turn][ids], axis=1)) < \
                ARM_AGREEMENT_MM
        assert triple["calibration_check"]["fits"]


@pytest.fixture(scope="module")
def arm_session(tmp_path_factory):
    """An arm session without calibration groups: measure triples and the truth only."""
    root = tmp_path_factory.mktemp("arm_measure")
    config = SimConfig(arm=True, groups=0, measure_triples=2, seed=5)
    truth = simulate_session(config, root)
    return root, truth, config


def _calibration(path: Path, X, camera: dict, T_view_board=None, robot_noise=None,
                 setup="eye_in_hand") -> Path:
    record = {"format": "mmv-calibration/1", "method": "refine", "setup": setup,
              "hand_eye": {"R": X[:3, :3].tolist(), "t_mm": X[:3, 3].tolist()},
              "camera": camera, "groups": []}
    if T_view_board is not None:
        record["T_base_board"] = {"R": T_view_board[:3, :3].tolist(),
                                  "t_mm": T_view_board[:3, 3].tolist()}
    if robot_noise is not None:
        record["robot_noise"] = robot_noise
    write_json_atomic(path, record)
    return path


@pytest.mark.parametrize("k", range(4))
def test_every_turn_of_the_calibrations_board_is_followed(arm_session, tmp_path, k):
    """Whichever way round the calibration labelled the board, measure labels it alike."""
    root, truth, config = arm_session
    dataset = load_dataset(root)
    board = dataset.board
    true_corners = np.array(truth["corners_base_mm"])
    turn = board_turns(board.inner_corners)[k]
    # The calibration's corner j is the true corner turn[j].
    T_cal = _kabsch(board.corners_mm(), true_corners[turn])
    cal = _calibration(tmp_path / "cal.json", config.true_hand_eye(), truth["camera"], T_cal)
    run = measure_dataset(dataset, load_calibration(cal), workers=1)
    for t in run.triples:
        m = t.measurement
        err = np.linalg.norm(m.points_base_mm - true_corners[turn][m.ids], axis=1)
        assert np.median(err) < ARM_AGREEMENT_MM


def test_a_board_turned_since_the_calibration_is_refused(arm_session, tmp_path):
    root, truth, config = arm_session
    dataset = load_dataset(root)
    true_corners = np.array(truth["corners_base_mm"])
    T_true = _kabsch(dataset.board.corners_mm(), true_corners)
    centre = true_corners.mean(axis=0)
    # 45 deg about the board's normal through its centre: half way between two orders.
    R = matrix_from_rotvec(np.radians(45.0) * T_true[:3, 2])
    turned = homogeneous(R, centre - R @ centre) @ T_true
    cal = _calibration(tmp_path / "cal.json", config.true_hand_eye(), truth["camera"], turned)
    run = measure_dataset(dataset, load_calibration(cal), workers=1)
    for t in run.triples:
        assert not t.ok
        assert "turned 45 deg from where the calibration puts it" in t.failure


def test_without_a_board_pose_the_calibrations_views_decide(calibrated, tmp_path):
    """A calibration without T_base_board (bm, park, ...): the dataset's groups, observed as the
    calibration observed them, give the board, so measure labels the corners as refine's
    T_base_board from the same views does."""
    kind, root, _ = calibrated
    record = read_json(root / "calibration.json", "x")
    T_board = pose_from_json(record.pop("T_base_board"))
    record.pop("robot_noise", None)
    write_json_atomic(tmp_path / "no_board.json", record)
    dataset = load_dataset(root)
    run = measure_dataset(dataset, load_calibration(tmp_path / "no_board.json"), workers=1)
    assert run.order_from == "the calibration's views of the board"
    assert run.warnings == ()
    for t in run.triples:
        m = t.measurement
        assert _nearest_turn(m.points_base_mm, m.ids, _corners(T_board, dataset.board),
                             dataset.board) == 0, kind


def test_without_any_board_pose_the_ids_are_said_to_be_the_triples(arm_session, tmp_path):
    root, truth, config = arm_session
    cal = _calibration(tmp_path / "cal.json", config.true_hand_eye(), truth["camera"])
    run = measure_dataset(load_dataset(root), load_calibration(cal), workers=1)
    assert all(t.ok for t in run.triples)
    assert run.order_from == "each triple's own views"
    assert any("calibration gives no board pose" in w for w in run.warnings)
    assert measurement_json(run)["warnings"] == list(run.warnings)


# --- the robot's pose noise among the sources ----------------------------------------------

# Seeded sessions: the points' error against their predicted covariance, sqrt(e' C^-1 e / 3)
# over the corners of a triple, is about 1; the corners of a triple share its views' pose
# errors, so one triple is about one draw of them, and the bound is wide. Without the robot's
# noise among the sources it was 12-13 (issue 24).
HONESTY_BOUNDS = (0.3, 2.5)


def test_robot_noise_makes_the_sigma_honest(arm_session, tmp_path):
    root, truth, config = arm_session
    noise = {"rotation_deg": config.arm_rotation_noise_deg,
             "translation_mm": config.arm_translation_noise_mm}
    cal = load_calibration(_calibration(tmp_path / "cal.json", config.true_hand_eye(),
                                        truth["camera"], robot_noise=noise))
    dataset = load_dataset(root)
    run = measure_dataset(dataset, cal, workers=1)
    true_corners = np.array(truth["corners_base_mm"])
    board = dataset.board
    for t in run.triples:
        m = t.measurement
        u = m.uncertainty
        assert u.sources == ("corners", "robot poses")
        assert u.robot_sigma == (noise["rotation_deg"], noise["translation_mm"])
        k = _nearest_turn(m.points_base_mm, m.ids, true_corners, board)
        e = m.points_base_mm - true_corners[board_turns(board.inner_corners)[k]][m.ids]
        ratio = np.sqrt(np.mean(np.einsum("ni,ni->n", e, np.linalg.solve(
            u.covariance_mm2, e[..., None])[..., 0])) / 3)
        assert HONESTY_BOUNDS[0] < ratio < HONESTY_BOUNDS[1]
    record = measurement_json(run)["triples"][0]["uncertainty"]
    assert record["robot_sigma"] == {"rotation_deg": 0.02, "translation_mm": 0.1}


def test_without_an_estimate_the_platform_figures_are_the_robots(arm_session, tmp_path):
    root, truth, config = arm_session
    dataset = load_dataset(root)
    cal = load_calibration(_calibration(tmp_path / "cal.json", config.true_hand_eye(),
                                        truth["camera"]))
    run = measure_dataset(dataset, cal, workers=1)
    platform = dataset.raw["platform"]
    assert run.triples[0].measurement.uncertainty.robot_sigma == (
        platform["rotation_precision_deg"], platform["translation_precision_mm"])


def test_the_eye_to_hand_pose_noise_goes_through_the_inversion(tmp_path):
    """Eye-to-hand the view pose is the reading's inverse, so the rotation noise moves it by
    the flange's lever arm: the points' sigma is larger than with the noise taken as is."""
    from mmv.calibration.measurement import view_pose_noise

    T_view = homogeneous(matrix_from_rotvec([0.3, -0.2, 1.0]), [200.0, -350.0, 600.0])
    S = np.diag([np.radians(0.02) ** 2] * 3 + [0.1**2] * 3)
    C = view_pose_noise(T_view, S, inverted=True)
    # The rotation part is the reading's, turned; the translation part gains |t| x rotation.
    assert np.trace(C[:3, :3]) == pytest.approx(np.trace(S[:3, :3]))
    lever = np.linalg.norm(np.linalg.inv(T_view)[:3, 3])
    assert np.trace(C[3:, 3:]) == pytest.approx(
        3 * 0.1**2 + 2 * np.radians(0.02) ** 2 * lever**2, rel=1e-9)
    assert np.array_equal(view_pose_noise(T_view, S, inverted=False), S)


# --- the warning when the calibration does not fit -----------------------------------------


@pytest.mark.parametrize("name, wrong", [
    ("moved 100 mm", homogeneous(np.eye(3), [100.0, 0.0, 0.0])),
    ("turned 5 deg", homogeneous(matrix_from_rotvec(np.radians([5.0, 0.0, 0.0])),
                                 [0.0, 0.0, 0.0])),
])
def test_a_wrong_X_is_warned_of(arm_session, tmp_path, name, wrong):
    root, truth, config = arm_session
    X = config.true_hand_eye()
    T_true = _kabsch(load_dataset(root).board.corners_mm(), np.array(truth["corners_base_mm"]))
    good = _calibration(tmp_path / "good.json", X, truth["camera"], T_true)
    bad = _calibration(tmp_path / "bad.json", X @ wrong, truth["camera"], T_true)
    runner = CliRunner()
    for cal, warned in ((good, False), (bad, True)):
        out = tmp_path / f"{cal.stem}.out.json"
        result = runner.invoke(main, ["measure", str(root), "--calibration", str(cal), "-o",
                                      str(out)])
        assert result.exit_code == 0, result.output
        assert ("mmv: warning: triple 0: the calibration does not fit these views" in
                result.output) == warned, name
        record = json.loads(out.read_text())
        checks = [t["calibration_check"] for t in record["triples"]]
        assert [not c["fits"] for c in checks] == [warned] * 2
        assert all((max(c["edge_ratio"], c["reprojection_ratio"]) > CHECK_RATIO_LIMIT) == warned
                   for c in checks)
        assert len(record["warnings"]) == (2 if warned else 0)


# --- calibration.json's fields, checked as they are read -----------------------------------


@pytest.mark.parametrize("field, value, message", [
    ("T_base_board", {"R": [[1, 0], [0, 1]], "t_mm": [0, 0, 0]},
     r"T_base_board: must be \{\"R\": 3x3, \"t_mm\": 3\} finite numbers"),
    ("T_base_board", {"R": np.diag([1.0, 1.0, -1.0]).tolist(), "t_mm": [0, 0, 0]},
     "T_base_board: not a rigid transform"),
    ("T_base_board", [1, 2, 3], r"T_base_board: must be"),
    ("robot_noise", [0.02, 0.1], "robot_noise: must be an object"),
    ("robot_noise", {"rotation_deg": -1.0, "translation_mm": 0.1},
     r"robot_noise\.rotation_deg: must be a number >= 0"),
    ("robot_noise", {"rotation_deg": 0.02, "translation_mm": "0.1"},
     r"robot_noise\.translation_mm: must be a number >= 0"),
])
def test_bad_fields_of_the_calibration_are_refused(tmp_path, field, value, message):
    path = _calibration(tmp_path / "cal.json", np.eye(4), None)
    record = json.loads(path.read_text())
    record[field] = value
    path.write_text(json.dumps(record))
    with pytest.raises(InputError, match=message):
        read_calibration_fit(load_calibration(path))


def test_a_calibration_made_in_memory_has_no_fit():
    from mmv.formats.calibration_file import Calibration

    assert read_calibration_fit(Calibration(Path("<truth>"), "truth", np.eye(4), None)) == \
        CalibrationFit()


def test_the_files_board_pose_orders_only_the_dataset_it_was_calibrated_from(tmp_path):
    """calibration.json records its dataset.json's SHA-256: a new capture with its own groups
    is ordered by them, not by a board that may have moved since."""
    import json
    import shutil
    from pathlib import Path

    from click.testing import CliRunner

    from mmv.cli import main

    arm = Path(__file__).parents[2] / "data" / "regression_arm"
    same, other = tmp_path / "same", tmp_path / "other"
    shutil.copytree(arm, same)
    shutil.copytree(arm, other)
    manifest = json.loads((other / "dataset.json").read_text())
    manifest["note"] = "another capture"
    (other / "dataset.json").write_text(json.dumps(manifest))
    cal = tmp_path / "cal.json"
    runner = CliRunner()
    assert runner.invoke(main, ["calibrate", str(same), "-o", str(cal), "-q"]).exit_code == 0
    assert len(json.loads(cal.read_text())["dataset"]["sha256"]) == 64
    sources = {}
    for name, folder in (("same", same), ("other", other)):
        out = tmp_path / f"{name}.json"
        r = runner.invoke(main, ["measure", str(folder), "--calibration", str(cal), "-o",
                                 str(out), "-q"])
        assert r.exit_code == 0, r.output
        sources[name] = json.loads(out.read_text())["board"]["corner_order_from"]
    assert "T_base_board" in sources["same"]
    assert sources["other"] == "the calibration's views of the board"
