"""The OpenCV camera on an image sequence, which VideoCapture reads like a device."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from mmv.errors import HardwareError, InputError
from mmv.hardware.camera import OpenCvCamera, capture_source


@pytest.fixture
def sequence(tmp_path: Path) -> str:
    """Six 8x6 frames whose every pixel holds the frame number times 10."""
    for index in range(6):
        frame = np.full((6, 8, 3), index * 10, dtype=np.uint8)
        assert cv2.imwrite(str(tmp_path / f"frame_{index:03d}.png"), frame)
    return str(tmp_path / "frame_%03d.png")


def test_grab_returns_8_bit_frames_in_order(sequence: str) -> None:
    with OpenCvCamera(sequence, flush_frames=0) as camera:
        first, second = camera.grab(), camera.grab()
    assert first.dtype == np.uint8
    assert first.shape == (6, 8, 3)
    assert (first == 0).all() and (second == 10).all()


def test_flush_drops_the_stale_frames(sequence: str) -> None:
    with OpenCvCamera(sequence, flush_frames=3) as camera:
        camera.grab()
        camera.flush()
        assert (camera.grab() == 40).all()


def test_the_end_of_the_stream_is_a_hardware_error(sequence: str) -> None:
    with OpenCvCamera(sequence, flush_frames=6) as camera:
        camera.flush()
        with pytest.raises(HardwareError, match="gave no image"):
            camera.grab()
        with pytest.raises(HardwareError, match="stopped delivering"):
            camera.flush()


def test_a_missing_source_is_a_hardware_error(tmp_path: Path) -> None:
    with pytest.raises(HardwareError, match="cannot open camera"):
        OpenCvCamera(str(tmp_path / "none.avi"))


def test_negative_flush_is_an_input_error(sequence: str) -> None:
    with pytest.raises(InputError, match="flush_frames must be 0 or more"):
        OpenCvCamera(sequence, flush_frames=-1)


def test_capture_source_from_the_command_line() -> None:
    assert capture_source("0") == 0
    assert capture_source("rtsp://cam/stream") == "rtsp://cam/stream"
    assert capture_source("images/img_%03d.png") == "images/img_%03d.png"
