import dataclasses

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import Scenario, get_scenario
from vaisdc_mj.sim.simulation import simulate
from vaisdc_mj.studies.analyses.envelope import envelope, largest


def _run(name, **kw):
    p = PaperPlant().params
    sc = dataclasses.replace(get_scenario("runout"), **kw)
    return simulate(PaperPlant(p), make_controller(name, PaperDesignModel(p), 0.02), sc)


def test_largest_bisects_a_threshold():
    x, note = largest(lambda v: v <= 1.234, 0.0, 4.0, iterations=20)
    assert x == pytest.approx(1.234, abs=1e-5) and note == ""
    assert largest(lambda v: True, 0.0, 4.0)[0] == 4.0
    assert largest(lambda v: False, 0.0, 4.0)[0] is None


def test_input_delay_shifts_the_applied_input():
    a = _run("lqr")
    b = _run("lqr", input_delay=1)
    assert b.u[0] == 0.0  # nothing commanded yet reaches the plant
    assert b.u[1] == a.u[0]  # the same first command, one period later


def test_sensor_noise_is_seeded_and_hurts():
    clean = compute_metrics(_run("mpc"))
    n1 = _run("mpc", sensor_noise=(0.0, 0.005, 0.0, 0.05), seed=3)
    n2 = _run("mpc", sensor_noise=(0.0, 0.005, 0.0, 0.05), seed=3)
    n3 = _run("mpc", sensor_noise=(0.0, 0.005, 0.0, 0.05), seed=4)
    np.testing.assert_array_equal(n1.u, n2.u)
    assert not np.array_equal(n1.u, n3.u)
    assert compute_metrics(n1)["iae"] > clean["iae"]


@pytest.mark.parametrize(
    "kw",
    [{"sensor_noise": (0.0, -1.0, 0.0, 0.0)}, {"input_delay": -1}, {"force_noise": float("nan")}],
)
def test_bad_noise_and_delay(kw):
    with pytest.raises(ConfigError):
        Scenario(**kw)


def test_envelope_survives_below_and_fails_above():
    env = envelope("pid", PaperPlant, iterations=6)
    a = env["slope"]["value"]
    assert a is not None and 0 < a < 4.0
    p = PaperPlant().params
    from vaisdc_mj.sim.scenarios import LinearForce

    def stable(slope):
        sc = Scenario(
            initial_state=(0.0, 0.1, 0.0, 0.0), duration=10.0, force=LinearForce(a=slope, b=1.0)
        )
        return compute_metrics(
            simulate(PaperPlant(p), make_controller("pid", PaperDesignModel(p), 0.02), sc)
        )["stable"]

    assert stable(a) and not stable(a + 4.0 / 2**6 + 1e-9)
    assert env["delay"]["value"] is not None and env["delay"]["value"] < 6


def test_the_range_grows_until_failure_or_the_stated_bound():
    from vaisdc_mj.studies.analyses.envelope import largest

    v, why = largest(lambda x: x <= 37.0, 0.0, 4.0, iterations=30, bound=(100.0, "a bound"))
    assert v == pytest.approx(37.0, abs=1e-6) and why == ""
    v, why = largest(lambda x: True, 0.0, 4.0, bound=(100.0, "the press"))
    assert v == 100.0 and "the press" in why and "lower bound" in why


def test_seeded_envelopes_give_a_median_and_an_interval():
    res = envelope("lqr", PaperPlant, iterations=3, seeds=3)
    for key in ("slope", "jump", "noise", "delay"):
        cell = res[key]
        assert len(cell["per_seed"]) == 3
        assert cell["value"] == pytest.approx(float(np.median(cell["per_seed"])))
        lo, hi = cell["ci95"]
        assert min(cell["per_seed"]) <= lo <= cell["value"] <= hi <= max(cell["per_seed"])
    assert envelope("lqr", PaperPlant, iterations=3, seeds=3) == res  # seeded


def test_batched_envelope_on_mujoco_equals_one_run_at_a_time():
    from vaisdc_mj.sim.plants import plant_settings
    from vaisdc_mj.studies.analyses.envelope import plant_envelopes

    settings = plant_settings("mujoco", {"segments": 1, "tissue": "ideal", "base": "free"})
    kw = {"iterations": 1, "seeds": 2, "constant_forces": (1.0, 3.0)}
    rounds = []
    _, batched = plant_envelopes(["lqr"], "mujoco", settings, progress=rounds.append, **kw)
    _, single = plant_envelopes(["lqr"], "mujoco", settings, batch=False, **kw)
    assert batched == single
    assert any(": 8 runs" in r for r in rounds)  # 4 columns x 2 seeds in one round
    assert all(v is not None for v in batched["lqr"]["slope"]["per_seed"])


def test_the_constant_force_scan_agrees_with_the_linearised_closed_loop():
    # Paper-designed LQR on the clamped N = 10 chain: its closed loop on the plant's own
    # linearisation is unstable at 1 N (radius 1.061) and stable at 4 N (0.993); the
    # scan's simulated runs must say the same.
    from vaisdc_mj.sim.plants import make_plant, plant_settings
    from vaisdc_mj.studies.analyses.envelope import constant_force_scan, stable_runs
    from vaisdc_mj.studies.designing.linearize import controller_gain, linearize_plant

    settings = plant_settings("mujoco", {"segments": 10})
    plant = make_plant("mujoco", settings)
    lqr = make_controller("lqr", plant.design_model, 0.02)
    radius = {}
    for f in (1.0, 4.0):
        lin = linearize_plant(plant, f)
        K = controller_gain(lqr, f)
        radius[f] = float(np.max(np.abs(np.linalg.eigvals(lin.A - lin.B @ K[None, :] @ lin.C))))
    assert radius[1.0] > 1.0 > radius[4.0]
    batched = constant_force_scan(
        ["lqr"], stable_runs(lambda: make_plant("mujoco", settings), None, settings), (1.0, 4.0)
    )
    assert batched["lqr"]["unstable"] == [1.0]
