"""The measuring figures of motion stereo, in the layout of the paper's Table 2.

On simulated sessions of the reference platform (30 mm squares at 0.7 m, 6x6 = 36 inner
corners, alpha = beta = 10 deg, rendered images, 7 groups, encoders of 0.036 deg) each session
is calibrated with bm, lm, cm, park and refine (:func:`mmv.session.calibrate_dataset`, detection
included), and its measure triples are triangulated with each of those X and with the true
one (:func:`mmv.measure.measure_dataset`). Reported per method: the paper's M and D (mean and
range over the triples), the RMS distance of the points to the simulator's truth, and the
error of X. Then the time of one measure triple, detection included (median of ``--timing-runs``
runs), with the share spent in corner detection.

Run: ``.venv/bin/python -m mmv.eval.bench_measure --out bench_measure.json``.

``--honesty`` runs the study of the error model's honesty instead, on the default 6x6
(symmetric) board: arm sessions, eye-to-hand arm sessions and pan/tilt sessions with the board
mounted at 0, 90 and 180 deg, each calibrated with refine (``calibration.json`` written and
read back, as ``mmv calibrate`` and ``mmv measure`` do) and measured. Reported per kind: how
often the measured corner ids agree with the calibration's ``T_base_board`` (and with the
truth, under the turn that takes the calibration's board onto the truth's: a symmetric board's
order is only ever the calibration's), the ratio of the points' actual RMS error to their
predicted 1 sigma (1 is honest), the calibration check's scatter ratio, and with a wrong X
(moved by 100 mm, turned by 5 deg, another rig's) the M_mean and how often the check warns.
``.venv/bin/python -m mmv.eval.bench_measure --honesty --sessions 9``. """

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec, rotation_error_rad
from mmv.calibration.orientation import board_turns
from mmv.errors import MmvError
from mmv.eval.pool import add_scheduler_option, process_pool
from mmv.formats.calibration_file import Calibration, calibration_json, load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.files import read_json, write_json_atomic
from mmv.formats.records import pose_from_json
from mmv.measure import measure_dataset
from mmv.session import calibrate_dataset
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

METHODS = ("bm", "lm", "cm", "park", "refine")
ROWS = ("truth",) + METHODS
METRICS = ("M_max_mm", "M_mean_mm", "D_max_mm", "D_mean_mm")
# docs/method.md, "Measuring with the calibration": the paper's ranges with its method (BM).
PAPER_BM = {"M_max_mm": (2.7, 3.8), "M_mean_mm": (0.41, 0.58), "D_max_mm": (2.2, 2.5),
            "D_mean_mm": (0.35, 0.44)}


def reference_config(seed: int, groups: int = 7, measure_triples: int = 2) -> SimConfig:
    """The reference platform of docs/method.md at 0.7 m."""
    return SimConfig(groups=groups, measure_triples=measure_triples, distance_mm=700.0,
                     alpha_deg=10.0, beta_deg=10.0, inner_corners=(6, 6), square_mm=30.0,
                     seed=seed)


def _calibration(X: np.ndarray, camera, method: str) -> Calibration:
    return Calibration(Path(f"<{method}>"), method, X, camera)


def run_session(seed: int, measure_triples: int) -> dict:
    """Simulate one session, calibrate it four ways, measure its triples five ways."""
    config = reference_config(seed, measure_triples=measure_triples)
    with tempfile.TemporaryDirectory(prefix="bench_measure_") as tmp:
        truth = simulate_session(config, Path(tmp))
        dataset = load_dataset(Path(tmp))
        X_true = config.true_hand_eye()
        p_true = np.array(truth["corners_base_mm"])
        calibrations = {"truth": _calibration(X_true, dataset.camera, "truth")}
        out: dict = {"seed": seed, "methods": {}}
        for method in METHODS:
            try:
                run = calibrate_dataset(dataset, method, workers=1)
            except MmvError as e:
                out["methods"][method] = {"failure": str(e)}
                continue
            calibrations[method] = _calibration(run.result.X, run.camera, method)
        for name, cal in calibrations.items():
            measured = measure_dataset(dataset, cal, workers=1, ransac_seed=seed)
            rec: dict = {
                "X_rotation_error_deg": float(np.degrees(rotation_error_rad(cal.X[:3, :3],
                                                                            X_true[:3, :3]))),
                "X_translation_error_mm": float(np.linalg.norm(cal.X[:3, 3] - X_true[:3, 3])),
                "triples": [],
            }
            for t in measured.triples:
                if t.measurement is None:
                    rec["triples"].append({"failure": t.failure})
                    continue
                m = t.measurement
                err_mm = np.linalg.norm(m.points_base_mm - p_true, axis=1)
                rec["triples"].append({
                    **{k: float(getattr(m.metrics, k)) for k in METRICS},
                    "rms_to_truth_mm": float(np.sqrt(np.mean(err_mm**2))),
                    "ransac_D_mean_mm": m.ransac.D_mean_mm,
                })
            out["methods"][name] = rec
    return out


