"""The chain against beam theory, in motion and at large deflection.

Every reference is computed here, apart from the generator: the clamped-free
Euler-Bernoulli beam with the tip's mass and rotary inertia (its frequency equation),
the elastica under a dead lateral tip load (shooting), and the post-buckled elastica
(its elliptic integral). The chain's side comes from the compiled MJCF: its mass
matrix (``mj_fullM``), its stiffness and damping by central differences of MuJoCo's
smooth forces (``qfrc_smooth``), equilibria by a Newton solve on ``qfrc_smooth``, and
damping from a free vibration stepped with the integrator the plant runs.

``docs/physics.md`` carries the table `beam_table` makes from these numbers;
``VAISDC_WRITE_DOCS=1 pytest tests/sim/test_beam_dynamics.py`` rewrites it.
"""

import functools
import math
import os
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.special
from scipy.integrate import solve_ivp

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings, build_model

DOC = Path(__file__).resolve().parents[2] / "docs" / "physics.md"
SEGMENTS = (5, 10, 20, 40)
LATERAL = (0.5, 2.0, 5.0, 10.0)  # alpha = P l^2 / EI
AXIAL = (1.05, 1.5, 2.0, 3.0)  # P over the buckling load


@functools.cache
def chain(segments, **kw):
    return build_model(ChainSettings(segments=segments, tissue="ideal", **kw))


def _ids(m, kind, names):
    return [mujoco.mj_name2id(m, kind, n) for n in names]


def _hinges(c):
    m = c.model
    joints = _ids(m, mujoco.mjtObj.mjOBJ_JOINT, [f"hinge_{i}" for i in range(1, c.segments + 1)])
    return [int(m.jnt_qposadr[j]) for j in joints], [int(m.jnt_dofadr[j]) for j in joints]


def beam(c):
    """The continuum's constants, read back from the compiled chain."""
    m = c.model
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tip")
    v = c.values
    return {
        "EI": v["bending_stiffness"],
        "L": v["tool_length"],
        "rho_a": v["tool_mass"] / v["tool_length"],
        "tip_mass": float(m.body_mass[tip]),
        "tip_inertia": float(m.body_inertia[tip][1]),  # about the hinge axis (y)
    }


def continuum_frequencies(EI, L, rho_a, tip_mass, tip_inertia, count=3):
    """The clamped-free beam's first ``count`` bending frequencies (rad/s).

    w = a (cosh bx - cos bx) + b (sinh bx - sin bx) meets the clamp; at the tip the
    bending moment turns the tip's rotary inertia, EI w'' = J w^2 w', and the shear
    accelerates its mass, EI w''' = -m w^2 w.
    """

    def det(w):
        b = (rho_a * w * w / EI) ** 0.25
        x = b * L
        ch, sh, co, si = np.cosh(x), np.sinh(x), np.cos(x), np.sin(x)
        w0, w1 = np.array([ch - co, sh - si]), b * np.array([sh + si, ch - co])
        w2, w3 = b**2 * np.array([ch + co, sh + si]), b**3 * np.array([sh - si, ch + co])
        rows = np.array([EI * w2 - tip_inertia * w * w * w1, EI * w3 + tip_mass * w * w * w0])
        return np.linalg.det(rows) / ch**2

    grid = np.arange(0.5, 20000.0, 0.5)
    vals = np.array([det(w) for w in grid])
    roots = [
        scipy.optimize.brentq(det, grid[i], grid[i + 1], xtol=1e-13)
        for i in np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    ]
    return np.array(roots[:count])


