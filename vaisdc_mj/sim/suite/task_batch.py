"""Many episodes of one suite task advanced together through ``mujoco.batch``.

`run_batch` resets the task once per episode (its random state seeded per
episode, so each draws its force profile and initial state as the environment
would), hands each reset state to one simulation of a `ChainBatch`, and then
runs all of them through one `ClosedLoop`. Each period does what ``Environment.step``
does for one episode, on all the simulations' rows at once: the motor control
clipped to its ctrlrange (`soft_tool.motor_controls`, which the environment's
`motor_control` calls), the physics steps with the tissue force per step, then
the observation (the chord kernel `soft_tool.signals` uses, per row), the task's
reward (`soft_tool.rewards_of`, the function the environment calls), its
termination and the environment's step limit (worded by `end_reason`, as
`step_state` words them).
Per-episode results equal `evaluate.run_episode`'s bit for bit (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vaisdc_mj.controllers.base import Controller
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.batch import ChainBatch, check_episodes
from vaisdc_mj.sim.plants.chain import base_moment, curvature
from vaisdc_mj.sim.scenarios import ForceBatch
from vaisdc_mj.sim.simulation import ClosedLoop, Trajectory
from vaisdc_mj.sim.suite.plant import SuitePlant, end_reason, record_parameters
from vaisdc_mj.sim.suite.soft_tool import Physics, ends_rows, motor_controls, rewards_of

__all__ = ["run_batch"]


def run_batch(
    plant: SuitePlant,
    controllers: Sequence[Controller],
    seeds: Sequence[int],
    names: Sequence[str] | None = None,
    nthread: int = 1,
) -> list[Trajectory]:
    """Episode ``i``: ``controllers[i]`` on the task reset with random seed ``seeds[i]``.

    Long: the suite's episodes in one batch: reset, policy, step and the time-step records
    share the batch's arrays.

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
        >>> from vaisdc_mj.controllers import make_controller
        >>> plant = SuitePlant.load("soft_tool", "runout_force", {"time_limit": 0.1})
        >>> c = [make_controller("lqr", plant.design_model, 0.02) for _ in range(2)]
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
    nsub = round(env.control_timestep() / physics.timestep())
    step_limit = plant.time_limit / (physics.timestep() * nsub)  # as Environment computes it
    chain = ChainBatch(m, lay, n, nthread)
    scenarios, firsts, fields, drawn = [], [], [], []
    for i, seed in enumerate(seeds):
        env.task.random.seed(int(seed))
        sc = plant.begin_episode(names[i])
        firsts.append(plant.reset(sc))
        chain.load(i, physics.data.ptr)
        scenarios.append(sc)
        fields.append(dict(getattr(env.task, "fields", {})))
        drawn.append(dict(getattr(env.task, "parameters", {})))
    _randomized_rows(chain, env.task, fields)
    loop = ClosedLoop(controllers, scenarios, plant.input_limits)
    for i, state in enumerate(firsts):
        loop.start(i, state)
    forces = ForceBatch([sc.force for sc in scenarios])
    steps = np.zeros(n, dtype=np.int64)
    describe = plant.describe()
    while (cmd := loop.command()) is not None:
        ids, u = cmd
        if ids.size == 0:
            continue
        # The motor's control for the action u / gear, as the environment's step sets it.
        chain.ctrl[ids, lay.motor] = motor_controls(lay, ctrlrange, u / lay.gear)
        ids, t = chain.advance_running(loop, ids, forces, nsub, "suite")
        if ids.size == 0:
            continue
        # The task's after_step: the force now applied (also the prescribed force).
        applied = forces(ids, t[:, None])[:, 0]
        z = chain.states(ids)
        f = chain.measured_forces(ids, applied)
        r = rewards_of(z[:, 1], z[:, 0], chain.ctrl[ids, lay.motor])
        contact = chain.contacts(ids)
        steps[ids] += 1
        ended = _ended(ids, t, z[:, 1], r, contact, steps[ids] >= step_limit)
        loop.record(
            ids,
            t,
            z,
            applied,
            f,
            contact=contact,
            reward=r,
            ended=ended,
            base_moment=base_moment(lay, chain.sensordata[ids]),
            curvature=curvature(lay, chain.sensordata[ids]),
        )
    trs = loop.results(describe)
    for tr, params in zip(trs, drawn, strict=True):
        record_parameters(tr, params)
    return trs


def _randomized_rows(chain: ChainBatch, task: object, fields: list[dict[str, np.ndarray]]) -> None:
    # A randomised task's episodes (`vaisdc_mj.sim.randomize`): each row of the batch gets
    # its episode's model fields, the rows whose episode kept a field its nominal value.
    nominal = getattr(task, "nominal", {})
    for name in sorted(set(nominal).union(*fields)):
        rows = chain.batch.expand(name)
        for i, own in enumerate(fields):
            rows[i] = own[name] if name in own else nominal[name]


def _ended(
    ids: np.ndarray,
    t: np.ndarray,
    theta: np.ndarray,
    r: np.ndarray,
    contact: np.ndarray | None,
    at_limit: np.ndarray,
) -> dict[int, str]:
    # The environment's last step (`end_reason`, as `step_state` words it): the step
    # limit (discount 1, whatever the task says), else the task's termination
    # (`ends_rows`, the rule its get_termination applies: discount 0); or a reward that
    # is not finite.
    lost = np.zeros(theta.shape, dtype=bool) if contact is None else ~contact
    ended = ends_rows(theta, contact) & ~at_limit
    stop = at_limit | ended | ~np.isfinite(r)
    return {
        int(ids[j]): end_reason(
            float(t[j]), float(r[j]), bool(at_limit[j] or ended[j]), bool(ended[j]), bool(lost[j])
        )
        for j in np.flatnonzero(stop)
    }
