"""``mmv export``: calibrations for other tools (docs/formats.md, "mmv export").

``mmv.cli`` registers :data:`export`. The work is in :mod:`mmv.exporter`; the command parses,
calls and writes.
"""

from __future__ import annotations

from pathlib import Path

import click

from mmv.cli import reports_errors

# The choices are spelled out here rather than imported, so that ``mmv --help`` loads no
# format module; tests/mmv/test_export.py checks that they agree.
EXPORT_FORMATS = ("opencv", "ros", "tf", "urdf", "matrix")
UNITS = ("m", "mm")


@click.command("export")
@click.argument("calibration", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--format", "fmt", required=True, type=click.Choice(EXPORT_FORMATS),
              help="opencv: FileStorage YAML; ros: easy_handeye YAML; tf: a ros2 "
                   "static_transform_publisher line; urdf: a fixed joint; matrix: the 4x4.")
@click.option("-o", "--output", default=None, metavar="FILE",
              help="Write here instead of stdout ('-' is stdout).")
@click.option("--units", default="m", show_default=True, type=click.Choice(UNITS),
              help="Unit of the translation, in every format.")
@click.option("--parent-frame", default=None,
              help="Name of X's parent frame.  [default: end; base eye-to-hand]")
@click.option("--child-frame", default=None, help="Name of X's child frame.  [default: camera]")
@reports_errors
def export(calibration: Path, fmt: str, output: str | None, units: str,
           parent_frame: str | None, child_frame: str | None) -> None:
    """Write CALIBRATION (calibration.json) for another tool: X = T_parent_child."""
    from mmv.exporter import export_calibration
    from mmv.files import write_bytes_atomic
    from mmv.results import load_calibration

    text = export_calibration(load_calibration(calibration), fmt, units, parent_frame,
                              child_frame)
    if output in (None, "-"):
        click.echo(text, nl=False)
        return
    write_bytes_atomic(Path(output), text.encode("utf-8"))
    click.echo(f"wrote {output}", err=True)
