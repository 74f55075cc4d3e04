"""Policies for the dm_control tasks: every controller through one adapter, and a floor.

`ControllerPolicy` maps a dm_control observation to the design state
``[x, theta, xdot, thetadot]`` and the measured force, calls the controller
and returns the force as a normalised action (``u / gear``, clipped to [-1, 1]).
"""

from __future__ import annotations

import numpy as np

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import ControlInfo, Controller, Observation
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.suite.plant import observation_to_design

__all__ = ["ControllerPolicy", "RandomPolicy", "observation_to_design"]


class ControllerPolicy:
    """A `Controller` acting on a soft_tool environment.

    Args:
        controller: The controller (designed on the paper model).
        gear: Motor gear (N per unit action).
        env: The environment, for the time and (preview controllers) the task's force.
    """

    def __init__(self, controller: Controller, gear: float, env) -> None:
        self.controller = controller
        self.gear = float(gear)
        self.env = env
        self.last_info: ControlInfo | None = None
        self.last_u = 0.0

    @classmethod
    def for_env(cls, name: str, env, overrides: dict | None = None) -> ControllerPolicy:
        """Build controller ``name`` with design values read from the env's compiled model."""
        physics = env.physics
        M, m, l = physics.design_values()
        dt = float(env.control_timestep())
        ctrl = make_controller(name, PaperDesignModel(ModelParams(M=M, m=m, l=l)), dt, overrides)
        return cls(ctrl, physics.layout().gear, env)

    def reset(self) -> None:
        """Reset the controller before an episode."""
        self.controller.reset()

    def __call__(self, time_step) -> np.ndarray:
        """Return the normalised action for ``time_step``."""
        z, f = observation_to_design(time_step.observation)
        t = float(self.env.physics.data.time)
        n = self.controller.preview_steps
        preview = (
            self.env.task.force.preview(t, float(self.env.control_timestep()), n) if n else None
        )
        u, info = self.controller(Observation(t=t, z=z, f_measured=f, f_preview=preview))
        self.last_u, self.last_info = float(u), info
        return np.array([np.clip(u / self.gear, -1.0, 1.0)])


class RandomPolicy:
    """Uniform random actions in [-1, 1] from a seeded generator: the floor.

    Args:
        seed: Seed of the generator.
        gear: Motor gear (N per unit action), for ``last_u`` in newtons; read it
            from the model (``physics.layout().gear``), as `for_env` does.
    """

    def __init__(self, seed: int = 0, gear: float = 1.0) -> None:
        self.seed = seed
        self.gear = float(gear)
        self.reset()

    @classmethod
    def for_env(cls, env, seed: int = 0) -> RandomPolicy:
        """A random policy whose ``last_u`` is in newtons for ``env``'s motor."""
        return cls(seed, env.physics.layout().gear)

    def reset(self) -> None:
        """Restart the generator."""
        self._rng = np.random.default_rng(self.seed)
        self.last_u = 0.0
        self.last_info = ControlInfo(status="random")

    def __call__(self, time_step) -> np.ndarray:
        """Return a random action."""
        a = self._rng.uniform(-1.0, 1.0, size=1)
        self.last_u = float(a[0]) * self.gear
        return a
