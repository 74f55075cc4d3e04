import math

import numpy as np
import pytest
import scipy.linalg as sl

from vaisdc_mj.model.discretize import zoh, zoh_batch
from vaisdc_mj.model.dynamics import accelerations, energy, input_matrix, linearize, rhs
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants import PaperPlant, PaperPlantSettings
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario


@pytest.mark.parametrize("integrator", ["dop853", "solve_ivp-DOP853"])
@pytest.mark.parametrize("f", [0.98, 3.0])
def test_energy_conserved_without_input(params, integrator, f):
    sc = Scenario(
        force=ConstantForce(f), initial_state=(0.1, 0.3, 0.2, -0.5), duration=2.0, dt=0.02
    )
    plant = PaperPlant(params, PaperPlantSettings(integrator=integrator, rtol=1e-11, atol=1e-12))
    s = plant.reset(sc)
    e0 = energy(params, s.z, f)
    worst = 0.0
    swing = 0.0
    for _ in range(sc.n_steps):
        s = plant.step(0.0)
        worst = max(worst, abs(energy(params, s.z, f) - e0))
        swing = max(swing, abs(s.z[1] - sc.initial_state[1]))
    assert swing > 1.0  # the tool really falls over: a demanding test
    assert worst < 1e-8 * max(1.0, abs(e0))


def test_equations_satisfy_lagrange_form(params):
    # Residuals of the paper's eq. 6 and 7 vanish for the accelerations of eq. 9 (corrected).
    rng = np.random.default_rng(0)
    M, m, l = params.M, params.m, params.l
    for _ in range(50):
        th, thd, F, f = (
            rng.uniform(-3, 3),
            rng.uniform(-5, 5),
            rng.uniform(-20, 20),
            rng.uniform(-5, 10),
        )
        xdd, thdd = accelerations(params, th, thd, F, f)
        r6 = (M + m) * xdd + m * l * thdd * math.cos(th) - m * l * thd**2 * math.sin(th) - F
        r7 = m * l**2 * thdd + m * l * xdd * math.cos(th) - f * l * math.sin(th)
        assert abs(r6) < 1e-10 and abs(r7) < 1e-10


def test_classic_cartpole_anchor():
    # With f = m g the model is the textbook cart-pole.
    p = ModelParams(1.0, 0.1, 0.5)
    g = 9.81
    th, thd, F = 0.3, 0.7, 2.0
    s, c = math.sin(th), math.cos(th)
    expect = (g * s * (p.M + p.m) - c * (F + p.m * p.l * thd**2 * s)) / (p.l * (p.M + p.m * s * s))
    assert accelerations(p, th, thd, F, p.m * g)[1] == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("f", [-2.0, 0.0, 0.5, 4.0, 25.0])
def test_linearisation_equals_finite_differences(params, f):
    A = linearize(params, f)
    B = input_matrix(params)
    z0 = np.zeros(4)
    eps = 1e-6
    for j in range(4):
        dz = np.zeros(4)
        dz[j] = eps
        col = (rhs(params, z0 + dz, 0.0, f) - rhs(params, z0 - dz, 0.0, f)) / (2 * eps)
        np.testing.assert_allclose(A[:, j], col, atol=1e-7)
    colB = (rhs(params, z0, eps, f) - rhs(params, z0, -eps, f)) / (2 * eps)
    np.testing.assert_allclose(B[:, 0], colB, atol=1e-7)
    # The printed eq. 13 has the opposite signs on these two entries.
    assert B[3, 0] < 0
    if f > 0:
        assert A[2, 1] < 0


@pytest.mark.parametrize("f", [-50.0, -1.0, 0.0, 0.3, 2.0, 30.0, 500.0, 5000.0])
@pytest.mark.parametrize("h", [0.002, 0.02, 0.1])
def test_zoh_closed_form_equals_expm(params, f, h):
    E = np.zeros((5, 5))
    E[:4, :4] = linearize(params, f) * h
    E[:4, 4:] = input_matrix(params) * h
    X = sl.expm(E)
    Ad, Bd = zoh(params, f, h)
    scale = max(1.0, np.abs(X).max())
    np.testing.assert_allclose(Ad, X[:4, :4], atol=1e-12 * scale, rtol=1e-11)
    np.testing.assert_allclose(Bd, X[:4, 4:], atol=1e-12 * scale, rtol=1e-11)


def test_zoh_batch_matches_single(params):
    fs = np.array([0.5, 1.0, 200.0, -3.0])
    Ad, Bd = zoh_batch(params, fs, 0.02)
    for i, f in enumerate(fs):
        a, b = zoh(params, float(f), 0.02)
        np.testing.assert_allclose(Ad[i], a, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(Bd[i], b[:, 0], rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize(
    "kwargs", [{"M": 0.0}, {"m": -0.1}, {"l": 0.0}, {"M": float("nan")}, {"l": float("inf")}]
)
def test_bad_model_parameters(kwargs):
    with pytest.raises(ConfigError) as e:
        ModelParams(**kwargs)
    msg = str(e.value)
    assert "\n" not in msg and next(iter(kwargs)) in msg


def test_integrators_agree(params):
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0, 0.1, 0, 0), duration=1.0)
    ends = []
    for integ in ("dop853", "solve_ivp-DOP853", "solve_ivp-RK45"):
        plant = PaperPlant(params, PaperPlantSettings(integrator=integ, rtol=1e-10, atol=1e-12))
        s = plant.reset(sc)
        for k in range(sc.n_steps):
            s = plant.step(0.5 * math.sin(k))
        ends.append(s.z)
    np.testing.assert_allclose(ends[0], ends[1], atol=1e-8)
    np.testing.assert_allclose(ends[0], ends[2], atol=1e-7)


def test_substep_force_sampling_is_piecewise_constant(params):
    from vaisdc_mj.sim.scenarios import LinearForce

    sc = Scenario(force=LinearForce(a=50.0, b=1.0), initial_state=(0, 0.1, 0, 0), duration=0.02)
    cont = PaperPlant(params, PaperPlantSettings(force_sampling="continuous"))
    sub = PaperPlant(params, PaperPlantSettings(force_sampling="substep", substeps=10))
    cont.reset(sc)
    sub.reset(sc)
    a = cont.step(0.0).z
    b = sub.step(0.0).z
    # Different but close: holding f over 2 ms substeps lags the ramp slightly.
    assert not np.allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(a, b, atol=5e-3)
