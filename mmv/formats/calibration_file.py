"""The calibration file ``calibration.json`` (``mmv-calibration/1``), written and read back
exactly as docs/formats.md names its fields, and a calibration beside a reference X.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import INPUT_TOLERANCE, rigid_defect
from mmv.calibration.geometry import (
    homogeneous,
    matrix_from_quaternion_xyzw,
    quaternion_xyzw,
    rotation_error_rad,
)
from mmv.calibration.kinematics import Chain, tangents
from mmv.errors import InputError
from mmv.formats.dataset import (
    check_format,
    dataset_sha256,
    is_ideal_head,
    parse_camera,
    parse_chain,
)
from mmv.formats.fields import FieldReader, numbers_only
from mmv.formats.files import read_json
from mmv.formats.limits import REPEATED_ROTATION_DEG, REPEATED_TRANSLATION_MM
from mmv.formats.records import camera_json, pose_json
from mmv.formats.setups import SETUPS, hand_eye_frames
from mmv.pipeline import rejected_views

Array = NDArray[np.float64]

CALIBRATION_FORMAT = "mmv-calibration/1"


def hand_eye_json(X: Array, setup: str) -> dict:
    """calibration.json's ``hand_eye`` of X (4, 4): ``R``, ``t_mm``, and the additions of
    docs/formats.md ("Calibration file additions"): ``q_xyzw`` (Hamilton, w >= 0), ``t_m`` and the
    frames X maps between, ``parent`` and ``child`` (``T_parent_child``)."""
    parent, child = hand_eye_frames(setup)
    return {**pose_json(X), "q_xyzw": [float(v) for v in quaternion_xyzw(X[:3, :3])],
            "t_m": [float(v) / 1000.0 for v in X[:3, 3]], "parent": parent, "child": child}


def dataset_record(dataset) -> dict:
    """calibration.json's ``dataset``: the folder it was made from and its dataset.json's
    SHA-256, by which ``mmv measure`` knows the file's board pose is this dataset's."""
    return {"path": str(dataset.root), "sha256": dataset_sha256(dataset)}


def calibration_json(run, notes: Sequence[str] = (), setup: str = "eye_in_hand",
                     dataset=None) -> dict:
    """The ``mmv-calibration/1`` record of a :class:`mmv.pipeline.CalibrationRun`.

    ``notes``: what reading the dataset changed (``Dataset.notes``), kept as a ``"notes"`` list;
    ``dataset``: the dataset it was made from, recorded as ``dataset`` (:func:`dataset_record`);
    ``setup``: the dataset's, which names X's frames (``hand_eye.parent``, ``hand_eye.child``).
    """
    res = run.result
    groups = []
    for v in res.verdicts:
        entry = {"index": v.index, "kept": bool(v.kept),
                 "theta_A_deg": list(v.theta_A_deg),
                 "theta_B_deg": None if v.theta_B_deg is None else list(v.theta_B_deg),
                 "interval_deg": [list(i) for i in v.interval_deg],
                 "used": v.index in res.used_groups,
                 "reason": v.reason}
        obs = run.observations[v.index]
        entry["stations"] = [
            {"pnp_rms_px": o.pnp_rms_px, "board_found": o.T_cam_board is not None,
             **({"failure": o.failure} if o.failure else {}),
             **({"detector": o.detector, "n_corners": len(o.ids)} if o.ids is not None
                else {})}
            for o in obs
        ]
        groups.append(entry)
    out = {
        "format": CALIBRATION_FORMAT,
        "method": res.method,
        "hand_eye": hand_eye_json(res.X, setup),
        "setup": setup,
        "camera": None if run.camera is None else camera_json(run.camera),
        "groups": groups,
        "used_groups": list(res.used_groups),
        "rejected_views": [{"where": v.where, "image": v.image, "reason": v.reason}
                           for v in rejected_views(run.observations)],
        "timings_s": {k: round(v, 6) for k, v in run.timings.steps.items()},
        "notes": list(run.notes) + list(notes),
    }
    if dataset is not None:
        out["dataset"] = dataset_record(dataset)
    findings = getattr(run, "findings", ())
    if findings:
        # What the motions say is wrong with the inputs (mmv.calibration.consistency).
        out["warnings"] = list(findings)
    if run.intrinsics is not None:
        out["intrinsics"] = {"rms_px": run.intrinsics.rms_px,
                             "per_view_rms_px": list(run.intrinsics.per_view_rms_px)}
    refinement = getattr(run, "refinement", None)
    if refinement is not None:
        out.update(refinement_json(refinement, hand_eye_frames(setup)[0]))
        # Per station beside its pnp_rms_px: the refinement's residual and corrected pose.
        for f in refinement.stations:
            groups[f.group]["stations"][f.station].update(_station_fit_json(f))
    head = getattr(run, "head", None)
    if head is not None:
        out["kinematics"] = kinematics_json(head, getattr(run, "head_prediction", None))
        if head.head_chosen or not head.nominal_is_ideal:
            # X is the head fit's (or, on a nominal chain other than the ideal head, which
            # refine cannot model, the nominal chain's fit), and so are its uncertainty and
            # the board's pose.
            fit = head.chosen
            scale = np.array([np.degrees(1.0)] * 3 + [1.0] * 3)
            sd = np.sqrt(np.diag(fit.covariance))
            out.update({
                "hand_eye": hand_eye_json(fit.X, setup),
                "hand_eye_covariance": _floats(fit.covariance * np.outer(scale, scale)),
                "hand_eye_sigma": {"rotation_deg": _floats(np.degrees(sd[:3])),
                                   "translation_mm": _floats(sd[3:])},
                "covariance_inflation": 1.0,
                "T_base_board": pose_json(fit.T_base_board),
            })
            if fit.pose_sigma is None:
                out["corner_sigma_px"] = fit.corner_sigma_px
            else:
                # Fitted to board poses alone: their noise, as the residuals estimate it.
                out["board_pose_sigma"] = {
                    "rotation_deg": _floats(np.degrees(fit.pose_sigma[:3])),
                    "translation_mm": _floats(fit.pose_sigma[3:])}
    crossval = getattr(run, "cross_validation", None)
    if crossval is not None:
        out["cross_validation"] = cross_validation_json(crossval)
    if run.leave_one_out is not None:
        out["leave_one_out"] = leave_one_out_json(run.leave_one_out, res.method)
    return out


def _floats(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def sigma_meaning(parent: str) -> str:
    """What every 1-sigma of X in calibration.json is of (``hand_eye_sigma_meaning``)."""
    return (f"1-sigma per axis: rotation_deg of the rotation vector w (R = Exp(w) R_hat, w in "
            f"the {parent} frame), deg; translation_mm of t_mm, mm")


def refinement_json(ref, parent: str = "end") -> dict:
    """The refine fields of ``calibration.json`` (a :class:`RefineResult`), degrees and mm.

    ``hand_eye_covariance`` is 6x6 over [rotation (deg), translation (mm)]: the rotation is a
    rotation-vector perturbation on the left of X's rotation (``R = Exp(w) R_hat``, w in X's
    parent frame, ``parent``), the translation additive.
    """
    scale = np.array([np.degrees(1.0)] * 3 + [1.0] * 3)
    return {
        "start_method": ref.start_method,
        "hand_eye_covariance": _floats(ref.covariance * np.outer(scale, scale)),
        "hand_eye_covariance_parametrisation":
            f"[w_x, w_y, w_z] deg, left perturbation R = Exp(w) R_hat in the {parent} frame; "
            "[t_x, t_y, t_z] mm",
        "hand_eye_sigma": {"rotation_deg": _floats(ref.sigma_rotation_deg),
                           "translation_mm": _floats(ref.sigma_translation_mm)},
        "hand_eye_sigma_meaning": sigma_meaning(parent),
        # The covariance above is the noise model's times this factor (1: the model explains
        # the stations; above, their jackknife scatter sets X's uncertainty).
        "covariance_inflation": float(ref.inflation),
        "corner_sigma_px": float(ref.corner_sigma_px),
        "T_base_board": pose_json(ref.T_base_board),
        "rejections": [{"group": r.group, "station": r.station, "stage": r.stage,
                        "reason": r.reason} for r in ref.rejections],
        **({} if ref.robot_noise is None else {"robot_noise": {
            "rotation_deg": ref.robot_noise.rotation_deg,
            "translation_mm": ref.robot_noise.translation_mm,
            "rotation_spread_deg": ref.robot_noise.rotation_spread_deg,
            "translation_spread_mm": ref.robot_noise.translation_spread_mm,
            "start_rotation_deg": ref.robot_noise.start_rotation_deg,
            "start_translation_mm": ref.robot_noise.start_translation_mm,
            **({} if ref.robot_noise.field_rotation_deg is None else {
                "field_rotation_deg": ref.robot_noise.field_rotation_deg,
                "field_translation_mm": ref.robot_noise.field_translation_mm})}}),
    }


def kinematics_json(choice, prediction=None) -> dict:
    """calibration.json's ``kinematics`` (docs/formats.md, "Platform kinematics") of a
    :class:`mmv.calibration.kinematics.HeadChoice`: the chosen head as joints, their 1 sigma,
    what was estimated and what held and why, X's covariance with the head's parameters, and
    the test that chose it; with ``prediction``
    (:class:`mmv.calibration.kinematics.HeadPrediction`), the held-out views' RMS of both."""
    fit = choice.chosen
    # Each joint's tangents: the directions its axis turns about and its point moves along
    # in the covariance's axis_u/v and point_u/v (the nominal axis's, as the fit took them).
    joints = [{"name": j.name, "reading": j.reading, "axis": list(j.axis),
               "point_mm": list(j.point_mm), "scale": j.scale,
               "zero_offset_deg": j.zero_offset_deg, "backlash_deg": j.backlash_deg,
               **_joint_sigmas(fit, j.name),
               "tangents": [_floats(t) for t in tangents(nominal.axis)]}
              for j, nominal in zip(fit.chain().joints, fit.nominal.joints)]
    # The gauges and what the motions do not reach, as the fitted chain found them.
    gauges = [f"{name}: {why}" for name, why in choice.head.held if "prior holds" not in why]
    if choice.head_chosen:
        estimated = list(fit.estimated)
        fixed = [f"{name}: {why}" for name, why in fit.held]
    else:
        estimated = []
        fixed = [f"every parameter at its nominal value: fitting them lowered the "
                 f"residuals by chi-square {choice.statistic:.1f} on {choice.dof} (p = "
                 f"{choice.p:.2g}), which the nominal chain explains"] + gauges
    if choice.rejected:
        fixed.append("stations dropped as the chain's fit cannot explain them: " +
                     ", ".join(f"group {g} station {s}" for g, s in choice.rejected))
    out = {"joints": joints, "estimated": estimated, "fixed": fixed,
           "model_choice": {"statistic": choice.statistic, "dof": choice.dof,
                            "p": choice.p, "head_chosen": choice.head_chosen}}
    if prediction is not None:
        out["held_out"] = {"views": prediction.views, "ideal_rms_px": prediction.ideal_rms_px,
                           "head_rms_px": prediction.head_rms_px,
                           "floor_px": prediction.floor_px}
    if choice.head_chosen and fit.joint_covariance is not None:
        # X in calibration.json's units (deg, mm), then the head's in their own.
        scale = np.array([np.degrees(1.0)] * 3 + [1.0] * 3 + [1.0] * len(fit.free))
        out["covariance"] = {
            "parameters": ["X.rotation_x_deg", "X.rotation_y_deg", "X.rotation_z_deg",
                           "X.translation_x_mm", "X.translation_y_mm", "X.translation_z_mm",
                           *fit.free],
            "matrix": _floats(fit.joint_covariance * np.outer(scale, scale))}
    return out


