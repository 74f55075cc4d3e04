"""The scenario door, called directly: presets, run-time additions, what a factory returns."""

import dataclasses

import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.presets import SCENARIOS, register_scenario
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario, get_scenario


def test_every_preset_builds_its_named_scenario():
    for name in ("linear", "runout", "constant", "sinusoidal", "impulse", "respiration"):
        assert name in SCENARIOS
        sc = get_scenario(name)
        assert isinstance(sc, Scenario) and sc.name == name and sc.n_steps > 0
    assert get_scenario("respiration").force.moves_tissue
    assert not any(get_scenario(n).force.moves_tissue for n in ("linear", "runout"))


def test_a_scenario_added_at_run_time_is_a_preset(monkeypatch):
    monkeypatch.setattr(SCENARIOS, "_entries", dict(SCENARIOS._entries))  # (left as it was)
    steady = Scenario(name="", force=ConstantForce(1.5), duration=1.0)
    register_scenario("steady-test", steady)
    got = get_scenario("steady-test")
    assert got.name == "steady-test" and got.force(0.3) == 1.5  # (named after its entry)
    register_scenario("factory-test", lambda: dataclasses.replace(steady, name="f"))
    assert get_scenario("factory-test").name == "f"
    with pytest.raises(ConfigError, match="already registered"):
        register_scenario("steady-test", steady)


def test_what_a_preset_cannot_be_is_one_line(monkeypatch):
    monkeypatch.setattr(SCENARIOS, "_entries", dict(SCENARIOS._entries))
    with pytest.raises(ConfigError, match="expected a Scenario or a zero-argument factory"):
        register_scenario("bad-test", 42)
    register_scenario("wrong-test", lambda: "not a scenario")
    with pytest.raises(ConfigError, match="its factory returned a str; expected a Scenario"):
        get_scenario("wrong-test")
    with pytest.raises(ConfigError, match="unknown scenario 'nope'") as e:
        get_scenario("nope")
    assert "\n" not in str(e.value)
