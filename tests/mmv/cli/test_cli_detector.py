"""--detector: the CLI's choices are the library's, and its help says what each is for."""

from __future__ import annotations

import click
import pytest

from mmv.calibration.corners import DEFAULT_DETECTOR, DETECTORS
from mmv.cli import common
from mmv.cli.main import all_commands


def test_the_choices_are_the_detectors():
    assert common.DETECTORS == DETECTORS
    assert common.DEFAULT_DETECTOR == DEFAULT_DETECTOR


@pytest.mark.parametrize("command", ["calibrate", "measure", "report"])
def test_the_help_says_what_each_is_for(command):
    (option,) = [p for p in all_commands()[command].params if p.name == "detector"]
    assert isinstance(option.type, click.Choice) and tuple(option.type.choices) == DETECTORS
    assert option.default == DEFAULT_DETECTOR
    for words in ("saddle: the classic corners refined to the image's saddle points",
                  "sb: OpenCV's sector-based findChessboardCornersSB",
                  "classic: findChessboardCorners with cornerSubPix alone",
                  "ChArUco boards always use OpenCV's CharucoDetector"):
        assert words in option.help
