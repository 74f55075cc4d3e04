"""Many episodes of one suite task advanced together through ``mujoco.batch``.

`run_batch` resets the task once per episode (its random state seeded per
episode, so each draws its force profile and initial state as the environment
would), hands each reset state to one simulation of a `ChainBatch`, and then
runs one `ClosedLoop` per episode. Each period does what ``Environment.step``
does for one episode: the motor control clipped to its ctrlrange
(`soft_tool.motor_control`), the physics steps with the tissue force per step,
then the task's reward, observation and termination computed by the task's own
functions (`soft_tool.signals`, `rewards_of`, `ends`) on the
simulations' rows, and the step limit of the environment. Per-episode results
equal `evaluate.run_episode`'s bit for bit (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.base import Controller
from vaisdc_mj.batch import ChainBatch, check_episodes, commands
from vaisdc_mj.errors import ConfigError
from vaisdc_mj.simulation import ClosedLoop, Trajectory
from vaisdc_mj.suite.plant import SuitePlant, step_state
from vaisdc_mj.suite.soft_tool import Physics, ends, motor_control, rewards_of, signals

__all__ = ["run_batch"]


def run_batch(
    plant: SuitePlant,
    controllers: Sequence[Controller],
    seeds: Sequence[int],
    names: Sequence[str] | None = None,
    nthread: int = 1,
) -> list[Trajectory]:
    """Episode ``i``: ``controllers[i]`` on the task reset with random seed ``seeds[i]``.

    Args:
        plant: The task (a soft_tool environment behind `SuitePlant`); its
            environment is used to reset each episode and left as the last reset left it.
        controllers: One controller per episode (distinct objects: they keep state).
        seeds: The task's random seed for each episode.
        names: Episode names (default ``"episode i"``).
        nthread: Threads of the batch (0: every CPU).

    Returns:
        The trajectories, in order, as `simulate` gives them (the task's reward per step).

    Example:
        >>> from controllers import make_controller
        >>> plant = SuitePlant.load("soft_tool", "runout_force", {"time_limit": 0.1})
        >>> c = [make_controller("lqr", plant.design_params, 0.02) for _ in range(2)]
        >>> [tr.termination for tr in run_batch(plant, c, [1, 2])]
        ['completed', 'completed']
    """
    n = len(seeds)
    check_episodes(controllers, n)
    names = [f"episode {i}" for i in range(n)] if names is None else list(names)
    if len(names) != n:
        raise ConfigError(f"{len(names)} names for {n} episodes; expected as many")
    env = plant.env
    physics = env.physics
    if not isinstance(physics, Physics):
        raise ConfigError(f"run_batch needs a soft_tool task, not {type(physics).__name__}")
    m, lay = physics.model.ptr, physics.layout()
    ctrlrange = np.array(m.actuator_ctrlrange)
    period = env.control_timestep()
    nsub = round(period / physics.timestep())
    step_limit = plant.time_limit / (physics.timestep() * nsub)  # as Environment computes it
    chain = ChainBatch(m, lay, n, nthread)
    loops: list[ClosedLoop] = []
    for i, (ctrl, seed) in enumerate(zip(controllers, seeds, strict=True)):
        env.task.random.seed(int(seed))
        sc = plant.begin_episode(names[i])
        loop = ClosedLoop(ctrl, sc, plant.input_limits)
        ctrl.reset()
        loop.start(plant.reset(sc))
        chain.load(i, physics.data.ptr)
        loops.append(loop)
    forces = [lp.scenario.force for lp in loops]
    steps = np.zeros(n, dtype=int)
    describe = plant.describe()
    gear = lay.gear

    def to_ctrl(u: float) -> float:
        return motor_control(lay, ctrlrange, u / gear)

    while (go := commands(loops, chain, lay.motor, to_ctrl)) is not None:
        if not go:
            continue
        t0 = [float(chain.time[i]) for i in go]
        chain.advance(go, [forces[i] for i in go], t0, nsub)
        ok, ts, applied, rows = [], [], [], []
        for i, start in zip(go, t0, strict=True):
            t = float(chain.time[i])
            err = chain.failure(i)
            if err:  # (MuJoCo reset the data on a warning: t from the step's start)
                loops[i].end(f"suite: {err} at t={start + period:.4g}")
                continue
            a = float(forces[i](t))  # the task's after_step; also the prescribed force
            ok.append(i)
            ts.append(t)
            applied.append(a)
            rows.append(signals(lay, chain.qpos[i], chain.qvel[i], chain.sensordata[i], a))
        if not ok:
            continue
        sig = np.array(rows)
        # The task's reward on the batch's arrays: the arithmetic of its one-simulation form.
        r = rewards_of(sig[:, 1], sig[:, 0], chain.ctrl[ok, lay.motor])
        for j, i in enumerate(ok):
            steps[i] += 1
            contact = chain.contact(i)
            discount = 1.0 if steps[i] >= step_limit else ends(float(sig[j, 1]), contact)
            state = step_state(sig[j], float(r[j]), discount, ts[j], contact, applied[j])
            loops[i].record(state)
    return [lp.result(describe) for lp in loops]
