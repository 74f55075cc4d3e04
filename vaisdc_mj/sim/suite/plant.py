"""A suite task as a `Plant`, so that evaluation runs the one closed loop.

`SuitePlant` wraps a ``soft_tool`` dm_control environment: `begin_episode`
resets it (the task draws the force profile and initial state from its own
random state) and returns the episode as a `Scenario`; `simulate` then drives
it like any plant. Each step passes the base force as the normalised action
(``u / gear``), and reports the task's reward and termination with the state.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
from dm_control.rl.control import PhysicsError

from vaisdc_mj.model.errors import ConfigError, NumericalError
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants.contract import Plant, PlantState
from vaisdc_mj.sim.scenarios import Scenario

__all__ = ["SuitePlant", "end_reason", "observation_to_design", "record_parameters", "step_state"]


def record_parameters(tr: Any, params: dict[str, float]) -> None:
    """Record a randomised episode's drawn parameters with its trajectory's plant (none: no-op)."""
    if params:
        tr.plant = {**tr.plant, "parameters": dict(params)}


def observation_to_design(observation: Any) -> tuple[np.ndarray, float]:
    """``(z, f_measured)`` from a soft_tool observation (dict or flat array)."""
    if isinstance(observation, dict) and "observations" in observation:
        observation = observation["observations"]  # flat_observation=True
    if isinstance(observation, dict):
        pos, vel = observation["position"], observation["velocity"]
        f = float(np.asarray(observation["tissue_force"]).ravel()[0])
    else:
        flat = np.asarray(observation).ravel()
        pos, vel, f = flat[0:2], flat[2:4], float(flat[4])
    return np.array([pos[0], pos[1], vel[0], vel[1]], dtype=float), f


class SuitePlant(Plant):
    """A soft_tool environment behind the `Plant` interface.

    Args:
        env: A ``soft_tool`` environment (`vaisdc_mj.sim.suite.load`).
        time_limit: Its episode length (s), as given to the task factory.
    """

    kind = "suite"

    def __init__(self, env: Any, time_limit: float) -> None:
        self.env = env
        self.time_limit = float(time_limit)
        physics = env.physics
        self._layout = physics.layout()
        M, m, l = physics.design_values()
        self._params = ModelParams(M=M, m=m, l=l)
        self._pending: Scenario | None = None
        self._scenario: Scenario | None = None
        self._first: PlantState | None = None

    @classmethod
    def load(cls, domain: str, task: str, task_kwargs: dict[str, Any] | None = None) -> SuitePlant:
        """`vaisdc_mj.sim.suite.load` the task and wrap it, with its episode length.

        Example:
            >>> plant = SuitePlant.load("soft_tool", "runout_force", {"random": 0})
            >>> plant.time_limit
            10.0
        """
        import inspect

        from vaisdc_mj.sim import suite

        kwargs = dict(task_kwargs or {})
        env = suite.load(domain, task, task_kwargs=kwargs)
        if "time_limit" in kwargs:
            limit = float(kwargs["time_limit"])
        else:
            factory = suite.DOMAINS[domain].SUITE[task]
            limit = float(inspect.signature(factory).parameters["time_limit"].default)
        return cls(env, limit)

    @property
    def design_params(self) -> ModelParams:
        """``M``, ``m``, ``l`` read from the environment's compiled model."""
        return self._params

    @property
    def input_limits(self) -> tuple[float, float]:
        """The motor's force range (N), from the MJCF."""
        return self._layout.u_range

    @property
    def timestep(self) -> float:
        """The physics timestep (s)."""
        return float(self.env.physics.timestep())

    def describe(self) -> dict[str, Any]:
        """Plant kind, task and design parameters."""
        p = self._params
        return {
            "kind": self.kind,
            "task": type(self.env.task).__name__,
            "segments": self._layout.segments,
            "timestep": self.timestep,
            "params": {"M": p.M, "m": p.m, "l": p.l},
        }

    def begin_episode(self, name: str = "episode") -> Scenario:
        """Reset the environment; return the episode (drawn force, initial state) as a scenario."""
        ts = self.env.reset()
        z, f = observation_to_design(ts.observation)
        t = float(self.env.physics.data.time)
        force = self.env.task.force
        self._pending = Scenario(
            name=name,
            force=force,
            initial_state=tuple(float(v) for v in z),
            duration=self.time_limit,
            dt=float(self.env.control_timestep()),
        )
        physics = self.env.physics
        self._first = PlantState(
            t=t,
            z=z,
            f_measured=f,
            f_true=float(force(t)),
            contact=physics.in_contact(),
            base_moment=physics.base_moment(),
            curvature=physics.curvature(),
        )
        return self._pending

    def reset(self, scenario: Scenario) -> PlantState:
        """Start the episode `begin_episode` returned (the environment is already reset)."""
        if scenario is not self._pending or self._first is None:
            raise ConfigError("SuitePlant runs the scenario of begin_episode(); call it first")
        self._scenario, self._pending = scenario, None
        return self._first

    def step(self, u: float) -> PlantState:
        """One control step of the environment with the base force ``u`` (N)."""
        sc, u = self._begin_step(u)
        try:
            ts = self.env.step(np.array([u / self._layout.gear]))
        except PhysicsError as e:  # a MuJoCo warning: the episode ends with it on record
            # dm_control names the raised warnings in index order, as the batch reports the
            # first; the clock is the period's end (`ChainRows.advance` keeps it on the grid).
            found = re.search(r"mjWARN_\w+", str(e))
            name = found.group(0) if found else "(unnamed)"
            t = float(self.env.physics.data.time)
            raise NumericalError(f"suite: MuJoCo warning {name} at t={t:.4g}") from e
        t = float(self.env.physics.data.time)
        return step_state(
            ts.observation,
            ts.reward,
            ts.discount if ts.last() else None,
            t,
            self.env.physics.in_contact(),
            float(sc.force(t)),
            self.env.physics.base_moment(),
            self.env.physics.curvature(),
        )


