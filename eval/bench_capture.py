"""A capture through the real driver against the simulated unit calibrates like a simulation.

The hardware issue's check: ``mmv capture --simulate`` (the capture loop, the PTU driver over a
real pty, the simulated camera rendering what the unit's true angles show) and ``mmv simulate``
(the same scene rendered directly) are calibrated with the same methods; their errors against
their truth.json should be alike. Also the wall time per captured station.

    python -m mmv.eval.bench_capture [--sessions 10] [--workers 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.eval.pool import add_scheduler_option, process_pool
from mmv.formats.dataset import load_dataset
from mmv.formats.records import pose_from_json
from mmv.session import calibrate_dataset

METHODS = ("bm", "park", "refine")


def one_seed(seed: int) -> dict:
    """Both kinds of session for one seed, each calibrated with every method."""
    from mmv.capture import PlanOptions
    from mmv.sim.camera import SimRig, capture_simulated
    from mmv.sim.world import SimConfig
    from mmv.sim.writer import simulate_session

    out: dict = {"seed": seed}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("capture", "simulate"):
            folder = Path(tmp) / kind
            t0 = time.perf_counter()
            if kind == "capture":
                capture_simulated(folder, rig=SimRig(SimConfig(seed=seed)),
                                  options=PlanOptions(groups=7, measure=0, seed=seed))
            else:
                simulate_session(SimConfig(groups=7, measure_triples=0, seed=seed), folder)
            seconds = time.perf_counter() - t0
            X_true = pose_from_json(json.loads((folder / "truth.json").read_text())["hand_eye"])
            dataset = load_dataset(folder)
            rec = {"seconds_per_station": seconds / sum(len(g) for g in dataset.groups)}
            for method in METHODS:
                X = calibrate_dataset(dataset, method, workers=1).result.X
                rec[method] = (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
                               float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))
            out[kind] = rec
    return out


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark from the command line (``--help``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    add_scheduler_option(parser)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    records = []
    with process_pool(args.workers, args.scheduler) as pool:
        for i, r in enumerate(pool.map(one_seed, range(args.sessions)), 1):
            records.append(r)
            print(f"\rsessions {i}/{args.sessions}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    print(f"{args.sessions} seeds, 7 groups each; error against truth.json: median / max")
    print(f"{'session':>9} {'method':>7} {'rotation deg':>18} {'translation mm':>18}")
    for kind in ("capture", "simulate"):
        for method in METHODS:
            e = np.array([r[kind][method] for r in records])
            print(f"{kind:>9} {method:>7} {np.median(e[:, 0]):8.4f} / {e[:, 0].max():7.4f} "
                  f"{np.median(e[:, 1]):8.3f} / {e[:, 1].max():7.3f}")
    for kind in ("capture", "simulate"):
        s = np.median([r[kind]["seconds_per_station"] for r in records])
        print(f"{kind}: {s:.2f} s per station (median; rendering included)")
    if args.out:
        args.out.write_text(json.dumps(records, indent=1) + "\n")


if __name__ == "__main__":
    main()
