"""The closed loop: plant, controller and scenario, one control period at a time.

This is the only closed loop in the package: ``compare``, sweeps, envelopes,
``render`` (through ``on_sample``), the VAE dataset (through ``on_step``) and
suite evaluation (a `Plant` around the dm_control environment) all run it, so
the force preview, sensor noise, input delay, the actuator's input range and
the recording are written once.

Per control period: observe (with the scenario's seeded sensor noise), call
the controller (with a preview of ``f`` if it asks), delay the command by the
scenario's input delay, clip it to the plant's actuator range (counted in
``Trajectory.input_clipped``), step the plant, record. The loop runs ``n``
episodes in lockstep as array arithmetic (`ClosedLoop`); `simulate` is the case
n = 1 with one plant, `vaisdc_mj.sim.batch` steps a batch of MuJoCo simulations.

Numerical trouble never passes silently: a non-finite input or state, an
integrator failure or an exploding state ends the run early with the reason
recorded in ``Trajectory.termination``; everything computed up to then is kept.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.controllers.base import BatchLaw, ControlInfo, Controller, Observation
from vaisdc_mj.model.errors import ConfigError, NumericalError
from vaisdc_mj.sim.plants.contract import Plant, PlantState
from vaisdc_mj.sim.scenarios import Scenario
from vaisdc_mj.sim.sensors import CHANNELS, CURVATURE, CURVATURE_STATIONS, SensorBank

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
        step_time: Wall time of each controller call (s) (n,); not reproducible. For a
            controller evaluated in a group (`BatchLaw`), its share: the group's call
            divided by its rows.
        termination: ``"completed"`` or the reason the run ended early.
        controller: Controller name.
        plant: Plant description.
        scenario: Scenario description.
        plans: Optimal input sequences per step (n, Nc) for optimising controllers.
        dt: Control period (s).
        u_command: The controller's command per step (n,), before delay and clipping.
        input_clipped: Steps whose input the plant's actuator range clipped.
        reward: Per-step reward (n,) when the plant is a suite task, else None.
        f_felt: The force the tool felt at each sample (n+1,): the tissue's contact
            force (the touch sensor, noise-free; 0 where contact is lost), the
            prescribed force on a plant without a tissue body or with the ideal rung.
            None for a trajectory recorded without it.
        contact: Whether the tool touched the tissue at each sample (n+1,); None for a
            plant without a tissue body.
        readings: What the sensor channels read per step (n, 4), in
            `vaisdc_mj.sim.sensors.CHANNELS` order, through their sensor models; None
            when neither the scenario's sensors nor the controller asked for them.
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
    readings: np.ndarray | None = None
    f_felt: np.ndarray | None = None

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
        if self.readings is not None:
            arrays["readings"] = self.readings
        if self.f_felt is not None:
            arrays["f_felt"] = self.f_felt
        from vaisdc_mj.model.provenance import write_atomic

        def write(tmp: Path) -> None:
            with tmp.open("wb") as fh:  # (a file object: numpy adds no suffix)
                np.savez_compressed(fh, **arrays)

        write_atomic(Path(path), write)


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
    between the two: one plant (`simulate`) or a batch (`vaisdc_mj.sim.batch`). The
    running episodes advance in lockstep, one period per `command` and `record`;
    each step of the loop is array arithmetic over them, the same for one episode
    as for many, so an episode's result does not depend on the batch it ran in
    (tested). Controllers that share a `batch_key` (an LQR's product, a PID's
    update, the condensing of an MPC's QPs) are called as one group through their
    `BatchLaw`, which gives each row what its controller's own call would (an
    optimiser's iterations, status and plan through its `BatchLaw.report`); the
    others (a controller without a key, or alone in its group) are called one
    episode at a time.

    Args:
        controllers: One controller per episode, distinct objects (reset here).
        scenarios: One scenario per episode.
        input_limits: The plant's actuator range ``(lo, hi)`` (N).

    Example:
        Two LQR episodes (one group, one law) on two paper plants:

        >>> from vaisdc_mj.controllers import make_controller
        >>> from vaisdc_mj.model.params import ModelParams
        >>> from vaisdc_mj.sim.plants import PaperPlant
        >>> from vaisdc_mj.sim.scenarios import get_scenario
        >>> sc, plants = get_scenario("linear"), [PaperPlant(ModelParams()) for _ in range(2)]
        >>> loop = ClosedLoop([make_controller("lqr", pl.design_model, sc.dt) for pl in plants],
        ...                   [sc, sc], plants[0].input_limits)
        >>> for i, pl in enumerate(plants):
        ...     loop.start(i, pl.reset(sc))
        >>> while (cmd := loop.command()) is not None:
        ...     ids, u = cmd
        ...     st = [plants[i].step(float(ui)) for i, ui in zip(ids, u)]
        ...     loop.record(ids, np.array([s.t for s in st]), np.array([s.z for s in st]),
        ...                 np.array([s.f_true for s in st]), np.array([s.f_measured for s in st]))
        >>> [tr.termination for tr in loop.results({})], len(loop.laws)
        (['completed', 'completed'], 1)
    """

    def __init__(
        self,
        controllers: Sequence[Controller],
        scenarios: Sequence[Scenario],
        input_limits: tuple[float, float],
    ) -> None:
        """Allocate the closed loop's per-episode arrays.

        Long: the arrays of every episode of a batch, allocated once.
        """
        if len(controllers) != len(scenarios) or not scenarios:
            raise ValueError(f"{len(controllers)} controllers for {len(scenarios)} scenarios")
        self.controllers, self.scenarios = list(controllers), list(scenarios)
        self.n = n = len(scenarios)
        self.n_steps = np.array([sc.n_steps for sc in scenarios])
        self._lengths = {int(v) for v in self.n_steps}
        s = int(self.n_steps.max())
        self.t = np.zeros((n, s + 1))
        self.z = np.full((n, s + 1, 4), np.nan)
        self.f = np.full((n, s + 1), np.nan)
        self.felt = np.full((n, s + 1), np.nan)  # (the force the tool felt: `Trajectory.f_felt`)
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
        self._bounded = not (self.u_lo == -math.inf and self.u_hi == math.inf)
        self.clipped = np.zeros(n, dtype=np.int64)
        self.rewarded = np.zeros(n, dtype=bool)
        self.touching = np.zeros(n, dtype=bool)
        self.termination = ["completed"] * n
        self.period = 0  # periods completed by the running episodes
        self.k = np.zeros(n, dtype=np.int64)  # periods completed by each ended episode
        self.done = np.zeros(n, dtype=bool)
        self.now_fm = np.zeros(n)  # the measured force of the current sample
        # Sensor noise and input delay (scenario options): seeded, so runs stay reproducible.
        self.noise = np.array([np.asarray(sc.sensor_noise, dtype=float) for sc in scenarios])
        self.rngs: list[np.random.Generator | None] = []
        for sc, noise in zip(scenarios, self.noise, strict=True):
            noisy = bool(np.any(noise > 0) or sc.force_noise > 0)
            seed = 0 if sc.seed is None else sc.seed
            self.rngs.append(np.random.default_rng([seed, 7]) if noisy else None)
        self.pending = [collections.deque([0.0] * sc.input_delay) for sc in scenarios]
        self._previews: dict[int, np.ndarray] = {}
        self._seen: tuple[np.ndarray, np.ndarray] | None = None  # (ids, z) of the last command
        # The plants' full states, kept only when some controller reads them (the oracle).
        self.wants_full_state = any(c.full_state for c in self.controllers)
        self.now_x: list[np.ndarray | None] = [None] * n
        # The sensor channels (`vaisdc_mj.sim.sensors`), read for an episode whose scenario
        # gives them models or whose controller reads them (an estimating controller).
        self.banks = [
            SensorBank(dict(sc.sensors), sc.dt, 0 if sc.seed is None else sc.seed)
            if sc.sensors or c.sensors
            else None
            for sc, c in zip(scenarios, self.controllers, strict=True)
        ]
        self.moment = np.full(n, np.nan)  # the base moment of the current sample
        self.curv = np.full((n, CURVATURE_STATIONS), np.nan)  # and the curvature stations'
        # (the readings are kept only for a loop with channels)
        self.readings = np.full(
            (n, s if any(b is not None for b in self.banks) else 0, len(CHANNELS)), np.nan
        )
        self.fresh = np.ones((n, len(CHANNELS)), dtype=bool)
        for c in self.controllers:
            c.reset()
        self.laws, self.group, self.slot = _batch_laws(self.controllers)
        self._replan()

    def _replan(self) -> None:
        # Positions (in the running episodes) of each law's members, of the controllers
        # called alone, of the noisy and of the delayed episodes; redone when one ends.
        ids = self._running = np.flatnonzero(~self.done)
        # Every episode running: slices, cheaper than an index array, select them all.
        self._sel: slice | np.ndarray = slice(None) if ids.size == self.n else ids
        g = self.group[ids]
        self._plan = []
        for j, law in enumerate(self.laws):
            pos = np.flatnonzero(g == j)
            if pos.size:
                self._plan.append((law, pos, self.slot[ids[pos]]))
        self._alone = np.flatnonzero(g < 0).tolist()
        self._noisy = [j for j, i in enumerate(ids.tolist()) if self.rngs[i] is not None]
        self._sensed = [j for j, i in enumerate(ids.tolist()) if self.banks[i] is not None]
        self._delayed = [j for j, i in enumerate(ids.tolist()) if self.pending[i]]

    def start(self, i: int, state: PlantState) -> None:
        """Record episode ``i``'s initial state (after the plant's reset)."""
        self.z[i, 0], self.f[i, 0], self.t[i, 0] = state.z, state.f_true, state.t
        self.felt[i, 0] = state.f_measured
        self.touching[i] = state.contact is not None
        self.contact[i, 0] = bool(state.contact)
        self.now_fm[i] = state.f_measured
        self.now_x[i] = state.x
        if state.base_moment is not None:
            self.moment[i] = state.base_moment
        if state.curvature is not None:
            self.curv[i] = state.curvature
        missing = [
            c
            for c, v in zip(
                ("base-moment", *CURVATURE), (self.moment[i], *self.curv[i]), strict=True
            )
            if np.isnan(v)
        ]
        read = [c for c in missing if c in self.controllers[i].sensors]
        if read:
            raise ConfigError(
                f"{self.controllers[i].name or 'the controller'} reads the {read[0]} sensor; "
                "this plant has none"
            )

    def end(self, i: int, termination: str) -> None:
        """End episode ``i`` early with ``termination`` (its completed periods are kept)."""
        self.termination[i] = termination
        if not self.done[i]:
            self.done[i], self.k[i] = True, self.period
            self._replan()

    def command(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The running episodes' inputs for this period, delayed and clipped.

        Observe (noise and sensor models on the state and force), decide (each group's
        law, or a controller alone), actuate (drop failed episodes, delay, clip).

        Returns:
            ``(ids, u)``: the episodes whose plants step now (possibly none, when
            every command ended its episode) and their inputs; None once every
            episode has ended. `record` takes these episodes' new states, less
            those the caller ended (`end`) in between.
        """
        ids, p = self._running, self.period
        if ids.size == 0:
            return None
        z, f = self._observe(ids, p)
        u, failed = self._decide(ids, p, z, f)
        return self._actuate(ids, p, u, failed)

    def _observe(self, ids: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
        # What the controllers see this period: the state and force with their noise, and
        # the channels through their sensor models (touch: the force read).
        sel = self._sel
        z, f = self.z[sel, p].copy(), self.now_fm[sel].copy()
        for j in self._noisy:
            i = int(ids[j])
            z[j] = z[j] + self.rngs[i].normal(0.0, 1.0, 4) * self.noise[i]
            f[j] = f[j] + float(self.rngs[i].normal(0.0, 1.0)) * self.scenarios[i].force_noise
        for j in self._sensed:
            i = int(ids[j])
            y, self.fresh[i] = self.banks[i].read(
                (z[j, 0], z[j, 1], self.moment[i], f[j], *self.curv[i])
            )
            self.readings[i, p] = y
            f[j] = y[3]
        self.fm[sel, p] = f
        self._seen = (ids, z)
        return z, f

    def _decide(
        self, ids: np.ndarray, p: int, z: np.ndarray, f: float | np.ndarray
    ) -> tuple[np.ndarray, list[int]]:
        # Each group's law on its rows (rows with non-finite inputs called alone, so the
        # controller itself reports the error), then the controllers alone; the rows whose
        # command failed.
        u = np.zeros(ids.size)
        alone = list(self._alone)
        for law, pos, slots in self._plan:
            zz, ff = z[pos], f[pos]
            sensed = getattr(law, "reads_sensors", False)
            if sensed:  # (the channels it reads, not z: an estimating controller's law)
                zz = self.readings[ids[pos], p]
                good = np.isfinite(zz[:, law.reads]).all(axis=1)
            else:
                good = np.isfinite(zz).all(axis=1)
            if law.uses_force:
                good &= np.isfinite(ff)
            if not good.all():
                alone += pos[~good].tolist()
                pos, slots, zz, ff = pos[good], slots[good], zz[good], ff[good]
            t0 = time.perf_counter()
            if sensed:
                u[pos] = law(slots, zz, ff, self.fresh[ids[pos]])
            else:
                u[pos] = law(slots, zz, ff)
            rows = ids[pos]
            self.step_time[rows, p] = (time.perf_counter() - t0) / max(pos.size, 1)
            if (rep := law.report()) is not None:  # an optimiser's rows: as `_call` records
                for j, i in enumerate(rows.tolist()):
                    self._note(
                        i,
                        p,
                        float(rep.solve_time[j]),
                        int(rep.iterations[j]),
                        rep.status[j],
                        rep.fallback[j],
                        rep.plans[j],
                    )
        bad = []  # (rows called alone check their own input)
        if self._plan and not np.isfinite(u).all():
            bad = np.flatnonzero(~np.isfinite(u)).tolist()
        for j in bad:
            self._bad_input(int(ids[j]), float(u[j]))
        failed = list(bad)
        for j in alone:
            uk = self._call(int(ids[j]), p, z[j], float(f[j]))
            if uk is None:
                failed.append(j)
            else:
                u[j] = uk
        return u, failed

    def _actuate(
        self, ids: np.ndarray, p: int, u: np.ndarray, failed: list[int]
    ) -> tuple[np.ndarray, np.ndarray]:
        # The commands recorded, the failed episodes left out, the input delay, the
        # actuator's range (as the plant would clip it).
        sel, delayed = self._sel, self._delayed
        if failed:
            keep = np.ones(ids.size, dtype=bool)
            keep[failed] = False
            ids, u = ids[keep], u[keep]
            sel = ids
            delayed = [j for j, i in enumerate(ids.tolist()) if self.pending[i]]
        self.u_cmd[sel, p] = u
        for j in delayed:
            q = self.pending[ids[j]]
            q.append(float(u[j]))
            u[j] = q.popleft()  # the command of input_delay periods ago
        if self._bounded:
            clipped = np.minimum(np.maximum(u, self.u_lo), self.u_hi)
            out = clipped != u
            if out.any():
                self.clipped[ids[out]] += 1
                u = clipped
        self.u[sel, p] = u
        return ids, u

    def _call(self, i: int, k: int, z: np.ndarray, f: float) -> float | None:
        # One controller called alone: its input, or None when its call ended the episode.
        sc, c, t = self.scenarios[i], self.controllers[i], float(self.t[i, k])
        preview = sc.force.preview(t, sc.dt, c.preview_steps)
        if preview is not None:
            self._previews[i] = preview
        obs = Observation(
            t=t, z=z, f_measured=f, f_preview=preview, x=self.now_x[i], **self._sensor_fields(i, k)
        )
        t0 = time.perf_counter()
        try:
            uk, info = c(obs)
        except NumericalError as e:
            self.end(i, f"controller error at t={t:.4g}: {e}")
            return None
        self.step_time[i, k] = time.perf_counter() - t0
        self._note(i, k, info.solve_time, info.iterations, info.status, info.fallback, info.plan)
        if not np.isfinite(uk):
            self._bad_input(i, uk)
            return None
        return uk

    def _sensor_fields(self, i: int, k: int) -> dict[str, Any]:
        # Episode i's readings of period k for its Observation (none without a bank).
        if self.banks[i] is None:
            return {}
        return {"y": self.readings[i, k].copy(), "y_fresh": self.fresh[i].copy()}

    def _note(
        self,
        i: int,
        k: int,
        solve_time: float,
        iterations: int,
        status: str,
        fallback: str,
        plan: np.ndarray | None,
    ) -> None:
        # Episode i's controller report of period k (`info` reads it back).
        self.solve_time[i, k], self.iters[i, k] = solve_time, iterations
        self.status[i, k], self.fallback[i, k] = status, fallback
        self.plans[i].append(plan)

    def _bad_input(self, i: int, u: float) -> None:
        self.end(i, f"controller returned u={u!r} at t={float(self.t[i, self.period]):.4g}")

    def observation(self, i: int) -> Observation:
        """What episode ``i``'s controller saw in the last `command`."""
        if self._seen is None:
            raise ValueError("no command yet")
        ids, z = self._seen
        p = self.period
        return Observation(
            t=float(self.t[i, p]),
            z=z[int(np.searchsorted(ids, i))].copy(),
            f_measured=float(self.fm[i, p]),
            f_preview=self._previews.get(i),
            x=self.now_x[i],
            **self._sensor_fields(i, p),
        )

    def info(self, i: int) -> ControlInfo:
        """Episode ``i``'s controller's report of the last `command`, as recorded."""
        p, plans = self.period, self.plans[i]
        return ControlInfo(
            solve_time=float(self.solve_time[i, p]),
            iterations=int(self.iters[i, p]),
            status=str(self.status[i, p]),
            fallback=str(self.fallback[i, p]),
            plan=plans[p] if len(plans) > p else None,
        )

    def record(
        self,
        ids: np.ndarray,
        t: np.ndarray | float,
        z: np.ndarray,
        f_true: np.ndarray | float,
        f_measured: np.ndarray | float,
        *,
        contact: np.ndarray | None = None,
        reward: np.ndarray | None = None,
        ended: Mapping[int, str] | None = None,
        x: np.ndarray | None = None,
        base_moment: np.ndarray | None = None,
        curvature: np.ndarray | None = None,
    ) -> None:
        """Store the states the plants of the running episodes reached with the last commands.

        Long: the new states of the running episodes and every end condition (collapse, NaN,
        lost contact, MuJoCo's warnings) checked on the same rows.

        Args:
            ids: The running episodes (`command`'s, less any ended since), in order.
            t: Their times (s).
            z: Their design states (len(ids), 4).
            f_true: The prescribed tissue forces at ``t`` (N).
            f_measured: The forces the plants' sensors read (N, noise-free): what the tool
                felt (`Trajectory.f_felt`) and, with the scenario's force noise, what the
                controllers measure.
            contact: Whether each tool touches the tissue (None: no tissue body).
            reward: The task's reward for each step (suite plants).
            ended: The episodes that end here (the plant's termination, a hook's
                stop) and why; a diverged state ends its episode regardless.
            x: Their full states (len(ids), nx), kept when a controller reads them.
            base_moment: Their tools' bending moments at the base (N m), the
                base-moment channel's signal (None: the plant has no such sensor).
            curvature: Their curvature stations' readings (len(ids), stations), 1/m
                (None: the plant has none).
        """
        if len(ids) != self._running.size:
            raise ValueError(f"record of {len(ids)} episodes; {self._running.size} are running")
        p1, sel = self.period + 1, self._sel
        self.t[sel, p1], self.z[sel, p1], self.f[sel, p1] = t, z, f_true
        self.now_fm[sel] = f_measured
        self.felt[sel, p1] = f_measured
        if base_moment is not None:
            self.moment[sel] = base_moment
        if curvature is not None:
            self.curv[sel] = curvature
        if x is not None and self.wants_full_state:
            for j, i in enumerate(np.asarray(ids).tolist()):
                self.now_x[i] = x[j]
        if contact is not None:
            self.contact[sel, p1] = contact
        if reward is not None:
            self.reward[sel, p1 - 1] = reward
            self.rewarded[sel] = True
        self.period = p1
        if p1 in self._lengths:  # episodes whose last period this was
            for i in ids[self.n_steps[ids] == p1].tolist():
                self.end(i, "completed")
        for i, why in (ended or {}).items():
            self.end(i, why)
        a = np.abs(z)
        if a.size and not a.max() <= _EXPLODE:  # some row is huge or NaN: which diverged?
            big = a.max(axis=1) > _EXPLODE  # (a NaN row is not: its controller reports it)
            tj = np.broadcast_to(t, big.shape)
            for j in np.flatnonzero(big).tolist():
                self.end(int(ids[j]), f"diverged: |state| > {_EXPLODE:g} at t={float(tj[j]):.4g}")

    def result(self, i: int, plant: dict[str, Any]) -> Trajectory:
        """Episode ``i``'s trajectory: its completed periods and their samples.

        Args:
            i: The episode.
            plant: The plant's description (`Plant.describe`), recorded with it.
        """
        m = int(self.k[i]) if self.done[i] else self.period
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
            readings=None if self.banks[i] is None else self.readings[i, :m].copy(),
            f_felt=self.felt[i, : m + 1].copy(),
        )

    def results(self, plant: dict[str, Any]) -> list[Trajectory]:
        """Every episode's trajectory, in order (`result`)."""
        return [self.result(i, plant) for i in range(self.n)]


