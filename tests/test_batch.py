"""The batched closed loop gives the one-at-a-time loop's results, bit for bit."""

import json

import numpy as np
import pytest

from controllers import make_controller
from vaisdc_mj.batch import simulate_batch
from vaisdc_mj.errors import ConfigError
from vaisdc_mj.metrics import compute_metrics
from vaisdc_mj.plants import make_plant, plant_settings
from vaisdc_mj.scenarios import LinearForce, RunoutForce, Scenario, SinusoidalForce
from vaisdc_mj.simulation import simulate


def _scenarios():
    return [
        Scenario(name="a", force=RunoutForce.from_seed(3, 1.0), initial_state=(0, 0.1, 0, 0), duration=1.0),
        Scenario(name="b", force=LinearForce(a=0.5, b=1.0), initial_state=(0.01, -0.05, 0, 0), duration=1.0),
        Scenario(name="c", force=SinusoidalForce(mean=2.5, amplitude=1.0, frequency=0.7), initial_state=(0, 0.2, 0, 0),
                 duration=1.0, sensor_noise=(0.0, 0.002, 0.0, 0.02), seed=4, input_delay=1),
    ]  # fmt: skip


@pytest.mark.parametrize("name", ["lqr", "mpc", "pid"])
@pytest.mark.parametrize("segments", [1, 5])
def test_batched_equals_one_at_a_time(name, segments):
    settings = plant_settings("mujoco", {"segments": segments})
    plant = make_plant("mujoco", settings)
    scs = _scenarios()
    single = [simulate(plant, make_controller(name, plant.design_params, 0.02), sc) for sc in scs]
    for nthread in (1, 2):
        ctrls = [make_controller(name, plant.design_params, 0.02) for _ in scs]
        batch = simulate_batch(settings, ctrls, scs, nthread=nthread)
        for a, b in zip(single, batch, strict=True):
            for key in ("t", "z", "f", "f_measured", "u", "u_command", "contact"):
                np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
            ma, mb = compute_metrics(a), compute_metrics(b)
            assert json.dumps(ma, sort_keys=True) == json.dumps(mb, sort_keys=True)


def test_a_batch_refuses_shared_controllers_and_mixed_periods():
    settings = plant_settings("mujoco", {"segments": 1})
    c = make_controller("lqr", make_plant("mujoco", settings).design_params, 0.02)
    with pytest.raises(ConfigError, match="own controller"):
        simulate_batch(settings, [c, c], _scenarios()[:2])
    sc = _scenarios()[0]
    other = Scenario(force=sc.force, initial_state=sc.initial_state, duration=1.0, dt=0.01)
    with pytest.raises(ConfigError, match="control periods"):
        simulate_batch(settings, [c, make_controller("lqr", c.design, 0.01)], [sc, other])
