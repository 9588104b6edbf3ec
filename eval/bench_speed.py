"""The speed figures users wait for: every row of the speed table, measured in one run.

On the default simulated session (``mmv simulate``: 7 groups = 21 images and one measure
triple of 720x576 images) and on ``data/regression``:

- ``mmv calibrate`` (refine) against that session's detection alone (read, detect, PnP:
  :func:`mmv.pipeline.observe`), each a whole process, run in turn, and the median of each
  pair's ratio;
- corner detection per image, wall time and CPU time with two worker threads (CPU time twice
  the wall time means both cores worked), and its RMS distance to the true corners, with the
  default detector ("saddle") and with ``--detector sb``;
- ``mmv calibrate --kinematics`` of the default session of a head 2 mm off, 0.3 deg
  skewed, 500 ppm (refine refuses it; the head's fit carries on), a whole process;
- ``mmv measure`` of one triple, a whole process; one triple in the library, warm, with the
  default detector (its later views predicted) and with ``--detector sb``;
- ``mmv simulate`` of the default session; ``mmv report`` on ``data/regression``;
  ``mmv --help``;
- the virtual environment's size and Open3D's part of it (its own files and the packages
  only it pulls in).

Whole processes are timed with ``time.perf_counter`` around ``subprocess.run``, median of
``--repeat`` runs; library figures are medians of as many runs after one untimed one. Other
work on the machine slows everything: the load average and the core count are printed with
the table, and figures from a busy machine are upper bounds.

Run: ``.venv/bin/python -m mmv.eval.bench_speed [--repeat 5] [--out bench_speed.json]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import numpy as np

from mmv.calibration.corners import DEFAULT_DETECTOR

REGRESSION = Path(__file__).resolve().parents[1] / "data" / "regression"
# A hung child must not hang the benchmark; no figure here comes near it.
TIMEOUT_S = 300.0
MiB = 1024 * 1024
# Every venv has these, whatever it installs.
VENV_OWN = {"pip", "setuptools", "wheel"}


@dataclass(frozen=True)
class Row:
    """One line of the table: what was timed, the figure, the goal, and whether it is met.

    ``ok`` is None where the goal is a decision, not a number (the venv's row).
    """

    what: str
    measured: str
    goal: str
    ok: bool | None
    value: float
    unit: str
    issue_figure: str


def _mmv() -> str:
    return str(Path(sys.executable).with_name("mmv"))


def _process_once(cmd: Sequence[str]) -> float:
    """Wall time of one run of ``cmd`` as a whole process, s; RuntimeError if it fails."""
    t0 = time.perf_counter()
    done = subprocess.run(list(cmd), capture_output=True, text=True, timeout=TIMEOUT_S)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} exited {done.returncode}: "
                           f"{done.stderr.strip()[-500:]}")
    return wall


def process_s(cmd: Sequence[str], repeat: int) -> float:
    """Median wall time of ``repeat`` runs of ``cmd`` as a whole process, s."""
    return float(np.median([_process_once(cmd) for _ in range(repeat)]))


def paired_process_s(cmd: Sequence[str], reference: Sequence[str],
                     repeat: int) -> tuple[float, float, float]:
    """``cmd`` against ``reference``, run in turn ``repeat`` times each: the two medians, s,
    and the median of each pair's ratio.

    In turn, so that a pair shares the machine's state: on a shared 2-core machine a few
    seconds can run 30% slower than the next, and five runs of one command followed by five
    of the other put 1.09x, 1.16x and 1.32x in three runs of the benchmark at one commit.
    Every other pair runs the reference first, so that neither always meets the caches the
    other left.
    """
    pairs = []
    for i in range(repeat):
        if i % 2:
            b = _process_once(reference)
            pairs.append((_process_once(cmd), b))
        else:
            pairs.append((_process_once(cmd), _process_once(reference)))
    a_s, b_s = np.array(pairs).T
    return float(np.median(a_s)), float(np.median(b_s)), float(np.median(a_s / b_s))


def warm_s(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` runs after one untimed run, s."""
    fn()
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return float(np.median(walls))


def detect_session(session: Path, workers: int = 2, detector: str = DEFAULT_DETECTOR):
    """Read, detect and solve PnP for every group station (calibrate's first stage)."""
    from mmv.formats.dataset import load_dataset
    from mmv.pipeline import Timings, observe

    dataset = load_dataset(session)
    timings = Timings()
    observations = observe(dataset.groups, dataset, dataset.camera, timings, detector,
                           workers=workers)
    return dataset, observations, timings


def detection_figures(session: Path, repeat: int, workers: int = 2,
                      detector: str = DEFAULT_DETECTOR) -> dict:
    """Per image: median wall and CPU time of calibrate's first stage, ms; RMS to truth, px.

    The stage is :func:`detect_session` (reading and PnP take a few per cent of it); its CPU
    time counts every thread, so CPU over wall is the number of cores it kept busy. The RMS
    pairs every detected corner with the nearest true one, so that a symmetric board's order
    does not enter it.
    """
    import json

    from mmv.calibration.camera import project_from
    from mmv.calibration.geometry import T_base_end_from_angles, invert
    from mmv.formats.records import pose_from_json

    detect_session(session, workers, detector)
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        dataset, observations, _ = detect_session(session, workers, detector)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    n = sum(len(g) for g in dataset.groups)
    truth = json.loads((session / "truth.json").read_text())
    X, corners_base = pose_from_json(truth["hand_eye"]), np.array(truth["corners_base_mm"])
    errors = []
    for group, true_group in zip(observations, truth["groups"]):
        for obs, true in zip(group, true_group):
            if obs.q_px is None:
                continue
            T_base_end = T_base_end_from_angles(np.radians(true["true_pitch_deg"]),
                                                np.radians(true["true_yaw_deg"]))
            q_true = project_from(invert(T_base_end @ X), corners_base, dataset.camera)
            d = np.linalg.norm(obs.q_px[:, None, :] - q_true[None, :, :], axis=2)
            errors.append(d.min(axis=1))
    rms_px = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
    return {"images": n, "wall_ms": 1000 * float(np.median(walls)) / n,
            "cpu_ms": 1000 * float(np.median(cpus)) / n, "rms_px": rms_px}


def venv_figures() -> dict:
    """The environment's size, Open3D's own files, and the packages only Open3D requires."""
    from importlib import metadata

    prefix = Path(sys.prefix)
    total = sum(p.stat().st_size for p in prefix.rglob("*")
                if p.is_file() and not p.is_symlink())
    dists = {_norm(d.metadata["Name"]): d for d in metadata.distributions()}
    o3d = next((n for n in ("open3d", "open3d-cpu") if n in dists), None)
    out = {"venv_bytes": total, "open3d": o3d, "open3d_bytes": 0, "only_open3d": [],
           "only_open3d_bytes": 0}
    if o3d is None:
        return out
    # What uninstalling Open3D would free: its requirements that nothing else installed needs.
    only = _closure(dists, o3d) - {o3d, "mmv"} - VENV_OWN
    changed = True
    while changed:
        needed = set().union(*(_requires(dists, n, "test" if n == "mmv" else "")
                               for n in dists if n not in only and n != o3d))
        changed = bool(only & needed)
        only -= needed
    only = sorted(only)
    out.update(open3d_bytes=_dist_bytes(dists[o3d]), only_open3d=only,
               only_open3d_bytes=sum(_dist_bytes(dists[n]) for n in only))
    return out


def _norm(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def _requires(dists: dict, name: str, extra: str = "") -> set[str]:
    """Installed names a distribution requires here (with its ``extra``, if named)."""
    from packaging.requirements import Requirement

    out = set()
    for spec in dists[name].requires or []:
        req = Requirement(spec)
        if req.marker is not None and not req.marker.evaluate({"extra": extra}):
            continue
        if _norm(req.name) in dists:
            out.add(_norm(req.name))
    return out


def _closure(dists: dict, name: str) -> set[str]:
    seen, todo = set(), [name]
    while todo:
        n = todo.pop()
        if n not in seen:
            seen.add(n)
            todo.extend(_requires(dists, n) - seen)
    return seen


def _dist_bytes(dist) -> int:
    base = Path(sysconfig.get_paths()["purelib"])
    total = 0
    for f in dist.files or []:
        path = Path(dist.locate_file(f))
        if path.is_file() and base in path.parents:
            total += path.stat().st_size
    return total


def measure(repeat: int) -> list[Row]:
    """Run every timing of the table and return its rows."""
    from mmv.formats.calibration_file import load_calibration
    from mmv.formats.dataset import load_dataset
    from mmv.measure import measure_dataset

    mmv = _mmv()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
        session, cal = Path(tmp) / "session", Path(tmp) / "calibration.json"
        subprocess.run([mmv, "simulate", str(session)], check=True, capture_output=True,
                       timeout=TIMEOUT_S)
        calibrate, detect, ratio = paired_process_s(
            [mmv, "calibrate", str(session), "-o", str(cal)],
            [sys.executable, "-m", "mmv.eval.bench_speed", "--detect-only", str(session)],
            repeat)
        rows.append(Row("mmv calibrate (refine) 21 images / detection alone",
                        f"{calibrate:.2f} s / {detect:.2f} s, pairs' median {ratio:.2f}x",
                        "<= 1.2x",
                        ratio <= 1.2, ratio, "x", "2.0 s / 1.2 s = 1.6x"))

        for detector, what in ((DEFAULT_DETECTOR, "detection per 720x576 image, --workers 2"),
                               ("sb", "  the same, --detector sb")):
            det = detection_figures(session, repeat, detector=detector)
            both = det["cpu_ms"] >= 1.5 * det["wall_ms"]
            rows.append(Row(what,
                            f"{det['wall_ms']:.1f} ms wall, {det['cpu_ms']:.1f} ms CPU "
                            f"= {det['cpu_ms'] / det['wall_ms']:.1f} cores, "
                            f"{det['rms_px']:.3f} px RMS",
                            "<= 10 ms, CPU >= 1.5x wall, <= 0.040 px",
                            det["wall_ms"] <= 10.0 and both and det["rms_px"] <= 0.040,
                            det["wall_ms"], "ms", "about 35 ms on one core, 0.040 px RMS"))

        # --kinematics on a head 2 mm off, 0.3 deg skewed, 500 ppm: refine with the ideal
        # head refuses it, and the head's fit (two solves and the model choice) carries on.
        head = Path(tmp) / "head"
        subprocess.run([mmv, "simulate", str(head), "--axis-offset-mm", "2",
                        "--axis-skew-deg", "0.3", "--encoder-scale-ppm", "500"], check=True,
                       capture_output=True, timeout=TIMEOUT_S)
        kinematics = process_s([mmv, "calibrate", str(head), "--kinematics", "-o",
                                str(Path(tmp) / "head.json")], repeat)
        rows.append(Row("mmv calibrate --kinematics, 21 images of an imperfect head",
                        f"{kinematics:.2f} s", "<= 4 s", kinematics <= 4.0, kinematics, "s",
                        "the head's fits alone 4.9 s before T_base_end_many"))

        measure_cmd = [mmv, "measure", str(session), "--calibration", str(cal), "-o",
                       str(Path(tmp) / "measurement.json")]
        m_process = process_s(measure_cmd, repeat)
        rows.append(Row("mmv measure, one triple", f"{m_process:.2f} s", "<= 0.5 s",
                        m_process <= 0.5, m_process, "s", "1.0-1.7 s"))

        dataset, calibration = load_dataset(session), load_calibration(cal)
        for detector, what in ((DEFAULT_DETECTOR, "one measure triple in the library, warm"),
                               ("sb", "  the same, --detector sb")):
            m_warm = warm_s(partial(measure_dataset, dataset, calibration, detector=detector),
                            repeat)
            rows.append(Row(what, f"{1000 * m_warm:.0f} ms", "<= 60 ms", m_warm <= 0.060,
                            m_warm, "s", "0.21 s"))

        # --force: each run after the first replaces the session the one before wrote.
        simulate = process_s([mmv, "simulate", str(Path(tmp) / "again"), "--force"], repeat)
        rows.append(Row("mmv simulate, default session (24 images)",
                        f"{simulate:.2f} s", "<= 1.5 s", simulate <= 1.5, simulate, "s",
                        "7.1 s"))

        report = process_s([mmv, "report", str(REGRESSION), "-o",
                            str(Path(tmp) / "report.html")], repeat)
        rows.append(Row("mmv report data/regression", f"{report:.2f} s",
                        "<= 1.5 s", report <= 1.5, report, "s", "3.4-3.6 s"))

    help_s = process_s([mmv, "--help"], repeat)
    rows.append(Row("mmv --help", f"{help_s:.2f} s", "< 0.3 s", help_s < 0.3, help_s,
                    "s", "0.15-0.19 s"))

    venv = venv_figures()
    share = (f"{venv['open3d']} {venv['open3d_bytes'] / MiB:.0f} MiB + "
             f"{venv['only_open3d_bytes'] / MiB:.0f} MiB in {len(venv['only_open3d'])} "
             "packages only it needs" if venv["open3d"] else "no Open3D")
    rows.append(Row("virtual environment", f"{venv['venv_bytes'] / MiB:.0f} MiB; {share}",
                    "open3d-cpu if all tests pass", None, venv["venv_bytes"] / MiB, "MiB",
                    "1.7 GB, 907 MB of it Open3D"))
    return rows


def format_table(rows: list[Row], repeat: int) -> str:
    """The table the benchmark prints: each row's time beside its goal, with the cores used."""
    cores = os.cpu_count()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    head = ("what", "measured", "goal", "ok", "issue 14 said")
    cells = [(r.what, r.measured, r.goal, "-" if r.ok is None else ("ok" if r.ok else "NOT"),
              r.issue_figure) for r in rows]
    widths = [max(len(c[i]) for c in [head, *cells]) for i in range(len(head))]
    lines = [f"issue 14 speed figures on {cores} cores ({usable} usable), load average "
             f"{os.getloadavg()[0]:.2f}; processes: median of {repeat} runs"]
    lines += ["  ".join(c.ljust(w) for c, w in zip(cell, widths)).rstrip()
              for cell in [head, *cells]]
    return "\n".join(lines)


def compile_sources() -> None:
    """Byte-compile mmv's sources before anything is timed.

    An installed product runs from its bytecode; a checkout where PYTHONDONTWRITEBYTECODE is
    set (as on the machine these figures were first taken on) compiles every edited module
    again in every process, 0.06-0.15 s each run, which no user pays.
    """
    import compileall

    root = Path(__file__).resolve().parents[1]
    for package in ("calibration", "mmv", "eval", "hardware"):
        compileall.compile_dir(root / package, quiet=1)


def main(argv: list[str] | None = None) -> list[Row]:
    """Run the benchmark from the command line (``--help``); returns its rows."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5,
                        help="runs per figure (median); 1 for a quick look")
    parser.add_argument("--out", type=Path, default=None, help="write the rows as JSON")
    parser.add_argument("--detect-only", type=Path, default=None, metavar="SESSION",
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.detect_only is not None:
        # The child process of the calibrate row: detection alone, imports included.
        detect_session(args.detect_only)
        return []
    compile_sources()
    rows = measure(max(1, args.repeat))
    print(format_table(rows, args.repeat))
    if args.out is not None:
        from mmv.formats.files import write_json_atomic

        write_json_atomic(args.out, {"cores": os.cpu_count(), "repeat": args.repeat,
                                     "load_average_1min": os.getloadavg()[0],
                                     "rows": [asdict(r) for r in rows]})
        print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
