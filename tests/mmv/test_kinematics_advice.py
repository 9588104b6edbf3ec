"""What calibrate says --kinematics would change, when the ideal head does not explain the
stations (mmv.session.what_kinematics_changes)."""

import re

import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.session import what_kinematics_changes
from mmv.sim.synthetic import synthesize
from mmv.sim.world import SimConfig


def test_the_advice_says_how_far_the_heads_fit_moves_x_and_whether_it_earns_its_place():
    config = SimConfig(groups=10, measure_triples=0, corner_noise_px=0.05, seed=4,
                       axis_offset_mm=1.0, axis_skew_deg=0.2, encoder_scale_ppm=300.0)
    synthetic = synthesize(config, corners=True)
    session = synthetic.session(workers=1)
    ref = session.solve("refine").refinement
    text = what_kinematics_changes(session, ref)
    moved = re.search(r"moves X by ([0-9.]+) deg and ([0-9.]+) mm", text)
    assert moved is not None and "they earn their place" in text
    # The figures are the head fit's X against refine's; the truth confirms the turn: the
    # head fit's rotation is the nearer (its translation, at 0.6 m, is the less certain).
    fit = session.choose_head(ref).head
    assert float(moved.group(1)) == round(float(np.degrees(rotation_error_rad(
        fit.X[:3, :3], ref.X[:3, :3]))), 3)
    R = synthetic.scene.X[:3, :3]
    assert rotation_error_rad(fit.X[:3, :3], R) < rotation_error_rad(ref.X[:3, :3], R) / 2
    # Without a refinement there is nothing to compare: the plain advice.
    assert what_kinematics_changes(session, None) == ("--kinematics fits the head's "
                                                      "parameters with X")
