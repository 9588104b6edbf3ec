"""Leave-one-station-out prediction of every method, on the real set and on simulated arms.

Where no truth exists, how well a calibration predicts a view it was not given is the
accuracy figure (issue "Real rigs, part 2"): X is solved without station j, the board pose
from the other stations, and station j's corners are predicted from its robot pose
(:func:`mmv.calibration.crossval.leave_one_station_out`). This prints, per method:

- ``real px``: the prediction RMS on the real eye-in-hand set in ViSP's layout (``--real
  DIR``, as :mod:`mmv.eval.bench_real` reads it; never copied);
- ``sim px``: the median prediction RMS over simulated arm sessions whose robot noise is
  drawn per session from 0.1-0.5 mm and 0.01-0.05 deg;
- ``sim deg``, ``sim mm``: the median error of the full solve against the truth there;

and for refine, the RMS of its predicted 1-sigma over the RMS of its actual error (1 is
honest).

    python -m mmv.eval.bench_loo [--sessions 20] [--real DIR] [--workers 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from mmv.calibration.crossval import leave_one_station_out
from mmv.calibration.geometry import rotation_error_rad
from mmv.calibration.refine import rotvec_of
from mmv.dataset import load_dataset
from mmv.errors import MmvError
from mmv.eval.bench_arm import arm_config
from mmv.eval.pool import process_pool
from mmv.pipeline import METHODS, Timings, corner_stations, observe, station_solver
from mmv.results import X_from_json
from mmv.simulator import simulate_session


def loo_per_method(dataset_dir: Path) -> tuple[dict, list]:
    """{method: prediction RMS px (NaN if every fold failed)} and the corner stations."""
    dataset = load_dataset(dataset_dir)
    observations = observe(dataset.groups, dataset, dataset.camera, Timings(), "sb", 1)
    stations = corner_stations(observations, dataset.setup)
    out = {}
    for method in METHODS:
        loo = leave_one_station_out(stations, dataset.camera,
                                    station_solver(method, dataset.camera, dataset))
        out[method] = loo.rms_px
    return out, stations


def one_session(seed: int) -> dict:
    """A simulated arm session with drawn robot noise: LOO and truth error per method."""
    rng = np.random.default_rng([seed, 77])
    config = replace(arm_config("9x6", seed),
                     arm_translation_noise_mm=float(rng.uniform(0.1, 0.5)),
                     arm_rotation_noise_deg=float(rng.uniform(0.01, 0.05)))
    with tempfile.TemporaryDirectory() as tmp:
        truth = simulate_session(config, Path(tmp))
        loo, stations = loo_per_method(Path(tmp))
        dataset = load_dataset(Path(tmp))
        X_true = X_from_json(truth["hand_eye"])
        errors, refine_sigma, refine_delta = {}, None, None
        for method in METHODS:
            try:
                X, _ = station_solver(method, dataset.camera, dataset)(stations)
            except MmvError as e:
                errors[method] = str(e)
                continue
            errors[method] = (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
                              float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))
            if method == "refine":
                from mmv.calibration.refine import refine_hand_eye
                from mmv.pipeline import joint_prior

                res = refine_hand_eye(stations, dataset.camera, joint_prior(dataset))
                refine_sigma = np.concatenate([np.radians(res.sigma_rotation_deg),
                                               res.sigma_translation_mm]).tolist()
                refine_delta = np.concatenate([rotvec_of(res.X[:3, :3] @ X_true[:3, :3].T),
                                               res.X[:3, 3] - X_true[:3, 3]]).tolist()
    return {"seed": seed, "noise_mm": config.arm_translation_noise_mm,
            "noise_deg": config.arm_rotation_noise_deg, "loo_px": loo, "errors": errors,
            "refine_sigma": refine_sigma, "refine_delta": refine_delta}


def _median(values: list[float]) -> float:
    v = [x for x in values if np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def summarise(real: dict | None, sessions: list[dict]) -> dict:
    rows = []
    for method in METHODS:
        ok = [s["errors"][method] for s in sessions if not isinstance(s["errors"][method], str)]
        rows.append({"method": method,
                     "real_loo_px": None if real is None else real[method],
                     "sim_loo_px": _median([s["loo_px"][method] for s in sessions]),
                     "sim_rot_deg": _median([e[0] for e in ok]),
                     "sim_trans_mm": _median([e[1] for e in ok]),
                     "sim_failed": len(sessions) - len(ok)})
    sig = np.array([s["refine_sigma"] for s in sessions if s["refine_sigma"] is not None])
    err = np.array([s["refine_delta"] for s in sessions if s["refine_delta"] is not None])
    ratio = None
    if len(sig):
        ratio = {"rotation": float(np.sqrt(np.mean(sig[:, :3] ** 2)) /
                                   np.sqrt(np.mean(err[:, :3] ** 2))),
                 "translation": float(np.sqrt(np.mean(sig[:, 3:] ** 2)) /
                                      np.sqrt(np.mean(err[:, 3:] ** 2)))}
    return {"rows": rows, "refine_sigma_over_error": ratio, "sessions": len(sessions)}


def format_table(summary: dict) -> str:
    out = [f"{'method':10s} {'real px':>8s} {'sim px':>8s} {'sim deg':>8s} {'sim mm':>8s} "
           f"{'failed':>6s}"]

    def f(v, d=3):
        return "-" if v is None or not np.isfinite(v) else f"{v:.{d}f}"

    for r in summary["rows"]:
        out.append(f"{r['method']:10s} {f(r['real_loo_px'], 2):>8s} {f(r['sim_loo_px'], 2):>8s} "
                   f"{f(r['sim_rot_deg']):>8s} {f(r['sim_trans_mm']):>8s} "
                   f"{r['sim_failed']:>6d}")
    ratio = summary["refine_sigma_over_error"]
    out.append(f"(real: leave-one-station-out RMS on the real set; sim: medians over "
               f"{summary['sessions']} simulated arm sessions)")
    if ratio:
        out.append(f"refine: predicted sigma / actual error, RMS over the sessions: rotation "
                   f"{ratio['rotation']:.2f}, translation {ratio['translation']:.2f}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    from mmv.eval.bench_real import dataset_from_visp, default_real_folder

    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_loo",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--real", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    folder = args.real or default_real_folder()
    real = None
    if folder is not None and Path(folder).is_dir():
        with tempfile.TemporaryDirectory() as tmp:
            dataset_from_visp(Path(folder), Path(tmp))
            real, _ = loo_per_method(Path(tmp))
    else:
        print(f"bench_loo: no real set at {folder}; simulated rows only", file=sys.stderr)
    sessions = []
    if args.sessions:
        with process_pool(args.workers) as pool:
            for n, s in enumerate(pool.map(one_session, range(args.sessions)), 1):
                sessions.append(s)
                print(f"bench_loo: {n}/{args.sessions} sessions", file=sys.stderr, flush=True)
    summary = summarise(real, sessions)
    print(json.dumps(summary, indent=1) if args.json else format_table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
