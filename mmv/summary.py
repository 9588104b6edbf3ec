"""Readable summaries for the terminal. Formatting only: every number comes from the library."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.checks import INPUT_TOLERANCE, rigid_defect
from mmv.calibration.geometry import rotation_error_rad, rpy_from_matrix
from mmv.calibration.handeye import MIN_SPREAD_MOTIONS
from mmv.calibration.kinematics import HEAD_PARAMETERS
from mmv.errors import InputError
from mmv.measure import MeasureRun
from mmv.pipeline import rejected_views

# URDF's <origin rpy>: fixed (extrinsic) axes, roll about x, then pitch about y, then yaw
# about z, which is scipy's lowercase "xyz". (Not the pan/tilt unit's pitch joint, about x.)
RPY_LABEL = "roll/pitch/yaw (URDF fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll)), deg"
SIGMA_ROTATION = "1-sigma of the rotation vector per axis (R = Exp(w) R_hat, w in {frame}), deg"
SIGMA_TRANSLATION = "1-sigma per axis, mm"


def _rpy_line(R: NDArray, indent: str) -> str:
    """Roll/pitch/yaw of R, or why there are none: never raises on what a solver returned."""
    T = np.eye(4)
    T[:3, :3] = R
    defect = rigid_defect(T, INPUT_TOLERANCE)
    if defect:
        return f"{indent}roll/pitch/yaw: none, R is {defect}"
    rpy = np.degrees(rpy_from_matrix(R))
    return f"{indent}{RPY_LABEL} = [{', '.join(f'{v:+.4f}' for v in rpy)}]"


def format_pose(T: NDArray, indent: str = "  ") -> list[str]:
    """The rotation matrix, translation and roll/pitch/yaw of a (4, 4) transform.

    Formatting only: a NaN or a reflection is printed as it is, with a note instead of the
    angles.
    """
    lines = [f"{indent}R = [{', '.join(f'{v:+.6f}' for v in T[0, :3])}]"]
    lines += [f"{indent}    [{', '.join(f'{v:+.6f}' for v in row[:3])}]" for row in T[1:3]]
    lines.append(f"{indent}t_mm = [{', '.join(f'{v:+.4f}' for v in T[:3, 3])}]")
    lines.append(_rpy_line(T[:3, :3], indent))
    return lines


def format_calibration(run, dataset) -> str:
    """The summary ``mmv calibrate`` prints: screening table, result, time per step."""
    res = run.result
    n_st = sum(len(g) for g in dataset.groups)
    cam_src = "from the dataset" if run.intrinsics is None else \
        f"calibrated from {len(dataset.intrinsics_images)} images, " \
        f"RMS {run.intrinsics.rms_px:.3f} px"
    camera = "no camera (board poses only)" if run.camera is None else \
        f"camera {run.camera.image_size[0]}x{run.camera.image_size[1]} ({cam_src})"
    out = [*(f"Note: {note}" for note in run.notes),
           f"{len(dataset.groups)} groups, {n_st} stations; {camera}",
           *(f"Note: {note}" for note in dataset.notes)]
    screening = getattr(run, "screening", None)
    if screening is None:
        out += format_screening(res, dataset.precision_deg)
    else:
        out += format_robot_screening(res, screening)
    out += format_rejected_views(run.observations)
    used = ", ".join(str(i) for i in res.used_groups)
    parent, child = dataset.hand_eye_frames
    head = getattr(run, "head", None)
    fit = head.chosen if head is not None and (head.head_chosen or
                                               not head.nominal_is_ideal) else None
    fitted = fit is not None
    how = f"{res.method} with the head's parameters" if fitted else res.method
    if head is not None and not head.nominal_is_ideal:
        how = f"a fit through the dataset's chain (platform.kinematics) from {res.method}"
    out.append(f"Hand-eye X = T_{parent}_cam by {how} "
               f"(groups {used}): {frames_phrase((parent, child))}:")
    out += format_pose(res.X if fit is None else fit.X)
    if fit is not None:
        sd = np.sqrt(np.diag(fit.covariance))
        out += _sigma_line("uncertainty of X (with the head's parameters)",
                           np.degrees(sd[:3]), sd[3:], parent, "  ")
        if fit.pose_sigma is None:
            out.append(f"  corner noise estimated {fit.corner_sigma_px:.4f} px with the "
                       "head's parameters")
        else:
            rot = ", ".join(f"{v:.4f}" for v in np.degrees(fit.pose_sigma[:3]))
            tra = ", ".join(f"{v:.3f}" for v in fit.pose_sigma[3:])
            out.append(f"  board pose noise estimated with the head's parameters: rotation "
                       f"[{rot}] deg, translation [{tra}] mm (camera axes)")
    if getattr(run, "refinement", None) is not None:
        ref_lines = format_refinement(run.refinement, frame=parent)
        if fitted:
            out.append("  the ideal head's refinement, where the head fit started:")
            ref_lines = ["  " + line for line in ref_lines]
        out += ref_lines
    if head is not None:
        out += format_head(head)
        prediction = getattr(run, "head_prediction", None)
        if prediction is not None:
            out.append(f"  held out: the {prediction.views} measure views, which no fit used, "
                       f"predicted to {prediction.ideal_rms_px:.3f} px RMS by the ideal head and "
                       f"{prediction.head_rms_px:.3f} px by the head's parameters; a perfect "
                       f"calibration would leave {prediction.floor_px:.3f} px (the corners' and "
                       "the views' readings' noise)")
    if getattr(run, "prior_sensitivity", None) is not None:
        out += format_prior_sensitivity(run.prior_sensitivity)
    if getattr(run, "cross_validation", None) is not None:
        out += format_cross_validation(run.cross_validation, frame=parent)
    if run.leave_one_out is not None:
        out += format_leave_one_out(run.leave_one_out, frame=parent)
    total = run.timings.steps.get("total", 0.0)
    parts = [f"{k} {v:.3f} s ({100 * v / total:.0f}%)" for k, v in run.timings.steps.items()
             if k != "total" and total > 0]
    out.append(f"Time: {total:.3f} s: " + ", ".join(parts))
    return "\n".join(out)


def _verdict(v, used_groups) -> str:
    """A group's verdict in words: screened or not, and whether the method used it."""
    if v.theta_B_deg is None:
        return "not screened, its views with the board used" if v.index in used_groups \
            else "not screened"
    if v.kept:
        return "kept" + (", used" if v.index in used_groups else "")
    return "partly used (its runs of motions inside)" if v.index in used_groups else "dropped"