def hinge_jacobians(c, axial=0.0):
    """``-d qfrc_smooth / d q`` and ``/ d v`` over the hinges (straight chain, at rest, base
    held, a dead compressive tip force ``axial``), by central differences: the stiffness
    (with the load's geometric part) and the damping. Quadratic terms (the velocity's
    bias forces) cancel in the central difference."""
    m, d = c.model, mujoco.MjData(c.model)
    qadr, dofs = _hinges(c)
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tip")
    eps = 1e-6

    def smooth(kind, j, step):
        d.qpos[:], d.qvel[:] = 0.0, 0.0
        if kind == "q":
            d.qpos[qadr[j]] = step
        else:
            d.qvel[dofs[j]] = step
        d.xfrc_applied[tip, :3] = [0.0, 0.0, -axial]
        mujoco.mj_forward(m, d)
        return d.qfrc_smooth[dofs].copy()

    n = len(dofs)
    K, C = np.zeros((n, n)), np.zeros((n, n))
    for j in range(n):
        K[:, j] = -(smooth("q", j, eps) - smooth("q", j, -eps)) / (2 * eps)
        C[:, j] = -(smooth("v", j, eps) - smooth("v", j, -eps)) / (2 * eps)
    return (K + K.T) / 2, (C + C.T) / 2


def passive_matrices(c):
    """Hinge mass, stiffness and damping of the straight chain, the base held."""
    m, d = c.model, mujoco.MjData(c.model)
    _, dofs = _hinges(c)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return (full[np.ix_(dofs, dofs)], *hinge_jacobians(c))


@functools.cache
def chain_frequencies(segments):
    M, K, _ = passive_matrices(chain(segments))
    return np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True))


def modal_damping(c):
    """Damping ratio and frequency of each mode of the linearised, damped chain."""
    M, K, C = passive_matrices(c)
    n = len(M)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ C]])
    lam = np.linalg.eigvals(A)
    lam = lam[np.imag(lam) > 0]  # one of each underdamped pair
    lam = lam[np.argsort(np.abs(lam))]
    return -np.real(lam) / np.abs(lam), np.abs(lam)


def free_vibration_damping(c, duration=4.0):
    """The first mode's damping ratio from the log decrement of a free vibration.

    The base is held by a huge armature on the slider; the chain starts bent in its first
    mode's static shape (a tip load's) and is stepped with the model's own integrator.
    """
    m = c.model
    d = mujoco.MjData(m)
    slider = int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "slider")])
    arm = m.dof_armature.copy()
    m.dof_armature[slider] = 1e12
    try:
        qadr, _ = _hinges(c)
        q, _, _ = equilibrium(c, [0.05, 0.0, 0.0], np.zeros(c.segments))
        d.qpos[qadr] = q
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip_site")
        xs = []
        for _ in range(round(duration / m.opt.timestep)):
            mujoco.mj_step(m, d)
            xs.append(d.site_xpos[site][0])
    finally:
        m.dof_armature[:] = arm
    x = np.array(xs)
    peaks = [i for i in range(1, len(x) - 1) if x[i - 1] < x[i] >= x[i + 1] and x[i] > 0]
    amp = np.array([_parabola_peak(x, i) for i in peaks])
    delta = np.mean(np.log(amp[:-1] / amp[1:]))
    return delta / math.sqrt(4 * math.pi**2 + delta**2)


def _parabola_peak(x, i):
    a, b, c = x[i - 1], x[i], x[i + 1]
    return b - (a - c) ** 2 / (8 * (a - 2 * b + c))


def equilibrium(c, force, q0):
    """Hinge angles and tip position of the chain at rest under a dead tip force."""
    m, d = c.model, mujoco.MjData(c.model)
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tip")
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip_site")
    qadr, dofs = _hinges(c)

    def residual(q):
        d.qpos[:], d.qvel[:] = 0.0, 0.0
        d.qpos[qadr] = q
        d.xfrc_applied[tip, :3] = force
        mujoco.mj_forward(m, d)
        return d.qfrc_smooth[dofs].copy()

    sol = scipy.optimize.root(residual, q0, method="hybr", tol=1e-14)
    assert np.max(np.abs(residual(sol.x))) < 1e-10
    return sol.x, d.site_xpos[site].copy(), sol


