"""Every method on simulated 6-DOF arm sessions, against the truth and against itself on
correctly ordered corners.

Each session is an eye-in-hand arm (``SimConfig(arm=True)``): stations over the whole roll
circle and up to 30 deg of tilt, robot pose noise, rendered images. For every board type
(9x6, 7x6, 8x6, 6x6 chessboards and a ChArUco board) and every method the table gives the
median and worst error of X against the truth twice:

- ``mmv``: as ``mmv calibrate`` runs it (detection, physical corner order, checks, the
  motions choosing a symmetric board's order);
- ``oracle``: the same detected corners with ids taken from the truth (each corner the
  nearest true projection), which is the best any ordering can do.

A session is *wrong* when mmv's error exceeds the oracle's by more than the tolerance
(``WRONG_DEG``, ``WRONG_MM`` beyond twice the oracle's error): the silently wrong X the
corner order must never give. Views mmv refused are counted, with their reasons.

    python -m mmv.eval.bench_arm [--sessions 20] [--boards 9x6,7x6,8x6,6x6,charuco]
                                 [--workers 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.errors import MmvError
from mmv.eval.pool import add_scheduler_option, process_pool
from mmv.formats.dataset import load_dataset, read_image
from mmv.formats.records import pose_from_json
from mmv.session import Session
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

BOARDS = ("9x6", "7x6", "8x6", "6x6", "charuco")
# mmv's X is wrong when it is this much farther from the truth than the oracle's, beyond
# twice the oracle's error.
WRONG_DEG = 0.05
WRONG_MM = 0.5


def arm_config(board: str, seed: int) -> SimConfig:
    """A 4-group (12-station) arm session of 640x480 images with ``board``."""
    common = dict(arm=True, groups=4, measure_triples=0, seed=seed, image_size=(640, 480),
                  K=((560.0, 0.0, 319.5), (0.0, 560.0, 239.5), (0.0, 0.0, 1.0)),
                  dist=(-0.1, 0.05, 0.0, 0.0, 0.0), square_mm=25.0, distance_mm=450.0)
    if board == "charuco":
        return SimConfig(board_type="charuco", squares=(7, 5), marker_mm=18.0,
                         dictionary="DICT_5X5_100", occlusion=0.3, **common)
    cols, rows = (int(v) for v in board.split("x"))
    return SimConfig(inner_corners=(cols, rows), **common)


def _true_T_cam_board(truth: dict, group: int, station: int) -> np.ndarray:
    rec = truth["groups"][group][station]
    return pose_from_json(rec["T_cam_board"])


def _oracle(observations, raw_q_px, dataset, truth):
    """The observations with every corner's id from the nearest true projection.

    ``raw_q_px[g][s]`` is what the detector found at that station (None: nothing), used
    whether or not mmv then refused the view.
    """
    from mmv.calibration.board_pose import board_pose_from_corners
    from mmv.calibration.camera import project_from

    board, camera = dataset.board, dataset.camera
    out = []
    for gi, obs in enumerate(observations):
        row = []
        for si, o in enumerate(obs):
            q = raw_q_px[gi][si]
            if q is None:
                row.append(replace(o, T_cam_board=None, q_px=None, ids=None, p_board_mm=None))
                continue
            truth_px = project_from(_true_T_cam_board(truth, gi, si), board.corners_mm(), camera)
            ids = np.linalg.norm(q[:, None] - truth_px[None], axis=2).argmin(axis=1)
            order = np.argsort(ids)
            q, ids = q[order], ids[order]
            p = board.corners_mm(ids)
            pose = board_pose_from_corners(q, p, camera)
            row.append(replace(o, T_cam_board=pose.T_cam_board, q_px=q, ids=ids, p_board_mm=p,
                               pnp_rms_px=pose.rms_px, failure=""))
        out.append(tuple(row))
    return tuple(out)


def _solve_all(session: Session) -> dict:
    out = {}
    for method in METHODS:
        try:
            out[method] = session.solve(method, 0 if method == "cm" else None).X
        except MmvError as e:
            out[method] = str(e)
    return out


def _errors(X, X_true) -> tuple[float, float] | str:
    if isinstance(X, str):
        return X
    return (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
            float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))


def _detected(observation, board):
    from mmv.calibration.corners import detect_corners

    st = observation.station
    d = detect_corners(read_image(st.image, st.where), board)
    return d.q_px if d.found else None


def one_session(board: str, seed: int) -> dict:
    """Simulate one arm session and solve it both ways with every method."""
    config = arm_config(board, seed)
    with tempfile.TemporaryDirectory() as tmp:
        truth = simulate_session(config, Path(tmp))
        dataset = load_dataset(Path(tmp))
        X_true = pose_from_json(truth["hand_eye"])
        session = Session.open(dataset, "sb", workers=1)
        observations = session.observations
        # The oracle starts from every board the detector found, refused or not.
        raw = [[_detected(o, dataset.board) for o in obs] for obs in observations]
        oracle = _oracle(observations, raw, dataset, truth)
        mmv_X = _solve_all(session)
        oracle_X = _solve_all(replace(session, observations=oracle))
    refused = [o.failure for obs in observations for o in obs if o.failure]
    return {"board": board, "seed": seed,
            "stations": sum(len(g) for g in observations),
            "refused": refused,
            "methods": {m: {"mmv": _errors(mmv_X[m], X_true),
                            "oracle": _errors(oracle_X[m], X_true)} for m in METHODS}}


def _job(args):
    return one_session(*args)


def summarise(sessions: list[dict]) -> list[dict]:
    """One row per board type and method: medians, worst cases, failures, wrong X."""
    rows = []
    for board in dict.fromkeys(s["board"] for s in sessions):
        mine = [s for s in sessions if s["board"] == board]
        n_st = sum(s["stations"] for s in mine)
        n_ref = sum(len(s["refused"]) for s in mine)
        for method in METHODS:
            cells = [s["methods"][method] for s in mine]
            row = {"board": board, "method": method, "sessions": len(mine),
                   "stations": n_st, "refused": n_ref}
            for side in ("mmv", "oracle"):
                ok = [c[side] for c in cells if not isinstance(c[side], str)]
                row[f"{side}_failed"] = len(cells) - len(ok)
                rot = [e[0] for e in ok] or [float("nan")]
                tr = [e[1] for e in ok] or [float("nan")]
                row[f"{side}_rot_deg"] = (float(np.median(rot)), float(np.max(rot)))
                row[f"{side}_trans_mm"] = (float(np.median(tr)), float(np.max(tr)))
            wrong = 0
            for c in cells:
                a, b = c["mmv"], c["oracle"]
                if isinstance(a, str) or isinstance(b, str):
                    continue
                if a[0] > 2 * b[0] + WRONG_DEG or a[1] > 2 * b[1] + WRONG_MM:
                    wrong += 1
            row["wrong"] = wrong
            rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """The table the benchmark prints: per board and method, mmv's errors beside the oracle's."""
    head = (f"{'board':8s} {'method':10s} {'mmv rot deg':>16s} {'oracle rot':>16s} "
            f"{'mmv trans mm':>16s} {'oracle trans':>16s} {'failed':>7s} {'wrong':>6s} "
            f"{'refused views':>14s}")
    out = [head]
    for r in rows:
        def pair(v):
            return f"{v[0]:7.3f}/{v[1]:7.3f}"
        out.append(f"{r['board']:8s} {r['method']:10s} {pair(r['mmv_rot_deg']):>16s} "
                   f"{pair(r['oracle_rot_deg']):>16s} {pair(r['mmv_trans_mm']):>16s} "
                   f"{pair(r['oracle_trans_mm']):>16s} "
                   f"{r['mmv_failed']:>3d}/{r['oracle_failed']:<3d} {r['wrong']:>6d} "
                   f"{r['refused']:>6d}/{r['stations']:<7d}")
    out.append("(median/worst over the sessions; failed: mmv/oracle sessions where the method "
               "gave no X; wrong: mmv's X beyond 2x the oracle's error + "
               f"{WRONG_DEG} deg / {WRONG_MM} mm)")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark from the command line (``--help``)."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_arm",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--boards", default=",".join(BOARDS))
    parser.add_argument("--workers", type=int, default=2)
    add_scheduler_option(parser)
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    boards = [b.strip() for b in args.boards.split(",") if b.strip()]
    for b in boards:
        if b != "charuco" and not (len(b.split("x")) == 2 and all(
                v.isdigit() for v in b.split("x"))):
            print(f"bench_arm: --boards: {b!r} is neither COLSxROWS nor charuco",
                  file=sys.stderr)
            return 2
    jobs = [(b, seed) for b in boards for seed in range(args.sessions)]
    sessions = []
    with process_pool(args.workers, args.scheduler) as pool:
        for n, s in enumerate(pool.map(_job, jobs), 1):
            sessions.append(s)
            print(f"bench_arm: {n}/{len(jobs)} sessions", file=sys.stderr, flush=True)
    rows = summarise(sessions)
    refusals = Counter(r.split(":")[0] for s in sessions for r in s["refused"])
    if args.json:
        print(json.dumps({"rows": rows, "refusals": dict(refusals)}, indent=1))
    else:
        print(format_table(rows))
        for reason, n in refusals.most_common():
            print(f"refused {n}x: {reason}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
