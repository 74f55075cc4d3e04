"""Suite episodes stepped together through mujoco.batch equal the environment's, bit for bit."""

import json

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.suite.plant import SuitePlant
from vaisdc_mj.sim.suite.task_batch import run_batch
from vaisdc_mj.studies.runs.evaluate import (
    RandomController,
    episode_return,
    evaluate_many,
    run_episode,
)

_KEYS = ("t", "z", "f", "f_measured", "u", "u_command", "reward", "contact")


def _controllers(plant, names):
    out = []
    for k, name in enumerate(names):
        if name == "random":
            out.append(RandomController(plant.input_limits, seed=k))
        else:
            out.append(make_controller(name, plant.design_model, plant.env.control_timestep()))
    return out


@pytest.mark.parametrize(
    ("task", "kwargs"),
    [
        ("runout_force", {"time_limit": 2.0}),
        # (a free base: the random policy folds the tool over, so episodes end early)
        ("impulse_force", {"time_limit": 2.0, "tissue": "ideal", "base": "free"}),
        ("linear_force", {"time_limit": 1.5, "segments": 3, "base": "free"}),
    ],
)
def test_batched_episodes_equal_the_environment_episode_by_episode(task, kwargs):
    plant = SuitePlant.load("soft_tool", task, kwargs)
    # Mixed controllers: the random ones end early (the tool collapses), the others run on,
    # so the batch holds episodes of different lengths and terminations.
    names = ["lqr", "random", "pid", "mpc", "random", "lqr"]
    seeds = [11, 12, 13, 14, 15, 16]
    single = []
    for c, s in zip(_controllers(plant, names), seeds, strict=True):
        plant.env.task.random.seed(s)
        single.append(run_episode(plant, c)[1])
    ends = {tr.termination == "completed" for tr in single}
    assert ends == {True, False}, "the case must mix completed and ended episodes"
    for nthread in (1, 2):
        batch = run_batch(plant, _controllers(plant, names), seeds, nthread=nthread)
        for a, b in zip(single, batch, strict=True):
            assert a.termination == b.termination
            for key in _KEYS:
                x, y = getattr(a, key), getattr(b, key)
                assert (x is None) == (y is None), key
                if x is not None:
                    np.testing.assert_array_equal(x, y, err_msg=key)
            assert episode_return(a) == episode_return(b)
            ma, mb = compute_metrics(a), compute_metrics(b)
            assert json.dumps(ma, sort_keys=True) == json.dumps(mb, sort_keys=True)


def test_batched_evaluation_equals_one_at_a_time_and_any_split():
    kw = {"episodes": 6, "seed": 3, "task_kwargs": {"time_limit": 1.0}}
    names = ["lqr", "random"]
    seq, _ = evaluate_many("soft_tool", "runout_force", names, batch=False, **kw)
    for workers in (1, 2):
        got, _ = evaluate_many("soft_tool", "runout_force", names, workers=workers, **kw)
        assert json.dumps(got, sort_keys=True) == json.dumps(seq, sort_keys=True)


def test_a_batch_refuses_bad_input():
    plant = SuitePlant.load("soft_tool", "runout_force", {"time_limit": 0.1})
    c = make_controller("lqr", plant.design_model, 0.02)
    with pytest.raises(ConfigError, match="own controller"):
        run_batch(plant, [c, c], [1, 2])
    with pytest.raises(ConfigError, match="2 names for 1 episodes"):
        run_batch(plant, [c], [1], names=["a", "b"])


def test_batched_evaluation_on_dask_equals_one_at_a_time():
    from distributed import LocalCluster

    kw = {"episodes": 4, "seed": 5, "task_kwargs": {"time_limit": 0.6}}
    seq, _ = evaluate_many("soft_tool", "impulse_force", ["pid", "mpc"], batch=False, **kw)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        got, _ = evaluate_many(
            "soft_tool", "impulse_force", ["pid", "mpc"], scheduler=cluster.scheduler_address, **kw
        )
    assert json.dumps(got, sort_keys=True) == json.dumps(seq, sort_keys=True)


def test_the_batchs_end_conditions_word_them_as_the_environment_step_does():
    """`_ended` (the batch's last-step reasons, on arrays) gives the termination
    `step_state` gives one environment step: the step limit, a collapse, lost
    contact, a reward that is not finite, and their overlaps."""
    import itertools
    import math

    from vaisdc_mj.sim.suite.plant import step_state
    from vaisdc_mj.sim.suite.soft_tool import ends
    from vaisdc_mj.sim.suite.task_batch import _ended

    cases = list(
        itertools.product([0.1, -1.6, 1.6], [True, False, None], [0.5, math.nan], [False, True])
    )
    for contact_kind in (True, None):  # a contact tissue (bool per row), or the ideal tissue
        rows = [c for c in cases if (c[1] is None) == (contact_kind is None)]
        n = len(rows)
        ids = np.arange(n) + 3
        t = np.linspace(0.02, 1.0, n)
        theta = np.array([c[0] for c in rows])
        r = np.array([c[2] for c in rows])
        contact = None if contact_kind is None else np.array([c[1] for c in rows])
        at_limit = np.array([c[3] for c in rows])
        got = _ended(ids, t, theta, r, contact, at_limit)
        for j, (th, con, rew, lim) in enumerate(rows):
            discount = 1.0 if lim else ends(th, con)
            obs = np.array([0.0, th, 0.0, 0.0, 1.0])
            want = step_state(obs, rew, discount, float(t[j]), con, 1.0).terminal
            assert got.get(int(ids[j]), "") == want, (th, con, rew, lim)
