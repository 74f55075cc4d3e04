"""Many episodes of one MuJoCo chain advanced together: the closed loop at scale.

`simulate_batch` runs the episodes through one `ClosedLoop` (the loop `simulate`
runs, so preview, noise, delay, clipping and recording are the same code) and steps
all their plants together per control period through ``mujoco.batch.Batch``,
which advances many simulations of one model on a thread pool, bit-identical at
any thread count. Each simulation does what `MujocoPlant.step` does: the tissue
force held per physics step, the tissue track following the base, ``mj_step``,
and ``mj_forward`` at the end of the period; the observer is the same compiled
function. Per-episode results equal the one-at-a-time loop's bit for bit (tested).
Controllers with a batch law (LQR, PID, MPC) are evaluated once per group and
period (an MPC group's QPs written by one compiled call, each then solved on its
own); the others once per episode. From 16 episodes on, the episodes run in two
pipelined chunks, so that one chunk's controllers run while the other's physics
steps on MuJoCo's threads.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
import sys
import threading
from collections.abc import Iterator, Sequence

import mujoco
import mujoco.batch
import numpy as np

from controllers.base import Controller
from vaisdc_mj.errors import ConfigError
from vaisdc_mj.plants.chain import ChainLayout, chord_batch, contact_from_xpos
from vaisdc_mj.plants.mujoco_model import ChainSettings
from vaisdc_mj.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.scenarios import ForceBatch, Scenario
from vaisdc_mj.simulation import ClosedLoop, Trajectory

__all__ = ["ChainBatch", "check_episodes", "simulate_batch"]

_STATE = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "xfrc_applied", "qfrc_applied")


class ChainBatch:
    """``n`` simulations of one chain model in a persistent ``mujoco.batch.Batch``.

    Each simulation is advanced as `chain.step_with_force` advances one MjData: the
    tissue force set before every physics step (the press control, or the ideal
    force at the tip), the tissue track following the base, and ``mj_forward`` at
    the end of the period, so that sensors and contacts are those of the new state.

    Args:
        model: The compiled chain.
        layout: Its indices (`ChainLayout.from_model`).
        n: Number of simulations.
        nthread: Threads of the batch (0: every CPU).
    """

    def __init__(self, model: mujoco.MjModel, layout: ChainLayout, n: int, nthread: int) -> None:
        self.layout, self.n = layout, n
        self.timestep = float(model.opt.timestep)
        self.batch = mujoco.batch.Batch(model, n, nthread, persistent=True)
        b = self.batch
        self.rows = {name: b.bind(name) for name in (*_STATE, "time")}
        self.qpos, self.qvel, self.ctrl = self.rows["qpos"], self.rows["qvel"], self.rows["ctrl"]
        self.time = self.rows["time"]
        self.sensordata, self.geom_xpos = b.bind("sensordata"), b.bind("geom_xpos")
        self._warnings = np.zeros((n, int(mujoco.mjtWarning.mjNWARNING)), dtype=np.int64)

    def load(self, i: int, data: mujoco.MjData) -> None:
        """Give simulation ``i`` the state of ``data`` (a plant set up by its reset)."""
        for name in _STATE:
            self.rows[name][i] = getattr(data, name)
        self.time[i] = data.time
        self._warnings[i] = self.batch.warning[i, :, 1]  # counts from here on, as MujocoPlant

    def advance(self, ids: np.ndarray, forces: ForceBatch, t0: np.ndarray, n: int) -> None:
        """``n`` physics steps of simulations ``ids``, from times ``t0``, forces ``f(t)``.

        ``forces`` holds every simulation's profile (row ``i`` for simulation ``i``).
        """
        lay, ts = self.layout, self.timestep
        sel = np.asarray(ids)
        # The profile at each step's start, t0 + j h, as step_with_force evaluates it.
        f = forces(sel, np.asarray(t0, dtype=float)[:, None] + np.arange(n) * ts)
        qpos, qvel = self.qpos, self.qvel
        xfrc = self.rows["xfrc_applied"]
        every = sel.size == self.n  # (ids are sorted and unique: then they are all)
        bid, sel = (None, slice(None)) if every else (sel, sel)
        for j in range(n):
            if lay.ideal:
                xfrc[sel, lay.tip, 2] = -f[:, j]
            else:
                self.ctrl[sel, lay.press] = -f[:, j] / lay.press_gear
                qpos[sel, lay.track_q] = qpos[sel, lay.slider_q]
                qvel[sel, lay.track_v] = qvel[sel, lay.slider_v]
            self.batch.step(bid, 1, 0)
        if lay.ideal:
            xfrc[sel, lay.tip, 2] = 0.0  # applied per step, never left behind
        else:
            qpos[sel, lay.track_q] = qpos[sel, lay.slider_q]
            qvel[sel, lay.track_v] = qvel[sel, lay.slider_v]
        self.batch.forward(bid)

    def failures(self, ids: np.ndarray) -> dict[int, str]:
        """Why simulations ``ids`` failed in the last call, for those that did.

        MuJoCo's error first, then a warning raised in the call, then a non-finite state.
        """
        out = {}
        for i in ids.tolist():
            err = self.batch.error(i)
            if err:
                out[i] = err
        counts = self.batch.warning[ids, :, 1]  # (len(ids), mjNWARNING, [lastinfo, number])
        new = counts != self._warnings[ids]
        for j in np.flatnonzero(new.any(axis=1)):
            k = int(np.flatnonzero(new[j])[0])
            out.setdefault(int(ids[j]), f"MuJoCo warning {mujoco.mjtWarning(k).name}")
        q = self.qpos[ids]
        for j in np.flatnonzero(~np.isfinite((q * q).sum(axis=1))):
            out.setdefault(int(ids[j]), "state is not finite")
        return out

    def states(self, ids: np.ndarray) -> np.ndarray:
        """Design states ``[x, theta, xdot, thetadot]`` (len(ids), 4) of simulations ``ids``."""
        lay = self.layout
        th, thd = chord_batch(lay, self.qpos, self.qvel, ids)
        return np.stack([self.qpos[ids, lay.slider_q], th, self.qvel[ids, lay.slider_v], thd], 1)

    def contacts(self, ids: np.ndarray) -> np.ndarray | None:
        """Whether each tip touches the tissue (`contact_from_xpos`; None: ideal tissue)."""
        lay = self.layout
        return None if lay.ideal else contact_from_xpos(lay, self.geom_xpos[ids])

    def measured_forces(self, ids: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """The touch sensors of simulations ``ids``, or ``applied`` with the ideal tissue."""
        lay = self.layout
        return applied if lay.ideal else self.sensordata[ids, lay.touch]


class _Chunk:
    """Some episodes of a batch: their loop, their simulations and the period's inputs."""

    def __init__(self, plant: MujocoPlant, controllers, scenarios, nthread: int) -> None:
        self.lay, self.dt = plant.layout, scenarios[0].dt
        self.nsub = round(self.dt / plant.timestep)
        self.chain = ChainBatch(plant.model, self.lay, len(scenarios), nthread)
        self.loop = ClosedLoop(controllers, scenarios, plant.input_limits)
        for i, sc in enumerate(scenarios):
            state = plant.reset(sc)  # the scratch plant sets the design state ...
            self.chain.load(i, plant.data)  # ... and the batch takes it over
            self.loop.start(i, state)
        self.forces = ForceBatch([sc.force for sc in scenarios])
        self.k = 0
        self.ids: np.ndarray | None = None

    def command(self) -> bool:
        """The loop's command for the next period; False once every episode has ended."""
        while (cmd := self.loop.command()) is not None:
            ids, u = cmd
            if ids.size:
                self.chain.ctrl[ids, self.lay.motor] = u / self.lay.gear
                self.ids = ids
                return True
        return False

    def physics(self) -> None:
        """The period's physics steps (MuJoCo's threads; the GIL is free in its steps)."""
        ids = self.ids
        t0 = self.k * self.dt  # the period's start as MujocoPlant computes it
        self.chain.advance(ids, self.forces, np.full(ids.size, t0), self.nsub)

    def record(self) -> None:
        """Record the states the physics reached (and the simulations that failed)."""
        ids, chain = self.ids, self.chain
        self.k += 1
        t1 = self.k * self.dt
        failed = chain.failures(ids)
        for i, err in failed.items():
            self.loop.end(i, f"mujoco plant: {err} at t={t1:.4g}")
        if failed:
            ids = ids[~np.isin(ids, list(failed))]
        f1 = self.forces(ids, np.full((ids.size, 1), t1))[:, 0]
        self.loop.record(ids, np.full(ids.size, t1), chain.states(ids), f1,
                         chain.measured_forces(ids, f1), contact=chain.contacts(ids))  # fmt: skip