def time_triples(seed: int, runs: int) -> dict:
    """Seconds of one measure triple (``measure_dataset`` on a one-triple dataset), per run.

    One untimed run first, so that the median is not about first-call costs (imports, caches).
    """
    config = reference_config(seed, groups=0, measure_triples=runs)
    with tempfile.TemporaryDirectory(prefix="bench_measure_t_") as tmp:
        simulate_session(config, Path(tmp))
        dataset = load_dataset(Path(tmp))
        cal = _calibration(config.true_hand_eye(), dataset.camera, "truth")
        one = [dataclasses.replace(dataset, measure=(t,)) for t in dataset.measure]
        t0 = time.perf_counter()
        measure_dataset(one[0], cal, ransac_seed=seed)
        cold_s = time.perf_counter() - t0
        total_s, detection_s = [], []
        for ds in one:
            run = measure_dataset(ds, cal, ransac_seed=seed)
            total_s.append(run.timings.steps["total"])
            detection_s.append(run.timings.steps["corner detection"])
    total, det = np.array(total_s), np.array(detection_s)
    # Other work on the machine slows detection several-fold; the load says how quiet it was.
    return {"runs": runs, "load_average_1min": os.getloadavg()[0], "cold_first_run_s": cold_s,
            "median_s": float(np.median(total)),
            "median_detection_s": float(np.median(det)),
            "detection_share": float(np.sum(det) / np.sum(total)),
            "total_s": total_s, "detection_s": detection_s}


def summarise(sessions: list[dict]) -> dict:
    """Per method: mean, min and max of each metric over all measured triples."""
    out = {}
    for name in ROWS:
        recs = [s["methods"][name] for s in sessions if "triples" in s["methods"].get(name, {})]
        triples = [t for r in recs for t in r["triples"] if "failure" not in t]
        row: dict = {"triples": len(triples),
                     "failed_triples": sum("failure" in t for r in recs for t in r["triples"]),
                     "failed_calibrations": len(sessions) - len(recs)}
        for key in METRICS + ("ransac_D_mean_mm",):
            v = np.array([t[key] for t in triples])
            row[key] = {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())} \
                if v.size else None
        rms = np.array([t["rms_to_truth_mm"] for t in triples])
        row["rms_to_truth_mm"] = float(np.sqrt(np.mean(rms**2))) if rms.size else None
        for key in ("X_rotation_error_deg", "X_translation_error_mm"):
            row[key] = float(np.median([r[key] for r in recs])) if recs else None
        out[name] = row
    return out


def format_table(summary: dict, timing: dict, n_sessions: int) -> str:
    """The table the benchmark prints: per method, the paper's metrics and the errors."""
    head = (f"{'method':8s}" + "".join(f"{k[:-3]:>18s}" for k in METRICS) +
            f"{'RMS to truth':>14s}{'X err deg':>11s}{'X err mm':>10s}{'triples':>9s}")
    lines = [f"Reference platform, {n_sessions} sessions: 30 mm squares at 0.7 m, 6x6 corners, "
             "alpha = beta = 10 deg, 7 groups, rendered images",
             "Metrics in mm: mean [min-max] over the triples; X errors: median over sessions",
             head]
    for name, row in summary.items():
        cells = "".join(
            f"{row[k]['mean']:7.2f} [{row[k]['min']:4.2f}-{row[k]['max']:5.2f}]"
            if row[k] else f"{'-':>18s}" for k in METRICS)
        rms = f"{row['rms_to_truth_mm']:11.2f} mm" if row["rms_to_truth_mm"] is not None \
            else f"{'-':>14s}"
        xe = f"{row['X_rotation_error_deg']:11.4f}{row['X_translation_error_mm']:10.2f}" \
            if row["X_rotation_error_deg"] is not None else f"{'-':>11s}{'-':>10s}"
        failed = row["failed_triples"] + row["failed_calibrations"]
        lines.append(f"{name:8s}{cells}{rms}{xe}{row['triples']:6d}" +
                     (f" ({failed} failed)" if failed else ""))
    lines.append(f"{'paper BM':8s}" + "".join(
        f"{'':7s} [{lo:4.2f}-{hi:5.2f}]" for lo, hi in (PAPER_BM[k] for k in METRICS)))
    lines.append(
        f"One measure triple (3 images, detection included): median {timing['median_s']:.3f} s "
        f"of {timing['runs']} runs, corner detection {100 * timing['detection_share']:.0f}% "
        f"(first, cold run {timing['cold_first_run_s']:.3f} s; load average "
        f"{timing['load_average_1min']:.2f} on {os.cpu_count()} cores)")
    return "\n".join(lines)


