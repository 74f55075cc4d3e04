import dataclasses
import math

import mujoco
import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import ControlInfo, Controller
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import PaperPlant, PaperPlantSettings
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings, build_model
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario, get_scenario
from vaisdc_mj.sim.simulation import simulate

# The model check runs RK4 (fourth order: the equations, not the integrator, are compared);
# the default implicitfast is held to first-order convergence below.
PAPER_LIKE = ChainSettings(
    segments=1, tissue="ideal", base="free", tool_mass=1e-7, integrator="RK4"
)


class Sequence(Controller):
    """Replays a fixed input sequence (open loop)."""

    def __init__(self, u):
        self.u = u

    def reset(self):
        self.k = 0

    def __call__(self, obs):
        self.k += 1
        return float(self.u[self.k - 1]), ControlInfo()


def _paper_substep(plant: MujocoPlant):
    n = round(0.02 / plant.model.opt.timestep)
    return PaperPlant(
        plant.design_params,
        PaperPlantSettings(force_sampling="substep", substeps=n, rtol=1e-11, atol=1e-12),
    )


def test_design_values_come_from_the_compiled_model():
    pl = MujocoPlant(PAPER_LIKE)
    p = pl.design_params
    assert (p.M, p.m) == (1.0, 0.1)
    assert p.l == pytest.approx(0.5, abs=1e-12)


def test_n1_ideal_matches_paper_plant_open_loop():
    mj = MujocoPlant(PAPER_LIKE)
    sc = Scenario(
        force=get_scenario("linear").force, initial_state=(0.0, 0.05, 0.0, 0.0), duration=2.0
    )
    u = 2.0 * np.sin(np.arange(sc.n_steps) * 0.3) * np.exp(-np.arange(sc.n_steps) / 80.0)
    a = simulate(mj, Sequence(u), sc)
    b = simulate(_paper_substep(mj), Sequence(u), sc)
    assert np.max(np.abs(a.z[:, 1])) > 0.5  # it really falls: a demanding comparison
    assert np.max(np.abs(a.z[:, 1] - b.z[:, 1])) < 1e-3


def test_the_default_integrator_converges_to_the_paper_model_at_first_order():
    # implicitfast (semi-implicit Euler) at the template's 2 ms and at 1 ms against the ODE:
    # the error halves with the step, and is small at 2 ms on a fall to several radians.
    sc = Scenario(
        force=get_scenario("linear").force, initial_state=(0.0, 0.05, 0.0, 0.0), duration=2.0
    )
    u = 2.0 * np.sin(np.arange(sc.n_steps) * 0.3) * np.exp(-np.arange(sc.n_steps) / 80.0)
    errors = []
    for dt in (0.002, 0.001):
        settings = dataclasses.replace(PAPER_LIKE, integrator=None, timestep=dt)
        mj = MujocoPlant(settings)
        assert mj.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        a = simulate(mj, Sequence(u), sc)
        b = simulate(_paper_substep(mj), Sequence(u), sc)
        errors.append(np.max(np.abs(a.z[:, 1] - b.z[:, 1])))
    assert errors[0] < 0.02 * np.max(np.abs(b.z[:, 1]))
    assert 1.7 < errors[0] / errors[1] < 2.3


@pytest.mark.parametrize("scenario", ["linear", "runout"])
def test_n1_ideal_matches_paper_plant_closed_loop(scenario):
    mj = MujocoPlant(PAPER_LIKE)
    sc = get_scenario(scenario)
    sc = Scenario(force=sc.force, initial_state=sc.initial_state, duration=2.0)
    a = simulate(mj, make_controller("lqr", mj.design_model, sc.dt), sc)
    b = simulate(_paper_substep(mj), make_controller("lqr", mj.design_model, sc.dt), sc)
    assert np.max(np.abs(a.z[:, 1] - b.z[:, 1])) < 1e-3


@pytest.mark.parametrize("segments", [1, 2, 5, 10, 20])
@pytest.mark.parametrize("tissue", ["contact", "ideal"])
def test_scene_steps_without_warnings(segments, tissue):
    chain = build_model(ChainSettings(segments=segments, tissue=tissue))
    m = chain.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(segments)
    if tissue == "contact":
        d.ctrl[1] = 2.0
    for _ in range(round(2.0 / m.opt.timestep)):
        d.ctrl[0] = rng.uniform(-0.3, 0.3)
        mujoco.mj_step(m, d)
    assert all(d.warning[i].number == 0 for i in range(len(d.warning)))
    assert np.all(np.isfinite(d.qpos))


