"""The head's kinematic calibration (``mmv calibrate --kinematics``) on imperfect heads.

A grid of simulated pan/tilt heads (pitch axis offset from the yaw axis, its skew, both
encoder scales, both backlashes) and board distances, on corner sessions (the true corners
plus ``--noise-px`` Gaussian noise; every station records its approach, as ``mmv capture``
does). Each session is calibrated twice, as ``mmv calibrate`` does: refine with the ideal head
(kept whole where it would refuse, as ``--kinematics`` starts from it), then the head's
parameters fitted with X and chosen by the likelihood-ratio test
(:func:`mmv.calibration.kinematics.choose_head`). Per row, over the sessions:

- X's error against the truth (RMS over sessions of the rotation and translation error
  norms): the ideal head's refinement, the head fit, and the model the test chose;
- the Cramér-Rao bound of the head fit at the truth
  (:func:`mmv.calibration.kinematics.head_crb`, sqrt of the trace, RMS over sessions) and the
  chosen model's error over it (``--kinematics`` must reach 1.3x);
- each estimated head parameter's error over its claimed sigma, RMS over sessions (must sit
  in 0.7-1.5), with how often it was held by its prior;
- how often the head's parameters were chosen;
- the held-out prediction: the session's measure views, which no fit used, predicted by the
  ideal head and by the chosen model, px RMS, beside the floor a perfect calibration leaves;
- the measurement error at 1 m: a second session of the same head with the board at 1000 mm,
  its measure triples triangulated with each calibration's X and head, RMS of the corners
  against the truth, mm; and its ratio to the ideal head's row at the same distance (must be
  at most 1.2x).

Run:

    python -m mmv.eval.bench_kinematics [--sessions 8] [--groups 12] [--noise-px 0.05]
                                        [--motion-error-deg 0.01] [--both-directions]
                                        [--workers 2] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.calibration.kinematics import (
    HEAD_PARAMETERS,
    IDEAL_HEAD,
    head_crb,
    prediction_floor_px,
    prediction_rms_px,
)
from mmv.calibration.measurement import measure_triple
from mmv.errors import ModelMisfitError
from mmv.eval.pool import map_tasks
from mmv.pipeline import joint_prior
from mmv.sim.synthetic import synthesize
from mmv.sim.world import SimConfig

# (label, axis offset mm, skew deg, encoder scale ppm, backlash deg)
HEADS = (
    ("ideal", 0.0, 0.0, 0.0, 0.0),
    ("0.5 mm, 0.1 deg, 200 ppm", 0.5, 0.1, 200.0, 0.0),
    ("2 mm, 0.3 deg, 500 ppm", 2.0, 0.3, 500.0, 0.0),
    ("backlash 0.05 deg", 0.0, 0.0, 0.0, 0.05),
    ("2 mm, 0.3 deg, 500 ppm, 0.05 deg", 2.0, 0.3, 500.0, 0.05),
)
DISTANCES_MM = (600.0, 1500.0)
MEASURE_DISTANCE_MM = 1000.0


def x_errors(X, X_true) -> tuple[float, float]:
    """X's rotation (deg) and translation (mm) error norms against the truth."""
    return (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
            float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))


def _config(head: tuple, distance_mm: float, seed: int, groups: int, noise_px: float,
            motion_error_deg: float, measure_triples: int,
            both_directions: bool = False) -> SimConfig:
    _, offset, skew, ppm, backlash = head
    return SimConfig(groups=groups, measure_triples=measure_triples, corner_noise_px=noise_px,
                     seed=seed, distance_mm=distance_mm, axis_offset_mm=offset,
                     axis_skew_deg=skew, encoder_scale_ppm=ppm, backlash_deg=backlash,
                     motion_error_deg=motion_error_deg, both_directions=both_directions)


