"""What an imperfect pan/tilt head does to refine's X under the ideal model, and whether refine
says so.

Simulated heads (``SimConfig``'s ``axis_offset_mm``, ``axis_skew_deg``, ``encoder_scale_ppm``
and ``backlash_deg``) at two board distances, on corner sessions (the true corners plus
``--noise-px`` Gaussian noise, ``--groups`` triples). Each session is solved with refine,
which models the ideal head. Per row, over the sessions:
- X's error against the truth, median;
- refine's own 1-sigma, median, and the error over that sigma (a ratio near 1 is an honest
  sigma; above 2, X is biased beyond what it claims);
- the joint misfit (:class:`mmv.calibration.results.JointMisfit`), median, and in how many
  sessions ``mmv calibrate`` warns that the ideal head does not explain the stations.

What fitting the head's parameters (``--kinematics``) then gives is
:mod:`mmv.eval.bench_kinematics`'s.

Run:

    python -m mmv.eval.bench_head [--sessions 8] [--groups 20] [--noise-px 0.05] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from mmv.calibration.consistency import joint_misfit_finding
from mmv.calibration.geometry import rotation_error_rad
from mmv.sim.synthetic import synthesize
from mmv.sim.world import SimConfig

# (label, axis offset mm, skew deg, encoder scale ppm, backlash deg)
HEADS = (
    ("ideal", 0.0, 0.0, 0.0, 0.0),
    ("0.5 mm, 0.1 deg, 200 ppm", 0.5, 0.1, 200.0, 0.0),
    ("2 mm, 0.3 deg, 500 ppm", 2.0, 0.3, 500.0, 0.0),
    ("backlash 0.05 deg", 0.0, 0.0, 0.0, 0.05),
)
DISTANCES_MM = (600.0, 1500.0)


def session_row(head: tuple, distance_mm: float, seed: int, groups: int,
                noise_px: float) -> dict:
    """One session of one head: refine's error, its sigma and the joint misfit."""
    _, offset, skew, ppm, backlash = head
    config = SimConfig(groups=groups, measure_triples=0, corner_noise_px=noise_px, seed=seed,
                       distance_mm=distance_mm, axis_offset_mm=offset, axis_skew_deg=skew,
                       encoder_scale_ppm=ppm, backlash_deg=backlash)
    synthetic = synthesize(config, corners=True)
    session = synthetic.session(workers=1)
    result = session.solve("refine")
    ref = result.refinement
    X = synthetic.scene.X
    misfit = ref.joint_misfit
    return {
        "rotation_deg": float(np.degrees(rotation_error_rad(result.X[:3, :3], X[:3, :3]))),
        "translation_mm": float(np.linalg.norm(result.X[:3, 3] - X[:3, 3])),
        "sigma_rotation_deg": float(np.linalg.norm(ref.sigma_rotation_deg)),
        "sigma_translation_mm": float(np.linalg.norm(ref.sigma_translation_mm)),
        "misfit": None if misfit is None else misfit.ratio,
        "warned": joint_misfit_finding(misfit) is not None,
    }


def main(argv: list[str] | None = None) -> int:
    """Print the table (or its JSON)."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_head",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--groups", type=int, default=20)
    parser.add_argument("--noise-px", type=float, default=0.05)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = []
    for distance in DISTANCES_MM:
        for head in HEADS:
            runs = [session_row(head, distance, seed, args.groups, args.noise_px)
                    for seed in range(args.sessions)]
            med = {k: float(np.median([r[k] for r in runs]))
                   for k in ("rotation_deg", "translation_mm", "sigma_rotation_deg",
                             "sigma_translation_mm")}
            misfits = [r["misfit"] for r in runs if r["misfit"] is not None]
            rows.append({"head": head[0], "distance_mm": distance, **med,
                         "error_over_sigma_rotation": med["rotation_deg"] /
                         med["sigma_rotation_deg"],
                         "error_over_sigma_translation": med["translation_mm"] /
                         med["sigma_translation_mm"],
                         "misfit": float(np.median(misfits)) if misfits else None,
                         "warned": sum(r["warned"] for r in runs), "sessions": len(runs)})
            print(f"  {head[0]} at {distance:g} mm done", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"refine (the ideal head) on imperfect heads: {args.sessions} corner sessions per "
          f"row, {args.groups} groups, {args.noise_px:g} px corner noise; medians")
    print(f"{'head':26s} {'dist':>6s} {'X err':>17s} {'refine sigma':>17s} "
          f"{'err/sigma':>11s} {'misfit':>7s} {'warned':>7s}")
    for r in rows:
        print(f"{r['head']:26s} {r['distance_mm']:6.0f} "
              f"{r['rotation_deg']:7.4f} deg {r['translation_mm']:5.2f} mm "
              f"{r['sigma_rotation_deg']:7.4f} deg {r['sigma_translation_mm']:5.2f} mm "
              f"{r['error_over_sigma_rotation']:5.1f} {r['error_over_sigma_translation']:5.1f} "
              f"{r['misfit']:7.2f} {r['warned']:3d}/{r['sessions']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
