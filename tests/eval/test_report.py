"""The report page: its sections in order, self-contained, and the numbers it must show."""

import json
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.errors import InputError
from mmv.eval import pdf
from mmv.eval.report import build_report, collect_report
from mmv.eval.report_page import SECTION_TITLES, render_report
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


def test_sections_in_the_issues_order(demo_report):
    found = re.findall(r"<h2>(\d)\. ([A-Za-z]+)</h2>", demo_report)
    assert found == [(str(i + 1), t) for i, t in enumerate(SECTION_TITLES)]


def test_page_is_self_contained(demo_report):
    # Nothing that would make a browser fetch: no URLs, no linked styles, scripts, fonts or
    # images; the figures are inline SVG, each one well-formed XML. The SVG namespace on each
    # figure's root is a name that nothing fetches, so it alone may look like a URL.
    namespace = ' xmlns="http://www.w3.org/2000/svg"'
    assert not re.search(r"https?:|file:|//[a-z]|<link|<script|<img|@import|url\(",
                         demo_report.replace(namespace, ""), re.IGNORECASE)
    figures = re.findall(r"<svg .*?</svg>", demo_report, re.DOTALL)
    assert len(figures) == 6 == demo_report.count(namespace)
    for f in figures:
        ET.fromstring(f)
    hrefs = re.findall(r'href="([^"]*)"', demo_report)
    assert all(h.startswith("#") for h in hrefs)
    assert "@media print" in demo_report


def test_tables_of_the_paper_and_every_method(demo_report):
    from mmv.calibration.methods import METHOD_NAMES as METHODS

    for head in ("theta_A1", "theta_B2", "interval 1", "M_max", "M_mean", "D_max", "D_mean",
                 "roll/pitch/yaw"):
        assert head in demo_report
    for method in METHODS:
        assert f"<td class=\"l\">{method}" in demo_report
    assert "vs truth: rot (deg)" in demo_report and "vs truth RMS" in demo_report


def test_refine_gives_its_sigma_and_the_others_none(rendered_session):
    data = collect_report(rendered_session, methods=["refine", "bm"])
    assert data.chosen.method == "refine"
    assert data.chosen.sigma_rotation_deg.shape == (3,)
    assert data.chosen.sigma_translation_mm.shape == (3,)
    bm = data.outcomes[1]
    assert bm.ok and bm.sigma_rotation_deg is None and bm.sigma_translation_mm is None


def test_no_truth_no_truth_errors(rendered_session, tmp_path):
    copy = tmp_path / "s"
    shutil.copytree(rendered_session, copy)
    (copy / "truth.json").unlink()
    page = build_report(copy, methods=["bm", "lm"])
    assert "vs truth" not in page and "No <code>truth.json</code>" in page


def test_truth_errors_match_compare(poses_session):
    from mmv.calibration.geometry import rotation_error_rad
    from mmv.formats.records import pose_from_json

    data = collect_report(poses_session, methods=["lm"])
    X_true = pose_from_json(json.loads((poses_session / "truth.json").read_text())["hand_eye"])
    assert data.X_true is not None and abs(data.X_true - X_true).max() == 0
    err = rotation_error_rad(data.chosen.X[:3, :3], X_true[:3, :3])
    assert f"{err * 180 / 3.141592653589793:.4f}" in render_report(data)


def test_far_board_advice_names_the_distance(tmp_path):
    far = tmp_path / "far"
    simulate_session(SimConfig(groups=3, poses_only=True, measure_triples=0, distance_mm=1200,
                               alpha_deg=5, beta_deg=5, seed=3), far)
    data = collect_report(far, methods=["lm"])
    by_topic = {a.topic: a for a in data.advice}
    board = by_topic["Board distance"]
    assert board.level in ("warn", "bad")
    assert "1.20 m" in board.text and "Move the board closer" in board.text
    motions = by_topic["Motion angles"]
    # alpha 5 deg is 139 counts of 0.036 deg; the readings move it by a count or so.
    turn = float(re.search(r"turns (\d+\.\d+) deg", motions.text).group(1))
    assert motions.level == "warn" and abs(turn - 5.0) < 0.1
    assert "as large as the image allows" in motions.text


def test_near_board_no_distance_warning(poses_session):
    data = collect_report(poses_session, methods=["lm"])
    assert {a.topic: a.level for a in data.advice}["Board distance"] == "ok"


