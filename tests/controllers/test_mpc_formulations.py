"""The condensed and sparse QP formulations of the MPC: same problem, same optimum."""

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.horizon_model import MU_MAX, HorizonModel
from vaisdc_mj.controllers.mpc import MPC, MPCSettings
from vaisdc_mj.controllers.mpc_scipy import condense as numpy_condense
from vaisdc_mj.controllers.qp_condensed import ILL_CONDITIONED, condensed_cost
from vaisdc_mj.controllers.riccati import riccati_table
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario, get_scenario
from vaisdc_mj.sim.simulation import simulate

DT = 0.02
TIGHT = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 400000}


def test_compiled_condensing_equals_the_numpy_one(params):
    rng = np.random.default_rng(3)
    forces = rng.uniform(0.5, 30.0, size=12)
    Ad, Bd = HorizonModel(params, DT).matrices(forces)
    Q = np.diag([100.0, 1.0, 1000.0, 1.0])
    QN = riccati_table(params, Q, 0.1, DT).at(forces[-1])[0]
    for nc in (1, 5, 12):
        H, F = condensed_cost(Ad, Bd, nc, Q, QN, 0.1)
        z0 = rng.normal(size=4)
        H_ref, g_ref = numpy_condense(Ad, Bd, nc, [Q] * 11 + [QN], 0.1, z0)
        np.testing.assert_allclose(H, H_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(F @ z0, g_ref, rtol=1e-10, atol=1e-12)


def _states(n, scale, seed):
    return np.random.default_rng(seed).normal(scale=scale, size=(n, 4))


def _exact_plan(params, forces, z, nc, terminal):
    """The box-constrained QP solved exactly: numpy condensing + bounded least squares."""
    from scipy.linalg import cholesky, solve_triangular
    from scipy.optimize import lsq_linear

    Q = np.diag([100.0, 1.0, 1000.0, 1.0])
    Ad, Bd = HorizonModel(params, DT).matrices(forces)
    QN = riccati_table(params, Q, 0.1, DT).at(forces[-1])[0] if terminal == "riccati" else Q
    H, g = numpy_condense(Ad, Bd, nc, [Q] * (len(forces) - 1) + [QN], 0.1, z)
    L = cholesky(H, lower=True)  # U'HU + 2g'U = |L'U + L^-1 g|^2 + const
    res = lsq_linear(
        L.T, -solve_triangular(L, g, lower=True), bounds=(-10.0, 10.0), method="bvls", tol=1e-14
    )
    return res.x


@pytest.mark.parametrize("force_model", ["held", "preview"])
@pytest.mark.parametrize("control_horizon", [None, 4])
@pytest.mark.parametrize("terminal", ["riccati", "none"])
def test_condensed_qp_reaches_the_exact_optimum(params, force_model, control_horizon, terminal):
    # Large states make the bounds active: the box constraints must be handled exactly.
    kw = {"force_model": force_model, "control_horizon": control_horizon, "terminal": terminal}
    # Polishing (an active-set step) makes the OSQP answer exact, so the QP's data are tested.
    c = make_controller("mpc", PaperDesignModel(params), DT, {**kw, **TIGHT, "polishing": True})
    nc = control_horizon or 10
    active = 0
    for i, z in enumerate(_states(8, [0.05, 0.3, 0.2, 0.5], 7)):
        f = 0.5 + 3.0 * i
        preview = f + 0.4 * np.arange(10)
        _, info = c(Observation(0.0, z, f, preview))
        assert info.status == "solved"
        forces = preview if force_model == "preview" else np.full(10, f)
        np.testing.assert_allclose(
            info.plan, _exact_plan(params, forces, z, nc, terminal), atol=1e-5
        )
        active += int(np.any(np.abs(info.plan) >= 10.0 - 1e-9))
    assert active >= 2  # the comparison covered active bounds


@pytest.mark.parametrize("force_model", ["held", "preview"])
@pytest.mark.parametrize("control_horizon", [None, 4])
def test_sparse_qp_reaches_the_same_optimum(params, force_model, control_horizon):
    # Forces up to 9 N: above about 13 N OSQP declares the sparse QP infeasible (below).
    kw = {"force_model": force_model, "control_horizon": control_horizon, "polishing": True}
    a = make_controller(
        "mpc", PaperDesignModel(params), DT, {**kw, **TIGHT, "formulation": "condensed"}
    )
    b = make_controller(
        "mpc", PaperDesignModel(params), DT, {**kw, **TIGHT, "formulation": "sparse"}
    )
    for i, z in enumerate(_states(6, [0.01, 0.03, 0.03, 0.1], 8)):
        f = 1.0 + 1.6 * i
        obs = Observation(0.0, z, f, f + 0.4 * np.arange(10))
        _, ia = a(obs)
        _, ib = b(obs)
        assert ia.status == ib.status == "solved"
        np.testing.assert_allclose(ia.plan, ib.plan, atol=1e-4)


@pytest.mark.parametrize("f", [15.0, 20.0, 30.0])
def test_sparse_qp_can_fail_where_the_condensed_one_solves(params, f):
    # A finding, kept as a test: from about 13 N on, OSQP declares the sparse QP (states
    # as variables, equality rows of growing magnitude) primal infeasible even from a
    # small state; the condensed QP (bounds only) is always feasible and solves. The
    # MPC counts the failure and falls back.
    z = _states(1, [0.01, 0.03, 0.03, 0.1], 8)[0]
    _, ia = make_controller("mpc", PaperDesignModel(params), DT)(Observation(0.0, z, f))
    sparse = make_controller("mpc", PaperDesignModel(params), DT, {"formulation": "sparse"})
    _, ib = sparse(Observation(0.0, z, f))
    assert ia.status == "solved"
    assert ib.status == "primal infeasible" and ib.fallback == "lqr" and sparse.qp_failures == 1


@pytest.mark.parametrize("ratio", [0.99, 1.01])
def test_condensed_qp_data_match_the_closed_form_zoh(params, ratio):
    # mu = f (M+m)/(M m l) dt^2 below MU_MAX takes the series, above it the closed form;
    # on either side the QP data must be those of the exact ZOH matrices.
    c = make_controller("mpc", PaperDesignModel(params), DT)
    form = c._form
    f = ratio * MU_MAX / HorizonModel(params, DT).mu_per_f
    z = np.array([0.0, 1e-3, 0.0, 0.0])
    form.prepare(np.array([f]), z)
    Ad, Bd = HorizonModel(params, DT).matrices(np.full(10, f))
    QN = riccati_table(params, np.diag([100.0, 1.0, 1000.0, 1.0]), 0.1, DT).at(f)[0]
    H, F = condensed_cost(Ad, Bd, 10, np.diag([100.0, 1.0, 1000.0, 1.0]), QN, 0.1)
    D = form.D
    expected = [2 * D[a] * D[b] * H[a, b] for b in range(10) for a in range(b + 1)]  # CSC, upper
    np.testing.assert_allclose(form._P_data, expected, rtol=1e-11)
    np.testing.assert_allclose(form._q, 2 * D * (F @ z), rtol=1e-11, atol=1e-12)


def test_condensed_is_the_default_and_converges_in_fewer_iterations(params):
    sc = get_scenario("linear")
    assert MPCSettings().formulation == "condensed"
    it = {}
    for form in ("condensed", "sparse"):
        tr = simulate(
            PaperPlant(params),
            make_controller("mpc", PaperDesignModel(params), DT, {"formulation": form}),
            sc,
        )
        assert tr.completed
        it[form] = float(np.mean(tr.iterations))
    assert it["condensed"] < it["sparse"]


@pytest.mark.parametrize("form", ["condensed", "sparse"])
def test_reset_rewrites_the_model(params, form):
    # After a reset the same force must not reuse a model that a later force replaced.
    c = make_controller("mpc", PaperDesignModel(params), DT, {**TIGHT, "formulation": form})
    z = np.array([0.01, 0.02, 0.0, 0.0])
    u1, _ = c(Observation(0.0, z, 2.0))
    c(Observation(0.0, z, 9.0))
    c.reset()
    u2, _ = c(Observation(0.0, z, 2.0))
    assert u1 == pytest.approx(u2, abs=1e-9)


@pytest.mark.parametrize("form", ["condensed", "sparse"])
def test_last_solution_layout(params, form):
    c = make_controller("mpc", PaperDesignModel(params), DT, {"formulation": form})
    c.record_solution = True
    _, info = c(Observation(0.0, np.array([0.0, 0.05, 0.0, 0.0]), 2.0))
    w, v = c.last_solution()
    nz = 0 if form == "condensed" else 4 * 11
    assert w.shape == v.shape == (nz + 10,)
    np.testing.assert_allclose(np.clip(w[nz:], -10, 10), info.plan, atol=1e-12)
    if nz:
        np.testing.assert_allclose(w[:4], [0.0, 0.05, 0.0, 0.0], atol=1e-5)


@pytest.mark.parametrize("form", ["condensed", "sparse"])
def test_cold_start_is_cold_and_warm_start_is_warm(params, form):
    # The same problem twice: a cold start repeats the iterations, a warm one stops at once.
    obs = Observation(0.0, np.array([0.0, 0.05, 0.0, 0.0]), 2.0)
    iters = {}
    for ws in ("none", "previous"):
        over = {"formulation": form, "warm_start": ws, "check_termination": 1, "solver": "osqp"}
        c = make_controller("mpc", PaperDesignModel(params), DT, over)
        iters[ws] = [c(obs)[1].iterations for _ in range(3)]
    assert iters["none"][0] == iters["none"][1] == iters["none"][2] > 5
    assert iters["previous"][0] == iters["none"][0] and max(iters["previous"][1:]) <= 2


@pytest.mark.parametrize("form", ["condensed", "sparse"])
def test_shifted_warm_start_keeps_the_answer(params, form):
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0.0, 0.2, 0.0, 0.0), duration=1.0)
    runs = [
        simulate(
            PaperPlant(params),
            make_controller(
                "mpc", PaperDesignModel(params), DT, {**TIGHT, "formulation": form, "warm_start": w}
            ),
            sc,
        )
        for w in ("previous", "shifted", "none")
    ]
    for r in runs[1:]:
        np.testing.assert_allclose(r.u, runs[0].u, atol=1e-5)