# --- honesty: corner order, sigma honesty and the calibration check ---------------------

HONESTY_KINDS: dict[str, dict[str, Any]] = {
    "arm": dict(arm=True, groups=3, measure_triples=2),
    "arm eye-to-hand": dict(arm=True, eye_to_hand=True, groups=3, measure_triples=2),
    "pan/tilt": dict(measure_triples=2),
    "pan/tilt roll 90": dict(board_roll_deg=90.0, measure_triples=2),
    "pan/tilt roll 180": dict(board_roll_deg=180.0, measure_triples=2),
}
# The wrong calibrations of the issue: X moved, X turned (about an axis across the optical
# one), and another rig's X (the arm's on a pan/tilt session and the reverse).
WRONG_X = {"moved 100 mm": homogeneous(np.eye(3), [100.0, 0.0, 0.0]),
           "turned 5 deg": homogeneous(matrix_from_rotvec(np.radians([5.0, 0.0, 0.0])),
                                       [0.0, 0.0, 0.0])}


def nearest_turn(points_mm: np.ndarray, ids: np.ndarray, corners_mm: np.ndarray,
                 turns: list[np.ndarray]) -> int:
    """Which of the board's turns puts ``corners_mm`` (every corner, id order) nearest the
    measured ``points_mm`` of ``ids``: 0 when the ids agree. The nearest, not within a
    distance: pan/tilt triples are off by up to tens of mm in depth."""
    return int(np.argmin([np.sqrt(np.mean(np.sum((points_mm - corners_mm[t[ids]]) ** 2,
                                                 axis=1))) for t in turns]))


def _with_X(path: Path, X: np.ndarray, out: Path) -> Path:
    """A copy of the calibration file at ``path`` holding X instead."""
    raw = read_json(path, "calibration file")
    raw["hand_eye"] = {"R": X[:3, :3].tolist(), "t_mm": X[:3, 3].tolist(),
                       "parent": raw["hand_eye"].get("parent", "end"), "child": "camera"}
    write_json_atomic(out, raw)
    return out


def honesty_session(kind: str, seed: int) -> dict:
    """Simulate one session of ``kind``, calibrate it with refine, measure it with that
    calibration and with the wrong ones, and compare with the truth."""
    config = SimConfig(seed=seed, **HONESTY_KINDS[kind])
    out: dict = {"kind": kind, "seed": seed}
    with tempfile.TemporaryDirectory(prefix="bench_measure_h_") as tmp:
        root = Path(tmp)
        truth = simulate_session(config, root)
        dataset = load_dataset(root)
        try:
            run = calibrate_dataset(dataset, "refine", workers=1)
        except MmvError as e:
            return out | {"failure": str(e)}
        path = root / "calibration.json"
        write_json_atomic(path, calibration_json(run, dataset.notes, dataset.setup, dataset))
        raw = read_json(path, "calibration file")
        T_board = pose_from_json(raw["T_base_board"])
        p_board = dataset.board.corners_mm()
        cal_corners = p_board @ T_board[:3, :3].T + T_board[:3, 3]
        p_true = np.array(truth["corners_base_mm"])
        # The turn of the board's ids that takes the calibration's board onto the truth's.
        turns = board_turns(dataset.board.inner_corners)
        offsets = [float(np.sqrt(np.mean(np.sum((cal_corners - p_true[t]) ** 2, axis=1))))
                   for t in turns]
        turn = turns[int(np.argmin(offsets))]
        out.update(calibration_turned=bool(np.argmin(offsets) != 0),
                   calibration_board_to_truth_mm=min(offsets), triples=[])
        measured = measure_dataset(dataset, load_calibration(path), workers=1)
        out["warnings"] = list(measured.warnings)
        for t in measured.triples:
            m = t.measurement
            if m is None:
                out["triples"].append({"failure": t.failure})
                continue
            assert m.ids is not None and m.uncertainty is not None and m.check is not None
            err = m.points_base_mm - p_true[turn[m.ids]]
            C = m.uncertainty.covariance_mm2
            out["triples"].append({
                "to_calibration_mm": float(np.median(np.linalg.norm(
                    m.points_base_mm - cal_corners[m.ids], axis=1))),
                "turn_to_calibration": nearest_turn(m.points_base_mm, m.ids, cal_corners,
                                                    turns),
                "turn_to_truth": nearest_turn(m.points_base_mm, m.ids, p_true, turns),
                "error_sq_mm2": float(np.sum(err**2)),
                "predicted_var_mm2": float(np.trace(C, axis1=1, axis2=2).sum()),
                "mahalanobis_sq": float(np.einsum("ni,ni->", err,
                                                  np.linalg.solve(C, err[..., None])[..., 0])),
                "corners": len(m.ids), "check_ratio": m.check.ratio,
                "check_reprojection_ratio": m.check.reprojection_ratio, "fits": m.check.fits,
                "M_mean_mm": m.metrics.M_mean_mm})
        X = run.result.X
        other = SimConfig(arm=not config.arm).true_hand_eye()
        wrongs = {name: X @ T for name, T in WRONG_X.items()} | {"another rig's": other}
        out["wrong_X"] = {}
        for name, X_wrong in wrongs.items():
            cal = load_calibration(_with_X(path, X_wrong, root / "wrong.json"))
            try:
                bad = measure_dataset(dataset, cal, workers=1)
            except MmvError as e:
                out["wrong_X"][name] = {"failure": str(e)}
                continue
            ok = [t.measurement for t in bad.triples if t.measurement is not None]
            out["wrong_X"][name] = {
                "M_mean_mm": [m.metrics.M_mean_mm for m in ok],
                "check_ratios": [[m.check.ratio, m.check.reprojection_ratio] for m in ok
                                 if m.check is not None],
                "warned": [m.check is not None and not m.check.fits for m in ok],
                "refused": [t.failure for t in bad.triples if t.measurement is None]}
    return out