def test_residuals_are_small_for_a_good_x(rendered_session):
    data = collect_report(rendered_session, methods=["park"])
    assert len(data.residuals) == 9
    # Corner noise of the renderer (~0.05 px) plus the encoders' quantisation: well under 1 px.
    RESIDUAL_TOLERANCE_PX = 0.5
    assert max(r.rms_px for r in data.residuals) < RESIDUAL_TOLERANCE_PX


def test_unknown_method_is_refused(poses_session):
    with pytest.raises(InputError, match="--methods: unknown method.*nope"):
        collect_report(poses_session, methods=["lm", "nope"])


def test_calibration_file_is_the_chosen_result(poses_session, tmp_path):
    cal = tmp_path / "cal.json"
    r = CliRunner().invoke(main, ["calibrate", str(poses_session), "-o", str(cal),
                                  "--method", "lm"])
    assert r.exit_code == 0, r.output
    data = collect_report(poses_session, cal, methods=["bm", "park"])
    assert data.chosen.method == "lm (file)"
    assert [o.method for o in data.outcomes] == ["lm (file)", "bm", "park"]


def test_cli_report_writes_the_page(poses_session, tmp_path):
    out = tmp_path / "r" / "report.html"
    r = CliRunner().invoke(main, ["report", str(poses_session), "-o", str(out),
                                  "--methods", "lm,park"])
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("<!DOCTYPE html>") and f"wrote {out}" in r.output


def test_cli_pdf_without_chromium_is_one_clear_line(poses_session, tmp_path, monkeypatch):
    monkeypatch.setattr(pdf, "find_chromium", lambda: None)
    r = CliRunner().invoke(main, ["report", str(poses_session), "-o", str(tmp_path / "r.html"),
                                  "--methods", "lm", "--pdf", str(tmp_path / "r.pdf")])
    assert r.exit_code == 2
    assert "Chromium was not found" in r.output and "apt-get install chromium" in r.output
    # Both or neither: the page is not written when its PDF cannot be.
    assert not (tmp_path / "r.html").exists() and not (tmp_path / "r.pdf").exists()


