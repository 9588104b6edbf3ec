"""Leave-one-station-out prediction of every method, on the real set and on simulated arms.

Where no truth exists, how well a calibration predicts a view it was not given is the
accuracy figure: X is solved without station j, the board pose
from the other stations, and station j's corners are predicted from its robot pose
(:func:`mmv.calibration.crossval.leave_one_station_out`). This prints, per method:

- ``real px``: the prediction RMS on the real eye-in-hand set in ViSP's layout (``--real
  DIR``, as :mod:`mmv.eval.bench_real` reads it; never copied);
- ``sim px``: the median prediction RMS over simulated arm sessions whose robot noise is
  drawn per session from 0.1-0.5 mm and 0.01-0.05 deg, a share of 0-0.5 of it correlated
  with the pose (``arm_correlated_noise``);
- ``sim deg``, ``sim mm``: the median error of the full solve against the truth there, and
  ``rms deg``, ``rms mm`` its RMS over the sessions;

and for refine, how honest its own 1-sigma is: over the simulated sessions, the RMS of its
predicted sigma over the RMS of its actual error; on the real set, its predicted sigma over
the jackknife spread of the leave-one-out solves (1 is honest; RMS over the three axes).
Where another method has the better median rotation or translation error, a paired line says
in how many sessions refine is the closer one, and the median of the paired difference with
its bootstrap 90% interval: a median over 20 sessions moves by more than the methods differ.

Corners are found with the detector ``mmv calibrate`` uses by default (``--detector`` to
compare; the tables before the saddle detector became the default used ``sb``).

    python -m mmv.eval.bench_loo [--sessions 20] [--real DIR] [--detector NAME] [--workers 2]
                                 [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from mmv.calibration.corners import DEFAULT_DETECTOR, DETECTORS
from mmv.calibration.geometry import rotation_error_rad, rotvec_of
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.errors import MmvError
from mmv.eval.bench_arm import arm_config
from mmv.eval.pool import add_scheduler_option, process_pool
from mmv.formats.records import pose_from_json
from mmv.session import Session
from mmv.sim.writer import simulate_session


def loo_per_method(dataset_dir: Path, detector: str = DEFAULT_DETECTOR) -> tuple[dict, Session]:
    """{method: LeaveOneOut} and the session."""
    session = Session.open(dataset_dir, detector, workers=1)
    return {method: session.leave_one_out(method) for method in METHODS}, session


def _rms(a) -> float:
    return float(np.sqrt(np.mean(np.asarray(a, float) ** 2)))


def real_row(folder: Path, detector: str = DEFAULT_DETECTOR) -> dict:
    """The real set: LOO RMS per method, and refine's sigma beside its LOO spread."""
    from mmv.eval.bench_real import dataset_from_visp

    with tempfile.TemporaryDirectory() as tmp:
        dataset_from_visp(folder, Path(tmp))
        loo, session = loo_per_method(Path(tmp), detector)
        res = session.solve("refine").refinement
    jack = loo["refine"]
    return {"loo_px": {m: r.rms_px for m, r in loo.items()},
            "refine_sigma_over_jackknife": {
                "rotation": _rms(res.sigma_rotation_deg) / _rms(jack.jackknife_sigma_rotation_deg),
                "translation": _rms(res.sigma_translation_mm) /
                _rms(jack.jackknife_sigma_translation_mm)},
            "robot_noise": None if res.robot_noise is None else {
                "rotation_deg": res.robot_noise.rotation_deg,
                "translation_mm": res.robot_noise.translation_mm}}


