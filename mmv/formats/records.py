"""The JSON records every mmv file shares: a pose ``{"R", "t_mm"}`` and a camera
``{"image_size", "K", "dist"}`` (docs/formats.md)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import homogeneous
from mmv.errors import InputError

Array = NDArray[np.float64]


def pose_json(T: Array) -> dict:
    """``{"R": 3x3, "t_mm": [3]}`` of a (4, 4) transform."""
    return {"R": [[float(v) for v in row] for row in T[:3, :3]],
            "t_mm": [float(v) for v in T[:3, 3]]}


def pose_from_json(obj: dict) -> Array:
    """(4, 4) from a ``{"R", "t_mm"}`` record (trusted input, e.g. truth.json)."""
    try:
        return homogeneous(np.array(obj["R"], float), np.array(obj["t_mm"], float))
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"not a pose record {{R, t_mm}}: {e}") from e


def camera_json(camera: CameraModel) -> dict:
    """The ``camera`` record of docs/formats.md."""
    return {"image_size": list(camera.image_size),
            "K": [[float(v) for v in row] for row in camera.K],
            "dist": [float(v) for v in camera.dist]}
