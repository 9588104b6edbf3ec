"""The report's page: :class:`~mmv.eval.report_data.ReportData` laid out by
``templates/report.html.j2``. This module turns the records into the tables' rows and draws
the figures (inline SVG, :mod:`~mmv.eval.report_figures`); the words and the markup are the
template's. Units: ``docs/conventions.md``.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import axis_angle_from_matrix, rotation_error_rad, rpy_from_matrix
from mmv.eval import report_figures as figures
from mmv.eval.pages import Cell, fmt, render_page
from mmv.eval.report_data import MethodOutcome, ReportData
from mmv.eval.report_residuals import coverage
from mmv.eval.report_scene import scene_section
from mmv.pipeline import rejected_views

Array = NDArray[np.float64]

SECTION_TITLES = ("Summary", "Screening", "Methods", "Measurement", "Residuals", "Advice")


def _rpy_deg(R: Array) -> Array:
    # The same convention as the terminal summary (mmv.summary.RPY_LABEL): URDF's fixed axes.
    return np.degrees(rpy_from_matrix(R))


def _pose(oc: MethodOutcome) -> dict:
    """X's rotation matrix rows, and its translation, axis-angle and angles; the 1 sigma of
    the translation per axis and of the rotation vector (not of the angles)."""
    from mmv.summary import RPY_LABEL
    X = oc.X
    axis, angle = axis_angle_from_matrix(X[:3, :3])
    sr, st = oc.sigma_rotation_deg, oc.sigma_translation_mm
    return {
        "matrix": [[Cell(code=" ".join(f"{v:+.6f}" for v in X[i, :3]))] for i in range(3)],
        "rows": [
            ["translation t (mm)", "  ".join(f"{v:+.3f}" for v in X[:3, 3]),
             "-" if st is None else "  ".join(f"{v:.3f}" for v in st) + " (per axis, mm)"],
            ["axis (unit)", "  ".join(f"{v:+.5f}" for v in axis), ""],
            ["angle (deg)", f"{np.degrees(angle):.4f}", ""],
            ["rotation vector w (R = Exp(w) R_hat, w in X's parent frame)", "",
             "-" if sr is None else "  ".join(f"{v:.4f}" for v in sr) + " (per axis, deg)"],
            [RPY_LABEL, "  ".join(f"{v:+.4f}" for v in _rpy_deg(X[:3, :3])), ""],
        ],
    }


def _camera_fact(camera: CameraModel | None, source: str) -> str:
    if camera is None:
        return "none given (board poses only)"
    (w, h), K = camera.image_size, camera.K
    return (f"{w}x{h} px, fx {K[0, 0]:.1f}, fy {K[1, 1]:.1f}, cx {K[0, 2]:.1f}, "
            f"cy {K[1, 2]:.1f} px, dist [{', '.join(f'{v:+.4g}' for v in camera.dist)}] "
            f"({source})")


def _summary(d: ReportData) -> dict:
    ds = d.dataset
    n_st = sum(len(g) for g in ds.groups)
    n_img = sum(s.image is not None for g in ds.groups + ds.measure for s in g)
    found = sum(o.T_cam_board is not None for g in d.observations for o in g)
    setup = ds.setup.replace("_", "-")
    platform, delta = (("robot end poses", "the robot's rotation precision") if d.end_poses
                       else ("pan/tilt encoder angles", "the encoder resolution"))
    near, far = (min(d.board_distances_mm), max(d.board_distances_mm)) \
        if d.board_distances_mm else (np.nan, np.nan)
    facts = [
        ["dataset", str(ds.root)],
        ["platform", f"{platform} ({setup})"],
        ["camera", _camera_fact(d.camera, d.camera_source)],
        ["board", f"{ds.board.describe()}, {fmt(near / 1000, 2)}-{fmt(far / 1000, 2)} m from "
                  f"the camera (median {fmt(d.board_distance_mm / 1000, 2)} m)"],
        ["screening delta", f"{ds.precision_deg:g} deg, {delta} (interval theta_A +- "
                            f"{2 * ds.precision_deg:.4f} deg)"],
        ["groups", f"{len(ds.groups)} ({n_st} stations; board found in {found})"],
        ["measure triples", str(len(ds.measure))],
        ["images", str(n_img)],
        ["truth.json", "yes" if d.X_true is not None else "no"],
    ]
    return {"frame": ds.hand_eye_frames[0], "facts": facts,
            "pose": _pose(d.chosen) if d.chosen.ok else None,
            "used": used_groups(d.chosen.used_groups, len(ds.groups)),
            "refused": [[v.where, v.image or "-", v.reason]
                        for v in rejected_views(d.observations)]}


def _screening(d: ReportData) -> dict:
    """Pan/tilt: the paper's Table 1, a row per group. End poses: a row per motion between
    consecutive stations (a group may hold many), and a short row per group."""
    delta = d.dataset.precision_deg
    out = {"delta_deg": delta, "kept": sum(v.kept for v in d.verdicts),
           **figures.screening_figures(d.motions, delta)}
    if d.end_poses:
        return {**out, **_motion_rows(d)}
    n_m = max(len(v.theta_A_deg) for v in d.verdicts)
    head = ["group"] + [f"theta_A{k + 1}" for k in range(n_m)] + \
        [f"theta_B{k + 1}" for k in range(n_m)] + [f"interval {k + 1}" for k in range(n_m)] + \
        ["verdict", "why"]
    rows = []
    for v in d.verdicts:
        a = [fmt(v.theta_A_deg[k]) if k < len(v.theta_A_deg) else "" for k in range(n_m)]
        b = [fmt(v.theta_B_deg[k]) if v.theta_B_deg and k < len(v.theta_B_deg) else "-"
             for k in range(n_m)]
        iv = [f"({v.interval_deg[k][0]:.4f}, {v.interval_deg[k][1]:.4f})"
              if k < len(v.interval_deg) else "-" for k in range(n_m)]
        rows.append([f"g{v.index}"] + a + b + iv +
                    [Cell(flag="kept" if v.kept else "dropped"),
                     "" if v.kept else Cell(note=v.reason)])
    return {**out, "head": head, "rows": rows, "groups": None}


def _motion_rows(d: ReportData) -> dict:
    """The per-motion table of an end-pose dataset and its per-group verdicts."""
    head = ["motion", "theta_A", "theta_B", "theta_B - theta_A", "interval", "verdict"]
    rows = []
    for m in d.motions:
        # The figure's label first (motion k ends at station k), then its two stations.
        where = f"g{m.group} m{m.stations[1]}: s{m.stations[0]}-s{m.stations[1]}"
        interval = f"({m.interval_deg[0]:.4f}, {m.interval_deg[1]:.4f})"
        if m.missing:
            rows.append([where, fmt(m.theta_A_deg), "-", "-", interval,
                         Cell(note=f"no camera angle: {m.missing}")])
            continue
        rows.append([where, fmt(m.theta_A_deg), fmt(m.theta_B_deg),
                     f"{m.theta_B_deg - m.theta_A_deg:+.4f}", interval,
                     Cell(flag="inside" if m.inside else "outside")])
    groups = []
    for v, obs in zip(d.verdicts, d.observations):
        mine = [m for m in d.motions if m.group == v.index]
        seen = [m for m in mine if not m.missing]
        groups.append([f"g{v.index}", len(obs), sum(o.T_cam_board is not None for o in obs),
                       f"{sum(m.inside for m in seen)} of {len(seen)}",
                       Cell(flag="kept" if v.kept else "dropped")])
    return {"head": head, "rows": rows,
            "groups": {"head": ["group", "stations", "board found", "motions inside",
                                "verdict (bm)"], "rows": groups}}


def _methods(d: ReportData) -> dict:
    ref = d.chosen
    head = ["method", "groups used", "t_x", "t_y", "t_z", "roll", "pitch", "yaw",
            f"vs {ref.method}: rot (deg)", "trans (mm)"]
    if d.X_true is not None:
        head += ["vs truth: rot (deg)", "trans (mm)"]
    loo = d.leave_one_out
    if loo:
        head.append("held-out (px)")
    rows = []
    for oc in d.outcomes:
        if not oc.ok:
            rows.append([Cell(oc.method, flag="failed"),
                         Cell(note=oc.failure, colspan=len(head) - 1)])
            continue
        row = [oc.method + (" (chosen)" if oc is ref else ""),
               used_groups(oc.used_groups, len(d.verdicts))]
        row += [f"{v:+.3f}" for v in oc.X[:3, 3]] + [f"{v:+.4f}" for v in _rpy_deg(oc.X[:3, :3])]
        for other in [ref.X if ref.ok else None] + \
                ([d.X_true] if d.X_true is not None else []):
            row += ["-", "-"] if other is None else [
                fmt(np.degrees(rotation_error_rad(oc.X[:3, :3], other[:3, :3]))),
                fmt(float(np.linalg.norm(oc.X[:3, 3] - other[:3, 3])), 3)]
        if loo:
            row.append(fmt(loo[oc.method].rms_px, 3) if oc.method in loo else "-")
        rows.append(row)
    out = {"head": head, "rows": rows, "loo": None}
    if loo:
        # Per station and method: the station's corners predicted by X solved without it. A
        # row per station, so that an arm's many stations make the table longer, not wider.
        held = {m: {(h.group, h.station): h.prediction_rms_px for h in r.stations}
                for m, r in loo.items()}
        where = sorted({k for by_station in held.values() for k in by_station})
        out["loo"] = {
            "head": ["station"] + list(loo),
            "rows": [[f"g{g} s{st}"] + [fmt(held[m].get((g, st)), 2) for m in loo]
                     for g, st in where] + [["all"] + [fmt(r.rms_px, 3) for r in loo.values()]]}
    return out


# A correlation this strong between two of the head fit's parameters is worth a line.
STRONG_CORRELATION = 0.7


def _head(d: ReportData) -> dict | None:
    """The calibration file's head (--kinematics): each joint's calibrated axis, point,
    scale and backlash with their 1 sigma, the strong correlations of X's covariance with
    the head's parameters, the model choice and the held-out views."""
    if d.head is None:
        return None
    chain, record = d.head
    head = ["joint", "reads", "axis (unit)", "axis sigma (deg)", "point (mm)",
            "point sigma (mm)", "scale (ppm off 1)", "backlash (deg)"]
    rows = []
    for joint, sig in zip(chain.joints, record.sigmas if record else [{}] * len(chain.joints)):
        rows.append([joint.name, joint.reading,
                     " ".join(f"{v:+.5f}" for v in joint.axis),
                     fmt(sig.get("axis_sigma_deg", 0.0), 4),
                     " ".join(f"{v:+.3f}" for v in joint.point_mm),
                     fmt(sig.get("point_sigma_mm", 0.0), 3),
                     f"{(joint.scale - 1) * 1e6:+.0f} +- {sig.get('scale_sigma', 0.0) * 1e6:.0f}",
                     f"{joint.backlash_deg:.4f} +- {sig.get('backlash_sigma_deg', 0.0):.4f}"])
    correlations = []
    if record is not None and record.covariance is not None:
        sd = np.sqrt(np.clip(np.diag(record.covariance), 1e-300, None))
        rho = record.covariance / np.outer(sd, sd)
        names = record.covariance_names
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                if abs(rho[i, j]) >= STRONG_CORRELATION:
                    correlations.append(f"{names[i]} with {names[j]}: {rho[i, j]:+.2f}")
    return {"head": head, "rows": rows, "record": record, "correlations": correlations}


