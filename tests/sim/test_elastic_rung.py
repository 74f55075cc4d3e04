"""The elastic tissue rung against contact mechanics and beam theory.

The tissue is anchored to the world and driven by displacement: a light pad the tip
indents, MuJoCo's contact fitted to Sneddon's sphere (Hertz at small indentation), a
series spring-damper to the anchor, Mindlin's springs sideways. Each check computes what
it compares with another way: Hertz's and Sneddon's laws, Mindlin's stiffness from E and
nu, Coulomb's slip load, the spring-held column's characteristic equation and the chain's
own discrete buckling problem, the energy of a free vibration.
"""

import math
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants import contact_law as law
from vaisdc_mj.sim.plants.chain import set_design_state, set_tissue_force
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings, model_dir
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario

E, NU, R = 5e4, 0.45, 0.008  # the MJCF's defaults: modulus (Pa), Poisson's ratio, tip (m)
E_STAR = law.effective_modulus(E, NU)


def _plant(**kw) -> MujocoPlant:
    return MujocoPlant(ChainSettings(tissue="elastic", **kw))


def _at_rest(p: MujocoPlant, f: float, th0: float = 0.0) -> None:
    m, d = p.model, p.data
    mujoco.mj_resetData(m, d)
    set_design_state(p.layout, m, d, (0.0, th0, 0.0, 0.0), f)


def _normal_row(d: mujoco.MjData) -> int:
    rows = np.flatnonzero(d.efc_type == mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC)
    assert rows.size, "no contact"
    return int(rows[0])


def test_the_fit_follows_sneddon_and_hertz_within_its_stated_error():
    # The arithmetic: Sneddon's sphere is Hertz's at small a/R; the fit's stated errors.
    a = np.array([1e-4, 1e-3]) * R
    delta, force = law.sneddon(a, E_STAR, R)
    assert np.allclose(force, law.hertz_force(delta, E_STAR, R), rtol=1e-6)
    # dF/d(delta) of Sneddon's law is 2 E* a, by central differences along a.
    a0, da = law.sneddon_radius(2.0, E_STAR, R), 1e-9
    (d1, f1), (d0, f0) = law.sneddon(a0 + da, E_STAR, R), law.sneddon(a0 - da, E_STAR, R)
    assert law.sneddon_stiffness(2.0, E_STAR, R) == pytest.approx((f1 - f0) / (d1 - d0), rel=1e-5)
    fit = law.fit_contact(E_STAR, R, 0.1, 5.0)
    assert fit.max_error < 0.05 and fit.hertz_error < 0.05


@pytest.mark.parametrize("f", [0.1, 0.3, 0.8, 1.6, 3.0, 5.0])
def test_the_static_indentation_is_the_laws_and_the_straight_tool_feels_f(f):
    # The straight tool at rest against the tissue anchored for f, left to settle for 1 s:
    # MuJoCo's contact force (the touch sensor) is f to 1%, and its penetration is
    # Sneddon's for that force within the fit's stated error, Hertz's too where Hertz holds.
    p = _plant()
    m, d, lay = p.model, p.data, p.layout
    _at_rest(p, f)
    for _ in range(500):
        set_tissue_force(lay, d, f, f, m.opt.timestep)
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    felt = float(d.sensordata[lay.touch])
    assert felt == pytest.approx(f, rel=0.01)
    pen = -float(d.efc_pos[_normal_row(d)])
    v = p.chain.values
    # MuJoCo's penetration against Sneddon's (and Hertz's) for the force it carries. The
    # fit's stated error is in force at equal indentation; the force grows faster than
    # the indentation (as delta^1.5 in Hertz), so the indentation's error is smaller.
    sneddon_pen = law.sneddon_indentation(felt, E_STAR, R)
    assert abs(pen / sneddon_pen - 1) <= v["elastic_fit_error"]
    if felt <= v["elastic_hertz_force_limit"]:
        hertz_pen = (felt / (4 / 3 * E_STAR * math.sqrt(R))) ** (2 / 3)
        assert abs(pen / hertz_pen - 1) <= v["elastic_hertz_error"]
    # ... and the force at MuJoCo's indentation by Sneddon's law, within 1.5x the error.
    assert abs(_sneddon_force(pen) / felt - 1) <= 1.5 * v["elastic_fit_error"]


def _sneddon_force(delta: float) -> float:
    a = brentq(lambda a: float(law.sneddon(a, E_STAR, R)[0]) - delta, 0.0, R * (1 - 1e-12))
    return float(law.sneddon(a, E_STAR, R)[1])


