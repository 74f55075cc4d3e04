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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import BatchLaw, ControlInfo, Controller, Observation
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
    """The closed loop of ``n`` episodes, one control period at a time (`simulate`: n = 1).

    Split into `command` (observe, call the controllers, delay and clip) and `record`
    (store the plants' new states), so that the episodes' plants can be stepped
    between the two: one plant (`simulate`) or a batch (`vaisdc_mj.batch`). Every
    step of the loop is array arithmetic over the running episodes, the same for
    one episode as for many, so an episode's result does not depend on the batch
    it ran in (tested). Controllers with a `batch_key` are called as groups
    through their `BatchLaw` (an LQR's product, a PID's update); the others
    (an MPC) one episode at a time.

    Args:
        controllers: One controller per episode, distinct objects (reset here).
        scenarios: One scenario per episode.
        input_limits: The plant's actuator range ``(lo, hi)`` (N).
    """

    def __init__(
        self,
        controllers: Sequence[Controller],
        scenarios: Sequence[Scenario],
        input_limits: tuple[float, float],
    ) -> None:
        if len(controllers) != len(scenarios) or not scenarios:
            raise ValueError(f"{len(controllers)} controllers for {len(scenarios)} scenarios")
        self.controllers, self.scenarios = list(controllers), list(scenarios)
        self.n = n = len(scenarios)
        self.n_steps = np.array([sc.n_steps for sc in scenarios])
        s = int(self.n_steps.max())
        self.t = np.zeros((n, s + 1))
        self.z = np.full((n, s + 1, 4), np.nan)
        self.f = np.full((n, s + 1), np.nan)
        self.fm = np.full((n, s), np.nan)
        self.u = np.full((n, s), np.nan)
        self.u_cmd = np.full((n, s), np.nan)
        self.reward = np.full((n, s), np.nan)
        self.iters = np.zeros((n, s), dtype=np.int64)
        self.status = np.full((n, s), "explicit", dtype=object)
        self.fallback = np.full((n, s), "", dtype=object)
        self.solve_time = np.zeros((n, s))
        self.step_time = np.zeros((n, s))
        self.contact = np.zeros((n, s + 1), dtype=bool)
        self.plans: list[list[np.ndarray | None]] = [[] for _ in range(n)]
        self.u_lo, self.u_hi = input_limits
        self.clipped = np.zeros(n, dtype=np.int64)
        self.rewarded = np.zeros(n, dtype=bool)
        self.touching = np.zeros(n, dtype=bool)
        self.termination = ["completed"] * n
        self.k = np.zeros(n, dtype=np.int64)  # completed periods
        self.done = np.zeros(n, dtype=bool)
        # The current sample: what the next command observes.
        self.now_t, self.now_z, self.now_fm = np.zeros(n), np.zeros((n, 4)), np.zeros(n)
        self.z_obs = np.zeros((n, 4))
        # Sensor noise and input delay (scenario options): seeded, so runs stay reproducible.
        self.noise = np.array([np.asarray(sc.sensor_noise, dtype=float) for sc in scenarios])
        self.rngs: list[np.random.Generator | None] = []
        for sc, noise in zip(scenarios, self.noise, strict=True):
            noisy = bool(np.any(noise > 0) or sc.force_noise > 0)
            seed = 0 if sc.seed is None else sc.seed
            self.rngs.append(np.random.default_rng([seed, 7]) if noisy else None)
        self.noisy = np.flatnonzero([r is not None for r in self.rngs])
        self.pending = [collections.deque([0.0] * sc.input_delay) for sc in scenarios]
        self.delayed = np.array([sc.input_delay > 0 for sc in scenarios])
        self._infos: dict[int, ControlInfo] = {}
        self._previews: dict[int, np.ndarray] = {}
        for c in self.controllers:
            c.reset()
        self._group(self.controllers)

    def _group(self, controllers: list[Controller]) -> None:
        # group[i]: the index of episode i's batch law (-1: called alone); slot[i]: its row there.
        self.group = np.full(self.n, -1)
        self.slot = np.zeros(self.n, dtype=np.int64)
        members: dict[Any, list[int]] = {}
        for i, c in enumerate(controllers):
            key = None if c.preview_steps else c.batch_key()
            if key is not None:
                members.setdefault(key, []).append(i)
        self.laws: list[BatchLaw] = []
        for ids in members.values():
            group = [controllers[i] for i in ids]
            self.group[ids] = len(self.laws)
            self.slot[ids] = np.arange(len(ids))
            self.laws.append(group[0].batch_law(group))

    @property
    def finished(self) -> bool:
        """Whether every episode has ended."""
        return bool(self.done.all())

    def start(self, i: int, state: PlantState) -> None:
        """Record episode ``i``'s initial state (after the plant's reset)."""
        self.z[i, 0], self.f[i, 0], self.t[i, 0] = state.z, state.f_true, state.t
        self.touching[i] = state.contact is not None
        self.contact[i, 0] = bool(state.contact)
        self.now_t[i], self.now_z[i], self.now_fm[i] = state.t, state.z, state.f_measured

    def end(self, i: int, termination: str) -> None:
        """End episode ``i`` early with ``termination`` (its completed part is kept)."""
        self.termination[i], self.done[i] = termination, True

    def command(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The running episodes' inputs for this period, delayed and clipped.

        Returns:
            ``(ids, u)``: the episodes whose plants step now (possibly none, when
            every command ended its episode) and their inputs; None once every
            episode has ended.
        """
        ids = np.flatnonzero(~self.done)
        if ids.size == 0:
            return None
        k = self.k[ids]
        z, f = self.now_z[ids], self.now_fm[ids]
        for i in np.intersect1d(self.noisy, ids, assume_unique=True) if self.noisy.size else ():
            j = int(np.searchsorted(ids, i))
            rng, sc = self.rngs[i], self.scenarios[i]
            z[j] = z[j] + rng.normal(0.0, 1.0, 4) * self.noise[i]
            f[j] = f[j] + float(rng.normal(0.0, 1.0)) * sc.force_noise
        self.z_obs[ids], self.fm[ids, k] = z, f
        u = np.zeros(ids.size)
        ok = np.ones(ids.size, dtype=bool)
        alone = self.group[ids] < 0
        for g, law in enumerate(self.laws):
            sel = np.flatnonzero(self.group[ids] == g)
            if sel.size == 0:
                continue
            good = np.isfinite(z[sel]).all(axis=1)
            if law.uses_force:
                good &= np.isfinite(f[sel])
            alone[sel[~good]] = True  # the controller itself reports the error
            sel = sel[good]
            t0 = time.perf_counter()
            u[sel] = law(self.slot[ids[sel]], z[sel], f[sel])
            self.step_time[ids[sel], k[sel]] = (time.perf_counter() - t0) / max(sel.size, 1)
            for j in sel[~np.isfinite(u[sel])]:
                self._bad_input(int(ids[j]), float(u[j]))
                ok[j] = False
        for j in np.flatnonzero(alone):
            i = int(ids[j])
            uk = self._call(i, int(k[j]), z[j], float(f[j]))
            if uk is None:
                ok[j] = False
            else:
                u[j] = uk
        ids, k, u = ids[ok], k[ok], u[ok]
        self.u_cmd[ids, k] = u
        for j in np.flatnonzero(self.delayed[ids]):
            q = self.pending[ids[j]]
            q.append(float(u[j]))
            u[j] = q.popleft()  # the command of input_delay periods ago
        # The actuator's range, as the plant would clip it.
        out = ~((self.u_lo <= u) & (u <= self.u_hi))
        if out.any():
            u = np.where(out, np.minimum(np.maximum(u, self.u_lo), self.u_hi), u)
            self.clipped[ids[out]] += 1
        self.u[ids, k] = u
        return ids, u

    def _call(self, i: int, k: int, z: np.ndarray, f: float) -> float | None:
        # One controller called alone: its input, or None when its call ended the episode.
        sc, c, t = self.scenarios[i], self.controllers[i], float(self.now_t[i])
        preview = None
        if c.preview_steps:
            preview = sc.force.values(t + sc.dt * np.arange(c.preview_steps))
            self._previews[i] = preview
        obs = Observation(t=t, z=z, f_measured=f, f_preview=preview)
        t0 = time.perf_counter()
        try:
            uk, info = c(obs)
        except NumericalError as e:
            self.end(i, f"controller error at t={t:.4g}: {e}")
            return None
        self.step_time[i, k] = time.perf_counter() - t0
        self.iters[i, k], self.status[i, k], self.fallback[i, k] = (
            info.iterations,
            info.status,
            info.fallback,
        )
        self.solve_time[i, k] = info.solve_time
        self.plans[i].append(info.plan)
        self._infos[i] = info
        if not np.isfinite(uk):
            self._bad_input(i, uk)
            return None
        return uk

    def _bad_input(self, i: int, u: float) -> None:
        self.end(i, f"controller returned u={u!r} at t={float(self.now_t[i]):.4g}")

    def observation(self, i: int) -> Observation:
        """What episode ``i``'s controller saw in the last `command`."""
        k = int(self.k[i])
        return Observation(
            t=float(self.now_t[i]),
            z=self.z_obs[i].copy(),
            f_measured=float(self.fm[i, k]),
            f_preview=self._previews.get(i),
        )

    def info(self, i: int) -> ControlInfo:
        """Episode ``i``'s controller's report of the last `command` (a batch law's: explicit)."""
        return self._infos.get(i) or ControlInfo(status="explicit")

    def record(
        self,
        ids: np.ndarray,
        t: np.ndarray,
        z: np.ndarray,
        f_true: np.ndarray,
        f_measured: np.ndarray,
        *,
        contact: np.ndarray | None = None,
        reward: np.ndarray | None = None,
        ended: Mapping[int, str] | None = None,
    ) -> None:
        """Store the states the plants of episodes ``ids`` reached with the last commands.

        Args:
            ids: The episodes (from `command`, less any that failed in the plant).
            t: Their times (s).
            z: Their design states (len(ids), 4).
            f_true: The prescribed tissue forces at ``t`` (N).
            f_measured: The forces the controllers may measure (N).
            contact: Whether each tool touches the tissue (None: no tissue body).
            reward: The task's reward for each step (suite plants).
            ended: The episodes that end here (the plant's termination, a hook's
                stop) and why; a diverged state ends its episode regardless.
        """
        ids = np.asarray(ids, dtype=np.int64)
        k1 = self.k[ids] + 1
        self.t[ids, k1], self.z[ids, k1], self.f[ids, k1] = t, z, f_true
        self.now_t[ids], self.now_z[ids], self.now_fm[ids] = t, z, f_measured
        if contact is not None:
            self.contact[ids, k1] = contact
        if reward is not None:
            self.reward[ids, k1 - 1] = reward
            self.rewarded[ids] = True
        self.k[ids] = k1
        self.done[ids[k1 == self.n_steps[ids]]] = True
        for i, why in (ended or {}).items():
            self.end(i, why)
        for j in np.flatnonzero(np.max(np.abs(z), axis=1) > _EXPLODE):
            self.end(int(ids[j]), f"diverged: |state| > {_EXPLODE:g} at t={float(t[j]):.4g}")

    def result(self, i: int, plant: dict[str, Any]) -> Trajectory:
        """Episode ``i``'s trajectory: its completed periods and their samples.

        Args:
            i: The episode.
            plant: The plant's description (`Plant.describe`), recorded with it.
        """
        m = int(self.k[i])
        plans = self.plans[i][:m]
        plan_arr = None
        if m and len(plans) == m and all(p is not None for p in plans):
            plan_arr = np.array(plans)
        c = self.controllers[i]
        return Trajectory(
            t=self.t[i, : m + 1].copy(),
            z=self.z[i, : m + 1].copy(),
            f=self.f[i, : m + 1].copy(),
            f_measured=self.fm[i, :m].copy(),
            u=self.u[i, :m].copy(),
            iterations=self.iters[i, :m].copy(),
            status=self.status[i, :m].astype(str),
            fallback=self.fallback[i, :m].astype(str),
            solve_time=self.solve_time[i, :m].copy(),
            step_time=self.step_time[i, :m].copy(),
            termination=self.termination[i],
            controller=getattr(c, "name", type(c).__name__),
            plant=plant,
            scenario=self.scenarios[i].to_dict(),
            plans=plan_arr,
            dt=self.scenarios[i].dt,
            u_command=self.u_cmd[i, :m].copy(),
            input_clipped=int(self.clipped[i]),
            reward=self.reward[i, :m].copy() if self.rewarded[i] else None,
            contact=self.contact[i, : m + 1].copy() if self.touching[i] else None,
        )

    def results(self, plant: dict[str, Any]) -> list[Trajectory]:
        """Every episode's trajectory, in order (`result`)."""
        return [self.result(i, plant) for i in range(self.n)]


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
    loop = ClosedLoop([controller], [scenario], plant.input_limits)
    state = plant.reset(scenario)
    loop.start(0, state)
    if on_sample is not None:
        on_sample(0, state)
    while (cmd := loop.command()) is not None:
        ids, u = cmd
        if ids.size == 0:
            break
        uk = float(u[0])
        try:
            state = plant.step(uk)
        except NumericalError as e:
            loop.end(0, str(e))
            break
        k = int(loop.k[0])
        if on_sample is not None:
            on_sample(k + 1, state)
        stop = None
        if on_step is not None:
            stop = on_step(Step(k, loop.observation(0), uk, loop.info(0), state))
        why = state.terminal or stop
        loop.record(
            ids,
            np.array([state.t]),
            state.z[None, :],
            np.array([state.f_true]),
            np.array([state.f_measured]),
            contact=None if state.contact is None else np.array([state.contact]),
            reward=None if state.reward is None else np.array([state.reward]),
            ended={0: str(why)} if why else None,
        )
    return loop.result(0, plant.describe())