def _joint_sigmas(fit, joint: str) -> dict:
    """A joint's 1 sigmas in calibration.json's terms from a chain fit's free parameters
    (0 where held): the axis's and the point's over both their tangents."""
    var = dict.fromkeys(("axis", "point", "scale", "zero", "backlash"), 0.0)
    kinds = {"axis_u_deg": "axis", "axis_v_deg": "axis", "point_u_mm": "point",
             "point_v_mm": "point", "scale": "scale", "zero_offset_deg": "zero",
             "backlash_deg": "backlash"}
    for name, s in zip(fit.names, fit.sigma):
        j, p = name.split(".", 1)
        if j == joint:
            var[kinds[p]] += float(s) ** 2
    return {"axis_sigma_deg": var["axis"] ** 0.5, "point_sigma_mm": var["point"] ** 0.5,
            "scale_sigma": var["scale"] ** 0.5, "zero_offset_sigma_deg": var["zero"] ** 0.5,
            "backlash_sigma_deg": var["backlash"] ** 0.5}


def _station_fit_json(fit) -> dict:
    out = {"residual_rms_px": fit.residual_rms_px}
    if fit.angles_rad is None:
        out["corrected_end_pose"] = pose_json(fit.T_base_end)
    else:
        out["corrected_angles"] = {"pitch_deg": float(np.degrees(fit.angles_rad[0])),
                                   "yaw_deg": float(np.degrees(fit.angles_rad[1]))}
    return out