def _batch_laws(controllers: list[Controller]) -> tuple[list[BatchLaw], np.ndarray, np.ndarray]:
    # The laws of the groups of two or more controllers with one batch key; per
    # controller its group (-1: called alone) and its row in the group's law.
    group, slot = np.full(len(controllers), -1), np.zeros(len(controllers), dtype=np.int64)
    members: dict[Any, list[int]] = {}
    for i, c in enumerate(controllers):
        key = None if c.preview_steps else c.batch_key()
        if key is not None:
            members.setdefault(key, []).append(i)
    laws: list[BatchLaw] = []
    for ids in members.values():
        if len(ids) > 1:
            group[ids], slot[ids] = len(laws), np.arange(len(ids))
            laws.append(controllers[ids[0]].batch_law([controllers[i] for i in ids]))
    return laws, group, slot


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
        k = loop.period
        if on_sample is not None:
            on_sample(k + 1, state)
        stop = None
        if on_step is not None:
            stop = on_step(Step(k, loop.observation(0), uk, loop.info(0), state))
        why = state.terminal or stop
        loop.record(
            ids,
            state.t,
            state.z[None, :],
            state.f_true,
            state.f_measured,
            contact=None if state.contact is None else np.array([state.contact]),
            reward=None if state.reward is None else np.array([state.reward]),
            ended={0: str(why)} if why else None,
            x=None if state.x is None else state.x[None, :],
            base_moment=None if state.base_moment is None else np.array([state.base_moment]),
            curvature=None if state.curvature is None else state.curvature[None, :],
        )
    return loop.result(0, plant.describe())