def format_screening(res, delta_deg: float) -> list[str]:
    """The paper's screening table (pan/tilt groups): one row per group, its motions' angles."""
    out = [f"Screening: camera angle theta_B must lie in theta_A +- 2 delta "
           f"(delta = {delta_deg:g} deg, +- {2 * delta_deg:.4f} deg)"]
    n_motions = max(len(v.theta_A_deg) for v in res.verdicts)
    head = "  group" + "".join(f"  theta_A{k + 1}  theta_B{k + 1}" for k in range(n_motions))
    out.append(head + "  verdict")
    for v in res.verdicts:
        cells = []
        for k in range(n_motions):
            a = f"{v.theta_A_deg[k]:9.4f}" if k < len(v.theta_A_deg) else " " * 9
            b = f"{v.theta_B_deg[k]:9.4f}" if v.theta_B_deg and k < len(v.theta_B_deg) \
                else "        -"
            cells.append(f"  {a}  {b}")
        line = f"  {v.index:5d}" + "".join(cells) + f"  {_verdict(v, res.used_groups)}"
        if not v.kept:
            line += f" ({v.reason})"
        out.append(line)
    kept = sum(v.kept for v in res.verdicts)
    out.append(f"  {kept} of {len(res.verdicts)} groups pass the screening")
    return out


