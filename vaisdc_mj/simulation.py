"""The closed loop: plant, controller and scenario, one control period at a time.

This is the only closed loop in the package: ``compare``, sweeps, envelopes,
``render`` (through ``on_sample``), the VAE dataset (through ``on_step``) and
suite evaluation (a `Plant` around the dm_control environment) all run it, so
the force preview, sensor noise, input delay, the actuator's input range and
the recording are written once.

Per control period: observe (with the scenario's seeded sensor noise), call
the controller (with a preview of ``f`` if it asks), delay the command by the
scenario's input delay, clip it to the plant's actuator range (counted in
``Trajectory.input_clipped``), step the plant, record.

Numerical trouble never passes silently: a non-finite input or state, an
integrator failure or an exploding state ends the run early with the reason
recorded in ``Trajectory.termination``; everything computed up to then is kept.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import ControlInfo, Controller, Observation
from vaisdc_mj.errors import NumericalError
from vaisdc_mj.plants.base import Plant, PlantState
from vaisdc_mj.scenarios import Scenario

__all__ = ["Trajectory", "Step", "ClosedLoop", "simulate"]

# |x| or |theta| beyond this is divergence, not a result worth integrating further.
_EXPLODE = 1e6


@dataclass
class Trajectory:
    """A recorded closed-loop run.

    Samples are at the control instants ``t_k = k dt``: ``z`` and ``f`` have one
    more row than the per-step arrays (``u`` and the controller info), which hold
    over ``[t_k, t_k+1)``.

    Attributes:
        t: Sample times (n+1,).
        z: States (n+1, 4).
        f: Tissue force prescribed at each sample (n+1,).
        f_measured: Force the controller saw at each step (n,).
        u: Applied input per step (n,) (with an input delay: the command of earlier steps).
        iterations: Optimiser iterations per step (n,).
        status: Optimiser status per step (n,).
        fallback: Fallback used per step, "" for none (n,).
        solve_time: Optimiser time per step (s) (n,); wall clock, not reproducible.
        step_time: Wall time of each controller call (s) (n,); not reproducible.
        termination: ``"completed"`` or the reason the run ended early.
        controller: Controller name.
        plant: Plant description.
        scenario: Scenario description.
        plans: Optimal input sequences per step (n, Nc) for optimising controllers.
        dt: Control period (s).
        u_command: The controller's command per step (n,), before delay and clipping.
        input_clipped: Steps whose input the plant's actuator range clipped.
        reward: Per-step reward (n,) when the plant is a suite task, else None.
        contact: Whether the tool touched the tissue at each sample (n+1,); None for a
            plant without a tissue body.
    """

    t: np.ndarray
    z: np.ndarray
    f: np.ndarray
    f_measured: np.ndarray
    u: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    solve_time: np.ndarray
    step_time: np.ndarray
    termination: str
    controller: str
    plant: dict[str, Any] = field(default_factory=dict)
    scenario: dict[str, Any] = field(default_factory=dict)
    plans: np.ndarray | None = None
    dt: float = 0.02
    u_command: np.ndarray | None = None
    input_clipped: int = 0
    reward: np.ndarray | None = None
    contact: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        """Number of control periods that were run."""
        return int(self.u.shape[0])

    @property
    def completed(self) -> bool:
        """Whether the run reached the scenario's end."""
        return self.termination == "completed"

    def save(self, path: str | Path) -> None:
        """Write the arrays to a compressed ``.npz`` file."""
        arrays = {
            "t": self.t,
            "z": self.z,
            "f": self.f,
            "f_measured": self.f_measured,
            "u": self.u,
            "iterations": self.iterations,
            "status": self.status.astype(str),
            "fallback": self.fallback.astype(str),
        }
        if self.plans is not None:
            arrays["plans"] = self.plans
        if self.u_command is not None:
            arrays["u_command"] = self.u_command
        if self.reward is not None:
            arrays["reward"] = self.reward
        if self.contact is not None:
            arrays["contact"] = self.contact
        np.savez_compressed(path, **arrays)


