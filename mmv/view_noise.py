"""What moves a measured point besides its own pixels' noise: X's covariance, the encoders'
quantisation through the head, a robot's pose noise (docs/method.md, "Measuring with the
calibration"). ``mmv measure`` propagates them for the board's corners and ``--scene`` for
image features alike."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.measurement import view_pose_noise
from mmv.formats.calibration_file import Calibration, CalibrationFit
from mmv.formats.dataset import Dataset
from mmv.pipeline import Observation, joint_prior

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ViewNoise:
    """What moves a measured point besides its own pixels' noise: X's covariance, each
    view's reading (:func:`view_noise`), in the form
    :func:`mmv.calibration.triangulation.point_errors` takes them."""

    sources: tuple[str, ...]  # "hand-eye", "encoders", "robot poses"
    angles: list[tuple[float, float]] | None
    joint_sigma_rad: float
    view_covariances: list[Array] | None
    robot_sigma: tuple[float, float] | None
    # A calibrated head's: X's covariance with its parameters (rad, mm, then theirs), and
    # how each parameter moves each view's pose; None without one (X's alone then).
    X_head_covariance: Array | None = None
    head_view_twists: list[Array] | None = None

    def point_error_sources(self, X_covariance: Array | None) -> dict:
        """The keyword arguments of :func:`mmv.calibration.triangulation.point_errors` for
        these sources, with the calibration's ``X_covariance`` (replaced by X's with the
        head's parameters where there is one)."""
        return {"X_covariance": X_covariance, "joint_angles_rad": self.angles,
                "joint_sigma_rad": self.joint_sigma_rad if self.angles else 0.0,
                "view_covariances": self.view_covariances,
                "X_head_covariance": self.X_head_covariance,
                "head_view_twists": self.head_view_twists}


def view_noise(observations: Sequence[Observation], calibration: Calibration,
               dataset: Dataset, fit: CalibrationFit | None = None) -> ViewNoise:
    """The shared error sources of points measured from ``observations``' views: X's
    covariance (when the calibration has one), the encoders' quantisation (pan/tilt
    stations; through a calibrated head's joints where there is one), a robot's pose noise
    (end-pose stations: the calibration's estimate, else the platform's figures)."""
    sources = []
    joint = head_source(observations, calibration, fit)
    if joint is not None:
        sources.append("hand-eye and head")
    elif calibration.covariance is not None:
        sources.append("hand-eye")
    eye_to_hand = dataset.setup == "eye_to_hand"
    angles, joint_sigma = None, 0.0
    view_covariances: list[Array] | None = None
    if dataset.encoder_resolution_deg and all(o.station.end_pose is None
                                              for o in observations):
        joint_sigma = float(np.radians(dataset.encoder_resolution_deg) / np.sqrt(12))
        chain = observations[0].station.chain
        if chain is not None:
            # A calibrated head: each reading's noise through that head's joints.
            view_covariances = [view_pose_noise(o.T_base_end, _chain_noise(o, joint_sigma),
                                                inverted=eye_to_hand) for o in observations]
        elif eye_to_hand:
            # The view pose is the reading's inverse, no longer two angles: its noise as a
            # view pose's, pitch turning about the end's x, yaw about the base's y.
            view_covariances = [view_pose_noise(o.T_base_end, _encoder_noise(o, joint_sigma),
                                                 inverted=True) for o in observations]
        else:
            angles = [(float(np.radians(o.station.pitch_deg or 0.0)),
                       float(np.radians(o.station.yaw_deg or 0.0))) for o in observations]
        sources.append("encoders")
    robot_sigma = None
    if all(o.station.end_pose is not None for o in observations):
        robot_sigma = robot_pose_sigma(dataset, fit)
        rot_rad, tra_mm = np.radians(robot_sigma[0]), robot_sigma[1]
        S = np.diag([rot_rad**2] * 3 + [tra_mm**2] * 3)
        view_covariances = [view_pose_noise(o.T_base_end, S, inverted=eye_to_hand)
                            for o in observations]
        sources.append("robot poses")
    return ViewNoise(tuple(sources), angles, joint_sigma, view_covariances, robot_sigma,
                     *(joint if joint is not None else (None, None)))


