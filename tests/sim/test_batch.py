"""The batched closed loop gives the one-at-a-time loop's results, bit for bit."""

import json

import mujoco
import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.batch import simulate_batch
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import make_plant, plant_settings
from vaisdc_mj.sim.scenarios import (
    ConstantForce,
    ForceBatch,
    LinearForce,
    RunoutForce,
    Scenario,
    SinusoidalForce,
)
from vaisdc_mj.sim.simulation import simulate


def _scenarios():
    return [
        Scenario(
            name="a",
            force=RunoutForce.from_seed(3, 1.0),
            initial_state=(0, 0.1, 0, 0),
            duration=1.0,
        ),
        Scenario(
            name="b",
            force=LinearForce(a=0.5, b=1.0),
            initial_state=(0.01, -0.05, 0, 0),
            duration=1.0,
        ),
        Scenario(
            name="c",
            force=SinusoidalForce(mean=2.5, amplitude=1.0, frequency=0.7),
            initial_state=(0, 0.2, 0, 0),
            duration=1.0,
            sensor_noise=(0.0, 0.002, 0.0, 0.02),
            seed=4,
            input_delay=1,
        ),
    ]


@pytest.mark.parametrize("name", ["lqr", "mpc", "pid"])
@pytest.mark.parametrize("segments", [1, 5])
def test_batched_equals_one_at_a_time(name, segments):
    settings = plant_settings("mujoco", {"segments": segments})
    plant = make_plant("mujoco", settings)
    scs = _scenarios()
    single = [simulate(plant, make_controller(name, plant.design_model, 0.02), sc) for sc in scs]
    for nthread in (1, 2):
        ctrls = [make_controller(name, plant.design_model, 0.02) for _ in scs]
        batch = simulate_batch(settings, ctrls, scs, nthread=nthread)
        for a, b in zip(single, batch, strict=True):
            for key in ("t", "z", "f", "f_measured", "f_felt", "u", "u_command", "contact"):
                np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
            ma, mb = compute_metrics(a), compute_metrics(b)
            assert json.dumps(ma, sort_keys=True) == json.dumps(mb, sort_keys=True)


def test_a_batch_refuses_shared_controllers_and_mixed_periods():
    settings = plant_settings("mujoco", {"segments": 1})
    c = make_controller("lqr", make_plant("mujoco", settings).design_model, 0.02)
    with pytest.raises(ConfigError, match="own controller"):
        simulate_batch(settings, [c, c], _scenarios()[:2])
    sc = _scenarios()[0]
    other = Scenario(force=sc.force, initial_state=sc.initial_state, duration=1.0, dt=0.01)
    with pytest.raises(ConfigError, match="control periods"):
        simulate_batch(settings, [c, make_controller("lqr", c.design, 0.01)], [sc, other])


def test_batched_runs_that_blow_up_end_as_one_at_a_time():
    # Forces far beyond what the free-base chain survives: MuJoCo's warnings (a huge qpos or
    # qacc, the data reset) end these runs; the batch must end them at the same period, alike.
    # Each case blows up robustly: the same warning ending when theta0 moves by 1e-9 rad.
    # (A ramp of 2 N/s over 8 s, once here, was chaotic: 1e-12 rad in theta0 turned its
    # BADQACC at 7.84 s into a completed run, BADQPOS at 8 s or |state| > 1e6 at 7.56 s, so
    # MuJoCo 4.1's rounding decided whether a warning ended it.)
    # The ideal force (no press to bound it) at kilonewtons: BADQACC at 0.34, 0.08 and
    # 1.02 s, the same with theta0 moved by 1e-9 rad (implicitfast holds far smaller
    # forces: the chain falls and its damping keeps it bounded).
    settings = plant_settings("mujoco", {"segments": 5, "base": "free", "tissue": "ideal"})
    plant = make_plant("mujoco", settings)
    base = Scenario(initial_state=(0.0, 0.1, 0.0, 0.0), duration=3.0)
    scs = [
        Scenario(initial_state=base.initial_state, duration=3.0, force=LinearForce(a=a, b=1.0))
        for a in (1e3, 3e3)
    ]
    scs.append(
        Scenario(
            initial_state=base.initial_state,
            duration=3.0,
            force=RunoutForce(times=(0.0, 1.0), levels=(1.0, 1e4)),
        )
    )
    single = [simulate(plant, make_controller("lqr", plant.design_model, 0.02), sc) for sc in scs]
    assert all("MuJoCo warning" in tr.termination for tr in single)
    ctrls = [make_controller("lqr", plant.design_model, 0.02) for _ in scs]
    for a, b in zip(single, simulate_batch(settings, ctrls, scs), strict=True):
        assert a.termination == b.termination
        np.testing.assert_array_equal(a.z, b.z)
        np.testing.assert_array_equal(a.u, b.u)


@pytest.mark.parametrize("field", ["qpos", "qvel"])
def test_a_state_huge_at_a_periods_end_is_a_warning_alone_and_in_a_batch(field):
    # The check at a period's end (a state that turned huge in the period's last physics
    # step, which no mj_step of that period checks): set by hand, so no chaos decides it.
    from vaisdc_mj.sim.batch import ChainBatch
    from vaisdc_mj.sim.plants.chain import OneChain

    plant = make_plant("mujoco", plant_settings("mujoco", {"segments": 3}))
    plant.reset(Scenario(initial_state=(0.0, 0.1, 0.0, 0.0), duration=1.0))
    m, d, lay = plant.model, plant.data, plant.layout
    getattr(d, field)[lay.slider_q if field == "qpos" else lay.slider_v] = 1e11
    batch = ChainBatch(m, lay, 1, 1)
    batch.load(0, d)
    before = d.warning.number.copy()
    forces = ForceBatch([ConstantForce(1.0)])
    OneChain(m, d, lay).advance(np.array([0]), forces, 0)  # no physics step: the end checks only
    kind = "mjWARN_BADQPOS" if field == "qpos" else "mjWARN_BADQVEL"
    new = np.flatnonzero(d.warning.number != before)
    assert [mujoco.mjtWarning(int(k)).name for k in new] == [kind]
    batch.advance(np.array([0]), forces, 0)
    assert batch.failures(np.array([0])) == {0: f"MuJoCo warning {kind}"}


def test_a_batch_whose_runs_all_fail_in_one_period_ends_them_all():
    # Two copies of a run that blows up: both fail in the same period, so the loop's
    # record of that period has no episode left; each still ends as it does alone.
    settings = plant_settings("mujoco", {"segments": 5, "base": "free", "tissue": "ideal"})
    plant = make_plant("mujoco", settings)
    sc = Scenario(initial_state=(0.0, 0.1, 0.0, 0.0), duration=3.0, force=LinearForce(a=3e3, b=1.0))
    alone = simulate(plant, make_controller("lqr", plant.design_model, 0.02), sc)
    assert "MuJoCo warning" in alone.termination
    ctrls = [make_controller("lqr", plant.design_model, 0.02) for _ in range(2)]
    for tr in simulate_batch(settings, ctrls, [sc, sc]):
        assert tr.termination == alone.termination
        np.testing.assert_array_equal(tr.z, alone.z)