def format_robot_screening(res, screening) -> list[str]:
    """The screening of a robot's groups: where its delta came from, one row per motion
    (robot angle, camera angle, their difference), a line per group that has no motions."""
    declared = np.degrees(screening.declared_rad)
    if screening.delta_rad is None:
        out = [f"Screening: not screened: {screening.motions} motions of complete groups, too "
               f"few to estimate the robot's noise ({MIN_SPREAD_MOTIONS} needed); every "
               "complete group is used"]
    else:
        delta = np.degrees(screening.delta_rad)
        spread = (f"robust sigma of theta_B - theta_A {np.degrees(screening.spread_rad):.4f} "
                  f"deg over {screening.motions} motions")
        why = (f"the motions' spread ({spread}) is wider than the declared rotation precision "
               f"{declared:g} deg" if screening.from_spread else
               f"the declared rotation precision (the motions' {spread})")
        out = [f"Screening: each motion's camera angle theta_B within theta_A +- 2 delta, "
               f"delta = {delta:.4f} deg: {why}"]
    out.append("  group  motion  theta_A deg  theta_B deg  B-A deg  verdict")
    for v in res.verdicts:
        if v.theta_B_deg is None:
            out.append(f"  {v.index:5d}       -            -            -        -  "
                       f"{_verdict(v, res.used_groups)} ({v.reason})")
            continue
        for k, (a, b) in enumerate(zip(v.theta_A_deg, v.theta_B_deg)):
            if v.interval_deg:
                lo, hi = v.interval_deg[k]
                inside = "inside" if lo < b < hi else "OUTSIDE"
            else:
                inside = "-"
            last = k == len(v.theta_A_deg) - 1
            out.append(f"  {v.index:5d}  {k:2d}->{k + 1:<2d} {a:12.4f} {b:12.4f} {b - a:+8.4f}  "
                       f"{inside}" + (f", group {_verdict(v, res.used_groups)}" if last else ""))
    kept = sum(v.kept for v in res.verdicts)
    out.append(f"  {kept} of {len(res.verdicts)} groups pass the screening"
               if screening.delta_rad is not None else
               f"  {kept} of {len(res.verdicts)} groups complete (none screened)")
    return out


def frames_phrase(frames: tuple[str, str]) -> str:
    """What X maps between, in words: ``parent end, child camera (camera coordinates into
    end)``."""
    parent, child = frames
    return f"parent frame {parent}, child frame {child} ({child} coordinates into {parent})"


def format_rejected_views(observations, indent: str = "  ") -> list[str]:
    """One line per view that was not used, naming its station, image and reason."""
    views = rejected_views(observations)
    n = sum(len(g) for g in observations)
    if not views:
        return []
    out = [f"Views not used: {len(views)} of {n}"]
    for v in views:
        image = f" ({v.image})" if v.image else ""
        out.append(f"{indent}{v.where}{image}: {v.reason}")
    return out


def _vec(v, fmt: str = "{:.4f}") -> str:
    return "[" + ", ".join(fmt.format(x) for x in v) + "]"


def _sigma_line(title: str, rotation_deg, translation_mm, frame: str, indent: str) -> list[str]:
    return [f"{indent}{title}:",
            f"{indent}  rotation: {SIGMA_ROTATION.format(frame=frame)} {_vec(rotation_deg)}",
            f"{indent}  translation: {SIGMA_TRANSLATION} {_vec(translation_mm, '{:.3f}')}"]