# Central-difference steps of a head parameter, in its unit (deg, mm, scale).
_HEAD_STEP = {"_deg": 1e-4, "_mm": 1e-4, "scale": 1e-7}


def head_source(observations: Sequence[Observation], calibration: Calibration,
                fit: CalibrationFit | None) -> tuple[Array, list[Array]] | None:
    """X's covariance with a calibrated head's parameters (``kinematics.covariance``, in rad
    and mm for X, the parameters' own units), and per view (6, k): how each parameter moves
    its ``T_base_end = [Exp(rho) R, t + kappa]`` (central differences through the chain,
    :func:`mmv.calibration.kinematics.perturbed`). None when the calibration has no head, or
    no such covariance, or a view is not the head's."""
    from mmv.calibration.geometry import rotvec_from_matrix
    from mmv.calibration.kinematics import HEAD_NAMES, perturbed

    chain = calibration.chain
    record = None if fit is None else fit.head
    if chain is None or record is None or record.covariance is None or \
            any(o.station.chain != chain or o.station.end_pose is not None
                for o in observations):
        return None
    names = record.covariance_names[6:]
    by_label = {v: k for k, v in HEAD_NAMES.items()}
    joints = {j.name for j in chain.joints}
    params = [by_label.get(n, n) for n in names]
    if any(p.split(".", 1)[0] not in joints for p in params):
        return None  # parameters of another chain than the file's: nothing to propagate
    scale = np.array([np.radians(1.0)] * 3 + [1.0] * 3 + [1.0] * len(params))
    C = np.asarray(record.covariance, float) * np.outer(scale, scale)
    twists = []
    for o in observations:
        readings, side = o.station.readings_deg(chain), o.station.approach
        G = np.zeros((6, len(params)))
        for i, p in enumerate(params):
            h = next(v for k, v in _HEAD_STEP.items() if p.endswith(k))
            T1 = perturbed(chain, {p: h}, record.tangents).T_base_end(readings, side)
            T0 = perturbed(chain, {p: -h}, record.tangents).T_base_end(readings, side)
            G[:3, i] = rotvec_from_matrix(T1[:3, :3] @ T0[:3, :3].T) / (2 * h)
            G[3:, i] = (T1[:3, 3] - T0[:3, 3]) / (2 * h)
        twists.append(G)
    return C, twists


def robot_pose_sigma(dataset: Dataset, fit: CalibrationFit | None) -> tuple[float, float]:
    """(rotation deg, translation mm), 1 sigma per axis, of a robot's pose readings: the
    calibration's estimate (``robot_noise``, method refine), else the platform's figures
    (``rotation_precision_deg``, ``translation_precision_mm``, 0.1 mm by default: the
    refinement's prior, docs/formats.md)."""
    if fit is not None and fit.robot_rotation_deg is not None and \
            fit.robot_translation_mm is not None:
        return fit.robot_rotation_deg, fit.robot_translation_mm
    # The refinement's own prior of the same dataset: the declared figures, or the encoder's
    # angle sigma where a robot dataset declares only encoder_resolution_deg.
    prior = joint_prior(dataset)
    return float(np.degrees(prior.rotation_rad)), float(prior.translation_mm)


def _encoder_noise(o: Observation, joint_sigma_rad: float) -> Array:
    """(6, 6) noise of a pan/tilt reading ``T_base_end = [Exp(rho) R, t + kappa]``: pitch
    turns it by ``R e_x`` (about the end's x), yaw by ``e_y`` (the base's y)."""
    assert o.station.pitch_deg is not None and o.station.yaw_deg is not None
    R = o.station.T_base_end[:3, :3]
    axes = np.column_stack([R[:, 0], np.array([0.0, 1.0, 0.0])])
    S = np.zeros((6, 6))
    S[:3, :3] = joint_sigma_rad**2 * axes @ axes.T
    return S


def _chain_noise(o: Observation, joint_sigma_rad: float) -> Array:
    """(6, 6) noise of a reading through a calibrated head (``o.station.chain``): each
    joint's reading with ``joint_sigma_rad``, through the head's Jacobian."""
    chain = o.station.chain
    assert chain is not None
    J = chain.reading_jacobian(o.station.readings_deg(chain), o.station.approach)
    return joint_sigma_rad**2 * J @ J.T
