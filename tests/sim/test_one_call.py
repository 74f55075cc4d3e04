"""One physics call per control period: the same numbers as stepping MuJoCo step by step.

`ChainRows.advance` lays the period's per-step inputs out and MuJoCo's rollout steps them
in one call. Checked here against the plain loop it replaced (the force written, then
``mj_step``, per physics step), on every rung; against a replay of a whole run in one
call; and for what the axial rung's wide face promises (contact wherever the base goes).
"""

import mujoco
import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.sim.plants.chain import rollout_inputs, set_tissue_force
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate


def _step_by_step(p, sc, inputs):
    # The reference: each period's force written before every mj_step, in Python.
    m, d, lay = p.model, p.data, p.layout
    h, nsub = m.opt.timestep, round(sc.dt / m.opt.timestep)
    p.reset(sc)
    for k, u in enumerate(inputs):
        d.ctrl[lay.motor] = u / lay.gear
        for j in range(nsub):
            i = k * nsub + j
            f, f_next = sc.force(i * h), sc.force((i + 1) * h)
            set_tissue_force(lay, d, float(f), float(f_next), h)
            mujoco.mj_step(m, d)
        if lay.ideal:
            d.xfrc_applied[lay.tip, 2] = 0.0
        d.time = (k + 1) * nsub * h
        mujoco.mj_forward(m, d)
    return d.qpos.copy(), d.qvel.copy(), d.sensordata.copy()


@pytest.mark.parametrize("tissue", ["axial", "fixed", "elastic", "ideal"])
def test_a_period_in_one_call_is_the_step_by_step_loop_bit_for_bit(tissue, chain):
    p = chain(tissue, segments=4)
    sc = get_scenario("runout")
    inputs = np.linspace(-2.0, 2.0, 40)
    p.reset(sc)
    for u in inputs:
        p.step(float(u))
    got = (p.data.qpos.copy(), p.data.qvel.copy(), p.data.sensordata.copy())
    want = _step_by_step(p, sc, inputs)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)


def test_a_force_the_caller_applies_is_held_over_the_period(chain):
    # MuJoCo's rollout resets the inputs it is not given; the plant hands them back.
    p = chain("fixed", segments=3)
    sc = get_scenario("linear")
    runs = []
    for push in (0.0, 0.05):
        p.reset(sc)
        p.data.xfrc_applied[p.layout.tip, 0] = push
        for _ in range(10):
            p.step(0.0)
        runs.append(p.data.qpos[p.layout.slider_q])
        assert p.data.xfrc_applied[p.layout.tip, 0] == push
    assert runs[0] != runs[1]


@pytest.mark.parametrize("tissue", ["axial", "ideal"])
def test_a_whole_run_replayed_in_one_call_ends_where_the_loop_did(tissue, chain):
    p = chain(tissue, segments=3)
    sc = get_scenario("linear")
    inputs = p.keep_inputs()
    simulate(p, make_controller("lqr", p.design_model, sc.dt), sc)
    p.keep_inputs(False)
    end = p.data.qpos.copy()
    assert len(inputs) == sc.n_steps
    p.reset(sc)
    rollout_inputs(p.model, p.data, p.snapshot(), np.concatenate([c[0] for c in inputs]))
    assert np.array_equal(p.data.qpos, end)


def test_the_axial_face_holds_the_tip_wherever_the_base_goes(chain):
    # The face is as wide as any run: a base 3 m from where the block started (beyond the
    # drawn block's 0.6 m half-width) still has the tip pressed with f along the axis.
    p = chain("axial", segments=3)
    m, d, lay = p.model, p.data, p.layout
    sc = get_scenario("linear")
    p.reset(sc)
    block = float(d.qpos[lay.track_q])
    d.qpos[lay.slider_q] += 3.0
    mujoco.mj_forward(m, d)
    for _ in range(50):  # 1 s at rest, straight
        st = p.step(0.0)
    assert st.contact
    assert st.f_measured == pytest.approx(st.f_true, rel=0.02)
    assert d.qpos[lay.track_q] == block  # the block itself never moved sideways
    shown = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tissue_block")
    assert m.geom_contype[shown] == 0 and m.geom_conaffinity[shown] == 0
    assert m.geom_group[lay.tissue_geom] == 3  # the wide face is not drawn
