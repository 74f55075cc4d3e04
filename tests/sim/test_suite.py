"""Properties of dm_control's suite_test.py, for every task, plus the policies."""

import numpy as np
import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim import suite
from vaisdc_mj.sim.policies import ControllerPolicy, RandomPolicy
from vaisdc_mj.studies.runs.evaluate import evaluate

TASKS = suite.ALL_TASKS
SHORT = {"time_limit": 2.0}


def _env(domain, task, seed=0, **kw):
    return suite.load(domain, task, task_kwargs={"random": seed, **SHORT, **kw})


def _steps(env, n, rng):
    spec = env.action_spec()
    for _ in range(n):
        yield env.step(rng.uniform(spec.minimum, spec.maximum, spec.shape))


@pytest.mark.parametrize("domain, task", TASKS)
def test_observations_match_spec_and_are_finite(domain, task):
    env = _env(domain, task)
    spec = env.observation_spec()
    first = env.reset()
    rng = np.random.default_rng(0)
    prev = None
    for ts in [first, *_steps(env, 20, rng)]:
        obs = ts.observation
        assert set(obs) == set(spec)
        for key, value in obs.items():
            spec[key].validate(value)
            assert value.dtype == np.float64 and np.all(np.isfinite(value))
        if prev is not None:
            for key in obs:
                assert not np.shares_memory(obs[key], prev[key])
        prev = obs


@pytest.mark.parametrize("domain, task", TASKS)
def test_reward_and_discount_in_unit_interval(domain, task):
    env = _env(domain, task)
    env.reset()
    rng = np.random.default_rng(1)
    for ts in _steps(env, 100, rng):
        assert 0.0 <= ts.reward <= 1.0
        assert 0.0 <= ts.discount <= 1.0
        if ts.last():
            break


@pytest.mark.parametrize("domain, task", TASKS)
def test_two_resets_differ_and_same_seed_is_identical(domain, task):
    env = _env(domain, task, seed=3)
    a = env.reset().observation["position"].copy()
    b = env.reset().observation["position"].copy()
    assert not np.array_equal(a, b)

    def rollout(seed):
        e = _env(domain, task, seed=seed)
        e.reset()
        rng = np.random.default_rng(7)
        return np.array(
            [np.concatenate([*ts.observation.values(), [ts.reward]]) for ts in _steps(e, 50, rng)]
        )

    np.testing.assert_array_equal(rollout(11), rollout(11))
    assert not np.array_equal(rollout(11), rollout(12))


@pytest.mark.parametrize("domain, task", TASKS)
def test_flat_observation(domain, task):
    env = suite.load(
        domain,
        task,
        task_kwargs={"random": 0, **SHORT},
        environment_kwargs={"flat_observation": True},
    )
    ts = env.reset()
    assert set(ts.observation) == {"observations"}
    assert ts.observation["observations"].shape == (5,)
    policy = ControllerPolicy.for_env("lqr", env)
    policy.reset()
    assert policy(ts).shape == (1,)


@pytest.mark.parametrize("domain, task", TASKS)
def test_model_is_named_and_has_two_cameras(domain, task):
    import mujoco

    m = _env(domain, task).physics.model.ptr
    O = mujoco.mjtObj
    counts = {O.mjOBJ_BODY: m.nbody, O.mjOBJ_JOINT: m.njnt, O.mjOBJ_GEOM: m.ngeom}
    counts.update({O.mjOBJ_ACTUATOR: m.nu, O.mjOBJ_SENSOR: m.nsensor, O.mjOBJ_CAMERA: m.ncam})
    for kind, count in counts.items():
        for i in range(1 if kind == O.mjOBJ_BODY else 0, count):
            assert mujoco.mj_id2name(m, kind, i)
    assert m.ncam >= 2