def leave_one_out_json(loo, method: str) -> dict:
    """The ``leave_one_out`` record: each station predicted by ``method`` solved without it."""
    def num(v: float) -> float | None:
        return float(v) if np.isfinite(v) else None

    return {"method": method, "rms_px": num(loo.rms_px),
            "jackknife_sigma": {"rotation_deg": [num(v) for v in loo.jackknife_sigma_rotation_deg],
                                "translation_mm": [num(v) for v in
                                                   loo.jackknife_sigma_translation_mm]},
            "stations": [{"group": h.group, "station": h.station,
                          "prediction_rms_px": num(h.prediction_rms_px),
                          "n_corners": h.n_corners,
                          **({"failure": h.failure} if h.failure else {})}
                         for h in loo.stations]}


def cross_validation_json(cv) -> dict:
    """The ``cross_validation`` record of a :class:`CrossValidation`."""
    return {
        "folds": [{"fold": f.index, "held_out_groups": list(f.held_out_groups),
                   "prediction_rms_px": f.prediction_rms_px, "corners": f.n_corners,
                   "hand_eye": pose_json(f.X)} for f in cv.folds],
        "jackknife_sigma": {"rotation_deg": _floats(cv.jackknife_sigma_rotation_deg),
                            "translation_mm": _floats(cv.jackknife_sigma_translation_mm)},
        "predicted_sigma": {"rotation_deg": _floats(cv.predicted_sigma_rotation_deg),
                            "translation_mm": _floats(cv.predicted_sigma_translation_mm)},
    }


