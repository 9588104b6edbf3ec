"""Import the real eye-in-hand set from its own files with ``mmv import``, and calibrate it.

The example of docs/formats.md ("mmv import"), run as a user runs it: the ViSP tutorial set
(``image-N.png``, ``pose_fPe_N.yaml``, ``camera.xml``; GPL, so read where it lies and never
copied into the repository) becomes a dataset in a temporary folder (or ``--out DIR``):

1. ``camera.yaml``: an OpenCV FileStorage file of camera.xml's values (px, py, u0, v0, and
   kud as k1), as OpenCV's calibration sample would have written it;
2. ``mmv import OUT --images 'DIR/image-*.png' --poses 'DIR/pose_fPe_*.yaml' --pose-format
   visp --board 9x6 --square-mm 26.2 --intrinsics camera.yaml``;
3. ``mmv calibrate OUT -o OUT/calibration.json --method M``;

then X beside ViSP's published ``eMc`` (an estimate, not the truth).

    python -m mmv.eval.import_real [--real DIR] [--method refine] [--out DIR]
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
from pathlib import Path

import click
import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.cli import main as mmv_main
from mmv.errors import InputError, MmvError
from mmv.eval.bench_real import (
    VISP_INNER_CORNERS,
    VISP_SQUARE_MM,
    default_real_folder,
    read_visp_camera,
    visp_reference,
)
from mmv.formats.calibration_file import load_calibration
from mmv.formats.camera_files import opencv_camera_text


def _mmv(args: list[str]) -> int:
    """Run one ``mmv`` command in this process, echoed as a shell line; its exit status."""
    print("$ mmv " + " ".join(shlex.quote(a) for a in args), flush=True)
    try:
        mmv_main.main(args=args, prog_name="mmv", standalone_mode=False)
    except SystemExit as e:
        return int(e.code or 0)
    except click.ClickException as e:
        e.show()
        return e.exit_code
    return 0


def import_and_calibrate(folder: Path, out: Path, method: str = "refine") -> Path:
    """Steps 1-3 on ``folder``; the calibration.json written in ``out``.

    Raises
    ------
    MmvError
        When a step fails (its message is printed by mmv first).
    """
    if not folder.is_dir():
        raise InputError(f"{folder}: ViSP data folder not found")
    out.mkdir(parents=True, exist_ok=True)
    intrinsics = out / "camera.yaml"
    intrinsics.write_text(opencv_camera_text(read_visp_camera(folder / "camera.xml").camera))
    dataset, calibration = out / "dataset", out / "calibration.json"
    cols, rows = VISP_INNER_CORNERS
    steps = [
        ["import", str(dataset), "--images", f"{folder}/image-*.png",
         "--poses", f"{folder}/pose_fPe_*.yaml", "--pose-format", "visp",
         "--board", f"{cols}x{rows}", "--square-mm", f"{VISP_SQUARE_MM:g}",
         "--intrinsics", str(intrinsics)],
        ["calibrate", str(dataset), "-o", str(calibration), "--method", method],
    ]
    for args in steps:
        if _mmv(args) != 0:
            raise MmvError(f"mmv {args[0]} failed")
    return calibration


def compare_with_visp(calibration: Path, reference: np.ndarray) -> str:
    """X of ``calibration`` beside ``reference`` (4, 4, mm): both, and their difference."""
    X = load_calibration(calibration).X
    rot = float(np.degrees(rotation_error_rad(X[:3, :3], reference[:3, :3])))
    tra = float(np.linalg.norm(X[:3, 3] - reference[:3, 3]))
    t = " ".join(f"{v:+.2f}" for v in X[:3, 3])
    t_ref = " ".join(f"{v:+.2f}" for v in reference[:3, 3])
    return (f"X = T_end_cam t_mm [{t}]\n"
            f"ViSP's eMc  t_mm [{t_ref}]\n"
            f"difference: rotation {rot:.3f} deg, translation {tra:.2f} mm")


def main(argv: list[str] | None = None, reference: np.ndarray | None = None) -> int:
    """Run the example; ``reference`` (4, 4, mm) replaces ViSP's published X (for tests)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=None,
                        help="the ViSP-layout folder, e.g. ViSP's tutorial/calibration "
                             "(default: as bench_real finds it)")
    parser.add_argument("--method", default="refine", help="mmv calibrate --method")
    parser.add_argument("--out", type=Path, default=None,
                        help="keep the dataset and calibration here (default: a temporary "
                             "folder)")
    args = parser.parse_args(argv)
    folder = (args.real or default_real_folder()).resolve()
    X_ref = visp_reference() if reference is None else np.asarray(reference, float)
    try:
        with tempfile.TemporaryDirectory(prefix="mmv-import-real-") as tmp:
            calibration = import_and_calibrate(folder, args.out or Path(tmp), args.method)
            print(compare_with_visp(calibration, X_ref))
    except MmvError as e:
        print(f"import_real: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