def lateral_elastica(alpha, L, EI):
    """Tip deflection across the axis under a dead lateral tip load, alpha = P L^2 / EI."""
    P = alpha * EI / L**2

    def shoot(k0):
        def rhs(_s, y):
            return [y[1], -P / EI * math.cos(y[0]), math.sin(y[0])]

        return solve_ivp(rhs, (0.0, L), [0.0, k0, 0.0], rtol=1e-12, atol=1e-14).y[:, -1]

    k0 = scipy.optimize.brentq(lambda k: shoot(k)[1], 0.0, P * L / EI, xtol=1e-14)
    return shoot(k0)[2]


def postbuckled_rotation(ratio):
    """Tip rotation of the post-buckled elastica at ``ratio`` times Euler's load.

    sqrt(P / EI) L = K(k) with k = sin(theta_L / 2), and Euler's load makes the left
    side pi / 2 sqrt(ratio).
    """
    target = math.pi / 2 * math.sqrt(ratio)
    mk = scipy.optimize.brentq(lambda mm: scipy.special.ellipk(mm) - target, 0, 1 - 1e-16)
    return 2.0 * math.asin(math.sqrt(mk))


def buckled_guess(c, ratio):
    """A start on the buckled branch: the first buckling mode's curvature, cos(pi s / 2l),
    integrated over each hinge's share of the tool, scaled to the elastica's tip rotation."""
    w = 1.0 / c.stiffness
    shape = np.cos(np.pi * c.hinge_positions / (2 * beam(c)["L"])) * w
    return postbuckled_rotation(ratio) * shape / shape.sum()


def buckling_load(c):
    """The straight chain's buckling load under a dead axial tip force (N)."""
    (K0, _), (K1, _) = hinge_jacobians(c), hinge_jacobians(c, axial=1.0)
    return float(scipy.linalg.eigh(K0, K0 - K1, eigvals_only=True)[0])


def euler_load(c):
    b = beam(c)
    return math.pi**2 * b["EI"] / (4 * b["L"] ** 2)


# Modes --------------------------------------------------------------------------------


@functools.cache
def _continuum():
    return continuum_frequencies(**beam(chain(10)))


def test_the_continuum_reference_is_the_known_beam():
    # Massless limit: sqrt(3 EI / (m L^3)); no tip: the cantilever's 1.8751^2 sqrt(EI/(rho A L^4)).
    w = continuum_frequencies(0.25, 0.5, 1e-9, 0.1, 0.0, count=1)[0]
    assert w == pytest.approx(math.sqrt(3 * 0.25 / (0.1 * 0.5**3)), rel=1e-6)
    w = continuum_frequencies(0.25, 0.5, 0.002, 0.0, 0.0)
    unit = math.sqrt(0.25 / (0.002 * 0.5**4))
    assert w / unit == pytest.approx([1.875104**2, 4.694091**2, 7.854757**2], rel=1e-6)


@pytest.mark.parametrize("segments", [10, 20, 40])
def test_first_two_bending_modes_within_1_percent(segments):
    ratio = chain_frequencies(segments)[:2] / _continuum()[:2]
    assert np.all(np.abs(ratio - 1) < 0.01), ratio


def test_three_modes_converge_at_second_order():
    err = np.array([np.abs(chain_frequencies(n)[:3] / _continuum() - 1) for n in SEGMENTS])
    order = np.log2(err[:-1] / err[1:])  # per doubling of N, per mode
    assert np.all((order > 1.8) & (order < 2.6)), order


def test_the_generator_reports_the_modes_it_compiled():
    c = chain(10)
    assert c.bending_frequencies[:3] == pytest.approx(chain_frequencies(10)[:3], rel=1e-6)
    assert c.values["first_mode_frequency"] == pytest.approx(chain_frequencies(10)[0], rel=1e-6)


# Mass ---------------------------------------------------------------------------------


