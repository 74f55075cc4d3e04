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
from collections.abc import Sequence

import mujoco
import mujoco.batch
import numpy as np

from controllers.base import Controller
from vaisdc_mj.errors import ConfigError
from vaisdc_mj.plants.base import PlantState
from vaisdc_mj.plants.chain import chord_rows, contact_from_xpos
from vaisdc_mj.plants.mujoco_model import ChainSettings
from vaisdc_mj.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.scenarios import Scenario
from vaisdc_mj.simulation import ClosedLoop, Trajectory

__all__ = ["simulate_batch"]

_STATE = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "xfrc_applied", "qfrc_applied")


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
    if n < 1 or len(controllers) != n:
        raise ConfigError(f"{len(controllers)} controllers for {n} scenarios; expected as many")
    if len({id(c) for c in controllers}) != n:
        raise ConfigError("every episode needs its own controller object (they keep state)")
    dts = {sc.dt for sc in scenarios}
    if len(dts) != 1:
        raise ConfigError(f"scenarios with control periods {sorted(dts)}; a batch needs one")
    plant = MujocoPlant(settings)
    m, lay = plant.model, plant.layout
    for sc in scenarios:
        plant.check_scenario(sc)  # every input checked before any run
    dt = scenarios[0].dt
    nsub = round(dt / plant.timestep)
    ts = plant.timestep
    b = mujoco.batch.Batch(m, n, nthread, persistent=True)
    rows = {name: b.bind(name) for name in (*_STATE, "time")}
    sensordata, geom_xpos = b.bind("sensordata"), b.bind("geom_xpos")
    pairs = zip(controllers, scenarios, strict=True)
    loops = [ClosedLoop(c, sc, plant.input_limits) for c, sc in pairs]
    for i, (loop, sc) in enumerate(zip(loops, scenarios, strict=True)):
        loop.controller.reset()
        state = plant.reset(sc)  # the scratch plant sets the design state ...
        d = plant.data
        for name in _STATE:  # ... and the batch takes it over
            rows[name][i] = getattr(d, name)
        rows["time"][i] = d.time
        loop.start(state)
    qpos, qvel, ctrl = rows["qpos"], rows["qvel"], rows["ctrl"]
    describe = plant.describe()
    k = 0
    while True:
        active = [i for i, lp in enumerate(loops) if not lp.done]
        if not active:
            break
        go = []
        for i in active:
            u = loops[i].command()
            if u is not None:
                ctrl[i, lay.motor] = u / lay.gear
                go.append(i)
        if not go:
            continue
        ids = np.array(go)
        # The force at each physics step of the period, by the scalar calls MujocoPlant
        # makes at the same times (a profile's vectorised form may differ in the last bit).
        t0 = k * dt
        times = [t0 + j * ts for j in range(nsub)]
        press = np.array([[-float(scenarios[i].force(t)) / lay.press_gear for t in times]
                          for i in go])  # fmt: skip
        for j in range(nsub):
            ctrl[ids, lay.press] = press[:, j]
            qpos[ids, lay.track_q] = qpos[ids, lay.slider_q]
            qvel[ids, lay.track_v] = qvel[ids, lay.slider_v]
            b.step(ids, 1, 0)
        qpos[ids, lay.track_q] = qpos[ids, lay.slider_q]
        qvel[ids, lay.track_v] = qvel[ids, lay.slider_v]
        b.forward(ids)
        k += 1
        t1 = k * dt
        for i in go:
            err = b.error(i)
            if err or not math.isfinite(float(qpos[i] @ qpos[i])):
                loops[i].end(f"mujoco plant: {err or 'state is not finite'} at t={t1:.4g}")
                continue
            th, thd = chord_rows(lay, qpos[i], qvel[i])
            z = np.array([qpos[i, lay.slider_q], th, qvel[i, lay.slider_v], thd])
            f1 = float(scenarios[i].force(t1))
            state = PlantState(t=t1, z=z, f_measured=float(sensordata[i, lay.touch]), f_true=f1,
                               contact=contact_from_xpos(lay, geom_xpos[i]))  # fmt: skip
            loops[i].record(state)
    return [lp.result(describe) for lp in loops]