def _measure_error_mm(test, fits) -> list[float]:
    """RMS, mm, of the test session's measure triples triangulated with each (X, chain)."""
    camera, board = test.scene.camera, test.scene.board
    out = []
    for X, chain in fits:
        sq, n = 0.0, 0
        for stations, views in zip(test.dataset.measure, test.measure):
            common = views[0].ids
            for v in views[1:]:
                common = np.intersect1d(common, v.ids)
            q = [v.q_px[np.searchsorted(v.ids, common)] for v in views]
            poses = [chain.T_base_end(st.readings_deg(chain), st.approach) for st in stations]
            m = measure_triple(q, poses, X, camera, board, ids=common)
            err = m.points_base_mm - test.scene.corners_base[common]
            sq += float(np.sum(err**2))
            n += len(common)
        out.append(float(np.sqrt(sq / n)))
    return out


def session_row(task: tuple) -> dict:
    """One session of one head at one distance: both calibrations, the bound, the held-out
    views and the measurement at 1 m."""
    head, distance_mm, seed, groups, noise_px, motion_error_deg, *rest = task
    both = bool(rest[0]) if rest else False
    prune = bool(rest[1]) if len(rest) > 1 else False
    synthetic = synthesize(_config(head, distance_mm, seed, groups, noise_px, motion_error_deg,
                                   2, both), corners=True)
    session = synthetic.session(workers=1)
    try:
        result = session.solve("refine")
        refused = False
    except ModelMisfitError:
        result = session.solve("refine", keep_all=True)
        refused = True
    ref = result.refinement
    if prune:
        from mmv.calibration.kinematics import choose_chain

        used_ = {(f.group, f.station) for f in ref.stations}
        st_ = [s for s in session.stations if (s.group, s.station) in used_]
        ap_ = [session.dataset.groups[s.group][s.station].approach for s in st_]
        rd_ = [session.dataset.groups[s.group][s.station].readings_deg(IDEAL_HEAD) for s in st_]
        choice = choose_chain(st_, rd_, session.camera, IDEAL_HEAD, ref.X, ref.T_base_board,
                              session.prior.angle_rad, ref.corner_sigma_px, ap_, prune=True)
    else:
        choice = session.choose_head(ref)
    X_true = synthetic.scene.X
    _, offset, skew, ppm, backlash = head
    scale = 1 + 1e-6 * ppm
    truth = np.array([offset, skew, scale, scale, backlash, backlash])
    used = {(f.group, f.station) for f in ref.stations}
    stations = [s for s in session.stations if (s.group, s.station) in used]
    approach = [session.dataset.groups[s.group][s.station].approach for s in stations]
    prior = joint_prior(session.dataset).angle_rad
    bound = head_crb(stations, session.camera, X_true, synthetic.scene.T_base_board, truth,
                     prior, noise_px, approach)
    fit = choice.head
    z = {name: float((fit.head[k] - truth[k]) / fit.head_sigma[k])
         for k, name in enumerate(HEAD_PARAMETERS) if name in fit.estimated}
    held = [name for name, why in fit.held if "prior holds" in why]
    sigma = {name: float(fit.head_sigma[k]) for k, name in enumerate(HEAD_PARAMETERS)
             if name in fit.estimated}

    # Held out: the measure views, by the ideal head's fit and by the chosen model.
    measure = [(st, v) for sts, vs in zip(session.dataset.measure, synthetic.measure)
               for st, v in zip(sts, vs)]
    board = session.dataset.board
    held_out = {}
    for label, f in (("ideal", choice.ideal), ("chosen", choice.chosen)):
        chain = f.chain()
        readings = [st.readings_deg(chain) for st, _ in measure]
        held_out[label] = prediction_rms_px(
            chain, f.X, f.T_base_board, session.camera, readings,
            [st.approach for st, _ in measure], [v.q_px for _, v in measure],
            board.corners_mm())
    chain = choice.head.chain()
    floor = prediction_floor_px(
        chain, X_true, synthetic.scene.T_base_board, session.camera,
        [st.readings_deg(chain) for st, _ in measure], [st.approach for st, _ in measure],
        [len(v.q_px) for _, v in measure], board.corners_mm(), noise_px,
        float(np.degrees(prior)))

    test = synthesize(_config(head, MEASURE_DISTANCE_MM, seed + 10_000, 1, noise_px,
                              motion_error_deg, 4), corners=True)
    m_ideal, m_chosen = _measure_error_mm(test, [(ref.X, IDEAL_HEAD),
                                                 (choice.chosen.X, choice.chosen.chain())])
    return {
        "ideal": x_errors(ref.X, X_true), "head": x_errors(fit.X, X_true),
        "chosen": x_errors(choice.chosen.X, X_true),
        "crb": (float(np.degrees(np.sqrt(np.trace(bound.X_covariance[:3, :3])))),
                float(np.sqrt(np.trace(bound.X_covariance[3:, 3:])))),
        "z": z, "sigma": sigma, "held": held, "head_chosen": choice.head_chosen,
        "refused": refused,
        "held_out_ideal_px": held_out["ideal"], "held_out_chosen_px": held_out["chosen"],
        "held_out_floor_px": floor, "measure_ideal_mm": m_ideal, "measure_chosen_mm": m_chosen,
    }


