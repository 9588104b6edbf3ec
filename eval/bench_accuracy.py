"""Accuracy of every hand-eye method against the truth and the Cramér-Rao bound.

One run, side by side: the reference scenario (docs/method.md's platform, 7 groups, alpha = beta =
10 deg, 600 mm, 30 mm squares, corner noise 0.1 px, encoder 0.036 deg) and its variations,
including sessions with outliers. For speed the corners are drawn directly (corner sessions of
:func:`mmv.sim.synthetic.synthesize`, with its :class:`~mmv.sim.synthetic.Outliers`) and the
pose-based methods get PnP poses of them; every method is solved through the session's
``solve``.
The bound is computed per session from the Fisher information of the refinement's own MAP
residuals at the TRUE parameters (:func:`mmv.calibration.crb.hand_eye_crb`), on the
outlier-free version of the session.

Run: ``.venv/bin/python -m mmv.eval.bench_accuracy [--sessions N] [--workers W] [--out F]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.methods import METHOD_NAMES
from mmv.eval.pool import add_scheduler_option, process_pool

Array = NDArray[np.float64]

METHODS = METHOD_NAMES
REFERENCE = {"groups": 7, "alpha_deg": 10.0, "beta_deg": 10.0, "distance_mm": 600.0,
             "square_mm": 30.0, "corner_noise_px": 0.1, "encoder_resolution_deg": 0.036}


@dataclass(frozen=True)
class Scenario:
    """One row: simulator settings and the outliers to inject.

    slip : a slip of U(0.2, 0.5) deg between encoder and camera (pitch, from station 1 or 2 to
        the group's end) in one group in five.
    hidden : this many stations show only part of the board (a random 40-60% of the corners).
    blurred : this many stations have 1.0 px corner noise.
    """

    name: str
    config: dict = field(default_factory=dict)
    slip: bool = False
    hidden: int = 0
    blurred: int = 0


SCENARIOS = (
    Scenario("reference"),
    Scenario("noise 0.05 px", {"corner_noise_px": 0.05}),
    Scenario("noise 0.2 px", {"corner_noise_px": 0.2}),
    Scenario("0.5 m, 25 mm", {"distance_mm": 500.0, "square_mm": 25.0}),
    Scenario("0.7 m, 30 mm", {"distance_mm": 700.0, "square_mm": 30.0}),
    Scenario("1.0 m, 55 mm", {"distance_mm": 1000.0, "square_mm": 55.0}),
    Scenario("5 groups", {"groups": 5}),
    Scenario("15 groups", {"groups": 15}),
    Scenario("slip 1 group in 5", slip=True),
    Scenario("3 partly hidden", hidden=3),
    Scenario("2 blurred", blurred=2),
    Scenario("all outliers", slip=True, hidden=3, blurred=2),
)


def bound_stations(synthetic, session) -> list:
    """The outlier-free version of a corner session's stations (``session``, the
    :class:`~mmv.sim.synthetic.SyntheticSession` ``synthetic``'s), for the bound: every corner of
    every station, at the protocol's true pose (the observed pixels do not enter the
    information, so the true ones stand in)."""
    from dataclasses import replace

    scene = synthetic.scene
    return [replace(s, q_px=scene.corners_px(synthetic.groups[s.group][s.station].T_view_true),
                    p_board_mm=scene.corners_board)
            for s in session.stations]


def _run_methods(session) -> tuple[dict[str, Array | None], Array | None]:
    """X (4, 4) of every method, None where it failed; and refine's predicted (6, 6)
    covariance of X (rad, mm), None where it failed."""
    from mmv.errors import GeometryError

    out: dict[str, Array | None] = {}
    covariance = None
    for method in METHODS:
        try:
            result = session.solve(method)
        except GeometryError:
            out[method] = None
            continue
        out[method] = result.X
        if result.covariance is not None:
            covariance = result.covariance
    return out, covariance


def _one(task: tuple[int, int, int]) -> dict:
    """One session of one scenario: every method's errors and the bound."""
    from mmv.calibration.crb import hand_eye_crb
    from mmv.calibration.geometry import rotation_error_rad
    from mmv.sim.synthetic import Outliers, synthesize
    from mmv.sim.world import SimConfig

    index, seed, base_seed = task
    sc = SCENARIOS[index]
    cfg = SimConfig(**{**REFERENCE, **sc.config, "measure_triples": 0, "seed": seed})
    rng = np.random.default_rng([base_seed, index, seed])
    synthetic = synthesize(cfg, corners=True, outliers=Outliers(sc.slip, sc.hidden, sc.blurred),
                           rng=rng)
    session = synthetic.session()
    scene = synthetic.scene
    X_true = scene.X
    bound = hand_eye_crb(bound_stations(synthetic, session), scene.camera, session.prior, X_true,
                         scene.T_base_board,
                         [synthetic.groups[s.group][s.station].T_view_true
                          for s in session.stations], cfg.corner_noise_px)
    errors = {}
    estimates, covariance = _run_methods(session)
    for method, X in estimates.items():
        if X is None:
            errors[method] = None
        else:
            errors[method] = (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
                              float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))
    predicted = None
    if covariance is not None:
        predicted = (float(np.degrees(1.0) ** 2 * np.trace(covariance[:3, :3])),
                     float(np.trace(covariance[3:, 3:])))
    return {"scenario": index, "errors": errors,
            "refine_predicted_rot_deg2_t_mm2": predicted,
            "bound_rot_deg2": bound.rotation_rms_deg**2,
            "bound_t_mm2": bound.translation_rms_mm**2}


