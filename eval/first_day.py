"""A robot-arm user's first day, run as they run it: import, calibrate with every method,
report, measure, every export, and the result beside a published X.

Two sets: the shared real eye-in-hand set in ViSP's layout (``--real DIR``, as
:mod:`mmv.eval.bench_real` reads it, read where it lies and imported into a temporary
folder only) with ViSP's ``camera.xml`` as the intrinsics and ViSP's published ``eMc`` as
the reference, and a simulated arm session (``mmv simulate --arm``) with its truth. Every
step is an ``mmv`` command in this process; the table gives each step's exit status and
every warning it printed, and for each method X against the reference.

    python -m mmv.eval.first_day [--real DIR] [--skip-real] [--skip-sim] [--out DIR]

Exit status 1 when any step failed (a method that refuses the data with its reason counts
as a failure: the first day should not need one).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import click
import numpy as np

from mmv.calibration.geometry import rotation_error_rad, rotvec_from_matrix
from mmv.calibration.methods import METHOD_NAMES
from mmv.cli import main as mmv_main
from mmv.eval.bench_real import (
    VISP_INNER_CORNERS,
    VISP_SQUARE_MM,
    default_real_folder,
    visp_reference,
)
from mmv.formats.calibration_file import load_calibration

EXPORTS: tuple[tuple[str, ...], ...] = (
    ("--format", "opencv"), ("--format", "ros"), ("--format", "ros", "--layout", "easy_handeye2"),
    ("--format", "tf"), ("--format", "tf", "--ros1"), ("--format", "launch"),
    ("--format", "urdf"), ("--format", "urdf", "--camera-link", "camera_link"),
    ("--format", "matrix"), ("--format", "matrix", "--units", "mm"),
)


@dataclass
class Step:
    """One mmv command: its arguments, exit status and the warning lines it printed."""

    args: list[str]
    status: int
    warnings: list[str] = field(default_factory=list)
    error: str = ""


def run(args: list[str]) -> Step:
    """``mmv ARGS`` in this process, its output captured."""
    out, err = io.StringIO(), io.StringIO()
    status = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            mmv_main.main(args=args, prog_name="mmv", standalone_mode=True)
        except SystemExit as e:
            status = int(e.code or 0)
        except click.ClickException as e:  # pragma: no cover - standalone mode exits
            status = e.exit_code
    lines = (out.getvalue() + err.getvalue()).splitlines()
    return Step(args, status, [x for x in lines if x.startswith("mmv: warning:")],
                next((x for x in lines if x.startswith("mmv: error:")), ""))


def write_visp_pose(path: Path, X_mm: np.ndarray) -> Path:
    """A vpPoseVector YAML of ``X_mm`` (metres, theta-u), as ViSP writes its eMc."""
    t = X_mm[:3, 3] / 1000.0
    tu = rotvec_from_matrix(X_mm[:3, :3])
    path.write_text("rows: 6\ncols: 1\ndata:\n" +
                    "".join(f"  - [{float(v)!r}]\n" for v in (*t, *tu)))
    return path


def first_day(dataset: Path, reference: Path, out: Path) -> list[Step]:
    """Every method, the report, measure and every export on an imported ``dataset``."""
    steps = []
    calibrations = {}
    for method in METHOD_NAMES:
        cal = out / f"{method}.json"
        steps.append(run(["calibrate", str(dataset), "--method", method, "-o", str(cal), "-q"]))
        if steps[-1].status == 0:
            calibrations[method] = cal
            steps.append(run(["compare", str(cal), "--reference", str(reference), "-q"]))
    steps.append(run(["report", str(dataset), "-o", str(out / "report.html"), "-q"]))
    default = calibrations.get("refine")
    if default is not None:
        steps.append(run(["measure", str(dataset), "--calibration", str(default),
                          "--stations", "auto", "-o", str(out / "measurement.json"), "-q"]))
        for i, extra in enumerate(EXPORTS):
            steps.append(run(["export", str(default), *extra, "-o", str(out / f"x{i}.txt"),
                              "-q"]))
    return steps


def errors_against(out: Path, X_ref: np.ndarray) -> list[tuple[str, float, float]]:
    """(method, rotation deg, translation mm) of every calibration in ``out`` against X_ref."""
    rows = []
    for method in METHOD_NAMES:
        path = out / f"{method}.json"
        if path.exists():
            X = load_calibration(path).X
            rows.append((method, float(np.degrees(rotation_error_rad(X[:3, :3], X_ref[:3, :3]))),
                         float(np.linalg.norm(X[:3, 3] - X_ref[:3, 3]))))
    return rows


def print_steps(title: str, steps: list[Step], errors: list[tuple[str, float, float]]) -> int:
    """The table of one set; the number of failed steps."""
    print(f"== {title}")
    failed = 0
    for s in steps:
        verdict = "ok" if s.status == 0 else f"FAILED ({s.status}): {s.error}"
        failed += s.status != 0
        print(f"  mmv {' '.join(s.args[:4])} ...: {verdict}")
        for w in s.warnings:
            print(f"      {w}")
    print("  X against the reference: method, rotation deg, translation mm")
    for method, rot, tra in errors:
        print(f"    {method:11s} {rot:7.3f} {tra:7.2f}")
    return failed


def real_set(folder: Path, out: Path) -> tuple[list[Step], list[tuple[str, float, float]]]:
    """Import the real set with its own camera.xml, then the first day."""
    dataset = out / "dataset"
    cols, rows = VISP_INNER_CORNERS
    steps = [run(["import", str(dataset), "--images", f"{folder}/image-*.png",
                  "--poses", f"{folder}/pose_fPe_*.yaml", "--pose-format", "visp",
                  "--board", f"{cols}x{rows}", "--square-mm", f"{VISP_SQUARE_MM:g}",
                  "--intrinsics", str(folder / "camera.xml"), "-q"])]
    reference = write_visp_pose(out / "eMc.yaml", visp_reference())
    if steps[0].status == 0:
        steps += first_day(dataset, reference, out)
    # A measure group declared at import (three of the views), measured as imported.
    measured = out / "dataset_measure"
    steps.append(run(["import", str(measured), "--images", f"{folder}/image-*.png",
                      "--poses", f"{folder}/pose_fPe_*.yaml", "--pose-format", "visp",
                      "--measure-images", f"{folder}/image-[1-3].png",
                      "--measure-poses", f"{folder}/pose_fPe_[1-3].yaml",
                      "--board", f"{cols}x{rows}", "--square-mm", f"{VISP_SQUARE_MM:g}",
                      "--intrinsics", str(folder / "camera.xml"), "-q"]))
    if steps[-1].status == 0 and (out / "refine.json").exists():
        steps.append(run(["measure", str(measured), "--calibration", str(out / "refine.json"),
                          "-o", str(out / "measurement_imported.json"), "-q"]))
    return steps, errors_against(out, visp_reference())


def simulated_arm(out: Path, seed: int = 3) -> tuple[list[Step], list[tuple[str, float, float]]]:
    """A simulated arm session (its truth the reference), then the first day."""
    from mmv.formats.truth import load_truth

    dataset = out / "dataset"
    steps = [run(["simulate", str(dataset), "--arm", "--groups", "4", "--seed", str(seed),
                  "-q"])]
    if steps[0].status != 0:
        return steps, []
    X_true = load_truth(dataset / "truth.json").X
    reference = write_visp_pose(out / "truth_eMc.yaml", X_true)
    steps += first_day(dataset, reference, out)
    return steps, errors_against(out, X_true)


def main(argv: list[str] | None = None) -> int:
    """Run both sets; 0 when every step passed."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.first_day",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=None, help="the ViSP-layout folder")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--skip-sim", action="store_true")
    parser.add_argument("--out", type=Path, default=None, help="keep the files here")
    args = parser.parse_args(argv)
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        if not args.skip_real:
            folder = args.real or default_real_folder()
            if folder.is_dir():
                (root / "real").mkdir(parents=True, exist_ok=True)
                failed += print_steps(f"real set {folder}", *real_set(folder, root / "real"))
            else:
                print(f"== real set: {folder} not found, skipped")
        if not args.skip_sim:
            (root / "sim").mkdir(parents=True, exist_ok=True)
            failed += print_steps("simulated arm (seed 3)", *simulated_arm(root / "sim"))
    print(f"{failed} steps failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
