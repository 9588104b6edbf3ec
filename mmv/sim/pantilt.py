"""The pan/tilt capture protocol on the simulator: the triples of docs/method.md, planned by
the one protocol ``mmv capture`` runs (:func:`mmv.capture.plan_capture`), and each
station's commanded, true and encoder angles."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from mmv.calibration.geometry import T_base_end_from_angles
from mmv.capture import PlanOptions, Triple, plan_capture
from mmv.hardware.platform import Limits, Resolution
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
    _plan: Iterator[Triple] | None = field(default=None, init=False)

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
        """The next triple of the session's plan: stations s0, s1 (+alpha pitch), s2 (+beta
        yaw), commanded in whole encoder counts, from start poses the board allows."""
        if self._plan is None:
            cfg = self.config
            r = cfg.range_deg
            d = cfg.encoder_resolution_deg
            options = PlanOptions(groups=cfg.groups, alpha_deg=cfg.alpha_deg,
                                  beta_deg=cfg.beta_deg, range_deg=r, seed=cfg.seed,
                                  measure=cfg.measure_triples)
            plan = plan_capture(Limits(-r, r, -r, r), Resolution(d, d), options,
                                accept=board_in_view(self.scene), who="simulator")
            self._plan = iter(plan.groups + plan.measure)
        return [self.station(c) for c in next(self._plan)]


def board_in_view(scene: Scene) -> Callable[[Triple], bool]:
    """A plan's ``accept``: whether the board stays in view at all three commanded stations."""

    def accept(triple: Triple) -> bool:
        return all(scene.visible(T_base_end_from_angles(*np.radians(station)))
                   for station in triple)

    return accept