@dataclass(frozen=True)
class Calibration:
    """A calibration read back from file, typed: what ``mmv measure``, ``mmv report`` and
    ``mmv export`` use of it, each field checked as it is read.

    Attributes
    ----------
    path : the file.
    method : the method that gave X.
    X : (4, 4) ``T_parent_child`` of :attr:`hand_eye_frames`.
    camera : the intrinsics; None for one made from board poses without a camera.
    setup : ``eye_in_hand`` or ``eye_to_hand``, which names X's frames.
    covariance : (6, 6) of X over [rotation vector rad (left perturbation), translation mm],
        from ``hand_eye_covariance`` (written in degrees); None when the method gives none.
    sigma_rotation_deg, sigma_translation_mm : (3,) 1 sigma per axis (``hand_eye_sigma``), or
        None.
    corner_sigma_px : the corner noise the refinement estimated, or None.
    used_groups : the groups the method used.
    notes : what the run did other than asked.
    chain : the chain X belongs to (``kinematics``): the calibrated head where
        ``model_choice.head_chosen``, or a dataset's own chain (not the ideal head) chosen or
        not; None for the ideal head.
    """

    path: Path
    method: str
    X: Array
    camera: CameraModel | None
    setup: str = "eye_in_hand"
    covariance: Array | None = None
    sigma_rotation_deg: Array | None = None
    sigma_translation_mm: Array | None = None
    corner_sigma_px: float | None = None
    used_groups: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    # The calibrated head X was fitted with (mmv calibrate --kinematics, where its
    # parameters earned their place); None: the ideal head.
    chain: Chain | None = None

    @property
    def hand_eye_frames(self) -> tuple[str, str]:
        """(parent, child): X = T_parent_child."""
        return hand_eye_frames(self.setup)


