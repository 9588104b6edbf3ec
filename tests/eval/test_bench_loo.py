import numpy as np
import pytest

from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.eval import bench_loo


def _session(scale: float, sigma: float) -> dict:
    return {"loo_px": dict.fromkeys(METHODS, 0.5 * scale),
            "errors": {m: (0.02 * scale, 0.2 * scale) for m in METHODS} | {"cm": "failed"},
            "refine_sigma": [sigma] * 6, "refine_delta": [scale, -scale] * 3}


def test_summary_takes_medians_and_the_sigma_ratio():
    real = {"loo_px": dict.fromkeys(METHODS, 1.25) | {"refine": 1.0},
            "refine_sigma_over_jackknife": {"rotation": 0.9, "translation": 1.1},
            "robot_noise": {"rotation_deg": 0.02, "translation_mm": 0.1}}
    summary = bench_loo.summarise(real, [_session(1.0, 2.0), _session(3.0, 2.0)])
    rows = {r["method"]: r for r in summary["rows"]}
    assert rows["park"]["sim_loo_px"] == 1.0 and rows["park"]["real_loo_px"] == 1.25
    assert rows["park"]["sim_rot_deg"] == np.median([0.02, 0.06])
    assert rows["park"]["sim_trans_rms_mm"] == pytest.approx(np.sqrt((0.2**2 + 0.6**2) / 2))
    assert rows["cm"]["sim_failed"] == 2 and np.isnan(rows["cm"]["sim_rot_deg"])
    # Predicted 2 against actual errors of RMS sqrt(5): the ratio says 0.89.
    assert summary["refine_sigma_over_error"]["rotation"] == 2 / np.sqrt(5)
    table = bench_loo.format_table(summary)
    assert "refine, simulated: predicted sigma / actual error" in table and "park" in table
    assert "leave-one-out spread (jackknife): rotation 0.90, translation 1.10" in table
    # Refine alone predicts the real set best: starred in that column only once.
    refine_line = next(line for line in table.splitlines() if line.startswith("refine "))
    assert "1.00*" in refine_line and table.count("*") >= 2


def test_a_better_median_elsewhere_gets_a_paired_line():
    sessions = []
    for refine, park in [(0.03, 0.02), (0.01, 0.02), (0.04, 0.025), (0.02, 0.03), (0.05, 0.01)]:
        s = _session(2.0, 2.0)  # every other method at 0.04 deg, 0.4 mm
        s["errors"] = dict(s["errors"], refine=(refine, 0.1), park=(park, 0.3))
        sessions.append(s)
    summary = bench_loo.summarise(None, sessions)
    # Park's median rotation (0.02) beats refine's (0.03); in translation refine is best.
    (paired,) = summary["paired"]
    assert paired["rival"] == "park" and paired["column"] == "sim_rot_deg"
    assert paired["sessions"] == 5 and paired["refine_closer"] == 2
    assert paired["median_difference"] == pytest.approx(0.01)
    lo, hi = paired["interval"]
    assert -0.01 - 1e-12 <= lo <= 0.01 <= hi <= 0.04 + 1e-12
    assert "refine is closer than park in 2 of 5 sessions" in bench_loo.format_table(summary)
    # Where refine has the best medians, no line.
    assert bench_loo.summarise(None, [_session(1.0, 2.0)])["paired"] == []


def test_no_paired_line_without_a_session_both_solved():
    a, b = _session(2.0, 2.0), _session(2.0, 2.0)
    a["errors"] = dict(a["errors"], refine=(0.03, 0.1), park="failed")
    b["errors"] = dict(b["errors"], refine="failed", park=(0.01, 0.3))
    assert bench_loo.summarise(None, [a, b])["paired"] == []
