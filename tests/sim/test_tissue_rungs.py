"""Tissue rungs against contact mechanics and beam theory.

``axial`` is the paper's block (a frictionless face along the axis wherever the base goes); ``fixed`` stays where the
world puts it, and the tip slides on its face with Coulomb friction or sticks. The
checks here compute what they compare with another way: the slip load mu f (Coulomb),
the free-tip and pinned-tip Euler loads of the clamped column (beam theory), and the
energy of a free vibration.
"""

import math

import mujoco
import numpy as np
import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants.chain import chord, set_design_state, set_tissue_force
from vaisdc_mj.sim.plants.mujoco_model import TISSUE_MODES, ChainSettings
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant

EI, L = 0.25, 0.5  # the MJCF's bending stiffness (N m^2) and tool length (m)
FREE_TIP = math.pi**2 * EI / (4 * L**2)  # clamped base, free tip: 2.467 N
PINNED_TIP = 2.046 * math.pi**2 * EI / L**2  # clamped base, pinned tip: 20.19 N


def _plant(tissue: str, **kw) -> MujocoPlant:  # (module helpers need it outside a test)
    return MujocoPlant(ChainSettings(tissue=tissue, **kw))


def test_the_rungs_and_the_old_name():
    assert TISSUE_MODES == ("axial", "fixed", "elastic", "ideal")
    assert ChainSettings(tissue="contact") == ChainSettings()  # "contact" is read as axial
    assert ChainSettings().tissue == "axial"
    axial, fixed = _plant("axial", segments=3), _plant("fixed", segments=3)
    assert axial.layout.track_q >= 0 and axial.layout.spring_q < 0
    assert fixed.layout.track_q < 0 and fixed.layout.spring_q >= 0  # no track, a sprung face
    with pytest.raises(ConfigError, match="plant.tissue"):
        ChainSettings(tissue="jelly")
    with pytest.raises(ConfigError, match="tissue_friction"):
        ChainSettings(tissue="fixed", tissue_friction=-0.1)


def _slip(mu: float, f: float = 2.0, rate: float = 0.05) -> tuple[float, float, float]:
    """Ramp a lateral force at the tip of the pressed, straight tool until the tip slides.

    Returns the applied force at the onset, the largest friction-to-normal ratio the
    contact reached before it, and how far the tip moved (m) before it.
    """
    p = _plant("fixed", segments=10, tissue_friction=mu)
    m, d, lay = p.model, p.data, p.layout
    mujoco.mj_resetData(m, d)
    set_design_state(lay, m, d, (0.0, 0.0, 0.0, 0.0), f)
    h, t, ratio, cf = m.opt.timestep, 0.0, 0.0, np.zeros(6)
    x_prev = x0 = float(d.geom_xpos[lay.tip_geom, 0])
    while t < 3.0 * mu * f / rate + 1.0:
        set_tissue_force(lay, d, f)
        d.xfrc_applied[lay.tip, 0] = rate * t
        mujoco.mj_step(m, d)
        t += h
        x = float(d.geom_xpos[lay.tip_geom, 0])
        if (x - x_prev) / h > 1e-3:  # sliding: 1 mm/s (a stuck tip creeps at < 0.2 mm/s)
            return rate * (t - h), ratio, x_prev - x0
        x_prev = x
        for c in range(d.ncon):
            mujoco.mj_contactForce(m, d, c, cf)
            ratio = max(ratio, math.hypot(cf[1], cf[2]) / cf[0])
    raise AssertionError("the tip never slid")


@pytest.mark.parametrize("mu", [0.05, 0.3])
def test_the_fixed_tip_sticks_then_slides_at_mu_f(mu):
    f = 2.0
    onset, ratio, moved = _slip(mu, f)
    assert onset == pytest.approx(mu * f, rel=0.05)  # Coulomb: the slip load is mu f
    assert ratio <= mu * (1 + 1e-3)  # inside the friction cone while stuck
    assert abs(moved) < 1e-3  # stuck: the tip moved less than a millimetre under the load


def _buckles(plant: MujocoPlant, f: float, th0: float = 0.01, T: float = 3.0) -> bool:
    # The clamped tool with its base held in place, pressed by f from a small bend: does
    # the bend grow? (The base is held by setting the slider every physics step.)
    m, d, lay = plant.model, plant.data, plant.layout
    mujoco.mj_resetData(m, d)
    set_design_state(lay, m, d, (0.0, th0, 0.0, 0.0), f)
    for _ in range(int(T / m.opt.timestep)):
        d.qpos[lay.slider_q], d.qvel[lay.slider_v] = 0.0, 0.0
        set_tissue_force(lay, d, f)
        mujoco.mj_step(m, d)
    th = chord(lay, d)[0]
    return not abs(th) < 3 * th0