def test_public_api_path_agrees_for_the_condensed_form(params):
    sc = Scenario(
        force=get_scenario("linear").force, initial_state=(0.0, 0.1, 0.0, 0.0), duration=1.0
    )
    s = MPCSettings(force_model="preview", formulation="condensed")
    a = simulate(PaperPlant(params), MPC(params, DT, s), sc)
    b = simulate(PaperPlant(params), MPC(params, DT, s, fast_osqp=False), sc)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.iterations, b.iterations)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"formulation": "dense"}, "mpc.formulation"),
        ({"rho": 0.0}, "mpc.rho"),
        ({"rho": -1.0}, "mpc.rho"),
    ],
)
def test_bad_formulation_settings(params, overrides, match):
    with pytest.raises(ConfigError, match=match):
        make_controller("mpc", PaperDesignModel(params), DT, overrides)


def test_refused_matrix_update_is_reported_not_solved():
    # OSQP keeps its old factorisation when a new P makes the KKT matrix indefinite and
    # then reports "solved"; OSQPAccess must say the update failed.
    import osqp
    import scipy.sparse as sp

    from vaisdc_mj.controllers.osqp_access import OSQPAccess

    prob = osqp.OSQP()
    prob.setup(
        sp.csc_matrix([[2.0]]),
        np.array([1.0]),
        sp.csc_matrix([[1.0]]),
        np.array([-1.0]),
        np.array([1.0]),
        verbose=False,
    )
    for fast in (True, False):
        qp = OSQPAccess(prob, fast)
        assert qp.update_mat(np.array([3.0]), None)
        assert not qp.update_mat(np.array([-5.0]), None)


def test_ill_conditioned_condensed_qp_is_a_counted_failure(params):
    # Np = 80 at 10 N: the condensed P is numerically indefinite; the step must not be
    # "solved" but counted and handled by the fallback. The sparse form solves it.
    z = np.array([0.0, 0.01, 0.0, 0.0])
    c = make_controller("mpc", PaperDesignModel(params), DT, {"horizon": 80})
    u, info = c(Observation(0.0, z, 10.0))
    assert info.status == ILL_CONDITIONED and info.fallback == "lqr" and c.qp_failures == 1
    assert abs(u) <= 10.0
    s = make_controller(
        "mpc", PaperDesignModel(params), DT, {"horizon": 80, "formulation": "sparse"}
    )
    assert s(Observation(0.0, z, 10.0))[1].status == "solved"
    # The paper's horizon is far from the limit, up to 40 N.
    short = make_controller("mpc", PaperDesignModel(params), DT)
    for f in (1.0, 10.0, 40.0):
        assert short(Observation(0.0, z, f))[1].status == "solved"