@pytest.mark.parametrize("segments", [1, 5])
@pytest.mark.parametrize("tissue", ["contact", "ideal"])
def test_every_element_named_and_two_cameras(segments, tissue):
    m = build_model(ChainSettings(segments=segments, tissue=tissue)).model
    kinds = {
        mujoco.mjtObj.mjOBJ_BODY: m.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: m.njnt,
        mujoco.mjtObj.mjOBJ_GEOM: m.ngeom,
        mujoco.mjtObj.mjOBJ_SITE: m.nsite,
        mujoco.mjtObj.mjOBJ_ACTUATOR: m.nu,
        mujoco.mjtObj.mjOBJ_SENSOR: m.nsensor,
        mujoco.mjtObj.mjOBJ_CAMERA: m.ncam,
        mujoco.mjtObj.mjOBJ_LIGHT: m.nlight,
    }
    for kind, count in kinds.items():
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # the world body
        for i in range(start, count):
            assert mujoco.mj_id2name(m, kind, i), f"unnamed {kind.name} {i}"
    assert m.ncam >= 2
    assert m.njnt == segments + 1 + 2 * (tissue == "contact")  # tissue: track and slide


@pytest.mark.parametrize("scenario", ["linear", "runout"])
def test_contact_force_tracks_the_commanded_force(scenario):
    # A tool that stands on its own: the contact force must follow f(t).
    pl = MujocoPlant(ChainSettings(segments=5, tissue="contact", bending_stiffness=2.0))
    sc = get_scenario(scenario)
    sc = Scenario(force=sc.force, initial_state=(0.0, 0.0, 0.0, 0.0), duration=sc.duration)
    tr = simulate(pl, Sequence(np.zeros(sc.n_steps)), sc)
    assert tr.completed
    t = tr.t[:-1]
    jumps = [0.0, *getattr(sc.force, "times", ())]
    settled = np.array([min(abs(tk - j) for j in jumps if j <= tk) > 0.3 for tk in t])
    f_cmd = tr.f[:-1][settled]
    f_meas = tr.f_measured[settled]
    assert np.max(np.abs(f_meas - f_cmd) / f_cmd) < 0.05


def _tip_deflection(N: int, P: float = 0.01) -> float:
    """Static tip deflection under a lateral tip load, base held, found by MuJoCo."""
    pl = MujocoPlant(ChainSettings(segments=N, tissue="ideal", damping_ratio=1.0))
    m, d = pl.model, pl.data
    # Heavy damping settles fast; implicit damping keeps it stable. The equilibrium
    # does not depend on the integrator.
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m.dof_armature[pl.layout.slider_v] = 1e12  # hold the base: it does not accelerate
    mujoco.mj_resetData(m, d)
    for _ in range(4000):
        d.xfrc_applied[pl.layout.tip, 0] = P
        mujoco.mj_step(m, d)
    assert np.max(np.abs(d.qvel)) < 1e-9  # at rest
    return pl.chord()[2]


def test_static_tip_deflection_is_beam_theorys_at_every_N():
    # The hinge compliances integrate a tip load's (linear) moment exactly: the small
    # deflection is P l^3 / (3 EI) at any N (what is left, 1e-5, is the elastica's own
    # nonlinearity at P l^2 / EI = 0.01; large deflections: tests/sim/test_beam_dynamics.py).
    EI, l, P = 0.25, 0.5, 0.01
    beam = P * l**3 / (3 * EI)
    errors = [abs(_tip_deflection(N, P) / beam - 1.0) for N in (2, 5, 20)]
    assert max(errors) < 1e-4, errors