def test_the_contact_weight_is_the_same_when_the_tool_bends():
    # The solref is scaled by the contact's efc_diagA at the straight pose: at a bent one
    # it is the same, so the static law holds wherever the tip touches.
    p = _plant()
    m, d = p.model, p.data
    A = p.chain.values["elastic_contact_weight"]
    for th in (0.0, 0.05):
        _at_rest(p, 3.0, th)
        mujoco.mj_forward(m, d)
        assert float(d.efc_diagA[_normal_row(d)]) == pytest.approx(A, rel=1e-9)


def _push_sideways(p: MujocoPlant, f: float, lateral: float, T: float = 2.0):
    # The straight tool at rest on the tissue, its base held, pushed sideways at its tip by
    # a force ramped to `lateral` over 0.5 s, then held: (friction force, contact point's
    # displacement, pad's, the largest tangential-to-normal ratio).
    m, d, lay = p.model, p.data, p.layout
    _at_rest(p, f)
    h, cf = m.opt.timestep, np.zeros(6)
    for i in range(int(T / h)):
        d.xfrc_applied[lay.tip, 0] = lateral * min(1.0, i * h / 0.5)
        set_tissue_force(lay, d, f, f, h)
        mujoco.mj_step(m, d)
        d.qpos[lay.slider_q], d.qvel[lay.slider_v] = 0.0, 0.0
    mujoco.mj_forward(m, d)
    mujoco.mj_contactForce(m, d, 0, cf)
    phi = float(d.qpos[lay.hinge_q].sum())  # the tip sphere's rotation
    # The sphere's material point at the contact: its centre plus R phi (it rolls).
    point = float(d.geom_xpos[lay.tip_geom, 0]) + lay.tip_radius * phi
    return math.hypot(cf[1], cf[2]), point, float(d.qpos[lay.elastic.lateral[0]])


def test_the_lateral_stiffness_is_mindlins():
    # Pushed sideways below mu f, the stuck tip's contact point moves with the pad: the
    # tissue's lateral stiffness at the tip is Mindlin's 8 G* a at the operating force
    # (2 N), with G* = G / (2 - nu) and a Sneddon's contact radius, to 5%.
    p = _plant(tissue_friction=0.3)
    friction, point, pad = _push_sideways(p, 2.0, 0.2)
    a = law.sneddon_radius(2.0, E_STAR, R)
    g = E / (2 * (1 + NU))
    mindlin = 8 * g / (2 - NU) * a
    assert friction / point == pytest.approx(mindlin, rel=0.05)
    assert abs(point - pad) < 0.05 * abs(pad)  # stuck: no slip beyond 5% of the motion


@pytest.mark.parametrize("mu", [0.05, 0.3])
def test_the_tip_slips_at_mu_f(mu):
    # A lateral force ramped at the tip: the tip slips (its contact point moving faster
    # than 1 mm/s relative to the pad: the detector) when the friction force reaches mu
    # times the normal force, to 5%; before, it stays inside the cone.
    p = _plant(tissue_friction=mu)
    m, d, lay = p.model, p.data, p.layout
    f = 2.0
    _at_rest(p, f)
    h, cf, rate, ratio = m.opt.timestep, np.zeros(6), 0.1, 0.0
    pad = lay.elastic

    def point() -> float:
        phi = float(d.qpos[lay.hinge_q].sum())
        return float(d.geom_xpos[lay.tip_geom, 0]) + lay.tip_radius * phi - d.qpos[pad.lateral[0]]

    prev = point()
    for i in range(int((2.0 * mu * f / rate) / h)):
        d.xfrc_applied[lay.tip, 0] = rate * i * h
        set_tissue_force(lay, d, f, f, h)
        mujoco.mj_step(m, d)
        d.qpos[lay.slider_q], d.qvel[lay.slider_v] = 0.0, 0.0
        mujoco.mj_forward(m, d)
        now = point()
        mujoco.mj_contactForce(m, d, 0, cf)
        if abs(now - prev) / h > 1e-3:
            assert ratio == pytest.approx(mu, rel=0.05)
            return
        ratio = max(ratio, math.hypot(cf[1], cf[2]) / cf[0])
        assert ratio <= mu * (1 + 1e-3)
        prev = now
    raise AssertionError("the tip never slipped")