def simulate_batch(
    settings: ChainSettings,
    controllers: Sequence[Controller],
    scenarios: Sequence[Scenario],
    nthread: int = 0,
    chunks: int | None = None,
) -> list[Trajectory]:
    """Run episode ``i`` (``controllers[i]`` on ``scenarios[i]``) for every ``i``, together.

    The episodes run in ``chunks`` groups, each with its own loop and batch of
    simulations, pipelined: while one chunk's physics steps on MuJoCo's threads, the
    main thread runs the next chunk's controllers (an MPC's QPs), so that the
    controllers' serial time overlaps the physics. Results do not depend on it.

    Args:
        settings: The MuJoCo chain every episode runs on.
        controllers: One controller per episode (distinct objects: they keep state).
        scenarios: One scenario per episode, all with the same control period.
        nthread: Threads of the batch (0: every CPU).
        chunks: Pipelined groups (None: 2 from 16 episodes on when the physics has two
            or more threads, else 1: with one physics thread per process, as in a
            pool of processes, the CPUs are busy already).

    Returns:
        The trajectories, in order, as `simulate` gives them.
    """
    n = len(scenarios)
    check_episodes(controllers, n)
    dts = {sc.dt for sc in scenarios}
    if len(dts) != 1:
        raise ConfigError(f"scenarios with control periods {sorted(dts)}; a batch needs one")
    plant = MujocoPlant(settings)
    for sc in scenarios:
        plant.check_scenario(sc)  # every input checked before any run
    threads = (os.cpu_count() or 1) if nthread == 0 else nthread
    k = (2 if n >= 16 and threads >= 2 else 1) if chunks is None else chunks
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= n:
        raise ConfigError(f"chunks={chunks!r}; expected an integer from 1 to {n} (the episodes)")
    cuts = np.linspace(0, n, k + 1).round().astype(int)
    parts = [_Chunk(plant, controllers[a:b], scenarios[a:b], nthread)
             for a, b in zip(cuts[:-1], cuts[1:], strict=True)]  # fmt: skip
    describe = plant.describe()
    if k == 1:
        (c,) = parts
        while c.command():
            c.physics()
            c.record()
    else:
        _pipeline(parts)
    return [tr for c in parts for tr in c.loop.results(describe)]


