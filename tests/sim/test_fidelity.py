"""The MuJoCo plant's physics checked against physics computed another way (issue: the gap)."""

import copy
import math

import mujoco
import numpy as np
import pytest
from scipy.optimize import curve_fit

from vaisdc_mj.controllers.base import ControlInfo, Controller
from vaisdc_mj.sim import suite
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import make_plant, plant_settings
from vaisdc_mj.sim.scenarios import ConstantForce, RunoutForce, Scenario
from vaisdc_mj.sim.simulation import simulate


class Constant(Controller):
    def __init__(self, u: float) -> None:
        self.u = u

    def reset(self):
        pass

    def __call__(self, obs):
        return self.u, ControlInfo()


def _plant(**kw):
    return make_plant("mujoco", plant_settings("mujoco", kw))


@pytest.mark.parametrize("segments", [1, 10])
def test_static_penetration_per_newton_is_the_stated_stiffness(segments):
    plant = _plant(segments=segments)
    d, lay = plant.data, plant.layout
    K = lay.tissue_stiffness
    for F in (1.0, 3.0):
        plant.reset(Scenario(force=ConstantForce(F), initial_state=(0, 0, 0, 0), duration=0.2))
        for _ in range(10):
            plant.step(0.0)  # the straight tool stands (below buckling): the press settles
        pen = -float(d.qpos[lay.tissue_q])  # the face touches the straight tip at q = 0
        assert pen == pytest.approx(F / K, rel=0.02)
        assert d.sensordata[lay.touch] == pytest.approx(F, rel=0.02)


def test_tissue_mode_frequency_and_damping_ratio_from_free_vibration():
    """A light tissue damper, a kick, a damped-sinusoid fit: omega and zeta of K, B, m_t."""
    B = 1.0
    plant = _plant(segments=5, tissue_damping=B, timestep=0.0005)
    m, d, lay = plant.model, plant.data, plant.layout
    K = lay.tissue_stiffness
    m_t = float(m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tissue")])
    F = 2.0
    plant.reset(Scenario(force=ConstantForce(F), initial_state=(0, 0, 0, 0), duration=0.2))
    d.qvel[lay.tissue_v] = -0.02  # a kick into the tip
    t, q = [], []
    for _ in range(1200):
        d.ctrl[lay.press] = F
        mujoco.mj_step(m, d)
        t.append(d.time)
        q.append(d.qpos[lay.tissue_q] + F / K)
    t, q = np.array(t) - t[0], np.array(q)

    def model(t, a, zw, wd, ph):
        return a * np.exp(-zw * t) * np.cos(wd * t + ph)

    w0 = math.sqrt(K / m_t)
    (a, zw, wd, ph), _ = curve_fit(model, t, q, p0=(1e-4, 5.0, w0, 0.0))
    wn = math.hypot(zw, wd)
    assert wn == pytest.approx(w0, rel=0.02)
    assert zw / wn == pytest.approx(B / (2 * math.sqrt(K * m_t)), rel=0.02)
    assert plant.describe()["chain"]["values"]["tissue_mode_frequency"] == pytest.approx(w0)


def test_the_touch_force_is_that_of_the_current_state():
    plant = _plant(segments=3)
    m, d, lay = plant.model, plant.data, plant.layout
    sc = Scenario(
        force=RunoutForce(times=(0.0, 0.1), levels=(1.0, 3.0)),
        initial_state=(0, 0.05, 0, 0),
        duration=0.4,
    )
    plant.reset(sc)
    for _ in range(8):
        s = plant.step(0.5)
        fresh = copy.copy(d)
        mujoco.mj_forward(m, fresh)
        assert s.f_measured == fresh.sensordata[lay.touch]


def test_contact_is_kept_by_a_stable_run_and_lost_only_by_the_tools_motion():
    free = _plant(segments=10, base="free")
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim.scenarios import get_scenario

    sc = get_scenario("runout")
    m = compute_metrics(simulate(free, make_controller("lqr", free.design_model, sc.dt), sc))
    assert m["stable"] and m["contact_kept"] and m["contact_fraction"] == 1.0
    assert m["contact_lost_at"] is None
    # Pushed over by a constant +10 N the tool folds, and the pressed tissue follows the tip
    # down: a tool lying flat still touches it (the block is wider than the tool).
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0, 0.05, 0, 0), duration=1.0)
    tr = simulate(free, Constant(10.0), sc)
    assert np.max(np.abs(tr.z[:, 1])) > np.pi / 2 and compute_metrics(tr)["contact_kept"]
    # When the press lets go, the tissue springs off the tip: contact lost, and when.
    sc = Scenario(
        force=RunoutForce(times=(0.0, 0.5), levels=(2.0, 0.0)),
        initial_state=(0, 0.0, 0, 0),
        duration=1.0,
    )
    m = compute_metrics(simulate(free, Constant(0.0), sc))
    assert m["contact_kept"] is False and 0.5 < m["contact_lost_at"] < 0.6
    assert m["contact_fraction"] == pytest.approx(m["contact_lost_at"] / 1.0, abs=0.03)
    assert (
        compute_metrics(simulate(_plant(tissue="ideal"), Constant(0.0), sc))["contact_kept"] is None
    )


def test_a_suite_episode_ends_when_contact_is_lost():
    env = suite.load(
        "soft_tool", "linear_force", task_kwargs={"random": 1, "time_limit": 5.0, "base": "free"}
    )
    ts = env.reset()
    while not ts.last():
        ts = env.step(np.array([-1.0]))
    assert ts.discount == 0.0
    assert env.physics.in_contact() is False or abs(env.physics.deflection_angle()) >= np.pi / 2