def _buckling_load(N: int) -> float:
    """Axial tip load at which MuJoCo's stiffness of the straight chain turns singular."""
    pl = MujocoPlant(ChainSettings(segments=N, tissue="ideal"))
    m, d = pl.model, pl.data
    hq, hv, tip = pl.layout.hinge_q, pl.layout.hinge_v, pl.layout.tip

    def min_eig(f: float) -> float:
        eps = 1e-6
        K = np.zeros((N, N))
        for j in range(N):
            cols = []
            for sgn in (1.0, -1.0):
                mujoco.mj_resetData(m, d)
                d.qpos[hq[j]] = sgn * eps
                d.xfrc_applied[tip, 2] = -f
                mujoco.mj_forward(m, d)
                J = np.zeros((3, m.nv))
                mujoco.mj_jacBody(m, d, J, None, tip)
                gen = d.qfrc_passive + J.T @ np.array([0.0, 0.0, -f])
                cols.append(gen[hv])
            K[:, j] = -(cols[0] - cols[1]) / (2 * eps)
        return float(np.linalg.eigvalsh(0.5 * (K + K.T)).min())

    from scipy.optimize import brentq

    return brentq(min_eig, 0.1, 10.0, xtol=1e-6)


def test_buckling_load_converges_to_euler():
    EI, l = 0.25, 0.5
    euler = math.pi**2 * EI / (4 * l**2)
    errs = [abs(_buckling_load(N) / euler - 1.0) for N in (2, 5, 20)]
    assert errs[2] < 0.05
    assert errs[0] > errs[1] > errs[2]


@pytest.mark.parametrize("segments", [1, 5, 10, 20])
def test_buckling_load_is_eulers_within_2_percent(segments):
    EI, l = 0.25, 0.5
    assert _buckling_load(segments) == pytest.approx(math.pi**2 * EI / (4 * l**2), rel=0.02)


def test_below_buckling_the_tool_stands_above_it_falls():
    class Zero(Controller):
        def reset(self):
            pass

        def __call__(self, obs):
            return 0.0, ControlInfo()

    pl = MujocoPlant(ChainSettings(segments=10, tissue="ideal"))
    euler = math.pi**2 * 0.25 / (4 * 0.25)
    out = {}
    for f in (0.85 * euler, 1.15 * euler):
        sc = Scenario(force=ConstantForce(f), initial_state=(0, 0.01, 0, 0), duration=4.0)
        out[f] = np.max(np.abs(simulate(pl, Zero(), sc).z[:, 1]))
    lo, hi = sorted(out)
    assert out[lo] <= 0.0101 and out[hi] > 0.2


def test_free_base_and_stiff_inner_hinges_behave_like_the_paper_model():
    sc = get_scenario("linear")
    sc = Scenario(force=sc.force, initial_state=sc.initial_state, duration=3.0)
    chain = MujocoPlant(
        ChainSettings(
            segments=10,
            tissue="ideal",
            base="free",
            inner_stiffness_scale=1e3,
            tool_mass=1e-7,
        )
    )
    single = MujocoPlant(dataclasses.replace(PAPER_LIKE, integrator=None))  # one integrator
    a = simulate(chain, make_controller("mpc", chain.design_model, sc.dt), sc)
    b = simulate(single, make_controller("mpc", single.design_model, sc.dt), sc)
    assert np.max(np.abs(a.z[:, 1] - b.z[:, 1])) < 1e-3


def test_controllers_run_unchanged_on_the_mujoco_plant():
    pl = MujocoPlant(ChainSettings(segments=5, tissue="contact"))
    sc = Scenario(force=get_scenario("runout").force, initial_state=(0, 0.1, 0, 0), duration=1.0)
    for name in ("pid", "pid-literal", "lqr", "mpc", "mpc-preview", "mpc-scipy"):
        tr = simulate(pl, make_controller(name, pl.design_model, sc.dt), sc)
        assert tr.completed, (name, tr.termination)
        m = compute_metrics(tr)
        assert m["energy"] is not None


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"segments": 0}, "segments"),
        ({"segments": 2.5}, "segments"),
        ({"bending_stiffness": 0.0}, "bending_stiffness"),
        ({"bending_stiffness": -1.0}, "bending_stiffness"),
        ({"tool_mass": 0.0}, "tool_mass"),
        ({"tissue_stiffness": -5.0}, "tissue_stiffness"),
        ({"base_stiffness": -0.1}, "base_stiffness"),
        ({"tissue": "foam"}, "tissue"),
        ({"timestep": float("nan")}, "timestep"),
    ],
)
def test_bad_chain_settings(kwargs, word):
    with pytest.raises(ConfigError) as e:
        ChainSettings(**kwargs)
    assert word in str(e.value) and "\n" not in str(e.value)