def summarise(records: list[dict]) -> list[dict]:
    """Per scenario and method: median and rms errors, failure rate, ratio to the bound."""
    rows = []
    for index, sc in enumerate(SCENARIOS):
        recs = [r for r in records if r["scenario"] == index]
        if not recs:
            continue
        b_rot = float(np.sqrt(np.mean([r["bound_rot_deg2"] for r in recs])))
        b_t = float(np.sqrt(np.mean([r["bound_t_mm2"] for r in recs])))
        for method in METHODS:
            ok = np.array([r["errors"][method] for r in recs if r["errors"][method] is not None])
            row = {"scenario": sc.name, "method": method, "sessions": len(recs),
                   "failure_rate": 1.0 - len(ok) / len(recs),
                   "bound_rms_rot_deg": b_rot, "bound_rms_t_mm": b_t}
            if len(ok):
                rms = np.sqrt(np.mean(ok**2, axis=0))
                row.update(median_rot_deg=float(np.median(ok[:, 0])),
                           rms_rot_deg=float(rms[0]),
                           median_t_mm=float(np.median(ok[:, 1])), rms_t_mm=float(rms[1]),
                           ratio_rot=float(rms[0] / b_rot), ratio_t=float(rms[1] / b_t))
            predicted = [r["refine_predicted_rot_deg2_t_mm2"] for r in recs
                         if r.get("refine_predicted_rot_deg2_t_mm2") is not None]
            if method == "refine" and predicted:
                # The covariance's promise against the Monte Carlo truth: its rms sigma over
                # the sessions divided by the rms error actually made (1 = honest).
                pred = np.sqrt(np.mean(np.array(predicted), axis=0))
                row.update(predicted_rms_rot_deg=float(pred[0]),
                           predicted_rms_t_mm=float(pred[1]),
                           predicted_over_actual_rot=float(pred[0] / rms[0]),
                           predicted_over_actual_t=float(pred[1] / rms[1]))
            rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """The table the benchmark prints: per scenario and method, its errors beside the bound."""
    head = (f"{'scenario':20s} {'method':10s} {'fail':>5s} {'med rot':>8s} {'rms rot':>8s} "
            f"{'x CRB':>6s} {'med t':>7s} {'rms t':>7s} {'x CRB':>6s}")
    lines = [head, "  (rotation deg, translation mm; x CRB = rms / Cramér-Rao rms bound)"]
    last = None
    for r in rows:
        if r["scenario"] != last:
            lines.append(f"{r['scenario']:20s} {'bound':10s} {'':5s} {'':8s} "
                         f"{r['bound_rms_rot_deg']:8.4f} {'':6s} {'':7s} "
                         f"{r['bound_rms_t_mm']:7.3f}")
            last = r["scenario"]
        if "rms_rot_deg" not in r:
            lines.append(f"{'':20s} {r['method']:10s} {r['failure_rate']:5.0%}   (no result)")
            continue
        lines.append(f"{'':20s} {r['method']:10s} {r['failure_rate']:5.0%} "
                     f"{r['median_rot_deg']:8.4f} {r['rms_rot_deg']:8.4f} {r['ratio_rot']:6.2f} "
                     f"{r['median_t_mm']:7.3f} {r['rms_t_mm']:7.3f} {r['ratio_t']:6.2f}")
        if "predicted_rms_rot_deg" in r:
            lines.append(f"{'':20s} {'  sigma':10s} {'':5s} {'':8s} "
                         f"{r['predicted_rms_rot_deg']:8.4f} "
                         f"{r['predicted_over_actual_rot']:6.2f} {'':7s} "
                         f"{r['predicted_rms_t_mm']:7.3f} {r['predicted_over_actual_t']:6.2f}"
                         "   (refine's predicted 1 sigma, rms; ratio to its actual rms error)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark from the command line (``--help``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=100, help="Sessions per scenario.")
    parser.add_argument("--workers", type=int, default=2, help="Processes.")
    add_scheduler_option(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenarios", default="", help="Comma-separated row numbers (0-based).")
    parser.add_argument("--out", default=None, help="Write the table and raw errors as JSON.")
    args = parser.parse_args(argv)
    chosen = [int(v) for v in args.scenarios.split(",") if v] or range(len(SCENARIOS))
    tasks = [(i, s, args.seed) for i in chosen for s in range(args.sessions)]
    t0 = time.perf_counter()
    if args.workers > 1 or args.scheduler:
        with process_pool(args.workers, args.scheduler) as pool:
            records = list(pool.map(_one, tasks, chunksize=4))
    else:
        records = [_one(t) for t in tasks]
    rows = summarise(records)
    print(format_table(rows))
    print(f"{len(tasks)} sessions in {time.perf_counter() - t0:.0f} s on {args.workers} "
          "processes")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"command": " ".join(["python -m mmv.eval.bench_accuracy"] +
                                           (argv if argv is not None else sys.argv[1:])),
                       "rows": rows, "sessions": records}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
