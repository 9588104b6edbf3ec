"""The head-calibration benchmark: one session of a row gives every figure the table prints."""

import json

import numpy as np

from mmv.eval.bench_kinematics import HEADS, main, session_row


def test_an_imperfect_heads_session_is_calibrated_bounded_held_out_and_measured():
    head = HEADS[2]  # 2 mm, 0.3 deg, 500 ppm
    r = session_row((head, 600.0, 0, 8, 0.05, 0.01))
    assert r["head_chosen"]
    # The ideal head's refinement is off by several times what the head's fit is, which is
    # of the order of its bound.
    assert r["ideal"][0] > 2 * r["chosen"][0]
    assert r["chosen"][0] < 3 * r["crb"][0] and r["chosen"][1] < 3 * r["crb"][1]
    assert {"axis_offset_mm", "axis_skew_deg"} <= set(r["z"])
    assert all(abs(z) < 4 for z in r["z"].values())
    # Held out: the head brings the measure views to the floor, and measures at 1 m better.
    assert r["held_out_chosen_px"] < 1.3 * r["held_out_floor_px"]
    assert r["held_out_chosen_px"] < r["held_out_ideal_px"]
    assert r["measure_chosen_mm"] < r["measure_ideal_mm"]


def test_the_table_comes_as_json_with_a_row_per_head_and_distance(capsys):
    assert main(["--sessions", "1", "--groups", "6", "--quick", "--workers", "1",
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["head"], r["distance_mm"]) for r in rows] == [(HEADS[0][0], 600.0),
                                                            (HEADS[2][0], 600.0)]
    assert rows[0]["measure_over_ideal_head"] == 1.0
    assert all(np.isfinite(r["chosen_over_crb"][1]) for r in rows)
