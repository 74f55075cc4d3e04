"""Many episodes of one MuJoCo chain advanced together: the closed loop at scale.

`simulate_batch` runs one `ClosedLoop` per episode (the loop `simulate` runs,
so preview, noise, delay, clipping and recording are the same code) and steps
all their plants together per control period through ``mujoco.batch.Batch``,
which advances many simulations of one model on a thread pool, bit-identical at
any thread count. Each simulation does what `MujocoPlant.step` does: the tissue
force held per physics step, the tissue track following the base, ``mj_step``,
and ``mj_forward`` at the end of the period; the observer is the same compiled
function. Per-episode results equal the one-at-a-time loop's bit for bit (tested).
Controllers are called once per episode and period (an MPC solves one QP each).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import mujoco
import mujoco.batch
import numpy as np

from controllers.base import Controller
from vaisdc_mj.errors import ConfigError
from vaisdc_mj.plants.base import PlantState
from vaisdc_mj.plants.chain import ChainLayout, chord_rows, contact_from_xpos
from vaisdc_mj.plants.mujoco_model import ChainSettings
from vaisdc_mj.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.scenarios import ForceProfile, Scenario
from vaisdc_mj.simulation import ClosedLoop, Trajectory

__all__ = ["ChainBatch", "check_episodes", "commands", "simulate_batch"]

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
        self._counts: tuple[np.ndarray, np.ndarray] | None = None

    def load(self, i: int, data: mujoco.MjData) -> None:
        """Give simulation ``i`` the state of ``data`` (a plant set up by its reset)."""
        for name in _STATE:
            self.rows[name][i] = getattr(data, name)
        self.time[i] = data.time
        self._warnings[i] = self.batch.warning[i, :, 1]  # counts from here on, as MujocoPlant

    def advance(
        self, ids: Sequence[int], forces: Sequence[ForceProfile], t0: Sequence[float], n: int
    ) -> None:
        """``n`` physics steps of simulations ``ids``, from times ``t0``, forces ``f(t)``."""
        lay, ts = self.layout, self.timestep
        sel = np.asarray(ids)
        # The scalar calls step_with_force makes at the same times (a profile's
        # vectorised form may differ in the last bit).
        f = np.array([[float(fi(t + j * ts)) for j in range(n)]
                      for fi, t in zip(forces, t0, strict=True)])  # fmt: skip
        qpos, qvel = self.qpos, self.qvel
        xfrc = self.rows["xfrc_applied"]
        for j in range(n):
            if lay.ideal:
                xfrc[sel, lay.tip, 2] = -f[:, j]
            else:
                self.ctrl[sel, lay.press] = -f[:, j] / lay.press_gear
                qpos[sel, lay.track_q] = qpos[sel, lay.slider_q]
                qvel[sel, lay.track_v] = qvel[sel, lay.slider_v]
            self.batch.step(sel, 1, 0)
        self._counts = None  # warning counters of this period, read once on demand
        if lay.ideal:
            xfrc[sel, lay.tip, 2] = 0.0  # applied per step, never left behind
        else:
            qpos[sel, lay.track_q] = qpos[sel, lay.slider_q]
            qvel[sel, lay.track_v] = qvel[sel, lay.slider_v]
        self.batch.forward(sel)

    def failure(self, i: int) -> str:
        """Why simulation ``i`` failed in the last call (MuJoCo's error, a NaN), or ''."""
        err = self.batch.error(i)
        if err:
            return err
        if self._counts is None:  # every simulation's counters, once per period
            counts = self.batch.warning[:, :, 1]  # (nsim, mjNWARNING, [lastinfo, number])
            self._counts = (counts, np.any(counts != self._warnings, axis=1))
        counts, raised = self._counts
        if raised[i]:
            k = int(np.flatnonzero(counts[i] != self._warnings[i])[0])
            return f"MuJoCo warning {mujoco.mjtWarning(k).name}"
        q = self.qpos[i]
        return "" if math.isfinite(float(q @ q)) else "state is not finite"

    def chord(self, i: int) -> tuple[float, float]:
        """``(theta, thetadot)`` of simulation ``i``."""
        return chord_rows(self.layout, self.qpos[i], self.qvel[i])

    def contact(self, i: int) -> bool | None:
        """Whether simulation ``i``'s tip touches the tissue (None: ideal tissue)."""
        return None if self.layout.ideal else contact_from_xpos(self.layout, self.geom_xpos[i])

    def measured_force(self, i: int, applied: float) -> float:
        """The touch sensor of simulation ``i``, or ``applied`` with the ideal tissue."""
        return applied if self.layout.ideal else float(self.sensordata[i, self.layout.touch])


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
    pairs = zip(controllers, scenarios, strict=True)
    loops = [ClosedLoop(c, sc, plant.input_limits) for c, sc in pairs]
    for i, (loop, sc) in enumerate(zip(loops, scenarios, strict=True)):
        loop.controller.reset()
        state = plant.reset(sc)  # the scratch plant sets the design state ...
        chain.load(i, plant.data)  # ... and the batch takes it over
        loop.start(state)
    describe = plant.describe()
    k = 0
    while True:
        go = commands(loops, chain, lay.motor, lambda u: u / lay.gear)
        if go is None:
            break
        if not go:
            continue
        t0 = k * dt  # the period's start as MujocoPlant computes it
        chain.advance(go, [scenarios[i].force for i in go], [t0] * len(go), nsub)
        k += 1
        t1 = k * dt
        for i in go:
            err = chain.failure(i)
            if err:
                loops[i].end(f"mujoco plant: {err} at t={t1:.4g}")
                continue
            th, thd = chain.chord(i)
            q, v = chain.qpos[i], chain.qvel[i]
            z = np.array([q[lay.slider_q], th, v[lay.slider_v], thd])
            f1 = float(scenarios[i].force(t1))
            state = PlantState(t=t1, z=z, f_measured=chain.measured_force(i, f1), f_true=f1,
                               contact=chain.contact(i))  # fmt: skip
            loops[i].record(state)
    return [lp.result(describe) for lp in loops]


def check_episodes(controllers: Sequence[Controller], n: int) -> None:
    """One distinct controller object per episode (they keep state), at least one episode."""
    if n < 1 or len(controllers) != n:
        raise ConfigError(f"{len(controllers)} controllers for {n} episodes; expected as many")
    if len({id(c) for c in controllers}) != n:
        raise ConfigError("every episode needs its own controller object (they keep state)")


def commands(
    loops: Sequence[ClosedLoop], chain: ChainBatch, motor: int, to_ctrl: Callable[[float], float]
) -> list[int] | None:
    """Each running loop's command for this period, written to its motor control.

    Returns the simulations to advance (possibly none, when every command ended its
    loop this period), or None when every loop is done.
    """
    active = [i for i, lp in enumerate(loops) if not lp.done]
    if not active:
        return None
    go = []
    for i in active:
        u = loops[i].command()
        if u is not None:
            chain.ctrl[i, motor] = to_ctrl(u)
            go.append(i)
    return go