def test_cli_bad_dataset_exit_2(tmp_path):
    r = CliRunner().invoke(main, ["report", str(tmp_path / "none"), "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "dataset folder not found" in r.output


def test_mmv_report_subprocess(poses_session, tmp_path):
    mmv = Path(sys.executable).with_name("mmv")
    out = tmp_path / "report.html"
    r = subprocess.run([str(mmv), "report", str(poses_session), "-o", str(out), "--methods",
                        "bm,lm"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "<h2>6. Advice</h2>" in out.read_text()


ARM = Path(__file__).resolve().parents[2] / "data" / "regression_arm"


def test_an_arm_report_shows_each_methods_held_out_prediction():
    data = collect_report(ARM, methods=["refine", "park"])
    assert set(data.leave_one_out) == {"refine", "park"}
    assert all(len(loo.stations) == 12 for loo in data.leave_one_out.values())
    page = build_report(ARM, methods=["refine", "park"])
    assert "held-out (px)" in page and "Leave-one-station-out prediction" in page
    refine = data.leave_one_out["refine"]
    assert f"{refine.rms_px:.3f}" in page


def test_a_pan_tilt_report_has_no_held_out_columns(demo_report):
    assert "held-out (px)" not in demo_report


REGRESSION = Path(__file__).resolve().parents[2] / "data" / "regression"


def test_a_refine_files_sigma_is_shown(tmp_path):
    # calibration.json keeps refine's 1 sigma under hand_eye_sigma
    # (mmv.formats.calibration_file); the report once looked for it elsewhere and called it
    # "not known".
    cal = REGRESSION / "reference" / "refine.json"
    sigma = json.loads(cal.read_text())["hand_eye_sigma"]
    data = collect_report(REGRESSION, cal, methods=["bm"])
    assert data.chosen.method == "refine (file)"
    assert np.array_equal(data.chosen.sigma_rotation_deg, sigma["rotation_deg"])
    assert np.array_equal(data.chosen.sigma_translation_mm, sigma["translation_mm"])
    page = render_report(data)
    assert "not known" not in page and f"{sigma['rotation_deg'][0]:.4f}" in page
    # That sigma is of the rotation vector, not of roll/pitch/yaw, and the page says so.
    assert "rotation vector w (R = Exp(w) R_hat, w in X&#39;s parent frame)" in page
    assert " (per axis, deg)" in page
    assert "roll/pitch/yaw (URDF fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll)), deg" in page


def test_the_report_draws_without_matplotlib():
    # Its figures are SVG strings: nothing imports a plotting library (0.66 s).
    code = ("import sys; from mmv.eval.report import build_report; "
            f"build_report({str(REGRESSION)!r}, methods=['bm']); "
            "print(sorted(m for m in sys.modules if m.startswith('matplotlib')))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    assert out.strip() == "[]"


def test_a_calibration_files_result_is_the_chosen_row(tmp_path):
    page = build_report(REGRESSION, REGRESSION / "reference" / "refine.json", methods=["bm"])
    assert page.count(" (chosen)") == 1 and "refine (file) (chosen)" in page


def test_a_truth_with_hand_eye_only_is_read_as_the_contract_promises(poses_session, tmp_path):
    # docs/formats.md: truth.json "holds at least hand_eye"; no format string is promised.
    copy = tmp_path / "s"
    shutil.copytree(poses_session, copy)
    full = json.loads((copy / "truth.json").read_text())
    (copy / "truth.json").write_text(json.dumps({"hand_eye": full["hand_eye"]}))
    data = collect_report(copy, methods=["lm"])
    expected = collect_report(poses_session, methods=["lm"]).X_true
    assert data.X_true is not None and np.abs(data.X_true - expected).max() < 1e-12
    assert data.warnings == ()


@pytest.mark.parametrize("truth", ['{"hand_eye": {"R": [[1, 0], [0, 1]], "t_mm": [0, 0, 0]}}',
                                   '{"format": "mmv-truth/9", "hand_eye": {}}', "not json"])
def test_a_truth_that_cannot_be_read_is_left_out_with_a_warning(poses_session, tmp_path,
                                                                truth):
    copy = tmp_path / "s"
    shutil.copytree(poses_session, copy)
    (copy / "truth.json").write_text(truth)
    out = tmp_path / "r.html"
    r = CliRunner().invoke(main, ["report", str(copy), "-o", str(out), "--methods", "lm"])
    assert r.exit_code == 0, r.output
    assert "mmv: warning:" in r.output and "truth.json" in r.output
    assert "the report leaves the truth out" in r.output
    page = out.read_text()
    assert "Left out." in page and "vs truth" not in page


def test_each_motion_is_screened_as_the_groups_are(rendered_session):
    from mmv.calibration.handeye import screen_group
    from mmv.eval.report import check_motions
    from mmv.session import Session

    session = Session.open(rendered_session)
    motions = check_motions(session.observations, session.dataset.precision_deg)
    verdicts = [screen_group(g) for g in session.groups]
    assert [(m.group, m.stations) for m in motions] == \
        [(v.index, (k, k + 1)) for v in verdicts for k in range(len(v.theta_A_deg))]
    for v in verdicts:
        mine = [m for m in motions if m.group == v.index]
        assert np.allclose([m.theta_A_deg for m in mine], v.theta_A_deg, rtol=0, atol=1e-9)
        assert np.allclose([m.theta_B_deg for m in mine], v.theta_B_deg, rtol=0, atol=1e-9)
        assert np.allclose([m.interval_deg for m in mine], v.interval_deg, rtol=0, atol=1e-9)
        assert all(m.inside for m in mine) == v.kept


def test_an_arm_groups_motions_outlive_a_refused_view():
    # The group of a refused view has no camera poses as a group; its other motions keep
    # their camera angles, and the two beside the refused view say why they have none.
    import dataclasses

    from mmv.eval.report import check_motions
    from mmv.session import Session

    session = Session.open(ARM, workers=1)
    obs = [list(g) for g in session.observations]
    obs[1][1] = dataclasses.replace(obs[1][1], T_cam_board=None, q_px=None,
                                    failure="board not found")
    motions = check_motions(tuple(map(tuple, obs)), session.dataset.precision_deg)
    g1 = [m for m in motions if m.group == 1]
    assert [m.missing for m in g1] == ["station 1: board not found"] * 2
    assert all(np.isnan(m.theta_B_deg) and not m.inside for m in g1)
    others = [m for m in motions if m.group != 1]
    assert len(others) == 6 and all(np.isfinite(m.theta_B_deg) for m in others)


def test_an_arm_report_fits_its_tables_to_the_page_and_says_arm_words():
    page = build_report(ARM, methods=["park", "bm"])
    screening = page[page.index('<section id="screening">'):page.index('<section id="methods">')]
    # A row per motion and a short one per group, not a column per angle.
    assert "theta_A1" not in screening and "theta_B - theta_A" in screening
    assert screening.count("<tr>") == 1 + 8 + 1 + 4
    advice = page[page.index('<section id="advice">'):]
    for word in ("encoder", "pitch and yaw", "more groups", "the paper captures"):
        assert word not in advice
    assert "<b>Stations.</b>" in advice and "predicted from end poses and X" in page
    # Leave-one-out: a row per station, a column per method.
    assert '<th class="l">station</th><th>park</th><th>bm</th>' in page


def test_a_calibrated_head_is_shown_and_its_views_go_through_it(tmp_path):
    data = Path(__file__).resolve().parents[2] / "data" / "regression"
    raw = json.loads((data / "reference" / "refine.json").read_text())
    names = ["X.rotation_x_deg", "X.rotation_y_deg", "X.rotation_z_deg", "X.translation_x_mm",
             "X.translation_y_mm", "X.translation_z_mm", "axis_offset_mm"]
    cov = np.diag([1e-4] * 3 + [0.01] * 3 + [0.04])
    cov[5, 6] = cov[6, 5] = 0.9 * np.sqrt(0.01 * 0.04)
    raw["kinematics"] = {
        "joints": [
            {"name": "yaw", "reading": "yaw_deg", "axis": [0, 1, 0], "point_mm": [0, 0, 0],
             "scale": 1.0, "zero_offset_deg": 0.0, "backlash_deg": 0.0},
            {"name": "pitch", "reading": "pitch_deg", "axis": [1, 0, 0],
             "point_mm": [0, 0, 20.0], "scale": 1.0, "zero_offset_deg": 0.0,
             "backlash_deg": 0.0, "point_sigma_mm": 0.2}],
        "estimated": ["axis_offset_mm"], "fixed": ["both encoder zeros (gauges)"],
        "model_choice": {"statistic": 40.0, "dof": 1, "p": 2.5e-10, "head_chosen": True},
        "covariance": {"parameters": names, "matrix": cov.tolist()},
        "held_out": {"views": 3, "ideal_rms_px": 0.6, "head_rms_px": 0.17, "floor_px": 0.16}}
    path = tmp_path / "head.json"
    path.write_text(json.dumps(raw))
    with_head = collect_report(data, path, ["park"], detector="sb", workers=1)
    without = collect_report(data, data / "reference" / "refine.json", ["park"],
                             detector="sb", workers=1)
    page = render_report(with_head)
    assert "<h3>Head kinematics</h3>" in page and "<h3>Head kinematics</h3>" not in \
        render_report(without)
    assert "X.translation_z_mm with axis_offset_mm: +0.90" in page
    assert "predicted to 0.600 px RMS by the ideal head" in page
    # A pitch axis 20 mm off the yaw axis that the data never had: the file's X seen through
    # that head predicts its stations far worse than through the ideal one.
    worse = np.median([r.rms_px for r in with_head.residuals])
    ideal = np.median([r.rms_px for r in without.residuals])
    assert worse > 10 * ideal


def test_a_scene_report_shows_the_cloud_its_sigma_and_the_matches(tmp_path):
    root = tmp_path / "scene"
    config = SimConfig(groups=2, measure_triples=1, scene="planes", scene_distance_mm=900.0,
                       seed=6)
    truth = simulate_session(config, root)
    X = np.array(config.true_hand_eye())
    cal = tmp_path / "true.json"
    cal.write_text(json.dumps({"format": "mmv-calibration/1", "method": "truth",
                               "hand_eye": {"R": X[:3, :3].tolist(),
                                            "t_mm": X[:3, 3].tolist()},
                               "camera": truth["camera"], "groups": []}))
    data = collect_report(root, cal, ["park"], workers=1, scene=True)
    (sp,) = data.scenes
    assert len(sp.xyz_mm) > 300
    page = render_report(data)
    assert "<h3>Scene</h3>" in page
    for title in ("as the first view saw them", "from above", "Depth sigma against depth"):
        assert title in page
    figures = re.findall(r"<svg .*?</svg>", page, re.DOTALL)
    for f in figures:
        ET.fromstring(f)
    # Without --scene the page has no scene section, and a dataset without measure groups
    # is refused by name.
    assert "<h3>Scene</h3>" not in render_report(collect_report(root, cal, ["park"],
                                                                workers=1))
    bare = tmp_path / "bare"
    shutil.copytree(Path(__file__).resolve().parents[2] / "data" / "regression", bare)
    raw = json.loads((bare / "dataset.json").read_text())
    del raw["measure"]
    (bare / "dataset.json").write_text(json.dumps(raw))
    with pytest.raises(InputError, match="--scene measures the measure groups"):
        collect_report(bare, None, ["park"], workers=1, scene=True)
