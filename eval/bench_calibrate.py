"""Accuracy of every calibration method on simulated sessions, and the time of `mmv calibrate`.

The figures of the core issue: on sessions of the reference platform (7 groups, alpha = beta =
10 deg, board at 0.6 m, 30 mm squares, rendered images with sensor noise and blur), the
median and 90th-percentile rotation (deg) and translation (mm) error of each method against
the truth, the share of groups the paper's screening keeps, the corner accuracy and speed of
both OpenCV detectors, and the wall time of `mmv calibrate` on the regression dataset with the
share spent in corner detection.

    python -m mmv.eval.bench_calibrate [--sessions 50] [--workers 2] [--detector sb] [--out FILE]

``--detector`` picks the detection the methods solve on (default "saddle", the CLI's default);
the corner accuracy of every detector is printed either way.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

from mmv.calibration.corners import DEFAULT_DETECTOR, grid_symmetries
from mmv.calibration.geometry import T_base_end_from_angles, rotation_error_rad
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.errors import MmvError
from mmv.eval.pool import add_scheduler_option, process_pool
from mmv.formats.dataset import load_dataset
from mmv.formats.records import pose_from_json
from mmv.session import Session
from mmv.sim.world import Scene, SimConfig
from mmv.sim.writer import simulate_session

REGRESSION = Path(__file__).resolve().parents[1] / "data" / "regression"
DETECTORS = ("sb", "classic", "saddle")


def reference_config(seed: int) -> SimConfig:
    """The reference platform of docs/method.md, as the core issue states it."""
    return SimConfig(groups=7, alpha_deg=10.0, beta_deg=10.0, distance_mm=600.0,
                     square_mm=30.0, inner_corners=(6, 6), measure_triples=0, seed=seed)


def one_session(seed: int, detector: str = DEFAULT_DETECTOR) -> dict:
    """Simulate, detect with every detector, and solve with every method on ``detector``'s."""
    config = reference_config(seed)
    with tempfile.TemporaryDirectory() as tmp:
        truth = simulate_session(config, Path(tmp))
        dataset = load_dataset(Path(tmp))
        scene = Scene(config)
        X_true = pose_from_json(truth["hand_eye"])
        out: dict = {"seed": seed, "detectors": {}, "methods": {}}
        sessions = {}
        for name in DETECTORS:
            session = Session.open(dataset, name, workers=1)
            sessions[name] = session
            obs, timings = session.observations, session.timings
            # A symmetric board's corner order is fixed only up to its symmetry, the same in
            # every view of a session (the motions cannot tell more): the errors are taken
            # under the symmetry that fits the session best, the identity on the others.
            perms = grid_symmetries(config.inner_corners)
            by_perm: list[list] = [[] for _ in perms]
            for g_obs, g_truth in zip(obs, truth["groups"]):
                for o, t in zip(g_obs, g_truth):
                    if o.q_px is None:
                        continue
                    T = T_base_end_from_angles(np.radians(t["true_pitch_deg"]),
                                               np.radians(t["true_yaw_deg"]))
                    q_true = scene.corners_px(T)
                    for k, perm in enumerate(perms):
                        by_perm[k].append(np.linalg.norm(o.q_px - q_true[perm][o.ids], axis=1))
            errors = min(by_perm, key=lambda e: sum(float(np.sum(v**2)) for v in e))
            n_images = sum(len(g) for g in dataset.groups)
            out["detectors"][name] = {
                "corner_errors_px": np.concatenate(errors).tolist() if errors else [],
                "found": len(errors), "images": n_images,
                "seconds_per_image": timings.steps["corner detection"] / n_images,
            }
        for method in METHODS:
            try:
                res = sessions[detector].solve(method)
            except MmvError as e:
                out["methods"][method] = {"failed": str(e)}
                continue
            out["methods"][method] = {
                "rotation_deg": float(np.degrees(rotation_error_rad(res.X[:3, :3],
                                                                    X_true[:3, :3]))),
                "translation_mm": float(np.linalg.norm(res.X[:3, 3] - X_true[:3, 3])),
                "kept": [bool(v.kept) for v in res.verdicts],
            }
        return out