def load_calibration(path: Path) -> Calibration:
    """Read a ``calibration.json``, refusing unknown versions and malformed fields."""
    path = Path(path)
    raw = read_json(path, "calibration file")
    check_format(raw.get("format"), CALIBRATION_FORMAT, path)
    r = FieldReader(path)
    X = r.pose(raw, "hand_eye", "")
    _check_repeated_hand_eye(r, raw["hand_eye"], X)
    # A calibration from board poses alone may name no camera ("camera": null).
    camera = None if raw.get("camera", {}) is None else \
        parse_camera(r, r.get(raw, "camera", "", dict), "camera")
    method = r.get(raw, "method", "", str)
    covariance = _numbers(r, raw, "hand_eye_covariance", (6, 6))
    if covariance is not None:
        scale = np.array([np.radians(1.0)] * 3 + [1.0] * 3)
        covariance = covariance * np.outer(scale, scale)
        if not np.allclose(covariance, covariance.T, rtol=1e-9, atol=0.0) or \
                np.any(np.linalg.eigvalsh(covariance) < 0):
            raise r.fail("hand_eye_covariance", "must be a symmetric positive semi-definite "
                                                "6x6 matrix")
    sigma = r.get(raw, "hand_eye_sigma", "", dict, required=False) or {}
    rot = _numbers(r, sigma, "rotation_deg", (3,), "hand_eye_sigma")
    tra = _numbers(r, sigma, "translation_mm", (3,), "hand_eye_sigma")
    corner = _numbers(r, raw, "corner_sigma_px", ())
    used = r.get(raw, "used_groups", "", list, required=False) or []
    if not all(isinstance(g, int) and not isinstance(g, bool) and g >= 0 for g in used):
        raise r.fail("used_groups", "must be a list of group indices (integers >= 0)")
    notes = r.get(raw, "notes", "", list, required=False) or []
    if not all(isinstance(n, str) for n in notes):
        raise r.fail("notes", "must be a list of strings")
    chain = None
    kinematics = r.get(raw, "kinematics", "", dict, required=False)
    if kinematics is not None:
        # The calibrated head where its parameters were chosen; the nominal chain X was
        # fitted through where that is not the ideal head (a dataset's own chain), chosen or
        # not: X belongs to it.
        choice = kinematics.get("model_choice")
        chain = parse_chain(r, kinematics, "kinematics")
        chosen = isinstance(choice, dict) and choice.get("head_chosen") is True
        if not chosen and is_ideal_head(chain):
            chain = None
    return Calibration(path, method, X, camera, _calibration_setup(r, raw), covariance,
                       rot, tra, None if corner is None else float(corner), tuple(used),
                       tuple(notes), chain)


def _numbers(r: FieldReader, obj: dict, key: str, shape: tuple[int, ...],
             where: str = "") -> Array | None:
    """An optional field of finite, non-negative-where-a-sigma numbers of ``shape``; None
    when absent or null."""
    field = f"{where}.{key}" if where else key
    value = obj.get(key)
    if value is None:
        return None
    try:
        if not numbers_only(value):  # numpy would take "0.1" (a string) and true as numbers
            raise TypeError
        a = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise r.fail(field, f"must be numbers of shape {shape or 'a single number'}") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise r.fail(field, f"must be finite numbers of shape {shape or 'a single number'}, "
                            f"got {np.shape(value)}")
    if "sigma" in field and np.any(a < 0):
        raise r.fail(field, "a sigma must be >= 0")
    return a


