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

__all__ = ["Trajectory", "Step", "simulate"]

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
    n = scenario.n_steps
    dt = scenario.dt
    t = np.zeros(n + 1)
    z = np.full((n + 1, 4), np.nan)
    f = np.full(n + 1, np.nan)
    fm = np.full(n, np.nan)
    u = np.full(n, np.nan)
    u_cmd = np.full(n, np.nan)
    reward = np.full(n, np.nan)
    iters = np.zeros(n, dtype=np.int64)
    status = np.empty(n, dtype=object)
    fallback = np.empty(n, dtype=object)
    solve_time = np.zeros(n)
    step_time = np.zeros(n)
    plans: list[np.ndarray | None] = []
    preview_n = controller.preview_steps
    profile = scenario.force
    u_lo, u_hi = plant.input_limits
    clipped = 0
    rewarded = False
    contact = np.zeros(n + 1, dtype=bool)

    # Sensor noise and input delay (scenario options): seeded, so runs stay reproducible.
    noise = np.asarray(scenario.sensor_noise, dtype=float)
    noisy = bool(np.any(noise > 0) or scenario.force_noise > 0)
    rng = (
        np.random.default_rng([0 if scenario.seed is None else scenario.seed, 7]) if noisy else None
    )
    pending = collections.deque([0.0] * scenario.input_delay)

    controller.reset()
    state = plant.reset(scenario)
    z[0], f[0], t[0] = state.z, state.f_true, state.t
    touching = state.contact is not None
    contact[0] = bool(state.contact)
    if on_sample is not None:
        on_sample(0, state)
    termination = "completed"
    k = 0
    for k in range(n):
        preview = None
        if preview_n:
            preview = profile.values(state.t + dt * np.arange(preview_n))
        z_obs, f_obs = state.z, state.f_measured
        if rng is not None:
            z_obs = z_obs + rng.normal(0.0, 1.0, 4) * noise
            f_obs = f_obs + float(rng.normal(0.0, 1.0)) * scenario.force_noise
        obs = Observation(t=state.t, z=z_obs, f_measured=f_obs, f_preview=preview)
        t0 = time.perf_counter()
        try:
            uk, info = controller(obs)
        except NumericalError as e:
            termination = f"controller error at t={state.t:.4g}: {e}"
            break
        step_time[k] = time.perf_counter() - t0
        fm[k] = f_obs
        iters[k], status[k], fallback[k] = info.iterations, info.status, info.fallback
        solve_time[k] = info.solve_time
        plans.append(info.plan)
        if not np.isfinite(uk):
            termination = f"controller returned u={uk!r} at t={state.t:.4g}"
            break
        u_cmd[k] = uk
        if pending:
            pending.append(float(uk))
            uk = pending.popleft()  # the command of input_delay periods ago
        if not u_lo <= uk <= u_hi:  # the actuator's range, as the plant would clip it
            uk = min(max(uk, u_lo), u_hi)
            clipped += 1
        u[k] = uk
        try:
            state = plant.step(uk)
        except NumericalError as e:
            termination = str(e)
            break
        t[k + 1], z[k + 1], f[k + 1] = state.t, state.z, state.f_true
        contact[k + 1] = bool(state.contact)
        if state.reward is not None:
            reward[k], rewarded = state.reward, True
        if on_sample is not None:
            on_sample(k + 1, state)
        stop = on_step(Step(k, obs, float(uk), info, state)) if on_step is not None else None
        if np.max(np.abs(state.z)) > _EXPLODE:
            termination = f"diverged: |state| > {_EXPLODE:g} at t={state.t:.4g}"
            k += 1
            break
        if state.terminal or stop:
            termination = state.terminal or str(stop)
            k += 1
            break
    else:
        k = n
    # Keep the completed part only: k full steps and k + 1 samples.
    m = k
    plan_arr = None
    if plans[:m] and all(p is not None for p in plans[:m]):
        plan_arr = np.array(plans[:m])
    return Trajectory(
        t=t[: m + 1],
        z=z[: m + 1],
        f=f[: m + 1],
        f_measured=fm[:m],
        u=u[:m],
        iterations=iters[:m],
        status=status[:m].astype(str),
        fallback=fallback[:m].astype(str),
        solve_time=solve_time[:m],
        step_time=step_time[:m],
        termination=termination,
        controller=getattr(controller, "name", type(controller).__name__),
        plant=plant.describe(),
        scenario=scenario.to_dict(),
        plans=plan_arr,
        dt=dt,
        u_command=u_cmd[:m],
        input_clipped=clipped,
        reward=reward[:m] if rewarded else None,
        contact=contact[: m + 1] if touching else None,
    )
