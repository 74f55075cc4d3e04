import math

import numpy as np
import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.scenarios import (
    SCENARIOS,
    ImpulseTrainForce,
    LinearForce,
    RunoutForce,
    Scenario,
    SinusoidalForce,
    get_scenario,
    scenario_from_mapping,
)


def test_linear_force_is_a_t_plus_b():
    f = LinearForce(a=0.5, b=2.0)
    assert f(4.0) == 4.0
    np.testing.assert_allclose(f.values(np.array([0.0, 2.0])), [2.0, 3.0])


def test_runout_levels_and_breakpoints():
    f = RunoutForce(times=(0.0, 1.0, 2.5), levels=(1.0, 4.0, 2.0))
    assert [f(t) for t in (0.0, 0.99, 1.0, 2.4, 2.5, 9.0)] == [1.0, 1.0, 4.0, 4.0, 2.0, 2.0]
    np.testing.assert_array_equal(f.values(np.array([0.5, 1.5, 3.0])), [1.0, 4.0, 2.0])
    assert f.breakpoints(0.98, 1.02) == [1.0]
    assert f.breakpoints(1.0, 1.02) == []


def test_runout_from_seed_is_reproducible_and_seed_dependent():
    a = RunoutForce.from_seed(3, 10.0)
    b = RunoutForce.from_seed(3, 10.0)
    c = RunoutForce.from_seed(4, 10.0)
    assert a == b
    assert a != c
    assert all(0.5 <= v <= 5.0 for v in a.levels)
    assert a.times[0] == 0.0 and a.times[-1] < 10.0


def test_impulse_train_edges():
    f = ImpulseTrainForce(base=1.0, amplitude=2.0, period=1.0, width=0.1, start=0.5)
    assert f(0.4) == 1.0 and f(0.55) == 3.0 and f(0.65) == 1.0 and f(1.55) == 3.0
    assert f.breakpoints(0.0, 1.0) == pytest.approx([0.5, 0.6])


def test_sinusoid():
    f = SinusoidalForce(mean=2.0, amplitude=1.0, frequency=0.25)
    assert f(1.0) == pytest.approx(3.0)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_presets_validate_and_round_trip(name):
    sc = get_scenario(name)
    d = sc.to_dict()
    assert d["force"]["kind"] == sc.force.kind
    assert sc.n_steps == round(sc.duration / sc.dt)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.02}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"duration": 1.0, "dt": 0.3}, "multiple"),
        ({"initial_state": (0.0, float("nan"), 0.0, 0.0)}, "initial_state"),
        ({"initial_state": (0.0, 0.0, 0.0)}, "initial_state"),
        ({"initial_state": (0.0, 2.0, 0.0, 0.0)}, "theta_fail"),
    ],
)
def test_bad_scenarios(kwargs, word):
    with pytest.raises(ConfigError) as e:
        Scenario(**kwargs)
    assert word in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "make",
    [
        lambda: RunoutForce(times=(0.0, 1.0), levels=(1.0,)),
        lambda: RunoutForce(times=(0.5,), levels=(1.0,)),
        lambda: RunoutForce(times=(0.0, 2.0, 1.0), levels=(1.0, 2.0, 3.0)),
        lambda: SinusoidalForce(frequency=0.0),
        lambda: ImpulseTrainForce(width=2.0, period=1.0),
        lambda: LinearForce(a=math.inf),
    ],
)
def test_bad_forces(make):
    with pytest.raises(ConfigError):
        make()


def test_unknown_scenario_name():
    with pytest.raises(ConfigError, match="unknown scenario 'nope'; expected one of"):
        get_scenario("nope")


def test_scenario_from_mapping_overrides_and_rejects_unknown():
    sc = scenario_from_mapping(
        {"preset": "runout", "duration": 4.0, "force": {"levels": [1.0, 2.0], "times": [0.0, 1.0]}}
    )
    assert sc.duration == 4.0 and sc.force.levels == (1.0, 2.0)
    sc2 = scenario_from_mapping({"force": {"kind": "constant", "value": 3.0}})
    assert sc2.force(1.0) == 3.0
    with pytest.raises(ConfigError, match="unknown setting scenario.force.slope"):
        scenario_from_mapping({"force": {"slope": 1.0}})
    with pytest.raises(ConfigError, match="wrong type"):
        scenario_from_mapping({"duration": "long"})


def test_force_batch_equals_each_profiles_scalar_calls():
    """`ForceBatch` rows equal the profiles' own calls bit for bit: every kind, mixed in
    one batch, at random times and exactly at runout switching times and pulse edges."""
    from vaisdc_mj.sim.scenarios import ConstantForce, ForceBatch

    rng = np.random.default_rng(0)
    profiles = []
    for k in range(40):
        kind = k % 5
        if kind == 0:
            profiles.append(ConstantForce(float(rng.uniform(0, 5))))
        elif kind == 1:
            profiles.append(LinearForce(a=float(rng.normal()), b=float(rng.uniform(0, 3))))
        elif kind == 2:
            profiles.append(RunoutForce.from_seed(int(rng.integers(1 << 30)), 10.0))
        elif kind == 3:
            profiles.append(SinusoidalForce(frequency=float(rng.uniform(0.1, 2))))
        else:
            profiles.append(ImpulseTrainForce())
    fb = ForceBatch(profiles)
    for _ in range(20):
        ids = np.flatnonzero(rng.random(len(profiles)) < 0.7)
        t = rng.uniform(0.0, 10.0, (ids.size, 1)) + np.arange(10) * 0.002
        for j, i in enumerate(ids):  # some rows exactly on a jump
            p = profiles[i]
            if isinstance(p, RunoutForce) and len(p.times) > 1:
                t[j, 3] = p.times[1]
        got = fb(ids, t)
        want = np.array(
            [[profiles[i](float(tk)) for tk in row] for i, row in zip(ids, t, strict=True)]
        )
        assert np.array_equal(got, want)