def one_session(seed: int, detector: str = DEFAULT_DETECTOR) -> dict:
    """A simulated arm session with drawn robot noise: LOO and truth error per method."""
    rng = np.random.default_rng([seed, 77])
    config = replace(arm_config("9x6", seed),
                     arm_translation_noise_mm=float(rng.uniform(0.1, 0.5)),
                     arm_rotation_noise_deg=float(rng.uniform(0.01, 0.05)),
                     arm_correlated_noise=float(rng.uniform(0.0, 0.5)))
    with tempfile.TemporaryDirectory() as tmp:
        truth = simulate_session(config, Path(tmp))
        loo, session = loo_per_method(Path(tmp), detector)
        loo = {m: r.rms_px for m, r in loo.items()}
        X_true = pose_from_json(truth["hand_eye"])
        errors, refine_sigma, refine_delta = {}, None, None
        for method in METHODS:
            try:
                # As the leave-one-out solves it, on every station with corners (for refine
                # that is session.solve, whose result also carries the sigma).
                res = session.solve(method).refinement if method == "refine" else None
                X = res.X if res is not None else \
                    session.station_solver(method)(session.stations)[0]
            except MmvError as e:
                errors[method] = str(e)
                continue
            errors[method] = (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
                              float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))
            if res is not None:
                refine_sigma = np.concatenate([np.radians(res.sigma_rotation_deg),
                                               res.sigma_translation_mm]).tolist()
                refine_delta = np.concatenate([rotvec_of(res.X[:3, :3] @ X_true[:3, :3].T),
                                               res.X[:3, 3] - X_true[:3, 3]]).tolist()
    return {"seed": seed, "noise_mm": config.arm_translation_noise_mm,
            "noise_deg": config.arm_rotation_noise_deg,
            "correlated": config.arm_correlated_noise, "loo_px": loo, "errors": errors,
            "refine_sigma": refine_sigma, "refine_delta": refine_delta}