def format_refinement(ref, indent: str = "  ", frame: str = "end") -> list[str]:
    """The refinement's uncertainty, noise estimate, residuals and rejections; ``frame`` is
    X's parent, where the rotation's perturbation lives."""
    rms = [f.residual_rms_px for f in ref.stations]
    out = [f"{indent}refined from the {ref.start_method} solution",
           *_sigma_line("uncertainty of X", ref.sigma_rotation_deg, ref.sigma_translation_mm,
                        frame, indent),
           f"{indent}corner noise estimated {ref.corner_sigma_px:.4f} px; station residual RMS "
           f"{min(rms):.3f}..{max(rms):.3f} px over {len(rms)} stations"]
    if ref.inflation > 1.0:
        out.append(f"{indent}those sigmas are {np.sqrt(ref.inflation):.2f}x the noise model's: "
                   "the stations scatter more than it explains (jackknife over stations), so "
                   "they set X's uncertainty")
    n = ref.robot_noise
    if n is not None:
        out.append(f"{indent}robot pose noise (1-sigma per axis) estimated "
                   f"{n.rotation_deg:.4f} deg and {n.translation_mm:.3f} mm, the estimates' "
                   f"spread +- {n.rotation_spread_deg:.4f} deg and "
                   f"+- {n.translation_spread_mm:.3f} mm (from the platform's "
                   f"{n.start_rotation_deg:g} deg, {n.start_translation_mm:g} mm)")
        if n.field_rotation_deg is not None:
            out.append(f"{indent}pose-correlated part (1-sigma per axis at the workspace's RMS "
                       f"radius) estimated {n.field_rotation_deg:.4f} deg and "
                       f"{n.field_translation_mm:.3f} mm")
    if not ref.rejections:
        out.append(f"{indent}nothing rejected")
    for r in ref.rejections:
        what = f"group {r.group}" + ("" if r.station is None else f" station {r.station}")
        out.append(f"{indent}rejected {what} ({r.stage}): {r.reason}")
    return out


def format_prior_sensitivity(ps, indent: str = "  ") -> list[str]:
    """How far X moves with the robot's noise figures smaller and larger, and what to do
    when that is more than X's 1-sigma."""
    if ps.failure:
        return [f"{indent}with the robot's noise figures {ps.factor:g}x smaller or larger, "
                f"refine fails: {ps.failure}"]
    line = (f"{indent}with the robot's noise figures {ps.factor:g}x smaller or larger X moves "
            f"{ps.rotation_deg[0]:.3f} or {ps.rotation_deg[1]:.3f} deg, "
            f"{ps.translation_mm[0]:.2f} or {ps.translation_mm[1]:.2f} mm")
    if not ps.decisive:
        return [line + " (within its 1-sigma: the stations, not the figures, decide X)"]
    return [line + f", more than its 1-sigma ({ps.sigma_rotation_deg:.3f} deg, "
            f"{ps.sigma_translation_mm:.2f} mm): these stations do not tell the robot's "
            "rotation noise from its translation noise, so its figures decide part of X; "
            "give the robot's own (mmv import --rotation-precision-deg, "
            "--translation-precision-mm), or add stations with more varied rotations"]


def format_leave_one_out(loo, indent: str = "  ", frame: str = "end") -> list[str]:
    """The leave-one-station-out prediction, its worst stations and any failed fold."""
    done = [h for h in loo.stations if np.isfinite(h.prediction_rms_px)]
    out = [f"Leave-one-station-out prediction: each station's corners from its end pose by X "
           f"solved without it: RMS {loo.rms_px:.3f} px over {len(done)} stations"]
    worst = sorted(done, key=lambda h: -h.prediction_rms_px)[:3]
    if worst:
        out.append(f"{indent}worst: " + ", ".join(
            f"group {h.group} station {h.station} {h.prediction_rms_px:.3f} px" for h in worst))
    out += [f"{indent}group {h.group} station {h.station}: not predicted ({h.failure})"
            for h in loo.stations if not np.isfinite(h.prediction_rms_px)]
    if np.all(np.isfinite(loo.jackknife_sigma_rotation_deg)):
        out += _sigma_line("spread of X over those solves (jackknife)",
                           loo.jackknife_sigma_rotation_deg,
                           loo.jackknife_sigma_translation_mm, frame, indent)
    return out