def _check_repeated_hand_eye(r: FieldReader, hand_eye: dict, X: Array) -> None:
    """Refuse ``hand_eye.q_xyzw`` or ``hand_eye.t_m`` (X again, for other tools) that is not
    the X of ``R`` and ``t_mm`` (read first, and the X mmv uses), beyond the rounding of
    :data:`~mmv.formats.limits.REPEATED_ROTATION_DEG` and
    :data:`~mmv.formats.limits.REPEATED_TRANSLATION_MM`: the file would give another tool
    another calibration."""
    if hand_eye.get("q_xyzw") is not None:
        q = r.matrix(hand_eye["q_xyzw"], "hand_eye.q_xyzw", (4,))
        norm = float(np.linalg.norm(q))
        if not abs(norm - 1.0) <= INPUT_TOLERANCE:
            raise r.fail("hand_eye.q_xyzw", f"must be a unit quaternion, got norm {norm:.6g}")
        apart_deg = float(np.degrees(rotation_error_rad(matrix_from_quaternion_xyzw(q / norm),
                                                        X[:3, :3])))
        if not apart_deg <= REPEATED_ROTATION_DEG:
            raise r.fail("hand_eye.q_xyzw", f"is {apart_deg:.3g} deg from hand_eye.R; the two "
                                            f"repeat one rotation (to {REPEATED_ROTATION_DEG:g} "
                                            "deg): correct the one that is wrong, or drop "
                                            "q_xyzw")
    if hand_eye.get("t_m") is not None:
        t_m = r.matrix(hand_eye["t_m"], "hand_eye.t_m", (3,))
        # In metres, as written: 1000 t_m of a t_m near 1e308 would overflow.
        apart_mm = 1000.0 * float(np.abs(t_m - X[:3, 3] / 1000.0).max())
        if not apart_mm <= REPEATED_TRANSLATION_MM:
            raise r.fail("hand_eye.t_m", f"is {apart_mm:.3g} mm from hand_eye.t_mm; the two "
                                         f"repeat one translation (to "
                                         f"{REPEATED_TRANSLATION_MM:g} mm): correct the one "
                                         "that is wrong, or drop t_m")


def _calibration_setup(r: FieldReader, raw: dict) -> str:
    """The setup a calibration file names: ``setup``, else ``hand_eye.parent`` (files before
    either say neither, and are eye-in-hand); the two must agree."""
    setup = r.get(raw, "setup", "", str, required=False)
    if setup is not None and setup not in SETUPS:
        raise r.fail("setup", f"{setup!r} is not one of {', '.join(SETUPS)}")
    parent = r.get(raw["hand_eye"], "parent", "hand_eye", str, required=False)
    by_parent = {hand_eye_frames(s)[0]: s for s in SETUPS}
    if parent is not None and parent not in by_parent:
        raise r.fail("hand_eye.parent", f"{parent!r} is not one of {', '.join(by_parent)}")
    if setup is not None and parent is not None and by_parent[parent] != setup:
        raise r.fail("hand_eye.parent", f"{parent!r} contradicts setup {setup!r} (whose X "
                                        f"has parent {hand_eye_frames(setup)[0]!r})")
    return setup or by_parent.get(parent, "eye_in_hand")