def _median(values: list[float]) -> float:
    v = [x for x in values if np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def summarise(real: dict | None, sessions: list[dict]) -> dict:
    """Per method, the held-out prediction and truth errors; refine's sigma over its error."""
    rows = []
    for method in METHODS:
        ok = [s["errors"][method] for s in sessions if not isinstance(s["errors"][method], str)]
        rows.append({"method": method,
                     "real_loo_px": None if real is None else real["loo_px"][method],
                     "sim_loo_px": _median([s["loo_px"][method] for s in sessions]),
                     "sim_rot_deg": _median([e[0] for e in ok]),
                     "sim_trans_mm": _median([e[1] for e in ok]),
                     "sim_rot_rms_deg": _rms([e[0] for e in ok]) if ok else float("nan"),
                     "sim_trans_rms_mm": _rms([e[1] for e in ok]) if ok else float("nan"),
                     "sim_failed": len(sessions) - len(ok)})
    sig = np.array([s["refine_sigma"] for s in sessions if s["refine_sigma"] is not None])
    err = np.array([s["refine_delta"] for s in sessions if s["refine_delta"] is not None])
    ratio = None
    if len(sig):
        ratio = {"rotation": float(np.sqrt(np.mean(sig[:, :3] ** 2)) /
                                   np.sqrt(np.mean(err[:, :3] ** 2))),
                 "translation": float(np.sqrt(np.mean(sig[:, 3:] ** 2)) /
                                      np.sqrt(np.mean(err[:, 3:] ** 2)))}
    return {"rows": rows, "refine_sigma_over_error": ratio, "sessions": len(sessions),
            "real": real and {k: v for k, v in real.items() if k != "loo_px"},
            "paired": paired_against_best(rows, sessions)}


# The truth-error columns a paired line may explain: (row key, index in a session's errors,
# unit).
PAIRED_COLUMNS = (("sim_rot_deg", 0, "deg"), ("sim_trans_mm", 1, "mm"))
BOOTSTRAP_DRAWS = 2000


def paired_against_best(rows: list[dict], sessions: list[dict]) -> list[dict]:
    """Where another method has a smaller median truth error than refine: refine against it,
    session by session (the sessions are the same, so the comparison is paired).

    Each entry: the column, the rival, in how many of the sessions both solved refine is the
    closer one, the median of refine's error minus the rival's and its bootstrap 90% interval
    (a fixed seed, so the line is the same on every run).
    """
    by_method = {r["method"]: r for r in rows}
    out = []
    for key, index, unit in PAIRED_COLUMNS:
        rivals = [(r[key], r["method"]) for r in rows
                  if r["method"] != "refine" and np.isfinite(r[key])]
        if not rivals or not np.isfinite(by_method["refine"][key]):
            continue
        best, rival = min(rivals)
        if best >= by_method["refine"][key]:
            continue
        d = np.array([s["errors"]["refine"][index] - s["errors"][rival][index]
                      for s in sessions if not isinstance(s["errors"]["refine"], str)
                      and not isinstance(s["errors"][rival], str)])
        if not len(d):
            continue
        rng = np.random.default_rng(0)
        medians = np.median(d[rng.integers(0, len(d), (BOOTSTRAP_DRAWS, len(d)))], axis=1)
        out.append({"column": key, "unit": unit, "rival": rival, "sessions": len(d),
                    "refine_closer": int(np.sum(d < 0)),
                    "median_difference": float(np.median(d)),
                    "interval": [float(v) for v in np.quantile(medians, [0.05, 0.95])]})
    return out


COLUMNS = (("real px", "real_loo_px", 2), ("sim px", "sim_loo_px", 2),
           ("sim deg", "sim_rot_deg", 4), ("sim mm", "sim_trans_mm", 3),
           ("rms deg", "sim_rot_rms_deg", 4), ("rms mm", "sim_trans_rms_mm", 3))


def format_table(summary: dict) -> str:
    """The table the benchmark prints, the best of each column starred."""
    def ok(v) -> bool:
        return v is not None and bool(np.isfinite(v))

    best = {}
    for _, key, _ in COLUMNS:
        values = [(r[key], r["method"]) for r in summary["rows"] if ok(r[key])]
        best[key] = min(values)[1] if values else None
    out = [f"{'method':10s} " + " ".join(f"{title:>9s}" for title, _, _ in COLUMNS)
           + f" {'failed':>6s}"]
    for r in summary["rows"]:
        cells = [("-" if not ok(r[key]) else f"{r[key]:.{d}f}") +
                 ("*" if best[key] == r["method"] else " ") for _, key, d in COLUMNS]
        out.append(f"{r['method']:10s} " + " ".join(f"{c:>9s}" for c in cells)
                   + f" {r['sim_failed']:>6d}")
    out.append(f"(* best in its column; real: leave-one-station-out RMS on the real set; sim: "
               f"medians, rms: RMS over {summary['sessions']} simulated arm sessions)")
    for p in summary.get("paired", []):
        out.append(f"{p['column']}: refine is closer than {p['rival']} in {p['refine_closer']} "
                   f"of {p['sessions']} sessions; median of refine - {p['rival']}: "
                   f"{p['median_difference']:+.4f} {p['unit']} (bootstrap 90%: "
                   f"{p['interval'][0]:+.4f} to {p['interval'][1]:+.4f})")
    ratio = summary["refine_sigma_over_error"]
    if ratio:
        out.append(f"refine, simulated: predicted sigma / actual error, RMS over the sessions: "
                   f"rotation {ratio['rotation']:.2f}, translation {ratio['translation']:.2f}")
    real = summary.get("real")
    if real:
        r = real["refine_sigma_over_jackknife"]
        out.append(f"refine, real: predicted sigma / leave-one-out spread (jackknife): rotation "
                   f"{r['rotation']:.2f}, translation {r['translation']:.2f}")
        if real.get("robot_noise"):
            n = real["robot_noise"]
            out.append(f"refine, real: robot noise estimated at {n['rotation_deg']:.4f} deg, "
                       f"{n['translation_mm']:.3f} mm per axis")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark from the command line (``--help``)."""
    from mmv.eval.bench_real import default_real_folder

    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_loo",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--real", type=Path, default=None)
    parser.add_argument("--detector", choices=DETECTORS, default=DEFAULT_DETECTOR)
    parser.add_argument("--workers", type=int, default=2)
    add_scheduler_option(parser)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    folder = args.real or default_real_folder()
    real = None
    if folder is not None and Path(folder).is_dir():
        real = real_row(Path(folder), args.detector)
    else:
        print(f"bench_loo: no real set at {folder}; simulated rows only", file=sys.stderr)
    sessions = []
    if args.sessions:
        with process_pool(args.workers, args.scheduler) as pool:
            for n, s in enumerate(pool.map(partial(one_session, detector=args.detector),
                                                  range(args.sessions)), 1):
                sessions.append(s)
                print(f"bench_loo: {n}/{args.sessions} sessions", file=sys.stderr, flush=True)
    summary = summarise(real, sessions)
    print(json.dumps(summary, indent=1) if args.json else format_table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