def format_cross_validation(cv, indent: str = "  ", frame: str = "end") -> list[str]:
    """Per fold the held-out prediction RMS; the jackknife spread beside the predicted sigma."""
    out = [f"Cross-validation ({len(cv.folds)} folds over groups): corners of the held-out "
           "groups predicted from their encoder readings"]
    for f in cv.folds:
        groups = ", ".join(str(g) for g in f.held_out_groups)
        out.append(f"{indent}fold {f.index}: groups {groups}: prediction RMS "
                   f"{f.prediction_rms_px:.3f} px over {f.n_corners} corners")
    out += _sigma_line("spread of X over the folds (jackknife)",
                       cv.jackknife_sigma_rotation_deg, cv.jackknife_sigma_translation_mm,
                       frame, indent)
    out += _sigma_line("predicted by the refinement", cv.predicted_sigma_rotation_deg,
                       cv.predicted_sigma_translation_mm, frame, indent)
    return out


def format_comparison(X: NDArray, X_true: NDArray, method: str,
                      frames: tuple[str, str] = ("end", "camera"), label: str = "Truth") -> str:
    """An estimate beside the truth (or a reference, named by ``label``), with its rotation
    and translation errors; X maps ``frames`` (parent, child)."""
    dt = X[:3, 3] - X_true[:3, 3]
    out = [f"X = T_{frames[0]}_cam: {frames_phrase(frames)}"]
    out += [f"Estimate ({method}):"] + format_pose(X)
    out += [f"{label}:"] + format_pose(X_true)
    if rigid_defect(X, INPUT_TOLERANCE) or rigid_defect(X_true, INPUT_TOLERANCE):
        rotation = "rotation none (not both rotations)"
    else:
        rotation = f"rotation {np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3])):.4f} deg"
    out.append(f"Error: {rotation}, translation {np.linalg.norm(dt):.3f} mm "
               f"(dx {dt[0]:+.3f}, dy {dt[1]:+.3f}, dz {dt[2]:+.3f} mm, in {frames[0]})")
    return "\n".join(out)


@dataclass(frozen=True)
class WorstPoint:
    """One weak corner, for the summary: where it is and why it is weak."""

    triple: int
    corner: int
    column: int
    row: int
    reprojection_rms_px: float
    M_mm: float
    max_ray_angle_deg: float