def step_state(
    observation: Any,
    reward: float | None,
    discount: float | None,
    t: float,
    contact: bool | None,
    f_true: float,
    base_moment: float | None = None,
    curvature: np.ndarray | None = None,
) -> PlantState:
    """The state after one environment step.

    Args:
        observation: The task's observation.
        reward: The step's reward.
        discount: The last step's discount (0: the task ended the episode, 1: its
            time limit), or None while the episode goes on.
        t: Time after the step (s).
        contact: Whether the tip touches the tissue (None: ideal tissue).
        f_true: The prescribed tissue force at ``t`` (N).
        base_moment: The base-moment sensor's reading (N m), if any.
        curvature: The curvature stations' readings (1/m), if any.
    """
    z, f = observation_to_design(observation)
    r = float(reward or 0.0)
    terminal = end_reason(t, r, discount is not None, discount == 0.0, contact is False)
    return PlantState(
        t=t,
        z=z,
        f_measured=f,
        f_true=f_true,
        reward=r,
        terminal=terminal,
        contact=contact,
        base_moment=base_moment,
        curvature=curvature,
    )


def end_reason(t: float, reward: float, last: bool, ended: bool, lost: bool) -> str:
    """How an environment step ends the episode, as its termination ('' if it goes on).

    Args:
        t: Time after the step (s).
        reward: The step's reward (a non-finite one ends the episode with that reason).
        last: Whether the step was the episode's last (the task's end or its time limit).
        ended: Whether the task ended it (discount 0) rather than the time limit.
        lost: Whether the tip lost the tissue (else the tool collapsed).
    """
    if not math.isfinite(reward):
        return f"reward {reward!r} is not finite at t={t:.4g}"
    if not last:
        return ""
    if not ended:
        return "completed"
    return f"{'contact lost' if lost else 'collapsed'} at t={t:.4g}"
