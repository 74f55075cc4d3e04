"""The plant interface shared by the paper ODE and the MuJoCo chain."""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaisdc_mj.model.design import DesignModel, PaperDesignModel
from vaisdc_mj.model.errors import ConfigError, NumericalError
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.scenarios import Scenario

__all__ = ["Plant", "PlantState"]


def refuse_moving_tissue(scenario: Scenario, plant: str) -> None:
    """Refuse a scenario whose tissue moves (respiration) on a force-driven plant."""
    if scenario.force.moves_tissue:
        raise ConfigError(
            f"scenario {scenario.name!r} moves the tissue (force kind "
            f"{scenario.force.kind!r}), which {plant} cannot express: it applies a force, "
            "not a displacement; expected the MuJoCo plant with tissue='elastic'"
        )


@dataclass(frozen=True)
class PlantState:
    """What the plant reports after a reset or a step.

    Attributes:
        t: Time (s).
        z: Design state ``[x, theta, xdot, thetadot]``.
        f_measured: The tissue force the controller may measure (N).
        f_true: The tissue force the scenario prescribes at ``t`` (N).
        reward: The task's reward for the step that led here (suite plants), else None.
        terminal: Non-empty when the plant ended the episode (a suite task's
            termination); the reason, recorded as the run's termination.
        contact: Whether the tool touches the tissue (None: the plant has no tissue body).
        x: The plant's full state in the coordinates of its linearisation
            (`vaisdc_mj.studies.designing.linearize`), for full-state controllers such as the
            oracle; None for a plant that offers none.
        base_moment: The tool's bending moment at its base (N m, positive when it bends
            towards +x): what a strain gauge there reads; None for a plant without one.
        curvature: The curvature stations' readings (1/m, each gauge's mean curvature,
            positive when the tool bends towards +x; NaN at a station the plant lacks):
            what fibre Bragg gratings read; None for a plant without them.
    """

    t: float
    z: np.ndarray
    f_measured: float
    f_true: float
    reward: float | None = None
    terminal: str = ""
    contact: bool | None = None
    x: np.ndarray | None = None
    base_moment: float | None = None
    curvature: np.ndarray | None = None


class Plant(abc.ABC):
    """A simulated plant stepped once per control period with a held input."""

    kind: str = ""

    @property
    def input_limits(self) -> tuple[float, float]:
        """The actuator's range of the base force ``(lo, hi)`` (N); the closed loop clips to it.

        The paper plant has none (its PID reproduces the paper's unbounded input);
        a MuJoCo plant reads it from the motor's ``ctrlrange`` and ``gear``.
        """
        return (-math.inf, math.inf)

    @property
    def timestep(self) -> float | None:
        """The physics timestep (s) of a plant stepped in fixed substeps, else None."""
        return None

    def check_scenario(self, scenario: Scenario) -> None:
        """Raise `ConfigError` if this plant cannot run ``scenario`` as stated.

        Called before any run starts (e.g. a force outside an actuator's range,
        or a control period that is not a multiple of the physics timestep).
        The base class accepts every scenario. (One that moves the tissue runs as its
        preload: the paper's model, whose force is exogenous, sees nothing else; that is
        the gap's reference. A MuJoCo rung driven by force refuses it.)
        """
        return None

    @property
    @abc.abstractmethod
    def design_params(self) -> ModelParams:
        """The design-model parameters (``M``, ``m``, ``l``) that describe this plant."""

    @property
    def design_model(self) -> DesignModel:
        """The paper's design model with this plant's design values (`PaperDesignModel`).

        What a controller designed as the paper prescribes knows of this plant.
        """
        return PaperDesignModel(self.design_params)

    @abc.abstractmethod
    def reset(self, scenario: Scenario) -> PlantState:
        """Start a run of ``scenario`` from its initial state."""

    @abc.abstractmethod
    def step(self, u: float) -> PlantState:
        """Advance one control period with input ``u`` (N) held."""

    @abc.abstractmethod
    def describe(self) -> dict[str, Any]:
        """Return a JSON-ready description (plant kind, parameters, integrator)."""

    def _begin_step(self, u: float) -> tuple[Scenario, float]:
        """The running scenario and ``u`` as a float; raises before a reset or on a NaN input."""
        sc = getattr(self, "_scenario", None)
        if sc is None:
            raise RuntimeError(f"{type(self).__name__}.step called before reset")
        u = float(u)
        if not math.isfinite(u):
            raise NumericalError(f"{self.kind} plant: input u={u!r} is not finite")
        return sc, u