def test_missing_and_malformed_mjcf(tmp_path):
    with pytest.raises(ConfigError, match="soft_tool.xml.*does not exist"):
        build_model(ChainSettings(model_dir=str(tmp_path)))
    from vaisdc_mj.sim.plants.mujoco_model import model_dir

    (tmp_path / "scene.xml").write_text((model_dir() / "scene.xml").read_text())
    (tmp_path / "soft_tool.xml").write_text("<mujoco><worldbody>")
    with pytest.raises(ConfigError, match="soft_tool.xml.*malformed"):
        build_model(ChainSettings(model_dir=str(tmp_path)))
    bad = (model_dir() / "soft_tool.xml").read_text().replace('gear="10"', 'gear="ten"')
    (tmp_path / "soft_tool.xml").write_text(bad)
    with pytest.raises(ConfigError, match="does not compile") as e:
        build_model(ChainSettings(model_dir=str(tmp_path)))
    assert "\n" not in str(e.value)


def test_control_period_must_be_a_multiple_of_the_timestep():
    pl = MujocoPlant(ChainSettings(segments=2, timestep=0.003))
    with pytest.raises(ConfigError, match="not an integer multiple"):
        pl.reset(get_scenario("linear"))


def test_reset_sets_the_design_state():
    for settings in (ChainSettings(segments=7), ChainSettings(segments=3, base="free")):
        pl = MujocoPlant(settings)
        s = pl.reset(Scenario(initial_state=(0.05, -0.25, 0.1, 0.4)))
        np.testing.assert_allclose(s.z, [0.05, -0.25, 0.1, 0.4], atol=1e-12)
        assert s.f_measured == pytest.approx(1.0, rel=0.02)  # the tissue starts preloaded


def test_model_folders_follow_the_menagerie_layout():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "models"
    folders = [p for p in root.iterdir() if p.is_dir()]
    assert folders
    for folder in folders:
        for name in (f"{folder.name}.xml", "scene.xml", "README.md", "CHANGELOG.md"):
            assert (folder / name).is_file(), f"{folder.name} lacks {name}"
        assert f'file="{folder.name}.xml"' in (folder / "scene.xml").read_text()


def test_tissue_compliance_is_si():
    chain = build_model(ChainSettings(segments=1))
    m = chain.model
    d = mujoco.MjData(m)
    slide = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "tissue_slide")]
    for f in (1.0, 4.0):
        mujoco.mj_resetData(m, d)
        d.ctrl[1] = f
        mujoco.mj_step(m, d, nstep=3000)
        assert -d.qpos[slide] == pytest.approx(f / 2000.0, rel=0.01)
        assert d.sensordata[-1] == pytest.approx(f, rel=0.01)


def test_the_base_is_a_field_with_one_default_everywhere():
    import inspect

    from vaisdc_mj.sim.plants import plant_options
    from vaisdc_mj.sim.suite import soft_tool

    default = ChainSettings().base
    assert default == "clamped"
    for factory in (soft_tool.linear_force, soft_tool.runout_force, soft_tool.impulse_force):
        assert inspect.signature(factory).parameters["base"].default == default
    none_given = {"segments": None, "tissue": None, "base": None}
    assert plant_options("mujoco", None, none_given).base == default  # what every command gets
    free, clamped = MujocoPlant(ChainSettings(base="free")), MujocoPlant(ChainSettings())
    assert free.layout.stiffness[0] == 0.0 and clamped.layout.stiffness[0] > 0.0
    sprung = MujocoPlant(ChainSettings(base_stiffness=0.7))
    assert sprung.layout.stiffness[0] == pytest.approx(0.7)
    with pytest.raises(ConfigError, match="plant.base='free'"):
        ChainSettings(base="free", base_stiffness=1.0)
    with pytest.raises(ConfigError, match="plant.base"):
        ChainSettings(base="wobbly")
    with pytest.raises(ConfigError, match="--base applies to --plant mujoco only"):
        plant_options("paper", None, {"base": "free"})