def comparison_json(cal: Calibration, X_true: Array, reference: Path | None = None) -> dict:
    """``mmv compare --json``: the estimate and the truth as ``hand_eye`` records, and the
    error: the angle of ``R_true^T R`` (deg), and ``t - t_true`` in X's parent frame (mm).

    With ``reference`` (the file X_true was read from, ``--reference``) the record names it,
    and carries X_true as ``reference`` instead of ``truth``.
    """
    dt = cal.X[:3, 3] - X_true[:3, 3]
    both = not (rigid_defect(cal.X, INPUT_TOLERANCE) or rigid_defect(X_true, INPUT_TOLERANCE))
    compared = {"truth": hand_eye_json(X_true, cal.setup)} if reference is None else \
        {"reference_file": str(reference), "reference": hand_eye_json(X_true, cal.setup)}
    return {"method": cal.method, "calibration": str(cal.path), "setup": cal.setup,
            "estimate": hand_eye_json(cal.X, cal.setup),
            **compared,
            "error": {"rotation_deg": float(np.degrees(rotation_error_rad(cal.X[:3, :3],
                                                                          X_true[:3, :3])))
                      if both else None,
                      "translation_mm": float(np.linalg.norm(dt)),
                      "translation_mm_xyz": _floats(dt)}}


@dataclass(frozen=True)
class CalibrationFit:
    """What ``calibration.json`` says of its session beyond X, for measuring (docs/formats.md,
    refine's fields; all None for other methods).

    Attributes
    ----------
    T_view_board : (4, 4) or None
        ``T_base_board``: the board in ``base`` (in ``end`` eye-to-hand, where the board rides).
    robot_rotation_deg, robot_translation_mm : float or None
        ``robot_noise``: the robot's pose noise the refinement estimated, 1 sigma per axis.
    """

    T_view_board: Array | None = None
    robot_rotation_deg: float | None = None
    robot_translation_mm: float | None = None
    dataset_sha256: str | None = None  # of the dataset.json it was calibrated from
    head: HeadRecord | None = None  # ``kinematics`` (--kinematics), beyond its chain


# Each joint's 1-sigma fields in calibration.json's ``kinematics.joints``.
JOINT_SIGMAS = ("axis_sigma_deg", "point_sigma_mm", "scale_sigma", "zero_offset_sigma_deg",
                "backlash_sigma_deg")


@dataclass(frozen=True)
class HeadRecord:
    """What ``mmv calibrate --kinematics`` recorded of the head, for the report.

    Attributes
    ----------
    sigmas : per joint (in order), its 1-sigma fields (:data:`JOINT_SIGMAS`).
    estimated, fixed : which parameters were estimated, and which held and why.
    statistic, dof, p, head_chosen : the likelihood-ratio test of the ideal head.
    covariance_names, covariance : X's covariance with the head's parameters (names in
        order; calibration.json's units), or () and None.
    held_out : the held-out views' record (``views``, ``ideal_rms_px``, ``head_rms_px``,
        ``floor_px``), or None.
    tangents : per joint name, the two directions of its axis_u/v and point_u/v (the
        covariance's), where the file gives them.
    """

    sigmas: tuple[dict[str, float], ...]
    estimated: tuple[str, ...]
    fixed: tuple[str, ...]
    statistic: float
    dof: int
    p: float
    head_chosen: bool
    covariance_names: tuple[str, ...] = ()
    covariance: Array | None = None
    held_out: dict | None = None
    tangents: dict[str, tuple[Array, Array]] | None = None