@dataclass(frozen=True)
class Step:
    """One control period as the ``on_step`` hook of `simulate` sees it.

    Attributes:
        k: Index of the period.
        obs: What the controller saw.
        u: The input the plant applied (delayed and clipped).
        info: The controller's report.
        state: The plant's state at the end of the period.
    """

    k: int
    obs: Observation
    u: float
    info: ControlInfo
    state: PlantState


class ClosedLoop:
    """One episode's closed loop, one control period at a time: the loop `simulate` runs.

    Split into `command` (observe, call the controller, delay and clip) and `record`
    (store the plant's new state, run the hooks), so that a batch of episodes can
    step its plants together between the two (`vaisdc_mj.batch`) with exactly the
    arithmetic of one episode alone.

    Args:
        controller: The controller (reset by `start`).
        scenario: The scenario.
        input_limits: The plant's actuator range ``(lo, hi)`` (N).
        on_sample: As in `simulate`.
        on_step: As in `simulate`.
    """

    def __init__(
        self,
        controller: Controller,
        scenario: Scenario,
        input_limits: tuple[float, float],
        on_sample: Callable[[int, PlantState], None] | None = None,
        on_step: Callable[[Step], str | None] | None = None,
    ) -> None:
        n = scenario.n_steps
        self.controller, self.scenario, self.n = controller, scenario, n
        self.on_sample, self.on_step = on_sample, on_step
        self.t = np.zeros(n + 1)
        self.z = np.full((n + 1, 4), np.nan)
        self.f = np.full(n + 1, np.nan)
        self.fm = np.full(n, np.nan)
        self.u = np.full(n, np.nan)
        self.u_cmd = np.full(n, np.nan)
        self.reward = np.full(n, np.nan)
        self.iters = np.zeros(n, dtype=np.int64)
        self.status = np.empty(n, dtype=object)
        self.fallback = np.empty(n, dtype=object)
        self.solve_time = np.zeros(n)
        self.step_time = np.zeros(n)
        self.plans: list[np.ndarray | None] = []
        self.contact = np.zeros(n + 1, dtype=bool)
        self.u_lo, self.u_hi = input_limits
        self.clipped = 0
        self.rewarded = False
        self.touching = False
        # Sensor noise and input delay (scenario options): seeded, so runs stay reproducible.
        self.noise = np.asarray(scenario.sensor_noise, dtype=float)
        noisy = bool(np.any(self.noise > 0) or scenario.force_noise > 0)
        seed = 0 if scenario.seed is None else scenario.seed
        self.rng = np.random.default_rng([seed, 7]) if noisy else None
        self.pending = collections.deque([0.0] * scenario.input_delay)
        self.termination = "completed"
        self.k = 0  # completed periods
        self.done = False
        self._obs: Observation | None = None
        self._info: ControlInfo | None = None

    def start(self, state: PlantState) -> None:
        """Record the initial state (after the controller's and the plant's reset)."""
        self.z[0], self.f[0], self.t[0] = state.z, state.f_true, state.t
        self.touching = state.contact is not None
        self.contact[0] = bool(state.contact)
        self.state = state
        if self.on_sample is not None:
            self.on_sample(0, state)

    def end(self, termination: str) -> None:
        """End the episode early with ``termination`` (the completed part is kept)."""
        self.termination, self.done = termination, True

    def command(self) -> float | None:
        """The input for this period, delayed and clipped; None if the episode ended."""
        k, state, sc = self.k, self.state, self.scenario
        preview = None
        if self.controller.preview_steps:
            preview = sc.force.values(state.t + sc.dt * np.arange(self.controller.preview_steps))
        z_obs, f_obs = state.z, state.f_measured
        if self.rng is not None:
            z_obs = z_obs + self.rng.normal(0.0, 1.0, 4) * self.noise
            f_obs = f_obs + float(self.rng.normal(0.0, 1.0)) * sc.force_noise
        obs = Observation(t=state.t, z=z_obs, f_measured=f_obs, f_preview=preview)
        t0 = time.perf_counter()
        try:
            uk, info = self.controller(obs)
        except NumericalError as e:
            self.end(f"controller error at t={state.t:.4g}: {e}")
            return None
        self.step_time[k] = time.perf_counter() - t0
        self.fm[k] = f_obs
        self.iters[k], self.status[k], self.fallback[k] = (
            info.iterations,
            info.status,
            info.fallback,
        )
        self.solve_time[k] = info.solve_time
        self.plans.append(info.plan)
        if not np.isfinite(uk):
            self.end(f"controller returned u={uk!r} at t={state.t:.4g}")
            return None
        self.u_cmd[k] = uk
        if self.pending:
            self.pending.append(float(uk))
            uk = self.pending.popleft()  # the command of input_delay periods ago
        if not self.u_lo <= uk <= self.u_hi:  # the actuator's range, as the plant would clip it
            uk = min(max(uk, self.u_lo), self.u_hi)
            self.clipped += 1
        self.u[k] = uk
        self._obs, self._info = obs, info
        return float(uk)

    def record(self, state: PlantState) -> None:
        """Store the state the plant reached with the last command; run the hooks."""
        k = self.k
        self.t[k + 1], self.z[k + 1], self.f[k + 1] = state.t, state.z, state.f_true
        self.contact[k + 1] = bool(state.contact)
        if state.reward is not None:
            self.reward[k], self.rewarded = state.reward, True
        self.state = state
        self.k = k + 1
        if self.on_sample is not None:
            self.on_sample(k + 1, state)
        stop = None
        if self.on_step is not None:
            stop = self.on_step(Step(k, self._obs, float(self.u[k]), self._info, state))
        if np.max(np.abs(state.z)) > _EXPLODE:
            self.end(f"diverged: |state| > {_EXPLODE:g} at t={state.t:.4g}")
        elif state.terminal or stop:
            self.end(state.terminal or str(stop))
        elif self.k == self.n:
            self.done = True

    def result(self, plant: dict[str, Any]) -> Trajectory:
        """The trajectory: the completed periods and their samples.

        Args:
            plant: The plant's description (`Plant.describe`), recorded with it.
        """
        m = self.k
        plan_arr = None
        if self.plans[:m] and all(p is not None for p in self.plans[:m]):
            plan_arr = np.array(self.plans[:m])
        return Trajectory(
            t=self.t[: m + 1],
            z=self.z[: m + 1],
            f=self.f[: m + 1],
            f_measured=self.fm[:m],
            u=self.u[:m],
            iterations=self.iters[:m],
            status=self.status[:m].astype(str),
            fallback=self.fallback[:m].astype(str),
            solve_time=self.solve_time[:m],
            step_time=self.step_time[:m],
            termination=self.termination,
            controller=getattr(self.controller, "name", type(self.controller).__name__),
            plant=plant,
            scenario=self.scenario.to_dict(),
            plans=plan_arr,
            dt=self.scenario.dt,
            u_command=self.u_cmd[:m],
            input_clipped=self.clipped,
            reward=self.reward[:m] if self.rewarded else None,
            contact=self.contact[: m + 1] if self.touching else None,
        )


def simulate(
    plant: Plant,
    controller: Controller,
    scenario: Scenario,
    *,
    on_sample: Callable[[int, PlantState], None] | None = None,
    on_step: Callable[[Step], str | None] | None = None,
) -> Trajectory:
    """Run ``controller`` on ``plant`` through ``scenario`` and record the trajectory.

    Args:
        plant: The plant (reset here to the scenario's initial state).
        controller: The controller (reset here).
        scenario: Force, initial state, duration, period, noise and delay.
        on_sample: Called with ``(k, state)`` at every sample ``k = 0..n`` while
            the plant holds that state (``render`` snapshots MuJoCo's ``qpos``).
        on_step: Called after every period; a non-empty return ends the run
            with that string as its termination (the dataset's cut-off).

    Returns:
        The trajectory, cut at the last completed period if the run ended early.
    """
    loop = ClosedLoop(controller, scenario, plant.input_limits, on_sample, on_step)
    controller.reset()
    loop.start(plant.reset(scenario))
    while not loop.done:
        u = loop.command()
        if u is None:
            break
        try:
            state = plant.step(u)
        except NumericalError as e:
            loop.end(str(e))
            break
        loop.record(state)
    return loop.result(plant.describe())