@pytest.mark.parametrize("segments", [2, 10])
def test_mass_follows_length_and_the_tip_sphere_carries_its_inertia(segments):
    c = chain(segments)
    m = c.model
    bodies = _ids(m, mujoco.mjtObj.mjOBJ_BODY, [f"segment_{i}" for i in range(1, segments + 1)])
    per_length = m.body_mass[bodies] / c.link_lengths
    assert per_length == pytest.approx(beam(c)["rho_a"], rel=1e-12)
    assert m.body_mass[bodies].sum() == pytest.approx(c.values["tool_mass"], rel=1e-12)
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tip")
    geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tip_geom")
    r = float(m.geom_size[geom][0])
    assert m.body_inertia[tip] == pytest.approx([0.4 * m.body_mass[tip] * r * r] * 3, rel=1e-9)


# Damping ------------------------------------------------------------------------------


@pytest.mark.parametrize("segments", [1, 5, 10, 20])
def test_first_mode_damping_ratio_is_the_setting_at_every_N(segments):
    c = chain(segments)
    zeta = c.values["damping_ratio"]
    linear, _ = modal_damping(c)
    assert linear[0] == pytest.approx(zeta, rel=1e-3)
    assert free_vibration_damping(c) == pytest.approx(zeta, rel=0.02)


def test_a_set_damping_ratio_is_the_tools():
    c = chain(10, damping_ratio=0.1)
    assert free_vibration_damping(c) == pytest.approx(0.1, rel=0.02)


def test_higher_modes_are_damped_in_proportion_to_their_frequency():
    # Stiffness-proportional damping: zeta_n = beta omega_n / 2 (Kelvin-Voigt material).
    c = chain(10)
    zeta, w = modal_damping(c)
    assert zeta[0] / w[0] == pytest.approx(c.values["damping_time"] / 2, rel=1e-3)
    w_n = chain_frequencies(10)
    beta = c.values["damping_time"]
    assert w_n[1] * beta / 2 > 1  # the second mode is overdamped: no pair in zeta
    assert np.all(np.abs(w - w_n[: len(w)]) / w_n[: len(w)] < 0.2)


# Stability of the integration -----------------------------------------------------------


def test_the_generator_refuses_a_chain_its_integrator_cannot_hold():
    with pytest.raises(ConfigError, match=r"integrator=.RK4.*grows with RK4 at 0.002 s"):
        build_model(ChainSettings(segments=10, tissue="ideal", integrator="RK4"))
    with pytest.raises(ConfigError, match=r"damping_ratio=0.0: .*IMPLICITFAST.*>= 0.00387"):
        build_model(ChainSettings(segments=10, tissue="ideal", damping_ratio=0.0))
    # The bounds it names are the boundary: just above them the chain builds.
    build_model(ChainSettings(segments=10, tissue="ideal", damping_ratio=0.0039))
    build_model(ChainSettings(segments=10, tissue="ideal", integrator="RK4", timestep=3e-7))
    # One hinge has no stiff inner mode: RK4 holds it, and the template's step holds N = 50.
    build_model(ChainSettings(segments=1, tissue="ideal", integrator="RK4"))
    build_model(ChainSettings(segments=50, tissue="ideal"))


def test_a_refused_chain_really_diverges():
    # The check is MuJoCo's own behaviour: RK4 at 2 ms with N = 10 blows up when forced.
    c = build_model(ChainSettings(segments=10, tissue="ideal"))
    m = c.model
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    qadr, _ = _hinges(c)
    d.qpos[qadr[-1]] = 1e-3
    for _ in range(200):
        mujoco.mj_step(m, d)
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number > 0  # MuJoCo's NaN reset


# Large-deflection statics -------------------------------------------------------------


@pytest.mark.parametrize("alpha", LATERAL)
def test_large_lateral_deflection_within_1_percent_at_N10(alpha):
    c = chain(10)
    b = beam(c)
    P = alpha * b["EI"] / b["L"] ** 2
    _, tip, _ = equilibrium(c, [P, 0.0, 0.0], np.full(10, 0.01))
    assert tip[0] / lateral_elastica(alpha, b["L"], b["EI"]) == pytest.approx(1.0, abs=0.01)