def _head_record(r: FieldReader, kinematics: dict) -> HeadRecord:
    """:class:`HeadRecord` of calibration.json's ``kinematics``, each field checked."""
    where = "kinematics"
    joints = r.get(kinematics, "joints", where, list)
    sigmas = []
    tangent_rows: list[tuple[str, tuple[Array, Array]]] = []
    for i, joint in enumerate(joints):
        field = f"{where}.joints[{i}]"
        if not isinstance(joint, dict):
            raise r.fail(field, "must be an object")
        sigmas.append({key: r.number(joint, key, field, required=False) or 0.0
                       for key in JOINT_SIGMAS})
        if "tangents" in joint:
            t = r.matrix(joint["tangents"], f"{field}.tangents", (2, 3))
            if not np.allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-6) or \
                    abs(float(t[0] @ t[1])) > 1e-6:
                raise r.fail(f"{field}.tangents", "must be two unit vectors square to each "
                                                  "other")
            tangent_rows.append((str(joint.get("name", f"joint{i + 1}")), (t[0], t[1])))
    words = {}
    for key in ("estimated", "fixed"):
        items = r.get(kinematics, key, where, list, required=False) or []
        if not all(isinstance(v, str) for v in items):
            raise r.fail(f"{where}.{key}", "must be a list of strings")
        words[key] = tuple(items)
    choice = r.get(kinematics, "model_choice", where, dict)
    statistic = r.number(choice, "statistic", f"{where}.model_choice", required=False)
    dof = r.number(choice, "dof", f"{where}.model_choice", required=False)
    pval = r.number(choice, "p", f"{where}.model_choice", required=False)
    names: tuple[str, ...] = ()
    matrix = None
    cov = r.get(kinematics, "covariance", where, dict, required=False)
    if cov is not None:
        listed = r.get(cov, "parameters", f"{where}.covariance", list)
        if not all(isinstance(v, str) for v in listed):
            raise r.fail(f"{where}.covariance.parameters", "must be a list of names")
        names = tuple(listed)
        matrix = r.matrix(r.get(cov, "matrix", f"{where}.covariance"),
                          f"{where}.covariance.matrix", (len(names), len(names)))
    held = r.get(kinematics, "held_out", where, dict, required=False)
    if held is not None:
        held = {key: r.number(held, key, f"{where}.held_out")
                for key in ("views", "ideal_rms_px", "head_rms_px", "floor_px")}
    return HeadRecord(tuple(sigmas), words["estimated"], words["fixed"],
                      float(statistic or 0.0), int(dof or 0), 1.0 if pval is None else pval,
                      choice.get("head_chosen") is True, names, matrix, held,
                      dict(tangent_rows))


def read_calibration_fit(calibration: Calibration) -> CalibrationFit:
    """The :class:`CalibrationFit` of a calibration read from its file (``calibration.path``);
    empty for one made in memory. Each field is checked as it is read (InputError naming it).
    """
    path = Path(calibration.path)
    if not path.is_file():
        return CalibrationFit()
    raw = read_json(path, "calibration file")
    T = None
    board = raw.get("T_base_board")
    if board is not None:
        if not isinstance(board, dict) or not _numbers_of(board.get("R"), (3, 3)) or \
                not _numbers_of(board.get("t_mm"), (3,)):
            raise InputError(f"{path}: T_base_board: must be {{\"R\": 3x3, \"t_mm\": 3}} "
                             "finite numbers")
        T = homogeneous(np.array(board["R"], float), np.array(board["t_mm"], float))
        defect = rigid_defect(T, INPUT_TOLERANCE)
        if defect:
            raise InputError(f"{path}: T_base_board: not a rigid transform: {defect}")
    rotation = translation = None
    noise = raw.get("robot_noise")
    if noise is not None:
        if not isinstance(noise, dict):
            raise InputError(f"{path}: robot_noise: must be an object")
        values = []
        for key in ("rotation_deg", "translation_mm"):
            v = noise.get(key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or \
                    not np.isfinite(v) or v < 0:
                raise InputError(f"{path}: robot_noise.{key}: must be a number >= 0")
            values.append(float(v))
        rotation, translation = values
    source = raw.get("dataset")
    sha = source.get("sha256") if isinstance(source, dict) else None
    kinematics = raw.get("kinematics")
    head = None if not isinstance(kinematics, dict) else \
        _head_record(FieldReader(path), kinematics)
    return CalibrationFit(T, rotation, translation, sha if isinstance(sha, str) else None,
                          head)


def _numbers_of(value: object, shape: tuple[int, ...]) -> bool:
    """Whether ``value`` is finite JSON numbers (no booleans) of ``shape``."""
    def numbers(v: object) -> bool:
        if isinstance(v, list):
            return all(numbers(e) for e in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if not numbers(value):
        return False
    a = np.array(value, dtype=float)
    return a.shape == shape and bool(np.all(np.isfinite(a)))
