"""A toy plant, written as a newcomer would add one: this module plus one registry entry.

The paper model linearised at the running force and advanced by its exact
zero-order hold: a plant that is not the nonlinear ODE, yet close to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vaisdc_mj.model.discretize import zoh
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants.contract import Plant, PlantState
from vaisdc_mj.sim.scenarios import Scenario


@dataclass(frozen=True)
class ToySettings:
    """Settings of the toy plant.

    Attributes:
        gain: Scale of the input (1: the paper model's).
    """

    gain: float = 1.0


class ToyPlant(Plant):
    """The linearised paper model, exact ZOH per control period."""

    kind = "toy"

    def __init__(self, settings: ToySettings, params: ModelParams) -> None:
        self.settings, self.params = settings, params
        self._scenario: Scenario | None = None

    @property
    def design_params(self) -> ModelParams:
        return self.params

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "gain": self.settings.gain}

    def reset(self, scenario: Scenario) -> PlantState:
        self._scenario, self._k = scenario, 0
        self._z = np.array(scenario.initial_state, dtype=float)
        f = float(scenario.force(0.0))
        return PlantState(t=0.0, z=self._z.copy(), f_measured=f, f_true=f)

    def step(self, u: float) -> PlantState:
        sc, u = self._begin_step(u)
        A, B = zoh(self.params, float(sc.force(self._k * sc.dt)), sc.dt)
        self._z = A @ self._z + B[:, 0] * u * self.settings.gain
        self._k += 1
        t = self._k * sc.dt
        f = float(sc.force(t))
        return PlantState(t=t, z=self._z.copy(), f_measured=f, f_true=f)
