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


@dataclass(frozen=True, eq=False)
class SimStation:
    """One simulated station: commanded, true and encoder angles (deg), and the true pose.

    ``true_deg`` are the joints' output angles (what turns the camera), ``encoder_deg`` the
    readings; on an imperfect head (``SimConfig.ideal_head`` false) they differ by the
    encoders' scale and the backlash, and ``T_base_end`` follows the head's true axes.
    ``approach`` is the sign of each joint's last motion, in joint order (yaw, pitch).
    """

    commanded_deg: tuple[float, float]
    true_deg: tuple[float, float]
    encoder_deg: tuple[float, float]
    T_base_end: Array
    approach: tuple[int, int] = (1, 1)

    def T_base_end_true(self) -> Array:
        """(4, 4) the end pose at the true joint angles."""
        return self.T_base_end

    def dataset_json(self) -> dict:
        """The station's readings as the dataset gives them (docs/formats.md)."""
        out: dict = {"pitch_deg": self.encoder_deg[0], "yaw_deg": self.encoder_deg[1],
               "commanded_pitch_deg": self.commanded_deg[0],
               "commanded_yaw_deg": self.commanded_deg[1]}
        # Recorded as mmv capture records it, whatever the head: the backlash fit needs it.
        out["approach"] = list(self.approach)
        return out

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
    # The last commanded (pitch, yaw), deg, and the sign each joint last moved in: the head
    # starts at home, having last moved up.
    _last_deg: tuple[float, float] = field(default=(0.0, 0.0), init=False)
    _approach: tuple[int, int] = field(default=(1, 1), init=False)

    def quantise(self, angle_deg: float) -> float:
        """``angle_deg`` in whole encoder counts (as read), deg."""
        d = self.config.encoder_resolution_deg
        return angle_deg if d == 0 else round(angle_deg / d) * d

    def station(self, commanded_deg: tuple[float, float]) -> SimStation:
        """The station the head reaches when commanded there: the true angles off the
        commanded ones by the motion error, the encoders' reading of them."""
        cfg = self.config
        err = cfg.motion_error_deg
        scale = cfg.encoder_scale
        # The controller servos each motor to the commanded count, whose true angle is
        # scale times its nominal one; the encoder reads the motor in nominal counts.
        motor = [float(scale * c + (self.rng.normal(0, err) if err > 0 else 0.0))
                 for c in commanded_deg]
        pitch_sign, yaw_sign = (
            (1 if c > last else -1) if c != last else a
            for c, last, a in zip(commanded_deg, self._last_deg, self._approach[::-1]))
        self._last_deg = (float(commanded_deg[0]), float(commanded_deg[1]))
        self._approach = (yaw_sign, pitch_sign)
        half = cfg.backlash_deg / 2
        p, y = motor[0] - pitch_sign * half, motor[1] - yaw_sign * half
        reading = (float(self.quantise(motor[0] / scale)), float(self.quantise(motor[1] / scale)))
        return SimStation((float(commanded_deg[0]), float(commanded_deg[1])), (p, y), reading,
                          cfg.T_base_end(p, y), self._approach)

    def triple(self) -> list[SimStation]:
        """The next triple of the session's plan: stations s0, s1 (+alpha pitch), s2 (+beta
        yaw), or every other one the other way with ``both_directions``, commanded in whole
        encoder counts, from start poses the board allows."""
        if self._plan is None:
            cfg = self.config
            r = cfg.range_deg
            d = cfg.encoder_resolution_deg
            options = PlanOptions(groups=cfg.groups, alpha_deg=cfg.alpha_deg,
                                  beta_deg=cfg.beta_deg, range_deg=r, seed=cfg.seed,
                                  measure=cfg.measure_triples,
                                  both_directions=cfg.both_directions)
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