def _stiff_tissue(tmp: Path) -> str:
    # The buckling loads (about 8-20 N) lie above the default tissue's law (to 5 N): a
    # tissue of 200 kPa carries them within Sneddon's range, fitted to 0.1-25 N.
    folder = tmp / "stiff"
    shutil.copytree(model_dir(), folder)
    scene = (folder / "scene.xml").read_text()
    scene = scene.replace(
        'name="elastic_force_range" data="0.1 5"', 'name="elastic_force_range" data="0.1 25"'
    )
    scene = scene.replace('name="elastic_young" data="50000"', 'name="elastic_young" data="200000"')
    (folder / "scene.xml").write_text(scene)
    return str(folder)


def _chain_buckling(plant: MujocoPlant, k: float, radius: float) -> float:
    # The discrete chain's own held-base buckling load, computed apart from MuJoCo: hinge
    # springs, the load P along the axis at the tip sphere's centre, the pad's spring k at
    # the contact point, which the stuck sphere rolls on (x_pad = x_tip + R phi). The
    # smallest P that makes V = q'Kq/2 - P q'Gq/2 + k (c'q)^2/2 indefinite.
    lay = plant.layout
    T = np.tril(np.ones((lay.segments, lay.segments)))
    G = T.T @ np.diag(lay.lengths) @ T
    c = T.T @ (lay.lengths + radius * np.eye(lay.segments)[-1])
    K = np.diag(lay.stiffness) + k * np.outer(c, c)
    return float(np.min(scipy.linalg.eigvalsh(K, G)))


def _contact_arm(plant: MujocoPlant, k: float) -> float:
    # The stuck contact's lever arm above the sphere's centre: MuJoCo puts the contact (and
    # its friction) at the penetration's midpoint, R - r/2, r the fitted law's penetration
    # at the load, so the discrete value is found with its own load (a fixed point).
    pad, R = plant.layout.elastic, plant.layout.tip_radius
    arm = R
    for _ in range(4):
        f = _chain_buckling(plant, k, arm)
        r = float(np.interp(f, pad.table_f, pad.table_s)) - f / pad.k_s
        arm = R - r / 2
    return arm


#: A growth rate (1/s) that tells the buckling branch from the creep below it: a stuck tip
#: creeps at up to 0.01/s below the onset (MuJoCo holds it by its sliding speed), and the
#: linearisation's felt rate (0.1/s) lags the onset by 2% at the softest pad.
BUCKLING_RATE = 0.05


@pytest.mark.parametrize("k", [14.0, 120.0, 1000.0])
def test_the_held_base_buckles_as_the_spring_held_column(k, tmp_path):
    # k spans the pad's lateral stiffness for E = 1-100 kPa at the scenarios' forces
    # (a about R at 1 kPa, 0.7 R at 5 N and 100 kPa: 14-1000 N/m), held fixed while the
    # axial load rises, as the column's formula assumes. Three checks:
    # * the chain's own discrete value against the clamped column with a lateral tip
    #   spring, k L^3/EI = (aL)^3 / (aL - tan aL), for a fine chain and a point tip;
    # * MuJoCo's held-base onset (the linearisation, growing faster than BUCKLING_RATE)
    #   against the N = 10 chain's discrete value, its spring held by the stuck sphere at
    #   MuJoCo's contact point (the penetration's midpoint), to 1% (measured -0.44% to
    #   +0.54%; at the felt rate 0.1/s, -0.12% to +2.05%);
    # * the limits: the free column (2.47 N) below, the pinned one (20.19 N) above.
    from vaisdc_mj.studies.designing.linearize import buckling_onset

    EI, L = 0.25, 0.5
    column = law.spring_held_buckling(EI, L, k)
    fine = MujocoPlant(ChainSettings(tissue="ideal", segments=40))
    assert _chain_buckling(fine, k, 0.0) == pytest.approx(column, rel=2e-3)
    assert math.pi**2 * EI / (4 * L**2) < column < 2.046 * math.pi**2 * EI / L**2

    p = _plant(segments=10, tissue_friction=1.0, model_dir=_stiff_tissue(tmp_path))
    m = p.model
    for j in range(m.njnt):  # the pad's lateral springs set to k
        if m.jnt_qposadr[j] in p.layout.elastic.lateral:
            m.jnt_stiffness[j] = k
    onset = buckling_onset(p, 0.5, 25.0, held=True, rate=BUCKLING_RATE)
    assert onset == pytest.approx(_chain_buckling(p, k, _contact_arm(p, k)), rel=0.01)


