"""``mmv measure``: triangulate a dataset's measure triples with a calibration.

:mod:`mmv.cli.main` registers :data:`measure`. The work is :func:`mmv.measure.measure_dataset`.
"""

from __future__ import annotations

from pathlib import Path

import click

from mmv.cli.common import MmvCommand, detector_option
from mmv.cli.output import Output, is_stdout, json_option, quiet_option, renamed_option

# calibration.metrics.DEFAULT_RANSAC_THRESHOLD_MM and mmv.scene's defaults, spelled out so
# that `mmv --help` loads no numpy (tests/mmv/cli/test_cli_measure.py ties them).
DEFAULT_RANSAC_THRESHOLD_MM = 1.0
DEFAULT_MAX_DEPTH_SIGMA = 0.15
DEFAULT_TOLERANCE_PX = 2.0


def _pixel(value: str, param) -> tuple[float, float]:
    """``U,V`` as a pixel, or a usage error naming the option."""
    try:
        u, v = (float(x) for x in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: give a pixel, U,V", param=param) from None
    if not (u >= 0 and v >= 0):
        raise click.BadParameter(f"{value!r}: a pixel has U, V >= 0", param=param)
    return u, v


def _pair(value: str | None, param) -> tuple[float, float] | None:
    """``NEAR,FAR`` as two numbers, or a usage error naming the option."""
    if value is None:
        return None
    try:
        near, far = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: give two numbers, NEAR,FAR", param=param) \
            from None
    if not 0 < near < far:
        raise click.BadParameter(f"{value!r}: must be 0 < NEAR < FAR", param=param)
    return near, far


@click.command(cls=MmvCommand)
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.option("--calibration", "calibration_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="calibration.json from mmv calibrate.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
              default="measurement.json", show_default=True,
              help="The measurement file ('-': stdout).")
@click.option("--ply", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the triangulated corners as a PLY point cloud.")
@detector_option
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Threads for corner detection.")
@renamed_option("--min-ray-angle-deg", "--min-ray-angle", "min_ray_angle_deg",
                default=0.1, show_default=True, type=click.FloatRange(min=0),
                help="Smallest parallax accepted between the views of a corner, deg.")
@renamed_option("--ransac-threshold-mm", "--ransac-threshold", "ransac_threshold_mm",
                default=DEFAULT_RANSAC_THRESHOLD_MM, show_default=True,
                type=click.FloatRange(min=0, min_open=True),
                help="Inlier distance of the robust plane, mm.")
@click.option("--stations", "station_specs", multiple=True, metavar="I,J,K|auto",
              help="Measure these stations of the calibration groups instead of the "
                   "dataset's measure triples: indices in dataset order (or G:S, group G "
                   "station S), one set per option; auto: up to 3 triples of the widest ray "
                   "angles.")
@click.option("--scene", is_flag=True,
              help="Also measure what each measure group's views show: image features "
                   "matched along the calibrated epipolar lines, checked in a third view, "
                   "triangulated with their 1-sigma (scene_points; --ply writes them).")
@click.option("--depth-range-mm", "depth_range", default=None, metavar="NEAR,FAR",
              callback=lambda ctx, param, value: _pair(value, param),
              help="With --scene: the depths searched along the first view's rays, mm "
                   "[default: 150,20000].")
@click.option("--max-depth-sigma", default=DEFAULT_MAX_DEPTH_SIGMA, show_default=True,
              type=click.FloatRange(min=0, min_open=True),
              help="With --scene: drop points whose depth sigma is beyond this share of "
                   "their depth.")
@click.option("--epipolar-tolerance-px", default=DEFAULT_TOLERANCE_PX, show_default=True,
              type=click.FloatRange(min=0, min_open=True),
              help="With --scene: how far from its epipolar line a match may be, px.")
@click.option("--pixel", "pixels", multiple=True, metavar="U,V",
              callback=lambda ctx, param, value: tuple(_pixel(v, param) for v in value),
              help="Measure this pixel of each measure group's first view (found in its "
                   "other views along the epipolar line), and the distances between the "
                   "pixels given, with 1 sigma; repeat for each pixel.")
@json_option
@quiet_option
@click.pass_context
def measure(ctx: click.Context, dataset_dir: Path, calibration_path: Path, output: Path,
            ply: Path | None, detector: str, workers: int, min_ray_angle_deg: float,
            ransac_threshold_mm: float, station_specs: tuple[str, ...], scene: bool,
            depth_range: tuple[float, float] | None, max_depth_sigma: float,
            epipolar_tolerance_px: float, pixels: tuple[tuple[float, float], ...],
            as_json: bool, quiet: bool) -> None:
    """Three-view motion stereo of DATASET_DIR's measure triples; writes measurement.json."""
    from click.core import ParameterSource

    from mmv.errors import GeometryError, InputError
    from mmv.formats.calibration_file import load_calibration
    from mmv.formats.dataset import load_dataset
    from mmv.formats.files import check_output, json_bytes, write_files_atomic
    from mmv.formats.measurement_file import check_ply_name, measurement_json, ply_bytes
    from mmv.measure import measure_dataset, with_stations
    from mmv.optional import load_open3d
    from mmv.scene import SceneOptions
    from mmv.summary import format_measurement

    if not scene and not pixels:
        given = [f"--{name.replace('_', '-')}" for name in
                 ("depth_range", "max_depth_sigma", "epipolar_tolerance_px")
                 if ctx.get_parameter_source(name) is not ParameterSource.DEFAULT]
        if given:
            raise InputError(f"{', '.join(given)}: for --scene and --pixel only")
    options = SceneOptions(depth_range or SceneOptions.depth_range_mm, epipolar_tolerance_px,
                           max_depth_sigma)
    calibration = load_calibration(calibration_path)
    dataset = load_dataset(dataset_dir)
    if station_specs:
        dataset = with_stations(dataset, station_specs, calibration.X)
    # Every check that can fail runs before anything is written: exit 2 leaves files as they were.
    inputs = [calibration_path, *dataset.files]
    if not is_stdout(output):
        check_output(output, "-o", inputs)
    if ply is not None:
        check_ply_name(ply)
        check_output(ply, "--ply", [*inputs, *([] if is_stdout(output) else [output])])
        load_open3d("--ply")
    run = measure_dataset(dataset, calibration, detector=detector, workers=workers,
                          min_ray_angle_deg=min_ray_angle_deg,
                          ransac_threshold_mm=ransac_threshold_mm,
                          scene=options if scene else None, pixels=pixels)
    out = Output(quiet, stdout_taken=as_json or is_stdout(output))
    for i, triple in enumerate(dataset.measure if station_specs else ()):
        out.say(f"triple {i}: " + ", ".join(s.where for s in triple))
    out.say(format_measurement(run))
    for warning in run.warnings:
        out.warn(warning)
    if not any(t.ok for t in run.triples) and not any(len(sp.xyz_mm) for sp in run.scenes) \
            and not any(not p.failure for r in run.rulers for p in r.points):
        # The summary above gives each triple's reason; nothing is written.
        first = run.triples[0]
        raise GeometryError(f"no measure triple of {dataset_dir} could be measured "
                            f"(triple {first.index}: {first.failure})")
    record = measurement_json(run)
    # Both files or neither: the cloud is made before anything is written.
    files: list[tuple[Path, bytes]] = [] if is_stdout(output) else \
        [(Path(output), json_bytes(record))]
    n_points = None
    if ply is not None:
        cloud, n_points = ply_bytes(run)
        files.append((ply, cloud))
    write_files_atomic(files)
    if not is_stdout(output):
        out.say(f"wrote {output}")
    if ply is not None:
        out.say(f"wrote {ply} ({n_points} points)")
    if as_json or is_stdout(output):
        out.result(record)