_SWITCH = {"depth": 0, "saved": 0.0}
_SWITCH_LOCK = threading.Lock()


@contextlib.contextmanager
def _short_switch_interval(seconds: float = 1e-4) -> Iterator[None]:
    # The interpreter's switch interval shortened while any pipeline runs (pipelines in
    # several threads: the first in sets it, the last out restores it).
    with _SWITCH_LOCK:
        if _SWITCH["depth"] == 0:
            _SWITCH["saved"] = sys.getswitchinterval()
            sys.setswitchinterval(min(_SWITCH["saved"], seconds))
        _SWITCH["depth"] += 1
    try:
        yield
    finally:
        with _SWITCH_LOCK:
            _SWITCH["depth"] -= 1
            if _SWITCH["depth"] == 0:
                sys.setswitchinterval(_SWITCH["saved"])


def _pipeline(parts: list[_Chunk]) -> None:
    # Round robin: record a chunk's physics, command it, hand its physics to the worker
    # thread, go on to the next chunk. The worker re-takes the GIL between MuJoCo's step
    # calls: a short switch interval keeps the main thread's Python from stalling it
    # (with Python's default 5 ms, each of a period's step calls could wait that long).
    with _short_switch_interval():
        with concurrent.futures.ThreadPoolExecutor(1) as worker:
            running: dict[int, concurrent.futures.Future] = {}
            active = list(range(len(parts)))
            while active:
                for j in list(active):
                    c = parts[j]
                    if j in running:
                        running.pop(j).result()
                        c.record()
                    if c.command():
                        running[j] = worker.submit(c.physics)
                    else:
                        active.remove(j)


def check_episodes(controllers: Sequence[Controller], n: int) -> None:
    """One distinct controller object per episode (they keep state), at least one episode."""
    if n < 1 or len(controllers) != n:
        raise ConfigError(f"{len(controllers)} controllers for {n} episodes; expected as many")
    if len({id(c) for c in controllers}) != n:
        raise ConfigError("every episode needs its own controller object (they keep state)")