def test_no_energy_gain_in_free_vibration_without_damping(undamped, energy_gains):
    # Every damper off (the hinges', the tissue's series damper, the pad's), no friction,
    # the tissue anchored for 1 N, the tool released bent: the mechanical energy (kinetic
    # plus the joints' springs plus the contact's, less the press's work) never grows by
    # more than 0.5% of what the vibration carries.
    p = undamped("elastic", tissue_relaxation_time=0.0)
    m, d, lay = p.model, p.data, p.layout
    f = 1.0
    _at_rest(p, f, 0.02)
    push = float(lay.elastic.k_s * lay.elastic.anchor(f))  # the press's constant force
    r = np.linspace(0.0, 0.02, 20001)
    work = np.concatenate(
        [
            [0.0],
            np.cumsum(
                np.diff(r)
                * 0.5
                * (lay.elastic.contact_force(r[1:]) + lay.elastic.contact_force(r[:-1]))
            ),
        ]
    )

    def tissue_energy() -> float:
        face = float(d.geom_xpos[lay.tissue_geom, 2]) - lay.tissue_half[1]
        pen = max(0.0, float(d.geom_xpos[lay.tip_geom, 2]) + lay.tip_radius - face)
        return float(np.interp(pen, r, work)) + push * float(d.qpos[lay.tissue_q])

    h = m.opt.timestep
    gains, scale = energy_gains(p, tissue_energy, lambda: set_tissue_force(lay, d, f, f, h))
    assert max(gains) < 5e-3 * scale


def test_bad_elastic_settings_are_one_line_errors():
    for kw, what in (
        ({"tissue_young": 0.0}, "tissue_young"),
        ({"tissue_young": -5.0}, "tissue_young"),
        ({"tissue_poisson": 0.5}, "tissue_poisson"),
        ({"tissue_poisson": 0.0}, "tissue_poisson"),
        ({"tissue_poisson": 0.7}, "tissue_poisson"),
        ({"tissue_friction": -0.1}, "tissue_friction"),
        ({"tissue_radius": 0.0}, "tissue_radius"),
        ({"tissue_relaxation_time": -1.0}, "tissue_relaxation_time"),
    ):
        with pytest.raises(ConfigError, match=what) as e:
            ChainSettings(tissue="elastic", **kw)
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="only the elastic rung"):
        ChainSettings(tissue="fixed", tissue_young=1e4)
    # A soft tissue cannot carry the rung's forces on an 8 mm tip within Sneddon's law.
    with pytest.raises(ConfigError, match="tissue_young=1000.0") as e:
        _plant(tissue_young=1e3)
    assert "0.9 R at 0.142 N" in str(e.value)
    # A force beyond the law's range is refused before anything runs.
    p = _plant(segments=2)
    sc = Scenario(name="hard", force=ConstantForce(value=6.0))
    with pytest.raises(ConfigError, match="tissue force 6.0 N .* elastic") as e:
        p.reset(sc)
    assert "\n" not in str(e.value)


def test_a_bent_tool_feels_less_than_the_straight_one():
    # Displacement-driven: the anchor is where the straight tool at rest feels f; a tool
    # bent (its tip nearer the base) feels less, and a tissue anchored for 0 N none.
    p = _plant()
    d, lay = p.data, p.layout
    felt = []
    for th in (0.0, 0.02, 0.05):
        _at_rest(p, 3.0, th)
        felt.append(float(d.sensordata[lay.touch]))
    assert felt[0] == pytest.approx(3.0, rel=1e-3)
    assert felt[0] > felt[1] > felt[2] > 0
    _at_rest(p, 0.0)
    assert float(d.sensordata[lay.touch]) == 0.0