def _onset(plant: MujocoPlant, lo: float, hi: float) -> float:
    assert not _buckles(plant, lo) and _buckles(plant, hi)
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _buckles(plant, mid) else (mid, hi)
    return 0.5 * (lo + hi)


def test_a_tip_held_by_friction_buckles_near_the_pinned_limit():
    # Frictionless, the tip is free: Euler's clamped-free load (2.47 N; the chain's 2.46 N,
    # plus the slow growth a 3 s run allows). With mu = 1 the tip is held: near the
    # clamped-pinned load 2.046 pi^2 EI / L^2 = 20.2 N, 8.2 times higher.
    free = _onset(_plant("fixed", segments=10, tissue_friction=0.0), 2.0, 3.0)
    held = _onset(_plant("fixed", segments=10, tissue_friction=1.0), 15.0, 25.0)
    assert free == pytest.approx(FREE_TIP, rel=0.02)
    # (A 3 s indicator with the slider reset every step, a hold that leaks: with the
    # stiffness-proportional damping it reads 20.5 N at 3 s, 19.4 N at 6 s, 17.1 N at 12 s;
    # the chain's own clamped-pinned load is 19.8 N at N = 10. Within 5% of the beam's.)
    assert 0.95 * PINNED_TIP < held < 1.05 * PINNED_TIP
    # The frictionless axial block (its default) does not hold the tip either.
    assert _onset(_plant("axial", segments=10), 2.0, 3.0) == pytest.approx(free, rel=1e-3)


@pytest.mark.parametrize("tissue", ["axial", "fixed"])
def test_no_energy_gain_in_free_vibration_without_damping(tissue, undamped, energy_gains):
    # Every damper off (hinges, tissue), no friction, the tissue preloaded by a constant
    # force below buckling, the tool released bent: the mechanical energy (kinetic plus
    # the hinges' springs plus the tissue's, less the press's work) never grows.
    p = undamped(tissue, tissue_damping=0.0)
    m, d, lay = p.model, p.data, p.layout
    f = 1.0
    mujoco.mj_resetData(m, d)
    set_design_state(lay, m, d, (0.0, 0.05, 0.0, 0.0), f)

    def tissue_energy() -> float:
        # The press pushes the tissue body with f along -z: its potential is f z.
        z = float(d.qpos[lay.tissue_q])
        tissue = 0.0
        if lay.spring_q >= 0:
            # The face's spring is a joint's (in MuJoCo's energy); the stiff contact's own
            # (linear) spring holds F pen / 2.
            cf = np.zeros(6)
            for c in range(d.ncon):
                mujoco.mj_contactForce(m, d, c, cf)
                tissue += 0.5 * float(cf[0]) * max(0.0, -float(d.contact.dist[c]))
        else:  # the axial rung's compliance is its contact's: the penetration's spring
            pen = max(
                0.0,
                float(d.geom_xpos[lay.tip_geom, 2])
                + lay.tip_radius
                - (float(d.geom_xpos[lay.tissue_geom, 2]) - lay.tissue_half[1]),
            )
            tissue = 0.5 * lay.tissue_stiffness * pen**2
        return tissue + f * z

    gains, scale = energy_gains(p, tissue_energy, lambda: set_tissue_force(lay, d, f))
    # No gain beyond 0.5% of the vibration's energy on the axial rung (measured 0.001%),
    # 2% on the fixed one: 1.6%, the same at RK4 0.25 ms and implicitfast 0.2 ms, so the
    # stiff face contact's (solimp's impedance varies with penetration: not a conservative
    # spring), not the integration. With the armature's cap on the second mode, 0.19%:
    # the undamped 574 rad/s mode now reaches the contact. Damped, as run, nothing gains.
    bound = (5e-3 if tissue == "axial" else 2e-2) * scale
    assert max(gains) < bound
    assert gains[-1] < bound


def test_a_trajectory_records_the_force_the_tool_felt():
    # f is the scenario's force; f_felt what the tool felt: on the fixed rung the
    # paper-designed LQR loses contact and feels nothing from then on, though f > 0
    # (before, only f was recorded); on the ideal rung the force is applied itself.
    import numpy as np

    from vaisdc_mj.sim.metrics import compute_metrics
    from vaisdc_mj.studies.runs.experiment import run_compare
    from vaisdc_mj.studies.runs.sweep import build_run

    def run(tissue):
        cfg = {
            "controller": "lqr",
            "plant": {"kind": "mujoco", "segments": 5, "tissue": tissue},
            "scenario": {"preset": "runout", "duration": 4.0},
            "gap": False,
        }
        return run_compare(build_run(cfg), None, figures=False)[1]["lqr"]

    fixed = run("fixed")
    lost = ~fixed.contact
    assert lost.sum() > 100 and np.all(fixed.f[lost] > 0) and np.all(fixed.f_felt[lost] == 0)
    assert np.all(fixed.f_felt[fixed.contact] > 0)
    ideal = run("ideal")
    assert ideal.f_felt.tobytes() == ideal.f.tobytes()
    assert compute_metrics(ideal)["felt_force_rms_error"] == 0.0
    assert compute_metrics(fixed)["felt_force_rms_error"] > 1.0