def time_calibrate(repeats: int = 5) -> dict:
    """Median wall time of the `mmv calibrate` process on the regression dataset."""
    mmv = Path(sys.executable).with_name("mmv")
    walls, shares = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "c.json"
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([str(mmv), "calibrate", str(REGRESSION), "-o", str(out)],
                           check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
            steps = json.loads(out.read_text())["timings_s"]
            shares.append(steps["corner detection"] / steps["total"])
    return {"wall_s_median": float(np.median(walls)), "wall_s_all": walls,
            "detection_share_of_pipeline_median": float(np.median(shares)),
            "images": sum(len(g["stations"]) for g in
                          json.loads((REGRESSION / "dataset.json").read_text())["groups"])}


def summarise(sessions: list[dict]) -> dict:
    """Per method, the medians and RMS of its errors over the sessions."""
    table = {}
    for method in METHODS:
        rows = [s["methods"][method] for s in sessions]
        ok = [r for r in rows if "failed" not in r]
        entry = {"failures": len(rows) - len(ok), "sessions": len(rows)}
        if ok:
            rot = np.array([r["rotation_deg"] for r in ok])
            tra = np.array([r["translation_mm"] for r in ok])
            entry.update(rotation_deg_median=float(np.median(rot)),
                         rotation_deg_p90=float(np.percentile(rot, 90)),
                         translation_mm_median=float(np.median(tra)),
                         translation_mm_p90=float(np.percentile(tra, 90)))
        table[method] = entry
    kept = [k for s in sessions for k in s["methods"]["lm"]["kept"]] \
        if "kept" in sessions[0]["methods"]["lm"] else []
    detectors = {}
    for d in DETECTORS:
        e = np.concatenate([s["detectors"][d]["corner_errors_px"] for s in sessions])
        detectors[d] = {"rms_px": float(np.sqrt(np.mean(e**2))),
                        "p99_px": float(np.percentile(e, 99)),
                        "found": int(sum(s["detectors"][d]["found"] for s in sessions)),
                        "images": int(sum(s["detectors"][d]["images"] for s in sessions)),
                        "seconds_per_image": float(np.median(
                            [s["detectors"][d]["seconds_per_image"] for s in sessions]))}
    return {"methods": table, "screening_kept_share": float(np.mean(kept)) if kept else None,
            "sessions_with_no_group_kept": int(sum(not any(s["methods"]["lm"]["kept"])
                                                   for s in sessions)),
            "detectors": detectors}


def print_report(summary: dict, timing: dict, n: int, detector: str = DEFAULT_DETECTOR) -> None:
    """Print the method table, the screening share and the detectors' accuracy and time."""
    print(f"Reference platform, {n} rendered sessions (7 groups, alpha = beta = 10 deg, "
          f"0.6 m, 30 mm squares, 6x6 corners); methods on the {detector!r} detector's corners")
    print(f"{'method':>11} {'rot med':>9} {'rot p90':>9} {'trans med':>10} {'trans p90':>10}"
          f" {'failed':>7}")
    for m, e in summary["methods"].items():
        if "rotation_deg_median" in e:
            print(f"{m:>11} {e['rotation_deg_median']:9.4f} {e['rotation_deg_p90']:9.4f} "
                  f"{e['translation_mm_median']:10.3f} {e['translation_mm_p90']:10.3f} "
                  f"{e['failures']:4d}/{e['sessions']}")
        else:
            print(f"{m:>11} {'-':>9} {'-':>9} {'-':>10} {'-':>10} {e['failures']:4d}/"
                  f"{e['sessions']}")
    print("           (rotation in deg, translation in mm, against the truth)")
    share = summary["screening_kept_share"]
    print(f"Screening keeps {100 * share:.1f}% of groups; "
          f"{summary['sessions_with_no_group_kept']} sessions keep none")
    for d, e in summary["detectors"].items():
        print(f"Detector {d:>7}: corner error RMS {e['rms_px']:.4f} px, p99 {e['p99_px']:.4f} "
              f"px (up to the board's symmetry), found {e['found']}/{e['images']}, "
              f"{1000 * e['seconds_per_image']:.1f} ms per image")
    print(f"mmv calibrate on data/regression ({timing['images']} images): median wall "
          f"{timing['wall_s_median']:.2f} s per process; corner detection is "
          f"{100 * timing['detection_share_of_pipeline_median']:.0f}% of the pipeline time")


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark from the command line (``--help``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    add_scheduler_option(parser)
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--detector", choices=DETECTORS, default=DEFAULT_DETECTOR,
                        help="the detection the methods solve on")
    parser.add_argument("--out", type=Path, default=None, help="Write the figures as JSON.")
    parser.add_argument("--timing-only", action="store_true",
                        help="Only time mmv calibrate on the regression dataset.")
    args = parser.parse_args(argv)
    if args.timing_only:
        t = time_calibrate()
        print(f"mmv calibrate on data/regression ({t['images']} images): median wall "
              f"{t['wall_s_median']:.2f} s per process; corner detection is "
              f"{100 * t['detection_share_of_pipeline_median']:.0f}% of the pipeline time")
        return
    seeds = list(range(args.first_seed, args.first_seed + args.sessions))
    sessions = []
    with process_pool(args.workers, args.scheduler) as pool:
        for i, s in enumerate(pool.map(partial(one_session, detector=args.detector), seeds),
                              1):
            sessions.append(s)
            print(f"\rsessions {i}/{len(seeds)}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    summary = summarise(sessions)
    timing = time_calibrate()
    print_report(summary, timing, len(sessions), args.detector)
    if args.out:
        args.out.write_text(json.dumps({"summary": summary, "calibrate_timing": timing,
                                        "seeds": seeds, "detector": args.detector},
                                       indent=2) + "\n")


if __name__ == "__main__":
    main()
