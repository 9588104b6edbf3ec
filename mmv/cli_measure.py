"""``mmv measure``: triangulate a dataset's measure triples with a calibration.

``mmv.cli`` registers :data:`measure`. The work is :func:`mmv.measure.measure_dataset`.
"""

from __future__ import annotations

from pathlib import Path

import click

from mmv.calibration.metrics import DEFAULT_RANSAC_THRESHOLD_MM
from mmv.cli import reports_errors


@click.command()
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("--calibration", "calibration_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="calibration.json from mmv calibrate.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default="measurement.json", show_default=True)
@click.option("--ply", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the triangulated corners as a PLY point cloud.")
@click.option("--detector", default="sb", show_default=True,
              type=click.Choice(["sb", "classic", "saddle"]))
@click.option("--workers", default=2, show_default=True, help="Threads for corner detection.")
@click.option("--min-ray-angle", "min_ray_angle_deg", default=0.1, show_default=True,
              help="Smallest parallax accepted between the views of a corner, deg.")
@click.option("--ransac-threshold", "ransac_threshold_mm", default=DEFAULT_RANSAC_THRESHOLD_MM,
              show_default=True, help="Inlier distance of the robust plane, mm.")
@reports_errors
def measure(dataset_dir: Path, calibration_path: Path, output: Path, ply: Path | None,
            detector: str, workers: int, min_ray_angle_deg: float,
            ransac_threshold_mm: float) -> None:
    """Three-view motion stereo of DATASET_DIR's measure triples; writes measurement.json."""
    from mmv.dataset import load_dataset
    from mmv.errors import GeometryError
    from mmv.files import write_json_atomic
    from mmv.measure import format_measurement, measure_dataset, measurement_json, write_ply
    from mmv.results import load_calibration

    calibration = load_calibration(calibration_path)
    dataset = load_dataset(dataset_dir)
    run = measure_dataset(dataset, calibration, detector=detector, workers=workers,
                          min_ray_angle_deg=min_ray_angle_deg,
                          ransac_threshold_mm=ransac_threshold_mm)
    click.echo(format_measurement(run))
    write_json_atomic(output, measurement_json(run))
    click.echo(f"wrote {output}")
    if not any(t.ok for t in run.triples):
        # The file records why each triple failed; the status tells a script nothing came out.
        raise GeometryError(f"no measure triple of {dataset_dir} could be measured")
    if ply is not None:
        n = write_ply(ply, run)
        click.echo(f"wrote {ply} ({n} points)")
