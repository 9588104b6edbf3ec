"""The command line: the main job end to end, bad input as one line and exit status 2."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.formats.records import pose_from_json
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

DATA = Path(__file__).resolve().parents[3] / "data" / "regression"


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_simulate_calibrate_compare(tmp_path):
    r = _run("simulate", tmp_path / "s", "--groups", 3, "--poses-only", "--seed", 4)
    assert r.exit_code == 0, r.output
    out = tmp_path / "cal.json"
    r = _run("calibrate", tmp_path / "s", "-o", out, "--method", "lm")
    assert r.exit_code == 0, r.output
    assert "Screening: camera angle theta_B must lie in theta_A +- 2 delta" in r.output
    assert "Hand-eye X = T_end_cam by lm (groups 0, 1, 2): parent frame end, child frame " \
        "camera" in r.output
    assert "Time:" in r.output
    cal = json.loads(out.read_text())
    assert set(cal) >= {"format", "method", "hand_eye", "camera", "groups"}
    assert set(cal["groups"][0]) >= {"index", "kept", "theta_A_deg", "theta_B_deg"}
    assert len(cal["groups"]) == 3 and len(cal["groups"][0]["theta_A_deg"]) == 2
    r = _run("compare", out, tmp_path / "s" / "truth.json")
    assert r.exit_code == 0 and "Error: rotation" in r.output


@pytest.mark.parametrize("args,message", [
    (["calibrate", "{tmp}/nope"], "dataset folder not found"),
    (["calibrate", str(DATA), "--method", "cm", "--group", "7"], "--group 7: no such group"),
    (["calibrate", str(DATA), "--method", "andreff"], "andreff returned no valid result"),
    (["compare", "{tmp}/missing.json", str(DATA / "truth.json")], "calibration file not found"),
    (["simulate", "{tmp}/x", "--distance", "0"], "distance_mm must be > 0"),
])
def test_errors_are_one_line_and_exit_2(tmp_path, args, message):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "-o" not in args and args[0] == "calibrate":
        args += ["-o", str(tmp_path / "c.json")]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1 or r.output.startswith("Usage")


def test_unknown_calibration_version(tmp_path):
    cal = json.loads((DATA / "reference" / "bm.json").read_text())
    cal["format"] = "mmv-calibration/3"
    (tmp_path / "c.json").write_text(json.dumps(cal))
    r = _run("compare", tmp_path / "c.json", DATA / "truth.json")
    assert r.exit_code == 2 and "unknown version 'mmv-calibration/3'" in r.output


def test_mmv_runs_as_a_real_process(tmp_path):
    """Once through the installed console script, as a user runs it."""
    mmv = Path(sys.executable).with_name("mmv")
    assert mmv.exists(), "the console script is installed beside the interpreter"
    env = dict(os.environ)
    out = tmp_path / "cal.json"
    p = subprocess.run([str(mmv), "calibrate", str(DATA), "-o", str(out), "--method", "park"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    X = pose_from_json(json.loads(out.read_text())["hand_eye"])
    assert np.all(np.isfinite(X))
    p = subprocess.run([str(mmv), "calibrate", str(tmp_path / "none")], capture_output=True,
                       text=True, env=env, timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().startswith("mmv: error:") and "Traceback" not in p.stderr


def _board_pose_dataset(folder: Path, turned=(), identical=False) -> Path:
    """A noise-free pan/tilt dataset of board_pose stations (7 groups); the stations in
    ``turned`` (group, station) see the board turned by pi, as a view whose corners came out
    in the other order; ``identical`` repeats the first station everywhere."""
    from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, invert
    from mmv.formats.records import pose_json
    from mmv.sim.world import paper_hand_eye

    X = paper_hand_eye()
    T_base_board = X @ homogeneous(np.eye(3), [-75.0, -75.0, 600.0])
    groups = []
    for gi, (p0, y0) in enumerate([(-8, -10), (-3, 2), (2, -6), (-10, 4), (0, 0), (5, -2),
                                   (-6, -4)]):
        stations = []
        for si, (p, y) in enumerate([(p0, y0), (p0 + 10, y0), (p0 + 10, y0 + 10)]):
            if identical:
                p, y = -8, -10
            T = invert(X) @ invert(T_base_end_from_angles(*np.radians([p, y]))) @ T_base_board
            if (gi, si) in turned:
                T = T @ np.diag([1.0, -1.0, -1.0, 1.0])
            stations.append({"pitch_deg": p, "yaw_deg": y, "board_pose": pose_json(T)})
        groups.append({"stations": stations})
    folder.mkdir()
    (folder / "dataset.json").write_text(json.dumps({
        "format": "mmv-dataset/1",
        "camera": {"image_size": [720, 576], "K": [[570, 0, 359.5], [0, 570, 287.5], [0, 0, 1]],
                   "dist": [0, 0, 0, 0, 0]},
        "board": {"inner_corners": [6, 6], "square_mm": 30.0},
        "platform": {"encoder_resolution_deg": 0.036},
        "groups": groups}))
    return folder


@pytest.mark.parametrize("dataset,method,message", [
    ({"turned": {(0, 2)}}, "park", "park returned a reflection (det -1): the stations' corner "
                                   "orders or poses disagree"),
    ({"identical": True}, "tsai", "tsai has no solution: the end does not turn"),
    ({"identical": True}, "bm", "bm: two consecutive motions turn about (nearly) the same "
                                "axis or not at all"),
])
def test_a_failing_solver_is_one_line_and_exit_2(tmp_path, dataset, method, message):
    folder = _board_pose_dataset(tmp_path / "ds", **dataset)
    out = tmp_path / "c.json"
    r = _run("calibrate", folder, "--method", method, "-o", out)
    assert r.exit_code == 2, r.output
    assert r.output.strip().splitlines() == [r.output.strip()]
    assert r.output.startswith(f"mmv: error: {message}")
    assert "Traceback" not in r.output and not out.exists()


def test_the_command_line_loads_no_computation_to_list_its_commands():
    """`mmv --help` and every command's parser load click and the command modules, not numpy,
    OpenCV or a format module: those load when a command runs."""
    code = ("import sys; import mmv.cli\n"
            "heavy = ('numpy', 'cv2', 'scipy', 'mmv.formats.dataset', 'mmv.session')\n"
            "print(sorted(m for m in sys.modules if m in heavy))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("typed,meant", [("mesure", "measure"), ("exprot", "export"),
                                         ("calibrat", "calibrate")])
def test_a_mistyped_command_is_told_the_one_it_may_mean(typed, meant):
    """Loaded or not: click suggests only the commands it has loaded. A fresh process, where
    no test has loaded them yet."""
    proc = subprocess.run([sys.executable, "-c", "from mmv.cli import main; main()", typed],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert f"No such command '{typed}'. Did you mean '{meant}'?" in proc.stderr


def test_intrinsics_that_few_views_determine_poorly_are_warned_of_before_the_hand_eye(tmp_path):
    simulate_session(SimConfig(groups=2, intrinsics_images=4, measure_triples=0, seed=3),
                     tmp_path)
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    del manifest["camera"]
    (tmp_path / "dataset.json").write_text(json.dumps(manifest))
    result = CliRunner().invoke(main, ["calibrate", str(tmp_path), "-o",
                                       str(tmp_path / "c.json")])
    assert result.exit_code == 0, result.output
    assert "mmv: warning: intrinsics: the intrinsics rest on 4 views" in result.output


def test_kinematics_needs_refine_and_pan_tilt_corners(tmp_path):
    r = _run("calibrate", DATA, "--method", "park", "--kinematics", "-o", tmp_path / "c.json")
    assert r.exit_code == 2 and "--kinematics fits the head with refine" in r.output


@pytest.fixture(scope="module")
def imperfect_head(tmp_path_factory):
    """A rendered session of a head whose pitch axis misses the yaw axis by 2 mm, 0.3 deg off
    square, its encoders 500 ppm off: refine with the ideal head refuses it."""
    root = tmp_path_factory.mktemp("head")
    config = SimConfig(axis_offset_mm=2.0, axis_skew_deg=0.3, encoder_scale_ppm=500.0, seed=0)
    simulate_session(config, root)
    return root, config


def test_kinematics_calibrates_a_head_that_the_ideal_head_cannot_explain(imperfect_head,
                                                                         tmp_path):
    root, config = imperfect_head
    refused = _run("calibrate", root, "-o", tmp_path / "ideal.json")
    assert refused.exit_code == 2
    assert "stand out against the noise model" in refused.output
    assert "the head itself" in refused.output
    r = _run("calibrate", root, "--kinematics", "-o", tmp_path / "head.json")
    assert r.exit_code == 0, r.output
    assert "refine with the ideal head refused" in r.output
    assert "by refine with the head's parameters" in r.output
    assert "they earned their place" in r.output
    cal = json.loads((tmp_path / "head.json").read_text())
    assert cal["kinematics"]["model_choice"]["head_chosen"] is True
    pitch = cal["kinematics"]["joints"][1]
    sigma = np.array(cal["hand_eye_sigma"]["translation_mm"])
    X = np.array(config.true_hand_eye())
    err = np.abs(np.array(cal["hand_eye"]["t_mm"]) - X[:3, 3])
    # Each within 4 sigma of the truth; the ideal head's refinement is off by 0.6 mm.
    assert np.all(err < 4 * sigma), (err, sigma)
    assert pitch["point_mm"][2] == pytest.approx(2.0, abs=4 * pitch["point_sigma_mm"])
    skew = np.degrees(np.arctan2(pitch["axis"][1], pitch["axis"][0]))
    assert skew == pytest.approx(0.3, abs=4 * pitch["axis_sigma_deg"])
    names = cal["kinematics"]["covariance"]["parameters"]
    assert names[:6] == ["X.rotation_x_deg", "X.rotation_y_deg", "X.rotation_z_deg",
                         "X.translation_x_mm", "X.translation_y_mm", "X.translation_z_mm"]
    assert "axis_offset_mm" in names
    # The measure views, which no fit used: the head brings them to the noise floor, the
    # ideal head's fit misses them by several times it.
    held = cal["kinematics"]["held_out"]
    assert held["views"] >= 2
    assert held["head_rms_px"] < 1.3 * held["floor_px"]
    assert held["ideal_rms_px"] > 2 * held["head_rms_px"]
    assert "held out: the" in r.output
    m = _run("measure", root, "--calibration", tmp_path / "head.json", "-o",
             tmp_path / "m.json")
    assert m.exit_code == 0, m.output
    # The points' sigma holds the head's parameters with X (kinematics.covariance): the
    # same file without that covariance gives X's part alone, and another sigma (here a
    # smaller one: X's errors and the head's, correlated, partly cancel in the views' poses).
    measured = json.loads((tmp_path / "m.json").read_text())
    triple = next(t for t in measured["triples"] if "uncertainty" in t)
    assert "hand-eye and head" in triple["uncertainty"]["sources"]
    del cal["kinematics"]["covariance"]
    (tmp_path / "x_only.json").write_text(json.dumps(cal))
    m = _run("measure", root, "--calibration", tmp_path / "x_only.json", "-o",
             tmp_path / "m2.json")
    assert m.exit_code == 0, m.output
    alone = next(t for t in json.loads((tmp_path / "m2.json").read_text())["triples"]
                 if "uncertainty" in t)
    assert "hand-eye" in alone["uncertainty"]["sources"]
    with_head = np.mean(triple["uncertainty"]["sigma_axes_mm"])
    assert abs(with_head / np.mean(alone["uncertainty"]["sigma_axes_mm"]) - 1) > 0.01


def test_a_datasets_own_chain_is_calibrated_through_with_kinematics(imperfect_head, tmp_path):
    # The same head, declared in platform.kinematics as its datasheet has it (the pitch axis
    # 2 mm off the yaw axis, +-0.5 mm; the skew and the scales unknown), read as pan and tilt
    # in joint order: refine, which models the ideal head, refuses the chain by name;
    # --kinematics fits X through it, and its parameters.
    import shutil

    src, config = imperfect_head
    root = tmp_path / "ds"
    shutil.copytree(src, root)
    raw = json.loads((root / "dataset.json").read_text())
    raw["platform"]["kinematics"] = {"joints": [
        {"name": "pan", "reading": "pan_deg", "axis": [0, 1, 0], "point_mm": [0, 0, 0]},
        {"name": "tilt", "reading": "tilt_deg", "axis": [1, 0, 0], "point_mm": [0, 0, 2.0],
         "tolerance": {"point_mm": 0.5}}]}
    for group in raw["groups"] + raw["measure"]:
        for st in group["stations"]:
            st["joints_deg"] = [st.pop("yaw_deg"), st.pop("pitch_deg")]
    (root / "dataset.json").write_text(json.dumps(raw))
    refused = _run("calibrate", root, "-o", tmp_path / "c.json")
    assert refused.exit_code == 2
    assert "platform.kinematics describes a chain other than the ideal" in refused.output
    r = _run("calibrate", root, "--kinematics", "-o", tmp_path / "c.json")
    assert r.exit_code == 0, r.output
    assert "through the dataset's chain" in r.output
    cal = json.loads((tmp_path / "c.json").read_text())
    kin = cal["kinematics"]
    assert kin["model_choice"]["head_chosen"] is True
    assert [j["name"] for j in kin["joints"]] == ["pan", "tilt"]
    tilt = kin["joints"][1]
    assert tilt["point_mm"][2] == pytest.approx(2.0, abs=4 * tilt["point_sigma_mm"])
    skew = np.degrees(np.arctan2(tilt["axis"][1], tilt["axis"][0]))
    assert skew == pytest.approx(0.3, abs=4 * tilt["axis_sigma_deg"])
    assert tilt["scale"] == pytest.approx(1.0005, abs=4 * tilt["scale_sigma"])
    assert any(f.startswith("pan.axis_u_deg: a gauge") for f in kin["fixed"])
    sigma = np.array(cal["hand_eye_sigma"]["translation_mm"])
    X = np.array(config.true_hand_eye())
    assert np.all(np.abs(np.array(cal["hand_eye"]["t_mm"]) - X[:3, 3]) < 4 * sigma)
    m = _run("measure", root, "--calibration", tmp_path / "c.json", "-o", tmp_path / "m.json")
    assert m.exit_code == 0, m.output
    park = _run("calibrate", root, "--method", "park", "-o", tmp_path / "p.json")
    assert park.exit_code == 0, park.output


def test_a_datasets_true_chain_is_kept_and_goes_with_x_into_the_file(imperfect_head,
                                                                     tmp_path):
    # The head declared as it truly is: its parameters do not earn their place, and X is
    # the nominal chain's fit; the file carries that chain (X belongs to it), which measure
    # and the URDF export then use.
    import shutil

    src, config = imperfect_head
    root = tmp_path / "ds"
    shutil.copytree(src, root)
    raw = json.loads((root / "dataset.json").read_text())
    skew = np.radians(0.3)
    raw["platform"]["kinematics"] = {"joints": [
        {"name": "yaw", "reading": "yaw_deg", "axis": [0, 1, 0], "point_mm": [0, 0, 0],
         "scale": 1.0005},
        {"name": "pitch", "reading": "pitch_deg", "axis": [np.cos(skew), np.sin(skew), 0],
         "point_mm": [0, 0, 2.0], "scale": 1.0005}]}
    (root / "dataset.json").write_text(json.dumps(raw))
    r = _run("calibrate", root, "--kinematics", "-o", tmp_path / "c.json")
    assert r.exit_code == 0, r.output
    cal = json.loads((tmp_path / "c.json").read_text())
    assert cal["kinematics"]["model_choice"]["head_chosen"] is False
    assert cal["kinematics"]["joints"][1]["point_mm"] == [0, 0, 2.0]
    X = np.array(config.true_hand_eye())
    sigma = np.array(cal["hand_eye_sigma"]["translation_mm"])
    assert np.all(np.abs(np.array(cal["hand_eye"]["t_mm"]) - X[:3, 3]) < 4 * sigma)
    urdf = _run("export", tmp_path / "c.json", "--format", "urdf", "-o", tmp_path / "h.urdf")
    assert urdf.exit_code == 0, urdf.output
    assert (tmp_path / "h.urdf").read_text().count('type="revolute"') == 2
    m = _run("measure", root, "--calibration", tmp_path / "c.json", "-o", tmp_path / "m.json")
    assert m.exit_code == 0, m.output


def test_kinematics_fits_the_head_to_board_poses_alone(tmp_path):
    # A head 2 mm off, 0.3 deg skewed, seen as board poses only (no images): the head fit's
    # residuals are the poses', and its X comes closer to the truth than park's.
    config = SimConfig(groups=12, poses_only=True, axis_offset_mm=2.0, axis_skew_deg=0.3,
                       encoder_scale_ppm=500.0, seed=0)
    simulate_session(config, tmp_path)
    plain = _run("calibrate", tmp_path, "-o", tmp_path / "park.json")
    assert plain.exit_code == 0, plain.output
    r = _run("calibrate", tmp_path, "--kinematics", "-o", tmp_path / "head.json")
    assert r.exit_code == 0, r.output
    assert "board pose noise estimated" in r.output
    cal = json.loads((tmp_path / "head.json").read_text())
    assert cal["kinematics"]["model_choice"]["head_chosen"] is True
    assert "corner_sigma_px" not in cal and len(cal["board_pose_sigma"]["rotation_deg"]) == 3
    skew = np.degrees(np.arctan2(*cal["kinematics"]["joints"][1]["axis"][1::-1]))
    assert skew == pytest.approx(0.3, abs=4 * cal["kinematics"]["joints"][1]["axis_sigma_deg"])
    X = np.array(config.true_hand_eye())
    park = json.loads((tmp_path / "park.json").read_text())
    err = [np.linalg.norm(np.array(c["hand_eye"]["t_mm"]) - X[:3, 3]) for c in (park, cal)]
    assert err[1] < err[0]
    # The file reads back, backlash and all (none below zero is written).
    compared = _run("compare", tmp_path / "head.json", tmp_path / "truth.json")
    assert compared.exit_code == 0, compared.output