def test_the_held_base_onsets_of_the_linearisation_are_the_columns():
    # The base held as a weld holds it (the slider's force that keeps it still, in the
    # linearisation; no leaking reset): the fixed rung's tip, held by friction, buckles
    # with a felt rate within 1% of the clamped-pinned column (measured 20.14 N against
    # 20.19 N); below it the tool only creeps, friction holding the tip by its damping
    # (growth below 2e-3 1/s at 19 N). Frictionless, or on the axial rung, the held base
    # changes nothing: Euler's clamped-free load, to 1%, as with the slider free.
    from vaisdc_mj.studies.designing.linearize import (
        FELT_RATE,
        buckling_onset,
        held_base,
        held_onsets,
        linearize_plant,
    )

    fixed = _plant("fixed", segments=10, tissue_friction=1.0)
    held = held_onsets(fixed, 40.0)
    assert held["felt"] == pytest.approx(PINNED_TIP, rel=0.01)
    assert held["any"] < 3.0
    p = np.linalg.eigvals(held_base(linearize_plant(fixed, 19.0, stepped=False)))
    assert 0 < p.real.max() < 2e-3
    for plant in (_plant("fixed", segments=10, tissue_friction=0.0), _plant("axial", segments=10)):
        free = buckling_onset(plant, 0.05, 40.0)
        assert free == pytest.approx(FREE_TIP, rel=0.01)
        assert buckling_onset(plant, 0.05, 40.0, held=True) == pytest.approx(free, rel=0.01)
        assert buckling_onset(plant, 0.05, 40.0, held=True, rate=FELT_RATE) < 1.01 * FREE_TIP


def _welded(plant: MujocoPlant) -> MujocoPlant:
    # The same chain with its base welded to the world (an equality weld on the base body):
    # the hold the linearisation's `held_base` stands for, built into the model.
    import xml.etree.ElementTree as ET

    from vaisdc_mj.sim.plants.chain import ChainLayout, OneChain

    root = ET.fromstring(plant.chain.scene_xml)
    ET.SubElement(ET.SubElement(root, "equality"), "weld", name="base_weld", body1="base")
    m = mujoco.MjModel.from_xml_string(
        ET.tostring(root, encoding="unicode"), {"soft_tool.xml": plant.chain.tool_xml.encode()}
    )
    plant.model, plant.data = m, mujoco.MjData(m)
    plant.layout = ChainLayout.from_model(m)
    plant._rows = OneChain(m, plant.data, plant.layout)
    return plant


def test_the_held_base_is_the_welded_base():
    # The linearisation's held base (the slider's force that keeps it still) against the
    # chain with its base welded to the world, linearised with the slider free: the same
    # onsets to 1e-4 (measured 20.1419 against 20.1409 N on the fixed rung at mu = 1,
    # 2.4722 N on the axial one). And in simulation, welded and never reset, the fixed
    # rung's tool pressed from a 0.01 rad bend decays over 3 s at 19 N and doubles at
    # 23 N (near the onset the growth is too slow for 3 s to tell).
    from vaisdc_mj.studies.designing.linearize import FELT_RATE, buckling_onset

    for tissue, kw in (("fixed", {"tissue_friction": 1.0}), ("axial", {})):
        held = buckling_onset(
            _plant(tissue, segments=10, **kw), 0.05, 40.0, held=True, rate=FELT_RATE
        )
        weld = _welded(_plant(tissue, segments=10, **kw))
        assert buckling_onset(weld, 0.05, 40.0, rate=FELT_RATE) == pytest.approx(held, rel=1e-4)
    weld = _welded(_plant("fixed", segments=10, tissue_friction=1.0))

    def grows(f: float) -> bool:
        m, d, lay = weld.model, weld.data, weld.layout
        mujoco.mj_resetData(m, d)
        set_design_state(lay, m, d, (0.0, 0.01, 0.0, 0.0), f)
        for _ in range(int(3.0 / m.opt.timestep)):
            set_tissue_force(lay, d, f)
            mujoco.mj_step(m, d)
        assert abs(d.qpos[lay.slider_q]) < 2e-4  # the (soft) weld holds the base
        return abs(chord(lay, d)[0]) > 0.02

    assert not grows(19.0) and grows(23.0)


def test_every_rung_has_one_build_step():
    # The tissue rung is a step of the model's build of its own (issue 38): one per name.
    from vaisdc_mj.sim.plants.mujoco_model import TISSUE_STEPS

    assert tuple(TISSUE_STEPS) == TISSUE_MODES