def test_lateral_deflection_converges_at_second_order():
    alpha = 5.0
    errs = []
    for n in (5, 10, 20):
        c = chain(n)
        b = beam(c)
        _, tip, _ = equilibrium(c, [alpha * b["EI"] / b["L"] ** 2, 0, 0], np.full(n, 0.01))
        errs.append(abs(tip[0] / lateral_elastica(alpha, b["L"], b["EI"]) - 1))
    assert 1.8 < math.log2(errs[0] / errs[1]) < 2.6 and 1.8 < math.log2(errs[1] / errs[2]) < 2.6


def test_buckling_load_within_0_1_percent_of_eulers_at_N10():
    assert buckling_load(chain(10)) / euler_load(chain(10)) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("ratio", AXIAL)
def test_post_buckled_tip_rotation_within_0_1_percent_at_N10(ratio):
    # At ratio times the chain's own buckling load, against the elastica at ratio times
    # Euler's: the post-buckled branch's shape (the load itself is the test above).
    c = chain(10)
    q, _, _ = equilibrium(c, [0.0, 0.0, -ratio * buckling_load(c)], buckled_guess(c, ratio))
    assert abs(q.sum()) / postbuckled_rotation(ratio) == pytest.approx(1.0, abs=1e-3)


# The table in docs/physics.md ---------------------------------------------------------


def beam_rows():
    """The rows of the docs' table: every check above, per N."""
    ref = _continuum()
    rows = []
    for n in SEGMENTS:
        c = chain(n)
        b = beam(c)
        w = chain_frequencies(n)[:3] / ref
        P = 5.0 * b["EI"] / b["L"] ** 2
        _, tip, _ = equilibrium(c, [P, 0.0, 0.0], np.full(n, 0.01))
        pc = buckling_load(c)
        q, _, _ = equilibrium(c, [0.0, 0.0, -2.0 * pc], buckled_guess(c, 2.0))
        rows.append(
            [
                str(n),
                *(f"{x:.5f}" for x in w),
                f"{free_vibration_damping(c):.4f}",
                f"{tip[0] / lateral_elastica(5.0, b['L'], b['EI']):.4f}",
                f"{pc / euler_load(c):.5f}",
                f"{abs(q.sum()) / postbuckled_rotation(2.0):.5f}",
            ]
        )
    return rows


def beam_table():
    ref = _continuum()
    head = (
        "| N | mode 1 | mode 2 | mode 3 | first-mode damping ratio (set 0.05) "
        "| tip deflection, alpha = 5 | buckling load | post-buckled tip rotation, 2 P_cr |"
    )
    lines = [head, "|" + "---|" * 8]
    lines += ["| " + " | ".join(r) + " |" for r in beam_rows()]
    lines.append("")
    lines.append(
        f"Modes against the continuum's {ref[0]:.4f}, {ref[1]:.2f} and {ref[2]:.1f} rad/s; "
        "deflection against the elastica; the buckling load against Euler's; the "
        "rotation at twice the chain's own buckling load against the elastica at twice "
        "Euler's."
    )
    return "\n".join(lines)


def test_the_docs_table_is_todays():
    text = DOC.read_text()
    start, end = "<!-- beam-table: tests/sim/test_beam_dynamics.py -->", "<!-- /beam-table -->"
    table = beam_table()
    if os.environ.get("VAISDC_WRITE_DOCS") == "1":
        pattern = re.escape(start) + r".*?" + re.escape(end)
        text = re.sub(pattern, lambda _m: f"{start}\n\n{table}\n\n{end}", text, flags=re.S)
        DOC.write_text(text)
    inner = text[text.index(start) + len(start) : text.index(end)].strip()
    assert inner == table
