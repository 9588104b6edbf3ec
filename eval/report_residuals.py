"""The report's residual geometry: the chosen X checked against every station's corners.

The board rests in ``base``, so one ``T_base_board`` averaged over the stations and each
station's encoder reading predict its corners; how far the observed ones lie from that
prediction is the residual (``mmv report``, section 5). Frames: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.geometry import homogeneous, invert, project_to_so3
from mmv.eval.report_data import StationResidual
from mmv.formats.dataset import Dataset

Array = NDArray[np.float64]

# Coverage grid of the image for the coverage map and its share figure.
COVERAGE_CELLS = (12, 10)


def board_pose_in_base(observations: tuple, X: Array) -> Array | None:
    """(4, 4) ``T_base_board`` averaged over every observed station (the board never moves).

    Each station gives ``T_base_end @ X @ T_cam_board``; the rotations are averaged by
    projecting their sum onto SO(3), the translations by their mean.
    """
    poses = [o.T_base_end @ X @ o.T_cam_board for g in observations for o in g
             if o.T_cam_board is not None]
    if not poses:
        return None
    R = project_to_so3(sum(T[:3, :3] for T in poses))
    return homogeneous(R, np.mean([T[:3, 3] for T in poses], axis=0))


def station_residuals(observations: tuple, X: Array, T_base_board: Array,
                      camera: CameraModel, p_board_mm: Array) -> list[StationResidual]:
    """Every station's corners against those predicted from its encoders and X."""
    out = []
    for gi, g in enumerate(observations):
        for si, o in enumerate(g):
            if o.T_cam_board is None:
                continue
            detected = o.q_px is not None
            p_board = o.p_board_mm if detected else p_board_mm
            q = o.q_px if detected else project_from(o.T_cam_board, p_board, camera)
            pred = project_from(invert(X) @ invert(o.T_base_end) @ T_base_board, p_board,
                                camera)
            r = q - pred
            out.append(StationResidual(gi, si, q, r, float(np.sqrt(np.mean(np.sum(r**2, 1)))),
                                       o.pnp_rms_px, detected))
    return out


def board_geometry(observations: tuple, dataset: Dataset,
                   camera: CameraModel) -> tuple[float, float]:
    """Median distance of the board centre from the camera (mm) and share of image width
    its corners span, over every observed station."""
    p_board = dataset.board.corners_mm()
    dist = board_distances_mm(observations, dataset)
    fill = []
    for g in observations:
        for o in g:
            if o.T_cam_board is None or camera is None:
                continue
            q = o.q_px if o.q_px is not None else project_from(o.T_cam_board, p_board, camera)
            fill.append(float(np.ptp(q[:, 0]) / camera.image_size[0]))
    if not dist:
        return float("nan"), float("nan")
    return float(np.median(dist)), float(np.median(fill)) if fill else float("nan")


def board_distances_mm(observations: tuple, dataset: Dataset) -> list[float]:
    """The board centre's distance from the camera (mm) at every station that saw it."""
    centre = np.append(dataset.board.corners_mm().mean(axis=0), 1.0)
    return [float(np.linalg.norm((o.T_cam_board @ centre)[:3])) for g in observations for o in g
            if o.T_cam_board is not None]


def coverage(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> Array:
    """(rows, cols) counts of corners per cell of :data:`COVERAGE_CELLS` over the image."""
    q = np.concatenate([r.q_px for r in residuals])
    w, h = image_size
    counts, _, _ = np.histogram2d(q[:, 1], q[:, 0], bins=(COVERAGE_CELLS[1], COVERAGE_CELLS[0]),
                                  range=((-0.5, h - 0.5), (-0.5, w - 0.5)))
    return counts
