"""The general chain benchmark: one session of a row gives every figure the table prints."""

import json

import numpy as np

from mmv.eval.bench_chain import CHAINS, main, session_row


def test_a_chain_of_three_joints_is_identified_fitted_and_bounded():
    r = session_row((1, 0, 30, 0.05, 25.0))  # yaw, pitch, roll
    assert (r["identified"], r["parameters"], r["gauges"]) == (9, 21, 9)
    assert r["chosen_head"]
    # The nominal chain's X is off by several times what the fitted chain's is, which is of
    # the order of its bound.
    assert r["nominal"][1] > 3 * r["chosen"][1]
    assert r["chosen"][0] < 3 * r["crb"][0] and r["chosen"][1] < 3 * r["crb"][1]
    assert len(r["z"]) >= 6 and all(abs(z) < 4 for z in r["z"].values())


def test_the_table_comes_as_json_with_a_row_per_chain(capsys):
    assert main(["--sessions", "1", "--stations", "24", "--chains", "0", "2", "--workers",
                 "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["chain"] for r in rows] == [CHAINS[0][0], CHAINS[2][0]]
    assert all(np.isfinite(r["chosen_over_crb"][1]) for r in rows)
    assert rows[1]["identified"] == 6  # both scales, both backlashes, the tilt axis's two
