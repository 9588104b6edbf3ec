"""The pan/tilt capture protocol on the simulator: the triples of docs/method.md, each
station's commanded, true and encoder angles."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mmv.calibration.geometry import T_base_end_from_angles
from mmv.errors import InputError
from mmv.sim.world import Array, Scene, SimConfig


@dataclass(frozen=True)
class SimStation:
    """One simulated station: commanded, true and encoder angles (deg), and the true pose."""

    commanded_deg: tuple[float, float]
    true_deg: tuple[float, float]
    encoder_deg: tuple[float, float]

    def T_base_end_true(self) -> Array:
        """(4, 4) the end pose at the true joint angles."""
        return T_base_end_from_angles(*np.radians(self.true_deg))

    def dataset_json(self) -> dict:
        """The station's readings as the dataset gives them (docs/formats.md)."""
        return {"pitch_deg": self.encoder_deg[0], "yaw_deg": self.encoder_deg[1],
                "commanded_pitch_deg": self.commanded_deg[0],
                "commanded_yaw_deg": self.commanded_deg[1]}

    def truth_json(self) -> dict:
        """The station's record in truth.json: its true joint angles, deg."""
        return {"true_pitch_deg": self.true_deg[0], "true_yaw_deg": self.true_deg[1]}


@dataclass
class PanTiltProtocol:
    """Draws the stations of a pan/tilt session (the counterpart of the arm protocol)."""

    config: SimConfig
    scene: Scene
    rng: np.random.Generator
    stations: list[list[SimStation]] = field(default_factory=list)

    def quantise(self, angle_deg: float) -> float:
        """``angle_deg`` in whole encoder counts (as read), deg."""
        d = self.config.encoder_resolution_deg
        return angle_deg if d == 0 else round(angle_deg / d) * d

    def station(self, commanded_deg: tuple[float, float]) -> SimStation:
        """The station the head reaches when commanded there: the true angles off the
        commanded ones by the motion error, the encoders' reading of them."""
        err = self.config.motion_error_deg
        p, y = (float(c + (self.rng.normal(0, err) if err > 0 else 0.0))
                for c in commanded_deg)
        return SimStation((float(commanded_deg[0]), float(commanded_deg[1])), (p, y),
                          (float(self.quantise(p)), float(self.quantise(y))))

    def triple(self) -> list[SimStation]:
        """Stations s0, s1 (+alpha pitch), s2 (+beta yaw) from a start pose the board allows."""
        cfg = self.config
        for _ in range(2000):
            p0, y0 = self.rng.uniform(-cfg.start_range_deg, cfg.start_range_deg, 2)
            p0, y0 = self.quantise(p0), self.quantise(y0)
            commanded = [(p0, y0), (p0 + cfg.alpha_deg, y0),
                         (p0 + cfg.alpha_deg, y0 + cfg.beta_deg)]
            # The controller servos on encoder counts, so commands are whole counts.
            commanded = [(self.quantise(p), self.quantise(y)) for p, y in commanded]
            if all(self.scene.visible(T_base_end_from_angles(*np.radians(c))) for c in commanded):
                return [self.station(c) for c in commanded]
        raise InputError(
            "simulator: the board does not stay in view for these motions; use smaller "
            "alpha/beta, a smaller board or a larger distance"
        )