def summarise_honesty(sessions: list[dict]) -> dict:
    """Per kind: agreement of the ids, sigma honesty, the check's ratios, the wrong X."""
    out = {}
    for kind in HONESTY_KINDS:
        mine = [s for s in sessions if s["kind"] == kind and "failure" not in s]
        triples = [t for s in mine for t in s["triples"] if "failure" not in t]
        if not triples:
            out[kind] = {"sessions": len(mine), "triples": 0}
            continue
        err = sum(t["error_sq_mm2"] for t in triples)
        var = sum(t["predicted_var_mm2"] for t in triples)
        n = sum(t["corners"] for t in triples)
        row: dict = {
            "sessions": len(mine), "triples": len(triples),
            "failed_triples": sum("failure" in t for s in mine for t in s["triples"]),
            "calibration_turned_against_truth": sum(s["calibration_turned"] for s in mine),
            "ids_agree_with_calibration": sum(t["turn_to_calibration"] == 0
                                              for t in triples),
            "ids_agree_with_truth_unturned": sum(t["turn_to_truth"] == 0 for t in triples),
            "to_calibration_mm": float(np.median([t["to_calibration_mm"] for t in triples])),
            "error_over_sigma": float(np.sqrt(err / var)),
            "median_triple_error_over_sigma": float(np.median(
                [np.sqrt(t["error_sq_mm2"] / t["predicted_var_mm2"]) for t in triples])),
            "mahalanobis_per_axis": float(np.sqrt(sum(t["mahalanobis_sq"] for t in triples)
                                                  / (3 * n))),
            "per_triple_error_over_sigma": [float(np.sqrt(t["error_sq_mm2"] /
                                                          t["predicted_var_mm2"]))
                                            for t in triples],
            "check_ratio": [t["check_ratio"] for t in triples],
            "check_reprojection_ratio": [t["check_reprojection_ratio"] for t in triples],
            "false_warnings": sum(not t["fits"] for t in triples),
            "M_mean_mm": [t["M_mean_mm"] for t in triples], "wrong_X": {}}
        for name in ("moved 100 mm", "turned 5 deg", "another rig's"):
            recs = [s["wrong_X"][name] for s in mine]
            M = [v for r in recs for v in r.get("M_mean_mm", [])]
            ratios = [min(r) for rec in recs for r in rec.get("check_ratios", [])]
            row["wrong_X"][name] = {
                "M_mean_mm": [min(M), max(M)] if M else None,
                "smaller_check_ratio": [min(ratios), max(ratios)] if ratios else None,
                "warned": sum(w for r in recs for w in r.get("warned", [])),
                "measured": sum(len(r.get("warned", [])) for r in recs),
                "refused": sum(len(r.get("refused", [])) + ("failure" in r) for r in recs)}
        out[kind] = row
    return out


