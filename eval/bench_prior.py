"""How much a robot's noise figures decide refine's X on the real eye-in-hand set.

The figures (``platform.rotation_precision_deg``; the translation figure stays at its 0.1 mm
default) centre the noise levels' weak hyperprior (docs/method.md, "The refinement"). For each
rotation figure the table gives the levels refine estimates, X against ViSP's published X (an
estimate, not the truth), X's own 1-sigma, and the leave-one-station-out prediction RMS: where
no truth exists, how well X predicts a view it was not given is the accuracy figure.

The set is read where it lies (``--real DIR``, as :mod:`mmv.eval.bench_real` reads it) and
imported into a temporary folder only.

    python -m mmv.eval.bench_prior [--real DIR] [--figures 0.01,0.02,0.05,0.1,0.2,0.5]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from mmv.calibration.geometry import rotation_error_rad
from mmv.eval.bench_real import (
    VISP_INNER_CORNERS,
    VISP_SQUARE_MM,
    dataset_from_visp,
    default_real_folder,
    visp_reference,
)
from mmv.formats.dataset import load_dataset
from mmv.session import Session

FIGURES_DEG = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)


def row(dataset_dir: Path, figure_deg: float, reference: np.ndarray) -> dict:
    """Refine on the dataset with its rotation figure set to ``figure_deg``."""
    manifest = json.loads((dataset_dir / "dataset.json").read_text())
    manifest["platform"]["rotation_precision_deg"] = figure_deg
    (dataset_dir / "dataset.json").write_text(json.dumps(manifest))
    session = Session.open(load_dataset(dataset_dir))
    result = session.solve("refine")
    ref = result.refinement
    noise = ref.robot_noise
    loo = session.leave_one_out("refine")
    return {
        "figure_deg": figure_deg,
        "robot_rotation_deg": noise.rotation_deg, "robot_translation_mm": noise.translation_mm,
        "vs_visp_deg": float(np.degrees(rotation_error_rad(result.X[:3, :3],
                                                           reference[:3, :3]))),
        "vs_visp_mm": float(np.linalg.norm(result.X[:3, 3] - reference[:3, 3])),
        "sigma_deg": float(np.max(ref.sigma_rotation_deg)),
        "sigma_mm": float(np.max(ref.sigma_translation_mm)),
        "loo_px": loo.rms_px,
    }


def main(argv: list[str] | None = None) -> int:
    """Print the table; 0, or 1 when the set is missing."""
    parser = argparse.ArgumentParser(prog="python -m mmv.eval.bench_prior",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=None, help="the ViSP-layout folder")
    parser.add_argument("--figures", default=",".join(f"{f:g}" for f in FIGURES_DEG),
                        help="rotation figures, deg, comma-separated")
    args = parser.parse_args(argv)
    folder = args.real or default_real_folder()
    if not folder.is_dir():
        print(f"bench_prior: {folder}: real set not found", file=sys.stderr)
        return 1
    figures = [float(f) for f in args.figures.split(",")]
    reference = visp_reference()
    print("figure deg  robot deg  robot mm  vs ViSP deg  vs ViSP mm  1-sigma deg  1-sigma mm"
          "  LOO px")
    with tempfile.TemporaryDirectory() as tmp:
        dataset_dir = dataset_from_visp(folder, Path(tmp) / "dataset", VISP_INNER_CORNERS,
                                        VISP_SQUARE_MM)
        for figure in figures:
            r = row(dataset_dir, figure, reference)
            print(f"{r['figure_deg']:10g}  {r['robot_rotation_deg']:9.4f}  "
                  f"{r['robot_translation_mm']:8.3f}  {r['vs_visp_deg']:11.3f}  "
                  f"{r['vs_visp_mm']:10.2f}  {r['sigma_deg']:11.3f}  {r['sigma_mm']:10.2f}  "
                  f"{r['loo_px']:6.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
