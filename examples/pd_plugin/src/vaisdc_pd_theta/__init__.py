"""An example vaisdc-mj plug-in: a PD on the bend angle, and a force-step scenario."""

from __future__ import annotations

import math
from dataclasses import dataclass

from vaisdc_mj.controllers.base import ControlInfo, Controller, Observation, check_state
from vaisdc_mj.sim.scenarios import RunoutForce, Scenario

__all__ = ["PDTheta", "PDSettings", "make_pd", "step_scenario"]


@dataclass(frozen=True)
class PDSettings:
    """The PD's gains (N/rad, N s/rad) and the actuator's bound (N)."""

    kp: float = 60.0
    kd: float = 20.0
    u_max: float = 10.0


class PDTheta(Controller):
    """u = kp theta + kd thetadot, saturated at +-u_max: the bend alone, no base position."""

    def __init__(self, settings: PDSettings) -> None:
        self.settings = settings

    def reset(self) -> None:
        """A PD keeps no state between calls."""

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """The input for ``obs`` (a NaN state raises, as the contract asks)."""
        z = check_state(obs.z, obs.t)
        s = self.settings
        u = s.kp * z[1] + s.kd * z[3]
        return math.copysign(min(abs(u), s.u_max), u), ControlInfo()


def make_pd(model: object, dt: float) -> PDTheta:
    """A PD on the bend angle (kp 60 N/rad, kd 20 N s/rad, saturated at 10 N)."""
    return PDTheta(PDSettings())


def step_scenario() -> Scenario:
    """A force step from 0.5 N to 2 N at t = 1 s, 5 s long."""
    return Scenario(
        name="step-2n", force=RunoutForce(times=(0.0, 1.0), levels=(0.5, 2.0)), duration=5.0
    )
