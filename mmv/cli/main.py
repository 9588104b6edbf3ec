"""The ``mmv`` command group: every command, each defined in its family's module."""

from __future__ import annotations

import click

from mmv.cli.calibrate import calibrate, compare
from mmv.cli.common import MmvGroup
from mmv.cli.hardware import capture, platform, sim_device
from mmv.cli.interop import export, import_
from mmv.cli.measure import measure
from mmv.cli.report import report, study
from mmv.cli.simulate import simulate


@click.group(cls=MmvGroup)
@click.version_option(package_name="mmv")
def main() -> None:
    """mmv: hand-eye calibration and monocular motion stereo for pan/tilt camera platforms."""


for _command in (simulate, calibrate, compare, measure, sim_device, platform, capture, report,
                 study, import_, export):
    main.add_command(_command)


def all_commands() -> dict[str, click.Command]:
    """Every command of ``mmv`` by name: for what walks them all (the tests of every flag)."""
    return dict(main.commands)