def worst_points(run: MeasureRun, by: str = "rms", n: int = 5) -> list[WorstPoint]:
    """The ``n`` weakest corners over all measured triples, by reprojection RMS or by M.

    Parameters
    ----------
    by : "rms" (largest reprojection RMS) or "M" (largest in-plane deviation ``M_i``).
    """
    if by not in ("rms", "M"):
        raise InputError(f"worst_points: by must be 'rms' or 'M', got {by!r}")
    cols = run.board.inner_corners[0]
    points = []
    for t in run.triples:
        if t.measurement is None:
            continue
        m = t.measurement
        assert m.ids is not None  # measure_dataset measures by ids
        for i, corner in enumerate(m.ids):
            points.append(WorstPoint(t.index, int(corner), int(corner % cols), int(corner // cols),
                                     float(m.reprojection_rms_px[i]),
                                     float(m.metrics.M_mm[i]), float(m.max_ray_angle_deg[i])))
    key = (lambda w: w.reprojection_rms_px) if by == "rms" else (lambda w: np.nan_to_num(w.M_mm))
    return sorted(points, key=key, reverse=True)[:n]


def format_measurement(run: MeasureRun, n_worst: int = 5) -> str:
    """The summary ``mmv measure`` prints: the metrics per triple, the weakest corners, time."""
    cal = run.calibration
    assert cal.camera is not None  # measure_dataset refuses a calibration without one
    w, h = cal.camera.image_size
    cols, rows = run.board.inner_corners
    out = [f"{len(run.triples)} measure triples; board {cols}x{rows} inner corners of "
           f"{run.board.square_mm:g} mm; calibration {cal.path} ({cal.method}), camera {w}x{h}; "
           f"points in the {run.frame} frame, mm",
           "  triple  views  M_max_mm  M_mean_mm  D_max_mm  D_mean_mm  |  RANSAC D_max_mm  "
           "D_mean_mm  inliers"]
    for t in run.triples:
        m = t.measurement
        if m is None:
            out.append(f"  {t.index:6d}  failed: {t.failure}")
            continue
        bm, rp = m.metrics, m.ransac
        n = m.points_base_mm.shape[0]
        out.append(f"  {t.index:6d}  {len(t.views_used):5d}  {bm.M_max_mm:8.3f}  "
                   f"{bm.M_mean_mm:9.3f}  {bm.D_max_mm:8.3f}  {bm.D_mean_mm:9.3f}  |  "
                   f"{rp.D_max_mm:15.3f}  {rp.D_mean_mm:9.3f}  {rp.n_inliers:3d}/{n}")
    n_ok = sum(t.ok for t in run.triples)
    out.append(f"  {n_ok} of {len(run.triples)} triples measured")
    for t in run.triples:
        u = t.measurement.uncertainty if t.measurement is not None else None
        if u is None:
            continue
        depth = u.sigma_axes_mm[:, 0]
        robot = "" if u.robot_sigma is None else \
            f"; robot {u.robot_sigma[0]:.3g} deg, {u.robot_sigma[1]:.3g} mm"
        out.append(f"  triple {t.index}: each corner's 1-sigma position ellipsoid, mm (from "
                   f"{', '.join(u.sources)}; corner noise {u.corner_sigma_px:.3f} px{robot}): "
                   f"longest semi-axis median {np.median(depth):.2f} mm, max "
                   f"{depth.max():.2f} mm; shortest median {np.median(u.sigma_axes_mm[:, 2]):.3f} "
                   "mm")
        c = t.measurement.check if t.measurement is not None else None
        if c is not None:
            board = "" if c.board_rms_mm is None else \
                f"; {c.board_rms_mm:.2f} mm RMS from the calibration's board"
            out.append(f"  triple {t.index}: corner distances scatter {c.ratio:.2f}x their "
                       f"predicted sigma, residuals {c.reprojection_ratio:.2f}x ("
                       f"{'fits' if c.fits else 'does not fit'} the calibration{board})")
    if run.order_from:
        out.append(f"  symmetric board: corner order from {run.order_from}")
    for by, title in (("rms", "reprojection RMS"), ("M", "M")):
        worst = worst_points(run, by, n_worst)
        if not worst:
            continue
        out.append(f"Worst corners by {title}:")
        out += [f"  triple {p.triple} corner {p.corner:3d} (column {p.column}, row {p.row}): "
                f"RMS {p.reprojection_rms_px:.3f} px, M {p.M_mm:.3f} mm, "
                f"ray angle {p.max_ray_angle_deg:.3f} deg" for p in worst]
    out += format_scenes(run.scenes)
    out += format_rulers(run.rulers)
    total = run.timings.steps.get("total", 0.0)
    parts = [f"{k} {v:.3f} s ({100 * v / total:.0f}%)" for k, v in run.timings.steps.items()
             if k != "total" and total > 0]
    out.append(f"Time: {total:.3f} s: " + ", ".join(parts))
    return "\n".join(out)


def format_scenes(scenes) -> list[str]:
    """``--scene``: per measure group its points, and what was matched and dropped."""
    if not scenes:
        return []
    out = ["Scene points (features matched along the calibrated epipolar lines, checked in a "
           "third view):"]
    for sp in scenes:
        if sp.failure and not len(sp.xyz_mm):
            out.append(f"  group {sp.index}: no points: {sp.failure}")
            continue
        depth = np.median(sp.depth_mm)
        out.append(
            f"  group {sp.index}: {len(sp.xyz_mm)} points, depth median {depth:.0f} mm "
            f"(sigma median {np.median(sp.depth_sigma_mm):.1f} mm); features "
            f"{'/'.join(str(n) for n in sp.features)}, {sp.matched} matched in 3+ views, "
            f"{sp.refused_third_view} refused by a third view, dropped {sp.dropped_reprojection}"
            f" by their residuals and {sp.dropped_sigma} by their depth sigma; feature noise "
            f"{sp.feature_sigma_px:.3f} px; {sp.seconds:.2f} s")
        if sp.shape is not None and sp.shape.planes:
            planes = "; ".join(f"{pl.inliers} points, D_mean {pl.D_mean_mm:.1f} mm, D_max "
                               f"{pl.D_max_mm:.1f} mm" for pl in sp.shape.planes)
            out.append(f"    planes (Open3D RANSAC): {planes}; "
                       f"{sp.shape.statistical_outliers} statistical outliers")
    return out


def format_head(choice) -> list[str]:
    """The head's kinematics (--kinematics): which model the data chose, and the head (or the
    dataset's chain): each parameter solved for, with its 1 sigma, or why it was held."""
    verdict = "earned their place" if choice.head_chosen else "did not earn their place"
    nominal = "the ideal head's" if choice.nominal_is_ideal else "the nominal chain's"
    out = [f"Head kinematics: fitting the head's parameters lowered the residuals by "
           f"chi-square {choice.statistic:.1f} on {choice.dof} (p = {choice.p:.2g}): they "
           f"{verdict}" + (", and X above is the head fit's:" if choice.head_chosen else
                           f"; X above is {nominal}.")]
    if choice.rejected:
        out.append("  dropped as the fit cannot explain them: " +
                   ", ".join(f"group {g} station {s}" for g, s in choice.rejected))
    if not choice.head_chosen:
        return out
    fit = choice.head
    held = dict(fit.held)
    if choice.nominal_is_ideal:
        names = ("pitch axis offset from the yaw axis", "pitch axis off square",
                 "pitch encoder scale", "yaw encoder scale", "pitch backlash", "yaw backlash")
        for k, (name, label) in enumerate(zip(names, HEAD_PARAMETERS)):
            value, sigma = fit.head[k], fit.head_sigma[k]
            out.append(f"  {name}: " + (f"held ({held[label]})" if label in held else
                                        _parameter_text(label, value, sigma)))
        return out
    for name, offset, sigma in zip(fit.free, fit.offsets, fit.sigma):
        out.append(f"  {name}: " + (f"held ({held[name]})" if name in held else
                                    _parameter_text(name, offset, sigma, offset=True)))
    out += [f"  {name}: held ({why})" for name, why in fit.held
            if name not in fit.free and "gauge" not in why and "no approach" not in why]
    gauges = sum(1 for _, why in fit.held if "gauge" in why)
    if gauges:
        out.append(f"  {gauges} parameters held as gauges (X and the board pose absorb them; "
                   "calibration.json names them)")
    return out


def _parameter_text(name: str, value: float, sigma: float, offset: bool = False) -> str:
    """``+0.0123 +- 0.0040 deg``: a chain parameter with its 1 sigma, a scale in ppm
    (``value`` the scale, or with ``offset`` its offset from nominal)."""
    if "scale" in name:
        ppm = value if offset else value - 1
        return f"{ppm * 1e6:+.0f} +- {sigma * 1e6:.0f} ppm"
    unit = "mm" if name.endswith("_mm") else "deg"
    return f"{value:+.4f} +- {sigma:.4f} {unit}" + (" from nominal" if offset else "")


def format_rulers(rulers) -> list[str]:
    """``--pixel``: each marked point, and the distances between them, with 1 sigma."""
    out = []
    for ruler in rulers:
        out.append(f"Marked pixels, group {ruler.index} (matching noise {ruler.sigma_px:.3f} "
                   "px):")
        for k, p in enumerate(ruler.points):
            where = f"  {k}: pixel ({p.pixel[0]:g}, {p.pixel[1]:g})"
            if p.failure:
                out.append(f"{where}: not measured: {p.failure}")
                continue
            xyz = ", ".join(f"{v:.1f}" for v in p.xyz_mm)
            sig = ", ".join(f"{v:.1f}" for v in p.sigma_mm)
            out.append(f"{where}: ({xyz}) mm +- ({sig}) mm")
        for i, j, d, s in ruler.distances:
            out.append(f"  distance {i}-{j}: {d:.1f} +- {s:.1f} mm (1 sigma)")
    return out
