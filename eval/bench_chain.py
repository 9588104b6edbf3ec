"""The general chain fit (``mmv calibrate --kinematics`` on a dataset's own chain) on chains
other than the pan/tilt head.

Each row is a nominal chain and a true one off it (:data:`CHAINS`); each session draws
``--stations`` readings uniform within +-``--range-deg`` of zero on every joint, each
reached from a random side, and makes corner stations through the true chain
(:func:`mmv.sim.chains.chain_session`, ``--noise-px`` Gaussian noise), each joint truly
anywhere within half a count (0.036 deg) of its reading. The fit is the one
``--kinematics`` runs: the nominal chain's fit from a start 1 deg and 5 mm off the truth,
then :func:`mmv.calibration.kinematics.choose_chain` from its solution, which finds the
identifiable parameters (:func:`mmv.calibration.kinematics.identify`). Per row, over the
sessions:

- how many parameters were identified of the chain's 7 per joint, and how many held as gauges;
- X's error against the truth (RMS over sessions of the rotation and translation error norms)
  with the nominal chain and with the chosen model, and the Cramér-Rao bound of the chain fit
  at the truth (:func:`mmv.calibration.kinematics.chain_crb`, sqrt of the trace);
- the chosen model's X error over that bound (the head's benchmark asks 1.3x);
- every estimated parameter's error over its claimed sigma, RMS over sessions and parameters,
  and each parameter's; X's translation error over its claimed sigma, RMS over its axes;
- how often the chain's parameters were chosen, and the fit's time per session.

Run:

    python -m mmv.eval.bench_chain [--sessions 8] [--stations 40] [--noise-px 0.05]
                                   [--range-deg 25] [--poses] [--workers 2] [--json]

``--poses`` fits each station's board pose alone (PnP's of the same corners), as a dataset
without images; the bound stays the corners'.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.calibration.kinematics import (
    Chain,
    Joint,
    chain_crb,
    choose_chain,
    fit_chain,
    parameter_names,
    perturbed,
)
from mmv.eval.bench_kinematics import rms, x_errors
from mmv.eval.pool import map_tasks
from mmv.sim.chains import chain_session, pose_stations

# A 0.036 deg encoder: each joint stands anywhere within half a count of its reading, and
# the fit's reading prior is that quantisation's sigma.
ENCODER_COUNT_DEG = 0.036
READING_SIGMA_DEG = ENCODER_COUNT_DEG / np.sqrt(12)

_YAW = Joint("yaw", "yaw_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0))
_PITCH = Joint("pitch", "pitch_deg", (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))

# (label, nominal chain, the true chain's offsets from it, backlash recorded). The offsets
# are of parameters the fit can identify: one a gauge would move X's truth with it (X and the
# board pose absorb it), not the fit's error.
CHAINS = (
    ("pan/tilt, datasheet offset 2 mm", Chain((_YAW, Joint("pitch", "pitch_deg",
                                                           (1.0, 0.0, 0.0), (0.0, 0.0, 2.0)))),
     {"pitch.point_v_mm": 0.6, "pitch.axis_v_deg": 0.3, "pitch.scale": 5e-4,
      "yaw.scale": -3e-4}, False),
    ("yaw, pitch, roll", Chain((_YAW, _PITCH,
                                Joint("roll", "roll_deg", (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))),
     {"pitch.point_v_mm": 1.5, "pitch.axis_v_deg": 0.4, "roll.axis_u_deg": -0.3,
      "roll.point_u_mm": 2.0, "roll.scale": 8e-4, "yaw.scale": -5e-4}, False),
    ("positioner, axes 60 deg apart, backlash", Chain((
        _YAW, Joint("tilt", "tilt_deg", (0.5, float(np.sqrt(3) / 2), 0.0),
                    (0.0, 0.0, 20.0)))),
     {"tilt.point_u_mm": -1.0, "tilt.axis_u_deg": 0.2, "tilt.backlash_deg": 0.05,
      "yaw.backlash_deg": 0.03, "yaw.scale": 4e-4}, True),
)


def session_row(task: tuple) -> dict:
    """One session of one chain: the nominal fit, the choice, the bound."""
    index, seed, stations, noise_px, range_deg, *rest = task
    poses = bool(rest[0]) if rest else False
    _, nominal, truth, with_backlash = CHAINS[index]
    rng = np.random.default_rng([seed, index])
    n = len(nominal.joints)
    readings = rng.uniform(-range_deg, range_deg, (stations, n))
    approach = rng.choice([-1, 1], (stations, n)) if with_backlash else None
    s = chain_session(perturbed(nominal, truth), nominal, readings, approach, noise_px,
                      seed + 1000 * index, count_deg=ENCODER_COUNT_DEG)
    sigma_rad = float(np.radians(READING_SIGMA_DEG))
    start = homogeneous(matrix_from_rotvec(np.radians([1.0, 0.0, 0.0])) @ s.X[:3, :3],
                        s.X[:3, 3] + [5.0, 0.0, 0.0])
    seen = list(pose_stations(s)) if poses else list(s.stations)
    camera = None if poses else s.camera
    t0 = time.perf_counter()
    base = fit_chain(seen, readings, camera, nominal, start, s.T_base_board, sigma_rad,
                     None if poses else noise_px, approach, estimate=())
    choice = choose_chain(seen, readings, camera, nominal, base.X, base.T_base_board,
                          sigma_rad, base.whitening_px, approach)
    elapsed = time.perf_counter() - t0
    fit = choice.head
    # The bound of the corners' problem: what the poses, PnP's of the same corners, can at
    # best reach too.
    bound = chain_crb(list(s.stations), readings, s.camera, nominal, s.X, s.T_base_board,
                      truth, sigma_rad, noise_px, approach, fit.names)
    X_sigma = np.sqrt(np.diag(fit.covariance))
    X_z = list((choice.chosen.X[:3, 3] - s.X[:3, 3]) / X_sigma[3:])
    z = {name: float((offset - truth.get(chain_name, 0.0)) / sigma)
         for name, chain_name, offset, sigma in zip(fit.free, fit.names, fit.offsets,
                                                    fit.sigma) if name in fit.estimated}
    return {
        "identified": len(fit.free), "parameters": len(parameter_names(nominal)),
        "gauges": sum(1 for _, why in fit.held if "gauge" in why),
        "nominal": x_errors(choice.ideal.X, s.X), "chosen": x_errors(choice.chosen.X, s.X),
        "crb": (float(np.degrees(np.sqrt(np.trace(bound.X_covariance[:3, :3])))),
                float(np.sqrt(np.trace(bound.X_covariance[3:, 3:])))),
        "z": z, "X_translation_z": X_z, "chosen_head": choice.head_chosen,
        "seconds": elapsed,
    }


def summarise(index: int, runs: list[dict]) -> dict:
    """One row of the table from its sessions."""
    row: dict = {"chain": CHAINS[index][0], "sessions": len(runs),
                 "identified": runs[0]["identified"], "parameters": runs[0]["parameters"],
                 "gauges": runs[0]["gauges"]}
    for key in ("nominal", "chosen", "crb"):
        row[f"{key}_rotation_deg"] = rms([r[key][0] for r in runs])
        row[f"{key}_translation_mm"] = rms([r[key][1] for r in runs])
    row["chosen_over_crb"] = (row["chosen_rotation_deg"] / row["crb_rotation_deg"],
                              row["chosen_translation_mm"] / row["crb_translation_mm"])
    names = sorted({n for r in runs for n in r["z"]})
    per = {n: rms([r["z"][n] for r in runs if n in r["z"]]) for n in names}
    row["z_rms"] = per
    row["z_rms_all"] = rms([z for r in runs for z in r["z"].values()])
    row["X_translation_z_rms"] = rms([z for r in runs for z in r["X_translation_z"]])
    row["chosen"] = sum(r["chosen_head"] for r in runs)
    row["seconds"] = float(np.mean([r["seconds"] for r in runs]))
    return row


def main(argv: list[str] | None = None) -> int:
    """Print the table (or its JSON)."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_chain",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--stations", type=int, default=40)
    parser.add_argument("--noise-px", type=float, default=0.05)
    parser.add_argument("--range-deg", type=float, default=25.0)
    parser.add_argument("--poses", action="store_true",
                        help="fit the stations' board poses alone (PnP's of their corners), "
                             "as a dataset without images")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--chains", type=int, nargs="*", default=None,
                        help="rows of CHAINS by index (default all)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    which = list(range(len(CHAINS))) if args.chains is None else args.chains
    tasks = [(i, seed, args.stations, args.noise_px, args.range_deg, args.poses)
             for i in which for seed in range(args.sessions)]
    t0 = time.perf_counter()
    results = map_tasks(session_row, tasks, args.workers)
    elapsed = time.perf_counter() - t0
    rows = [summarise(i, results[k * args.sessions:(k + 1) * args.sessions])
            for k, i in enumerate(which)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"the chain fit on chains other than the ideal head: {args.sessions} sessions per "
          f"row, {args.stations} stations within +-{args.range_deg:g} deg, "
          f"{args.noise_px:g} px corners{' seen as PnP board poses' if args.poses else ''}, "
          f"0.036 deg encoders; RMS over sessions "
          f"({elapsed:.0f} s on {args.workers} processes)")
    print(f"{'chain':40s} {'free/all':>8s} {'gauges':>6s} {'nominal X':>16s} {'chosen X':>16s} "
          f"{'CRB':>16s} {'chosen/CRB':>11s} {'z rms':>6s} {'X t z':>6s} {'chosen':>7s} "
          f"{'s/fit':>6s}")

    def pair(r: dict, key: str) -> str:
        return f"{r[key + '_rotation_deg']:.4f}/{r[key + '_translation_mm']:.3f}"

    for r in rows:
        ratio = r["chosen_over_crb"]
        print(f"{r['chain']:40s} {r['identified']:3d}/{r['parameters']:<4d} {r['gauges']:6d} "
              f"{pair(r, 'nominal'):>16s} {pair(r, 'chosen'):>16s} {pair(r, 'crb'):>16s} "
              f"{ratio[0]:5.2f}/{ratio[1]:4.2f} {r['z_rms_all']:6.2f} "
              f"{r['X_translation_z_rms']:6.2f} "
              f"{r['chosen']:3d}/{r['sessions']:<3d} {r['seconds']:6.1f}")
    print("\neach estimated parameter's error over its claimed sigma (RMS over sessions)")
    for r in rows:
        print(f"  {r['chain']}: " + ", ".join(f"{n} {z:.2f}" for n, z in r["z_rms"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