def rms(values) -> float:
    """The root mean square of ``values``; nan for none."""
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else float("nan")


def summarise(head: tuple, distance_mm: float, runs: list[dict]) -> dict:
    """One row of the table from its sessions."""
    row = {"head": head[0], "distance_mm": distance_mm, "sessions": len(runs)}
    for key in ("ideal", "head", "chosen", "crb"):
        row[f"{key}_rotation_deg"] = rms([r[key][0] for r in runs])
        row[f"{key}_translation_mm"] = rms([r[key][1] for r in runs])
    row["chosen_over_crb"] = (row["chosen_rotation_deg"] / row["crb_rotation_deg"],
                              row["chosen_translation_mm"] / row["crb_translation_mm"])
    row["z_rms"] = {name: rms([r["z"][name] for r in runs if name in r["z"]])
                    for name in HEAD_PARAMETERS}
    row["sigma_rms"] = {name: rms([r["sigma"][name] for r in runs if name in r["sigma"]])
                        for name in HEAD_PARAMETERS}
    row["held"] = {name: sum(name in r["held"] for r in runs) for name in HEAD_PARAMETERS}
    row["head_chosen"] = sum(r["head_chosen"] for r in runs)
    row["refused"] = sum(r["refused"] for r in runs)
    for key in ("held_out_ideal_px", "held_out_chosen_px", "held_out_floor_px",
                "measure_ideal_mm", "measure_chosen_mm"):
        row[key] = rms([r[key] for r in runs])
    return row