def used_groups(used: tuple[int, ...], n_groups: int) -> str:
    """"3 of 4: g0, g1, g3": how many groups a result used, and which when not all."""
    if not used or len(used) == n_groups:
        return f"{len(used)} of {n_groups}"
    return f"{len(used)} of {n_groups}: {', '.join(f'g{g}' for g in used)}"


def _measurement(d: ReportData) -> dict:
    head = ["method", "triple", "M_max", "M_mean", "D_max", "D_mean"]
    has_truth = any(np.isfinite(m.truth_rms_mm) for m in d.measurements)
    if has_truth:
        head.append("vs truth RMS")
    rows = []
    for m in d.measurements:
        if m.measurement is None:
            rows.append([m.method, m.triple if m.triple >= 0 else "-",
                         Cell(flag="failed", note=m.failure, colspan=len(head) - 2)])
            continue
        bm = m.measurement.metrics
        row = [m.method, m.triple] + [fmt(v, 3) for v in (bm.M_max_mm, bm.M_mean_mm,
                                                         bm.D_max_mm, bm.D_mean_mm)]
        if has_truth:
            row.append(fmt(m.truth_rms_mm, 3))
        rows.append(row)
    out = {"head": head, "rows": rows, "figures": None}
    chosen = [m for m in d.measurements if m.method == d.chosen.method and m.measurement]
    if chosen:
        figs = figures.measurement_figures(d.measurements, d.chosen.method,
                                           d.dataset.board.square_mm)
        out["figures"] = {"triple": chosen[0].triple, **figs}
    return out


def _residuals(d: ReportData) -> dict | None:
    if not d.residuals:
        return None
    rms = np.array([r.rms_px for r in d.residuals])
    size = d.camera.image_size
    return {"median_px": float(np.median(rms)), "worst_px": float(rms.max()),
            "detected": all(r.detected for r in d.residuals),
            "share": float(np.mean(coverage(d.residuals, size) > 0)),
            **figures.residual_figures(d.residuals, size,
                                       "end poses" if d.end_poses else "encoders")}


def render_report(d: ReportData) -> str:
    """The HTML page of :class:`ReportData`: self-contained, no request of any kind."""
    return render_page(
        "report.html.j2", d=d, titles=SECTION_TITLES, date=time.strftime("%Y-%m-%d %H:%M"),
        total_s=d.timings_s.get("total", 0.0), summary=_summary(d), screening=_screening(d),
        methods=_methods(d), head=_head(d),
        scene=scene_section(d.scenes, d.camera.image_size) if d.scenes else None,
        measurement=_measurement(d) if d.dataset.measure else None,
        residuals=_residuals(d))
