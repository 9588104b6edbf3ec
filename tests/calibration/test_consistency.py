"""The motion check names each plausible mistake from its trace in the motions (issue 24)."""

import numpy as np
import pytest

from mmv.calibration.consistency import (
    diagnose_motions,
    diagnose_pan_tilt_hand_eye,
    motion_agreement,
)
from mmv.calibration.geometry import (
    T_base_end_from_angles,
    homogeneous,
    invert,
    matrix_from_rotvec,
)

X = homogeneous(matrix_from_rotvec([0.02, -0.01, 0.03]), [-36.0, -59.0, 30.0])
TOLERANCES = (0.5, 4.0)  # deg, mm: what mmv.pipeline.motion_tolerances gives an arm at 0.4 m


def _arm(n=12, seed=0):
    """End poses over a hemisphere above a board 400 mm below, and the board as seen."""
    rng = np.random.default_rng(seed)
    T_base_board = homogeneous(matrix_from_rotvec([np.pi, 0, 0]), [500.0, 0.0, 0.0])
    ends = []
    for _ in range(n):
        tilt = rng.uniform(-0.5, 0.5, 2)
        R = matrix_from_rotvec([np.pi + tilt[0], tilt[1], rng.uniform(-np.pi, np.pi)])
        T_base_cam = homogeneous(R, [500.0, 0.0, 0.0] + rng.uniform(-80, 80, 3) +
                                 [0.0, 0.0, 400.0])
        ends.append(T_base_cam @ invert(X))
    boards = [invert(X) @ invert(T) @ T_base_board for T in ends]
    return ends, [[B] for B in boards]


def _scaled_translation(T, k):
    out = T.copy()
    out[:3, 3] *= k
    return out


def test_consistent_motions_say_nothing():
    ends, cands = _arm()
    assert motion_agreement(ends, cands, *TOLERANCES).share == 1.0
    assert diagnose_motions(ends, cands, *TOLERANCES) == []


@pytest.mark.parametrize("k,words", [(1e3, "--units mm"), (1e-3, "--units m")])
def test_poses_in_the_wrong_unit_are_named(k, words):
    ends, cands = _arm()
    (finding,) = diagnose_motions([_scaled_translation(T, k) for T in ends], cands, *TOLERANCES)
    assert words in finding


@pytest.mark.parametrize("k,words", [(1.1, "10% off"), (0.9, "10% off"), (10.0, "10x off")])
def test_a_square_size_off_scales_the_camera_and_is_named(k, words):
    ends, cands = _arm()
    scaled = [[_scaled_translation(C[0], k)] for C in cands]
    (finding,) = diagnose_motions(ends, scaled, *TOLERANCES)
    assert words in finding and "--square-mm" in finding


def test_transposed_rotations_are_named():
    ends, cands = _arm()
    transposed = [homogeneous(T[:3, :3].T, T[:3, 3]) for T in ends]
    (finding,) = diagnose_motions(transposed, cands, *TOLERANCES)
    assert "transposed" in finding


def test_inverted_poses_keep_every_motion_invariant():
    # T_i inv(T_j) is a conjugate of inv(inv(T_i) T_j): the same angle and pitch, so the
    # motion check cannot see this mistake (the solve's board check must).
    ends, cands = _arm()
    assert motion_agreement([invert(T) for T in ends], cands, *TOLERANCES).share == 1.0


def test_mispaired_images_are_not_given_a_wrong_cause():
    ends, cands = _arm()
    shuffled = cands[3:] + cands[:3]
    (finding,) = diagnose_motions(ends, shuffled, *TOLERANCES)
    assert "paired with its own pose" in finding and "intrinsics" in finding


def test_a_symmetric_boards_other_orders_do_not_count_against_the_motions():
    ends, cands = _arm()
    turn = homogeneous(matrix_from_rotvec([0, 0, np.pi]), [125.0, 100.0, 0.0])
    both = [[C[0] @ turn, C[0]] if i % 2 else [C[0], C[0] @ turn] for i, C in enumerate(cands)]
    assert diagnose_motions(ends, both, *TOLERANCES) == []