def format_honesty(summary: dict) -> str:
    """The table ``--honesty`` prints."""
    lines = ["Default 6x6 board, refine. ids=cal, ids=truth: triples whose nearest board "
             "turn is none; cal turned: sessions whose calibration board is turned against the "
             "truth's; err/sigma: RMS point error over RMS predicted 1 sigma (pooled, and the "
             "median triple's); mahal.: sqrt(mean e' C^-1 e / 3)",
             f"{'kind':18s}{'triples':>8s}{'ids=cal':>8s}{'ids=truth':>10s}{'cal turned':>11s}"
             f"{'err/sigma':>10s}{'median':>8s}{'mahal.':>8s}{'edge ratio':>13s}"
             f"{'resid. ratio':>13s}{'false warn':>11s}"]
    for kind, row in summary.items():
        if not row["triples"]:
            lines.append(f"{kind:18s}{0:8d}")
            continue
        cr, rr = row["check_ratio"], row["check_reprojection_ratio"]
        lines.append(
            f"{kind:18s}{row['triples']:8d}{row['ids_agree_with_calibration']:8d}"
            f"{row['ids_agree_with_truth_unturned']:10d}"
            f"{row['calibration_turned_against_truth']:7d}/{row['sessions']:<3d}"
            f"{row['error_over_sigma']:10.2f}{row['median_triple_error_over_sigma']:8.2f}"
            f"{row['mahalanobis_per_axis']:8.2f}"
            f"{min(cr):7.2f}-{max(cr):<5.2f}{min(rr):7.2f}-{max(rr):<5.2f}"
            f"{row['false_warnings']:11d}")
    lines.append("Wrong X: M_mean range (mm), the smaller of the check's two ratios (range), "
                 "triples warned / measured, refused")
    for kind, row in summary.items():
        for name, w in row.get("wrong_X", {}).items():
            M = f"{w['M_mean_mm'][0]:.2f}-{w['M_mean_mm'][1]:.2f}" if w["M_mean_mm"] else "-"
            c = w["smaller_check_ratio"]
            r = f"{c[0]:.1f}-{c[1]:.0f}" if c else "-"
            lines.append(f"  {kind:18s}{name:15s} M_mean {M:>13s}  ratio {r:>11s}  warned "
                         f"{w['warned']}/{w['measured']}  refused {w['refused']}")
    return "\n".join(lines)


def honesty_main(args: argparse.Namespace) -> dict:
    """``--honesty``: :func:`honesty_session` over ``args.sessions`` seeds of every kind."""
    t0 = time.perf_counter()
    jobs = [(kind, args.seed + i) for kind in HONESTY_KINDS for i in range(args.sessions)]
    with process_pool(args.jobs, args.scheduler) as pool:
        sessions = list(pool.map(honesty_session, *zip(*jobs)))
    summary = summarise_honesty(sessions)
    print(format_honesty(summary))
    result = {"summary": summary, "sessions": sessions, "wall_s": time.perf_counter() - t0}
    print(f"wall time {result['wall_s']:.0f} s")
    if args.out is not None:
        write_json_atomic(args.out, result)
        print(f"wrote {args.out}")
    return result


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark from the command line (``--help``); returns its summary."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=8, help="simulated sessions")
    parser.add_argument("--triples", type=int, default=2, help="measure triples per session")
    parser.add_argument("--seed", type=int, default=0, help="first session's seed")
    parser.add_argument("--jobs", type=int, default=2, help="processes over sessions")
    add_scheduler_option(parser)
    parser.add_argument("--timing-runs", type=int, default=10)
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    parser.add_argument("--honesty", action="store_true",
                        help="the corner-order, sigma and calibration-check study instead")
    args = parser.parse_args(argv)
    if args.honesty:
        return honesty_main(args)

    t0 = time.perf_counter()
    seeds = [args.seed + i for i in range(args.sessions)]
    with process_pool(args.jobs, args.scheduler) as pool:
        sessions = list(pool.map(run_session, seeds, [args.triples] * len(seeds)))
    # Timed alone, after the pool, so that no other session competes for the cores.
    timing = time_triples(args.seed + 1000, args.timing_runs)
    summary = summarise(sessions)
    print(format_table(summary, timing, len(sessions)))
    result = {"config": dataclasses.asdict(reference_config(args.seed)) | {
                  "sessions": args.sessions, "triples_per_session": args.triples},
              "paper_bm": PAPER_BM, "summary": summary, "timing": timing,
              "sessions": sessions, "wall_s": time.perf_counter() - t0}
    print(f"wall time {result['wall_s']:.0f} s")
    if args.out is not None:
        write_json_atomic(args.out, result)
        print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