def main(argv: list[str] | None = None) -> int:
    """Print the tables (or their JSON)."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_kinematics",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--groups", type=int, default=12)
    parser.add_argument("--noise-px", type=float, default=0.05)
    parser.add_argument("--motion-error-deg", type=float, default=SimConfig.motion_error_deg,
                        help="the joints' motion error (the simulator's default 0.01 deg "
                             "leaves readings closer to the truth than the encoder's "
                             "quantisation; 0.03 fills the count)")
    parser.add_argument("--both-directions", action="store_true",
                        help="every other triple steps the other way (mmv simulate "
                             "--both-directions): each joint reached from both sides")
    parser.add_argument("--prune", action="store_true",
                        help="hold the head parameters within 2 sigma of nominal and fit "
                             "the others again (calibration.kinematics.PRUNE_Z)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true",
                        help="the ideal head and the 2 mm head at 600 mm only")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    heads = (HEADS[0], HEADS[2]) if args.quick else HEADS
    distances = DISTANCES_MM[:1] if args.quick else DISTANCES_MM
    cells = [(h, d) for d in distances for h in heads]
    tasks = [(h, d, seed, args.groups, args.noise_px, args.motion_error_deg,
              args.both_directions, args.prune) for h, d in cells
             for seed in range(args.sessions)]
    t0 = time.perf_counter()
    results = map_tasks(session_row, tasks, args.workers)
    elapsed = time.perf_counter() - t0
    rows = []
    for i, (h, d) in enumerate(cells):
        rows.append(summarise(h, d, results[i * args.sessions:(i + 1) * args.sessions]))
    ideal_measure = {r["distance_mm"]: r["measure_chosen_mm"] for r in rows
                     if r["head"] == HEADS[0][0]}
    for r in rows:
        base = ideal_measure.get(r["distance_mm"])
        r["measure_over_ideal_head"] = r["measure_chosen_mm"] / base if base else None
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"mmv calibrate --kinematics on imperfect heads: {args.sessions} corner sessions per "
          f"row, {args.groups} groups, {args.noise_px:g} px corner noise, 0.036 deg encoders, "
          f"{args.motion_error_deg:g} deg motion error"
          f"{', both directions' if args.both_directions else ''}; "
          f"RMS over sessions ({elapsed:.0f} s on {args.workers} processes)")
    print("\nX off the truth (rotation deg / translation mm) and the head fit's Cramér-Rao bound")
    print(f"{'head':34s} {'dist':>5s} {'ideal head':>16s} {'head fit':>16s} {'chosen':>16s} "
          f"{'CRB':>16s} {'chosen/CRB':>11s} {'chosen':>7s} {'refused':>7s}")
    def pair(r: dict, key: str) -> str:
        return f"{r[key + '_rotation_deg']:.4f}/{r[key + '_translation_mm']:.3f}"

    for r in rows:
        ratio = r["chosen_over_crb"]
        print(f"{r['head']:34s} {r['distance_mm']:5.0f} {pair(r, 'ideal'):>16s} "
              f"{pair(r, 'head'):>16s} {pair(r, 'chosen'):>16s} {pair(r, 'crb'):>16s} "
              f"{ratio[0]:5.2f}/{ratio[1]:4.2f} {r['head_chosen']:3d}/{r['sessions']:<3d} "
              f"{r['refused']:3d}/{r['sessions']:<3d}")
    print("\neach head parameter's error over its claimed sigma (RMS over sessions; 'held' counts "
          "the sessions whose prior held it), then its claimed sigma (RMS)")
    print(f"{'head':34s} {'dist':>5s} " + " ".join(f"{n:>18s}" for n in HEAD_PARAMETERS))
    for r in rows:
        cells_ = []
        for n in HEAD_PARAMETERS:
            z, held = r["z_rms"][n], r["held"][n]
            sd = r["sigma_rms"][n]
            cells_.append(f"{z:5.2f} s{sd:.2g}" + (f" (held {held})" if held else "")
                          if np.isfinite(z) else f"held {held}")
        print(f"{r['head']:34s} {r['distance_mm']:5.0f} " + " ".join(f"{c:>18s}" for c in cells_))
    print("\nheld-out measure views (px RMS) and the measurement at 1 m (corners' RMS, mm)")
    print(f"{'head':34s} {'dist':>5s} {'ideal px':>9s} {'chosen px':>9s} {'floor px':>9s} "
          f"{'ideal mm':>9s} {'chosen mm':>9s} {'vs ideal head':>13s}")
    for r in rows:
        ratio = r["measure_over_ideal_head"]
        print(f"{r['head']:34s} {r['distance_mm']:5.0f} {r['held_out_ideal_px']:9.3f} "
              f"{r['held_out_chosen_px']:9.3f} {r['held_out_floor_px']:9.3f} "
              f"{r['measure_ideal_mm']:9.3f} {r['measure_chosen_mm']:9.3f} "
              f"{'-' if ratio is None else f'{ratio:.2f}x':>13s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