def test_physics_accessors():
    env = _env("soft_tool", "runout_force", segments=4)
    ts = env.reset()
    ph = env.physics
    assert ph.deflection_angle() == pytest.approx(ts.observation["position"][1])
    assert ph.base_position() == pytest.approx(ts.observation["position"][0])
    assert ph.tip_position()[2] > 0.45
    assert ph.tissue_force() == pytest.approx(env.task.force(0.0), rel=0.05)
    assert ph.design_values() == (1.0, 0.1, pytest.approx(0.5))


def test_actions_are_normalised():
    env = _env("soft_tool", "linear_force")
    spec = env.action_spec()
    assert spec.shape == (1,) and spec.minimum == -1.0 and spec.maximum == 1.0
    # One bound per action, as dm_control's suite_test iterates them.
    assert spec.minimum.shape == (1,) and spec.maximum.shape == (1,)
    assert [float(v) for v in spec.minimum] == [-1.0]
    env.reset()
    env.step(np.array([0.5]))
    lay = env.physics.layout()
    assert env.physics.data.qfrc_actuator[lay.slider_v] == pytest.approx(5.0)  # gear 10


def test_collapse_terminates():
    env = suite.load("soft_tool", "linear_force", task_kwargs={"random": 0, "time_limit": 10.0})
    ts = env.reset()
    while not ts.last():
        ts = env.step(np.array([0.0]))  # no control: past the buckling load it folds over
    assert ts.discount == 0.0 and abs(env.physics.deflection_angle()) >= np.pi / 2


@pytest.mark.parametrize("domain, task", TASKS)
def test_mpc_beats_the_random_policy(domain, task):
    kw = {"time_limit": 5.0, "base": "free"}  # the paper's tool, which the MPC is designed for
    mpc, _ = evaluate(domain, task, "mpc", episodes=3, seed=5, task_kwargs=kw)
    rnd, _ = evaluate(domain, task, "random", episodes=3, seed=5, task_kwargs=kw)
    assert mpc["return"]["mean"] > 2.0 * rnd["return"]["mean"]
    assert len(mpc["per_episode"]) == 3 and "iae" in mpc["per_episode"][0]["metrics"]


def test_random_policy_is_seeded():
    a, b = RandomPolicy(4), RandomPolicy(4)
    assert np.array_equal(a(None), b(None))


def test_load_rejects_bad_names_and_arguments():
    with pytest.raises(ConfigError, match="unknown domain"):
        suite.load("cartpole", "balance")
    with pytest.raises(ConfigError, match="unknown task 'soft_tool/swingup'"):
        suite.load("soft_tool", "swingup")
    with pytest.raises(ConfigError, match="unknown task argument 'poles'"):
        suite.load("soft_tool", "linear_force", task_kwargs={"poles": 2})


def test_gymnasium_view_steps():
    import gymnasium
    from shimmy import DmControlCompatibilityV0

    env = DmControlCompatibilityV0(_env("soft_tool", "runout_force"))
    obs, info = env.reset(seed=0)
    assert isinstance(env.action_space, gymnasium.spaces.Box) and env.action_space.shape == (1,)
    assert env.observation_space.contains(obs)
    total = 0.0
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        total += reward
    assert 0.0 <= total <= 10.0


def test_reward_visualisation_colours_the_tool():
    # dm_control's convention: self / effector / target blend to their highlight with r^4.
    assert suite.NO_REWARD_VIZ == () and set(suite.REWARD_VIZ) == set(suite.ALL_TASKS)
    env = _env("soft_tool", "runout_force")
    env.task.visualize_reward = True
    env.reset()
    rgba = env.physics.named.model.mat_rgba
    r = float(np.clip(env.task.get_reward(env.physics), 0, 1))
    for name in ("self", "effector", "target"):
        want = r**4 * rgba[name + "_highlight"] + (1 - r**4) * rgba[name + "_default"]
        np.testing.assert_allclose(rgba[name], want)
    # Geoms show their material (a geom rgba other than the default would hide it).
    seg = env.physics.model.geom_matid[env.physics.model.name2id("segment_1_geom", "geom")]
    assert env.physics.model.id2name(seg, "material") == "self"
