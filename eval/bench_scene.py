"""Scene points (``mmv measure --scene``) on simulated textured scenes against their true depth.

One calibration first, as a user makes it: a rendered session of the board (``--groups``
groups at 600 mm) calibrated with refine, its X and covariance used for every row. Then per
row (a wall facing the home camera at a distance, in a texture), ``--sessions`` rendered
measure triples of it, each measured as ``mmv measure --scene`` does, and per point its depth
along the first view's axis against the depth map the renderer drew. Per row:

- points per group (median), and how many features the first view had;
- the depth error: RMS and 95th percentile, mm, and as a share of the depth;
- the error over the predicted sigma, RMS (an honest sigma gives 1; the issue asks
  0.7-1.5), and the share of points beyond 5 sigma (mismatches that got through);
- the time per group (median, the first group of a process excluded: it loads SIFT and
  scipy; with ``--workers 1`` the group's detection runs on both cores, as ``mmv measure``
  runs it, else each process has one and the time is a shared machine's).

Then the ruler (``--pixel``): on a 'planes' scene at 1 m and a 'box' at 0.6 m, pixels marked
on the surfaces (away from their edges) and every distance between two of them against the
truth: how often within the claimed 2 sigma (the issue asks 95%), and the error over sigma.

Run:

    python -m mmv.eval.bench_scene [--sessions 3] [--distances 300,500,750,1000,2000,3000]
                                   [--textures blobs,fine,dots] [--ruler-sessions 10]
                                   [--workers 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mmv.eval.pool import process_pool

DISTANCES_MM = (300.0, 500.0, 750.0, 1000.0, 2000.0, 3000.0)
TEXTURES = ("blobs", "fine", "dots")


def calibrate(folder: Path, groups: int, seed: int) -> Path:
    """The calibration every row uses: a rendered board session, refine."""
    from mmv.formats.calibration_file import calibration_json
    from mmv.formats.dataset import load_dataset
    from mmv.formats.files import json_bytes, write_bytes_atomic
    from mmv.session import calibrate_dataset
    from mmv.sim.world import SimConfig
    from mmv.sim.writer import simulate_session

    root = folder / "calibration_session"
    simulate_session(SimConfig(groups=groups, measure_triples=0, seed=seed), root)
    dataset = load_dataset(root)
    run = calibrate_dataset(dataset, "refine", workers=1)
    path = folder / "calibration.json"
    write_bytes_atomic(path, json_bytes(calibration_json(run, dataset.notes, dataset.setup,
                                                         dataset)))
    return path


def session_row(task: tuple) -> dict:
    """One rendered triple of one wall, measured: per point its depth error and sigma."""
    from mmv.formats.calibration_file import load_calibration, read_calibration_fit
    from mmv.formats.dataset import load_dataset
    from mmv.scene import SceneOptions, measure_group
    from mmv.sim.world import SimConfig
    from mmv.sim.writer import simulate_session

    distance, texture, seed, calibration_path, warm, threads = task
    calibration = load_calibration(Path(calibration_path))
    fit = read_calibration_fit(calibration)
    with tempfile.TemporaryDirectory(prefix="mmv-bench-scene-") as folder:
        root = Path(folder) / "scene"
        truth = simulate_session(SimConfig(groups=0, measure_triples=1, scene="wall",
                                           scene_distance_mm=distance, scene_texture=texture,
                                           seed=seed), root)
        dataset = load_dataset(root)
        if warm:  # the process's first group loads SIFT and scipy: not a user's wait
            measure_group(0, dataset.measure[0], dataset, calibration, fit, SceneOptions(),
                          threads)
        sp = measure_group(0, dataset.measure[0], dataset, calibration, fit, SceneOptions(),
                           threads)
        depth = np.load(root / truth["scene"]["depth_maps"]["images/m00_s0.png"])
    u = np.clip(np.round(sp.pixel[:, 0]).astype(int), 0, depth.shape[1] - 1)
    v = np.clip(np.round(sp.pixel[:, 1]).astype(int), 0, depth.shape[0] - 1)
    err = sp.depth_mm - depth[v, u]
    return {"points": len(err), "features": sp.features[0], "err_mm": err.tolist(),
            "depth_mm": sp.depth_mm.tolist(), "sigma_mm": sp.depth_sigma_mm.tolist(),
            "seconds": sp.seconds, "feature_sigma_px": sp.feature_sigma_px}


# The ruler's scenes: (scene, distance mm), and the pixels marked per triple.
RULER_SCENES = (("planes", 1000.0), ("box", 600.0))
RULER_PIXELS = 12


def ruler_row(task: tuple) -> dict:
    """``--pixel`` on one rendered triple of an object scene: RULER_PIXELS pixels marked on
    its surfaces (away from their edges, where a user marks a point of an object), every
    distance between two of them against the truth, over its claimed sigma."""
    from mmv.calibration.camera import undistort_exact
    from mmv.formats.calibration_file import load_calibration, read_calibration_fit
    from mmv.formats.dataset import load_dataset
    from mmv.scene import SceneOptions, measure_pixels
    from mmv.sim.world import SimConfig
    from mmv.sim.writer import simulate_session

    scene, distance, seed, calibration_path = task
    calibration = load_calibration(Path(calibration_path))
    fit = read_calibration_fit(calibration)
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory(prefix="mmv-bench-ruler-") as folder:
        root = Path(folder) / "scene"
        truth = simulate_session(SimConfig(groups=0, measure_triples=1, scene=scene,
                                           scene_distance_mm=distance, seed=seed), root)
        dataset = load_dataset(root)
        depth = np.load(root / truth["scene"]["depth_maps"]["images/m00_s0.png"])
        h, w = depth.shape
        r = 12
        pixels = []
        while len(pixels) < RULER_PIXELS:
            u, v = int(rng.integers(r + 100, w - r - 100)), int(rng.integers(r + 80, h - r - 80))
            window = depth[v - r:v + r + 1, u - r:u + r + 1]
            if window.max() - window.min() < 0.05 * window.min():
                pixels.append((float(u), float(v)))
        ruler = measure_pixels(0, dataset.measure[0], dataset, calibration, fit, pixels,
                               SceneOptions())
        T = dataset.measure[0][0].T_base_end @ calibration.X
    rays = np.concatenate([undistort_exact(np.array(pixels), calibration.camera),
                           np.ones((len(pixels), 1))], 1)
    true = (rays * depth[[int(p[1]) for p in pixels], [int(p[0]) for p in pixels]][:, None]) \
        @ T[:3, :3].T + T[:3, 3]
    z = [(d - np.linalg.norm(true[i] - true[j])) / s for i, j, d, s in ruler.distances]
    return {"z": z, "refused": sum(bool(p.failure) for p in ruler.points),
            "sigma_mm": [s for *_, s in ruler.distances]}


def summarise(distance: float, texture: str, runs: list[dict]) -> dict:
    """A row of the table from its sessions."""
    err = np.concatenate([r["err_mm"] for r in runs]) if runs else np.empty(0)
    sigma = np.concatenate([r["sigma_mm"] for r in runs]) if runs else np.empty(0)
    depth = np.concatenate([r["depth_mm"] for r in runs]) if runs else np.empty(0)
    z = err / sigma if len(err) else np.empty(0)
    return {"distance_mm": distance, "texture": texture, "sessions": len(runs),
            "points_median": float(np.median([r["points"] for r in runs])),
            "features_median": float(np.median([r["features"] for r in runs])),
            "rms_mm": float(np.sqrt(np.mean(err**2))) if len(err) else None,
            "p95_mm": float(np.percentile(np.abs(err), 95)) if len(err) else None,
            "rms_share": float(np.sqrt(np.mean((err / depth) ** 2))) if len(err) else None,
            "error_over_sigma": float(np.sqrt(np.mean(z**2))) if len(z) else None,
            "beyond_5_sigma": float(np.mean(np.abs(z) > 5)) if len(z) else None,
            "seconds_median": float(np.median([r["seconds"] for r in runs])),
            "feature_sigma_px": float(np.median([r["feature_sigma_px"] for r in runs]))}


def main(argv: list[str] | None = None) -> int:
    """Print the table (or its JSON)."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_scene",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=3)
    parser.add_argument("--distances", default=",".join(f"{d:g}" for d in DISTANCES_MM))
    parser.add_argument("--textures", default=",".join(TEXTURES))
    parser.add_argument("--groups", type=int, default=7, help="calibration groups")
    parser.add_argument("--ruler-sessions", type=int, default=10,
                        help="triples per ruler scene (within one, every distance shares its "
                             "views' reading errors: the sessions are the samples)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    distances = [float(d) for d in args.distances.split(",")]
    textures = args.textures.split(",")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mmv-bench-scene-cal-") as folder:
        cal = calibrate(Path(folder), args.groups, seed=0)
        cells = [(d, t) for d in distances for t in textures]
        # One process: the group's detection on both cores, as mmv measure runs it; more:
        # one thread each, and the time per group is then a shared machine's.
        threads = 2 if args.workers == 1 else 1
        tasks = [(d, t, 100 + s, str(cal), k < args.workers, threads)
                 for k, ((d, t), s) in enumerate((c, s) for c in cells
                                                 for s in range(args.sessions))]
        if args.workers > 1:
            with process_pool(args.workers) as pool:
                results = list(pool.map(session_row, tasks))
        else:
            results = [session_row(t) for t in tasks]
        ruler_tasks = [(scene, d, 200 + k, str(cal)) for scene, d in RULER_SCENES
                       for k in range(args.ruler_sessions)]
        if args.workers > 1:
            with process_pool(args.workers) as pool:
                ruled = list(pool.map(ruler_row, ruler_tasks))
        else:
            ruled = [ruler_row(t) for t in ruler_tasks]
    rows = [summarise(d, t, results[i * args.sessions:(i + 1) * args.sessions])
            for i, (d, t) in enumerate(cells)]
    rulers = []
    for i, (scene, d) in enumerate(RULER_SCENES):
        runs = ruled[i * args.ruler_sessions:(i + 1) * args.ruler_sessions]
        z = np.concatenate([r["z"] for r in runs])
        rulers.append({"scene": scene, "distance_mm": d, "pairs": len(z),
                       "within_2_sigma": float(np.mean(np.abs(z) <= 2)),
                       "error_over_sigma": float(np.sqrt(np.mean(z**2))),
                       "sigma_median_mm": float(np.median(np.concatenate(
                           [r["sigma_mm"] for r in runs]))),
                       "refused": sum(r["refused"] for r in runs),
                       "marked": RULER_PIXELS * len(runs),
                       "sessions_within_2_sigma": float(np.mean(
                           [np.mean(np.abs(r["z"]) <= 2) for r in runs if r["z"]]))})
    if args.json:
        print(json.dumps({"rows": rows, "ruler": rulers}, indent=1))
        return 0
    print(f"mmv measure --scene on rendered walls: {args.sessions} triples per row, the "
          f"calibration of a {args.groups}-group board session (refine); "
          f"{time.perf_counter() - t0:.0f} s on {args.workers} processes")
    print(f"{'dist mm':>7s} {'texture':>7s} {'points':>7s} {'features':>8s} {'RMS mm':>8s} "
          f"{'p95 mm':>8s} {'RMS/depth':>9s} {'err/sigma':>9s} {'>5 sigma':>8s} "
          f"{'feat px':>7s} {'s/group':>7s}")
    for r in rows:
        def f(v, fmt):
            return "-" if v is None else format(v, fmt)
        print(f"{r['distance_mm']:7.0f} {r['texture']:>7s} {r['points_median']:7.0f} "
              f"{r['features_median']:8.0f} {f(r['rms_mm'], '8.1f')} {f(r['p95_mm'], '8.1f')} "
              f"{f(r['rms_share'] and 100 * r['rms_share'], '8.1f')}% "
              f"{f(r['error_over_sigma'], '9.2f')} "
              f"{f(r['beyond_5_sigma'] is not None and 100 * r['beyond_5_sigma'], '7.2f')}% "
              f"{r['feature_sigma_px']:7.3f} {r['seconds_median']:7.2f}")
    print(f"\n--pixel: {RULER_PIXELS} pixels marked on each triple's surfaces, every distance "
          "between two against the truth")
    print(f"{'scene':>7s} {'dist mm':>7s} {'pairs':>6s} {'within 2 sigma':>14s} "
          f"{'err/sigma':>9s} {'sigma median mm':>15s} {'refused':>8s}")
    for r in rulers:
        print(f"{r['scene']:>7s} {r['distance_mm']:7.0f} {r['pairs']:6d} "
              f"{100 * r['within_2_sigma']:13.1f}% {r['error_over_sigma']:9.2f} "
              f"{r['sigma_median_mm']:15.1f} {r['refused']:4d}/{r['marked']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
