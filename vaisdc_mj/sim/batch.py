"""Many episodes of one MuJoCo chain advanced together: the closed loop at scale.

`simulate_batch` runs the episodes through one `ClosedLoop` (the loop `simulate`
runs, so preview, noise, delay, clipping and recording are the same code) and steps
all their plants together per control period through ``mujoco.batch.Batch``,
which advances many simulations of one model on a thread pool, bit-identical at
any thread count. The physics is stepped by the kernel `MujocoPlant.step` uses
(`chain.ChainRows.advance`: one stepping function, one time rule), and the observer
is the same compiled function. Per-episode results equal the one-at-a-time loop's
bit for bit (tested).
Controllers with a batch law (LQR, PID) are evaluated once per group and period;
the others once per episode (an MPC solves one QP each).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import mujoco.batch
import numpy as np

from vaisdc_mj.controllers.base import Controller
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants.chain import (
    ChainLayout,
    ChainRows,
    base_moment,
    chord_batch,
    contact_from_xpos,
    curvature,
)
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant, state_indices
from vaisdc_mj.sim.scenarios import ForceBatch, Scenario
from vaisdc_mj.sim.simulation import ClosedLoop, Trajectory

__all__ = ["ChainBatch", "check_episodes", "simulate_batch"]

_STATE = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "xfrc_applied", "qfrc_applied")


class ChainBatch(ChainRows):
    """``n`` simulations of one chain model in a persistent ``mujoco.batch.Batch``.

    Each simulation is advanced by the kernel one MjData is (`ChainRows.advance`):
    the tissue force set before every physics step, the tissue track following the
    base, the clock on the grid ``i h``, and ``mj_forward`` at the end of the period,
    so that sensors and contacts are those of the new state.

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
        self.xfrc, self.time = self.rows["xfrc_applied"], self.rows["time"]
        self.sensordata, self.geom_xpos = b.bind("sensordata"), b.bind("geom_xpos")
        self._warnings = np.zeros((n, int(mujoco.mjtWarning.mjNWARNING)), dtype=np.int64)

    def load(self, i: int, data: mujoco.MjData) -> None:
        """Give simulation ``i`` the state of ``data`` (a plant set up by its reset)."""
        for name in _STATE:
            self.rows[name][i] = getattr(data, name)
        self.time[i] = data.time
        self._warnings[i] = self.batch.warning[i, :, 1]  # counts from here on, as MujocoPlant

    def clock(self, sel: slice | np.ndarray) -> np.ndarray:  # noqa: D102
        return self.time[sel]

    def set_clock(self, sel: slice | np.ndarray, t: np.ndarray) -> None:  # noqa: D102
        self.time[sel] = t

    def _rollout(self, bid: np.ndarray | None, control: np.ndarray, spec: int) -> None:
        self.batch.rollout(control.shape[1], control, spec, record=(), ids=bid)

    def _mj_forward(self, bid: np.ndarray | None) -> None:
        self.batch.forward(bid)  # (it checks the state as OneChain's mj_checkPos/Vel)

    def failures(self, ids: np.ndarray) -> dict[int, str]:
        """Why simulations ``ids`` failed in the last call, for those that did.

        MuJoCo's error first, then a warning raised in the call, then a non-finite state.
        """
        out = {}
        for i in ids[self.batch.status[ids] != 0].tolist():  # (error() only where one is)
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

    def advance_running(
        self, loop: ClosedLoop, ids: np.ndarray, forces: ForceBatch, nsub: int, who: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``ids`` one control period; end in ``loop`` the runs that failed in it.

        A failed run ends with ``"<who>: <why> at t=<time>"`` (`failures`). Returns the
        runs that go on and their times.
        """
        t = self.advance(ids, forces, nsub)
        failed = self.failures(ids)
        for i, err in failed.items():
            loop.end(i, f"{who}: {err} at t={float(t[np.searchsorted(ids, i)]):.4g}")
        if failed:
            keep = ~np.isin(ids, list(failed))
            ids, t = ids[keep], t[keep]
        return ids, t

    def states(self, ids: np.ndarray) -> np.ndarray:
        """Design states ``[x, theta, xdot, thetadot]`` (len(ids), 4) of simulations ``ids``."""
        lay = self.layout
        th, thd = chord_batch(lay, self.qpos, self.qvel, ids)
        return np.stack([self.qpos[ids, lay.slider_q], th, self.qvel[ids, lay.slider_v], thd], 1)

    def full_states(self, ids: np.ndarray, qi: np.ndarray, vi: np.ndarray) -> np.ndarray:
        """Full states ``[qpos[qi], qvel[vi]]`` (len(ids), nx) (`MujocoPlant.full_state`)."""
        return np.concatenate([self.qpos[ids][:, qi], self.qvel[ids][:, vi]], axis=1)

    def contacts(self, ids: np.ndarray) -> np.ndarray | None:
        """Whether each tip touches the tissue (`contact_from_xpos`; None: ideal tissue)."""
        lay = self.layout
        return None if lay.ideal else contact_from_xpos(lay, self.geom_xpos[ids])

    def measured_forces(self, ids: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """The touch sensors of simulations ``ids``, or ``applied`` with the ideal tissue."""
        lay = self.layout
        return applied if lay.ideal else self.sensordata[ids, lay.touch]


def simulate_batch(
    settings: ChainSettings,
    controllers: Sequence[Controller],
    scenarios: Sequence[Scenario],
    nthread: int = 0,
) -> list[Trajectory]:
    """Run episode ``i`` (``controllers[i]`` on ``scenarios[i]``) for every ``i``, together.

    Args:
        settings: The MuJoCo chain every episode runs on.
        controllers: One controller per episode (distinct objects: they keep state).
        scenarios: One scenario per episode, all with the same control period.
        nthread: Threads of the batch (0: every CPU).

    Returns:
        The trajectories, in order, as `simulate` gives them.
    """
    n = len(scenarios)
    check_episodes(controllers, n)
    dts = {sc.dt for sc in scenarios}
    if len(dts) != 1:
        raise ConfigError(f"scenarios with control periods {sorted(dts)}; a batch needs one")
    plant = MujocoPlant(settings)
    lay = plant.layout
    for sc in scenarios:
        plant.check_scenario(sc)  # every input checked before any run
    dt = scenarios[0].dt
    nsub = round(dt / plant.timestep)
    chain = ChainBatch(plant.model, lay, n, nthread)
    loop = ClosedLoop(controllers, scenarios, plant.input_limits)
    for i, sc in enumerate(scenarios):
        state = plant.reset(sc)  # the scratch plant sets the design state ...
        chain.load(i, plant.data)  # ... and the batch takes it over
        loop.start(i, state)
    describe = plant.describe()
    qi, vi, _ = state_indices(plant.model, lay)
    forces = ForceBatch([sc.force for sc in scenarios])
    while (cmd := loop.command()) is not None:
        ids, u = cmd
        if ids.size == 0:
            continue
        chain.ctrl[ids, lay.motor] = u / lay.gear
        ids, t1 = chain.advance_running(loop, ids, forces, nsub, "mujoco plant")
        f1 = forces(ids, t1[:, None])[:, 0]
        x = chain.full_states(ids, qi, vi) if loop.wants_full_state else None
        loop.record(
            ids,
            t1,
            chain.states(ids),
            f1,
            chain.measured_forces(ids, f1),
            contact=chain.contacts(ids),
            x=x,
            base_moment=base_moment(lay, chain.sensordata[ids]),
            curvature=curvature(lay, chain.sensordata[ids]),
        )
    return loop.results(describe)


def check_episodes(controllers: Sequence[Controller], n: int) -> None:
    """One distinct controller object per episode (they keep state), at least one episode."""
    if n < 1 or len(controllers) != n:
        raise ConfigError(f"{len(controllers)} controllers for {n} episodes; expected as many")
    if len({id(c) for c in controllers}) != n:
        raise ConfigError("every episode needs its own controller object (they keep state)")