@pytest.mark.parametrize("tissue", ["axial", "fixed", "elastic", "ideal"])
def test_export_model_writes_a_scene_plain_mujoco_loads(tissue, tmp_path, capsys):
    # The compiled scene as one MJCF file: plain MuJoCo loads it from its path into the
    # same model, value for value (stiffness, damping, masses, solref, solimp, numerics).
    from vaisdc_mj.cli import main
    from vaisdc_mj.sim.plants.mujoco_model import build_model

    out = tmp_path / "scene" / f"{tissue}.xml"
    assert main(["export-model", "--tissue", tissue, "--segments", "4", "--out", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    ref = build_model(ChainSettings(tissue=tissue, segments=4)).model
    for field in ("geom_solref", "geom_solimp", "jnt_stiffness", "dof_damping", "body_mass"):
        assert np.array_equal(getattr(m, field), getattr(ref, field)), field
    assert np.array_equal(m.numeric_data, ref.numeric_data)
    assert (m.nq, m.nu, m.nsensor) == (ref.nq, ref.nu, ref.nsensor)


def test_export_model_refuses_bad_input_before_writing(tmp_path, capsys):
    from vaisdc_mj.cli import main

    for args in (
        ["--tissue", "elastic", "--out", str(tmp_path / "a.txt")],
        ["--tissue", "jelly", "--out", str(tmp_path / "b.xml")],
        ["--tissue", "elastic", "--tissue-young", "-1", "--out", str(tmp_path / "c.xml")],
    ):
        assert main(["export-model", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "error" in err
    assert list(tmp_path.iterdir()) == []


def test_respiration_moves_the_tissue_only_on_the_elastic_rung():
    # The tissue moving towards a straight tool by A sin(w t): in steady state the felt
    # force swings by A |k(w)| about the preload, k(w) the contact's stiffness at the
    # preload (2 E* a) in series with the standard linear solid's k_s + i w c (linear
    # theory, to 10%: the contact's stiffness changes over the swing). The force-driven
    # rungs refuse the scenario in one line.
    from vaisdc_mj.sim.plants.paper import PaperPlant
    from vaisdc_mj.sim.scenarios import RespirationForce

    sc = Scenario(
        name="breathing",
        force=RespirationForce(value=2.0, amplitude=1e-3, rate=0.25),
        initial_state=(0.0, 0.0, 0.0, 0.0),
        duration=12.0,
    )
    p = _plant(segments=4)
    p.reset(sc)
    felt = np.array([p.step(0.0).f_measured for _ in range(sc.n_steps)])
    late = felt[-200:]  # the last two breaths
    swing = 0.5 * (late.max() - late.min())
    k_contact = law.sneddon_stiffness(2.0, E_STAR, R)
    pad = p.layout.elastic
    w = 2 * math.pi * 0.25
    k = 1.0 / (1.0 / k_contact + 1.0 / (pad.k_s + 1j * w * pad.c))
    assert swing == pytest.approx(1e-3 * abs(k), rel=0.10)
    with pytest.raises(ConfigError, match="moves the tissue") as e:
        _plant_axial().check_scenario(sc)
    assert "\n" not in str(e.value)
    # The paper plant (the paper's exogenous force) runs it as its preload: the reference.
    paper = PaperPlant()
    paper.check_scenario(sc)
    paper.reset(sc)
    assert paper.step(0.0).f_measured == 2.0


def _plant_axial() -> MujocoPlant:
    return MujocoPlant(ChainSettings(tissue="axial", segments=2))


def test_gap_close_writes_identified_rows_on_the_elastic_rung(tmp_path, capsys):
    # The closure across rungs (short runs, a 2-segment chain): each rung's variant is
    # identified and the LQR redesigned on it; the table names the rung and the felt force.
    import json

    from vaisdc_mj.cli import main

    out = tmp_path / "gap"
    args = ["gap", "--close", "--tissue", "axial,elastic", "--segments", "2"]
    args += ["--controllers", "lqr", "--duration", "3", "--out", str(out)]
    assert main(args) == 0
    rows = json.loads((out / "gap.json").read_text())
    seen = {(r["variant"]["tissue"], r["design"]) for r in rows}
    assert {("axial", "identified"), ("elastic", "identified")} <= seen
    elastic = [r for r in rows if r["variant"]["tissue"] == "elastic"]
    assert all(r["felt_force_rms_error"] is not None for r in elastic)
    assert "| elastic | identified |" in (out / "gap.md").read_text()


def test_the_anchor_is_never_clipped():
    # A force step is an anchor step over one physics step: its damper force runs to kN on
    # the runout's jumps. The press has no range, so the force MuJoCo applies is the one
    # commanded at every step (with the scene's 0-1000 N range it was clipped).
    from vaisdc_mj.sim.scenarios import get_scenario

    p = _plant(segments=2)
    m, d, lay = p.model, p.data, p.layout
    sc = get_scenario("runout")
    p.reset(sc)
    h, worst = m.opt.timestep, 0.0
    n = round(sc.duration / h)
    t = np.arange(0, n + 1) * h
    push = lay.elastic.press(sc.force.values(t)[None, :], h)[0]
    assert push.max() > 1000.0 and push.min() < 0.0  # (what a 0-1000 N range would clip)
    for j in range(n):
        d.ctrl[lay.press] = push[j] / -lay.press_gear
        mujoco.mj_step(m, d)
        worst = max(worst, abs(float(d.actuator_force[lay.press]) - push[j] * -lay.press_gear))
    assert worst < 1e-9 * max(1.0, float(np.abs(push).max()))
