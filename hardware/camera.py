"""Cameras that give one 8-bit image per station."""

from __future__ import annotations

import abc

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.errors import HardwareError, InputError
from mmv.hardware.platform import Device


class Camera(Device):
    """A source of 8-bit images."""

    @abc.abstractmethod
    def grab(self) -> NDArray[np.uint8]:
        """The next image: (height, width) grey or (height, width, 3) BGR, uint8.

        Raises
        ------
        mmv.errors.HardwareError
            No image could be read.
        """

    @abc.abstractmethod
    def flush(self) -> None:
        """Drop what the camera buffered while the platform moved (a no-op where none is)."""

    def frame_size(self) -> tuple[int, int] | None:
        """(width, height) px of the frames the camera will give, without taking one; None
        where the camera cannot tell before a frame is grabbed."""
        return None


def capture_source(text: str) -> int | str:
    """A camera given on the command line: digits are a device index, anything else a path/URL."""
    return int(text) if text.isdigit() else text


class OpenCvCamera(Camera):
    """A ``cv2.VideoCapture``: a device index, a video or image-sequence file, or a stream URL.

    Parameters
    ----------
    source : int or str
        Device index, file path (``img_%03d.png`` for a sequence) or URL.
    flush_frames : int
        Frames :meth:`flush` reads and throws away. Capture drivers queue a few frames, so
        the first one after a move still shows the old pose.

    Raises
    ------
    mmv.errors.InputError
        ``flush_frames`` is negative.
    mmv.errors.HardwareError
        The source cannot be opened.
    """

    def __init__(self, source: int | str, *, flush_frames: int = 5) -> None:
        if flush_frames < 0:
            raise InputError(f"flush_frames must be 0 or more, got {flush_frames}")
        self._source = source
        self._flush_frames = flush_frames
        self._capture = cv2.VideoCapture(source)
        if not self._capture.isOpened():
            self._capture.release()
            raise HardwareError(f"cannot open camera {source!r} (no such device, file or stream)")

    def grab(self) -> NDArray[np.uint8]:
        """Read the next frame.

        Raises
        ------
        mmv.errors.HardwareError
            The device stopped delivering, the file ended, or the frame is not 8-bit.
        """
        ok, frame = self._capture.read()
        if not ok or frame is None:
            raise HardwareError(f"camera {self._source!r} gave no image (unplugged or at the end?)")
        if frame.dtype != np.uint8:
            raise HardwareError(
                f"camera {self._source!r} gives {frame.dtype} images; mmv needs 8-bit ones"
            )
        return frame

    def flush(self) -> None:
        """Read and drop ``flush_frames`` frames.

        Raises
        ------
        mmv.errors.HardwareError
            The device stopped delivering.
        """
        for _ in range(self._flush_frames):
            if not self._capture.grab():
                raise HardwareError(
                    f"camera {self._source!r} stopped delivering while dropping stale frames"
                )

    def frame_size(self) -> tuple[int, int] | None:
        """(width, height) px as the driver or the file reports it; None when it reports 0."""
        w = int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        return (w, h) if w > 0 and h > 0 else None

    def close(self) -> None:
        """Release the capture."""
        self._capture.release()
