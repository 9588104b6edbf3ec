"""The measuring figures of issue 3, in the layout of the paper's Table 2.

On simulated sessions of the reference platform (30 mm squares at 0.7 m, 6x6 = 36 inner
corners, alpha = beta = 10 deg, rendered images, 7 groups, encoders of 0.036 deg) each session
is calibrated with bm, lm, cm, park and refine (:func:`mmv.session.calibrate_dataset`, detection
included), and its measure triples are triangulated with each of those X and with the true
one (:func:`mmv.measure.measure_dataset`). Reported per method: the paper's M and D (mean and
range over the triples), the RMS distance of the points to the simulator's truth, and the
error of X. Then the time of one measure triple, detection included (median of ``--timing-runs``
runs), with the share spent in corner detection.

Run: ``.venv/bin/python -m mmv.eval.bench_measure --out bench_measure.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.dataset import load_dataset
from mmv.errors import MmvError
from mmv.eval.pool import add_scheduler_option, process_pool
from mmv.files import write_json_atomic
from mmv.measure import measure_dataset
from mmv.results import Calibration
from mmv.session import calibrate_dataset
from mmv.simulator import SimConfig, simulate_session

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
            run = measure_dataset(dataset, cal, workers=1, ransac_seed=seed)
            rec: dict = {
                "X_rotation_error_deg": float(np.degrees(rotation_error_rad(cal.X[:3, :3],
                                                                            X_true[:3, :3]))),
                "X_translation_error_mm": float(np.linalg.norm(cal.X[:3, 3] - X_true[:3, 3])),
                "triples": [],
            }
            for t in run.triples:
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
    args = parser.parse_args(argv)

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