def test_pan_tilt_motions_have_no_pitch_so_no_scale():
    T_base_board = homogeneous(np.eye(3), [0.0, 0.0, 600.0])
    ends = [T_base_end_from_angles(*np.radians([p, y])) for p in (-10, 0, 10) for y in (-10, 10)]
    cands = [[_scaled_translation(invert(X) @ invert(T) @ T_base_board, 1.1)] for T in ends]
    m = motion_agreement(ends, cands, *TOLERANCES)
    assert m.scale is None
    assert diagnose_motions(ends, cands, *TOLERANCES) == []


def test_a_camera_looking_backwards_points_at_the_encoder_signs():
    assert diagnose_pan_tilt_hand_eye(X) == []
    flipped = homogeneous(matrix_from_rotvec([0, np.pi, 0]), [0, 0, 0]) @ X
    (finding,) = diagnose_pan_tilt_hand_eye(flipped)
    assert "encoder" in finding and "backwards" in finding


def test_a_unit_error_beside_a_square_error_still_gets_the_right_unit():
    # The correction alone does not restore the motions (the square is 10% off too), so the
    # pitch scale speaks: the robot's pitches 1000x long are poses in mm read as metres.
    ends, cands = _arm()
    (finding,) = diagnose_motions([_scaled_translation(T, 1e3) for T in ends],
                                  [[_scaled_translation(C[0], 1.1)] for C in cands], *TOLERANCES)
    assert "--units mm" in finding


def test_eye_to_hand_readings_are_corrected_before_they_are_inverted():
    # Eye-to-hand the view pose is inv(T_base_end): a transposed R in the file is undone on
    # the reading, then inverted again.
    ends, cands = _arm()
    readings = [invert(T) for T in ends]  # these views are the inverses of the readings
    transposed = [homogeneous(T[:3, :3].T, T[:3, 3]) for T in readings]
    (finding,) = diagnose_motions([invert(T) for T in transposed], cands, *TOLERANCES,
                                  inverted_readings=True)
    assert "transposed" in finding


def test_a_negative_scale_is_not_read_as_a_square_size():
    from mmv.calibration.consistency import MotionAgreement, _scale_finding

    (finding,) = _scale_finding(MotionAgreement(20, 20, 20, -0.05, 0.001, 20))
    assert "--square-mm" not in finding and "paired" in finding


@pytest.mark.parametrize("head,flagged", [
    ({}, False),
    ({"axis_offset_mm": 2.0, "axis_skew_deg": 0.3, "encoder_scale_ppm": 500.0}, True),
    ({"backlash_deg": 0.05}, True),
])
def test_refine_says_when_the_ideal_head_does_not_explain_the_stations(head, flagged):
    # Corner sessions of 20 groups, 0.05 px corner noise: a head whose pitch axis misses the
    # yaw axis by 2 mm and is 0.3 deg off square, or whose gears have 0.05 deg of backlash,
    # leaves joint corrections four times what the encoders allow; an ideal one, below one.
    from mmv.calibration.consistency import joint_misfit_finding
    from mmv.sim.synthetic import synthesize
    from mmv.sim.world import SimConfig

    for seed in (0, 1):
        config = SimConfig(groups=20, measure_triples=0, corner_noise_px=0.05, seed=seed, **head)
        result = synthesize(config, corners=True).session(workers=1).solve("refine")
        misfit = result.refinement.joint_misfit
        assert misfit is not None and misfit.dof > 20
        finding = joint_misfit_finding(misfit)
        assert (finding is not None) == flagged, misfit
        if flagged:
            assert misfit.ratio > 2.5 and "ideal pan/tilt head does not explain" in finding
        else:
            assert misfit.ratio < 1.2


def test_end_pose_stations_have_no_joint_misfit():
    from mmv.sim.synthetic import synthesize
    from mmv.sim.world import SimConfig

    config = SimConfig(arm=True, groups=4, measure_triples=0, seed=3)
    assert synthesize(config, corners=True).session(workers=1).solve("refine") \
        .refinement.joint_misfit is None
