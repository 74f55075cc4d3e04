"""The active-set backend: exact on the box QP, warm-startable, failures counted."""

import numpy as np
import pytest

from vaisdc_mj.bench.mpc_bench import exact_plan
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario
from vaisdc_mj.sim.simulation import simulate

DT = 0.02


@pytest.mark.parametrize("solver, tol", [("daqp", 1e-6), ("osqp", 0.5)])
def test_both_backends_reach_the_bvls_optimum_with_active_bounds(solver, tol):
    ctrl = make_controller("mpc", PaperDesignModel(ModelParams()), DT, {"solver": solver})
    rng = np.random.default_rng(3)
    active = 0
    errs = []
    for _ in range(60):
        z = rng.normal(0.0, [0.05, 0.15, 0.1, 0.5])
        ctrl.reset()
        u, info = ctrl(Observation(t=0.0, z=z, f_measured=float(rng.uniform(0.5, 8.0))))
        exact = exact_plan(ctrl)
        errs.append(np.max(np.abs(info.plan - exact)))
        active += int(np.any(np.abs(exact) >= 10.0 - 1e-9))
    assert active >= 10  # the bounds matter in these states
    assert max(errs) <= tol
    if solver == "osqp":  # ADMM stops at its tolerance: the active set is exact, OSQP is not
        assert max(errs) > 1e-6


def test_daqp_warm_start_from_the_working_set():
    obs = Observation(0.0, np.array([0.0, 0.3, 0.0, 0.0]), 2.0)  # saturating: bounds active
    iters = {}
    for ws in ("none", "previous"):
        c = make_controller("mpc", PaperDesignModel(ModelParams()), DT, {"warm_start": ws})
        iters[ws] = [c(obs)[1].iterations for _ in range(3)]
    assert iters["none"][0] == iters["none"][1] == iters["none"][2] >= 2
    assert iters["previous"][0] == iters["none"][0] and max(iters["previous"][1:]) <= 1


def test_warm_starts_never_change_the_answer():
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0.0, 0.2, 0.0, 0.0), duration=1.0)
    us = [
        simulate(
            PaperPlant(),
            make_controller("mpc", PaperDesignModel(ModelParams()), DT, {"warm_start": w}),
            sc,
        ).u
        for w in ("none", "previous", "shifted")
    ]
    np.testing.assert_allclose(us[1], us[0], atol=1e-9)
    np.testing.assert_allclose(us[2], us[0], atol=1e-9)


def test_a_failing_active_set_solve_is_counted_and_falls_back():
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0.0, 0.3, 0.0, 0.0), duration=0.6)
    ctrl = make_controller(
        "mpc", PaperDesignModel(ModelParams()), DT, {"max_iter": 1, "warm_start": "none"}
    )
    tr = simulate(PaperPlant(), ctrl, sc)
    assert ctrl.qp_failures > 0 and "iteration limit reached" in set(tr.status)
    assert np.all(tr.fallback[tr.status != "solved"] != "")
    assert tr.completed


def test_daqp_needs_the_condensed_form():
    with pytest.raises(ConfigError, match="condensed"):
        make_controller(
            "mpc", PaperDesignModel(ModelParams()), DT, {"solver": "daqp", "formulation": "sparse"}
        )
    assert (
        make_controller(
            "mpc", PaperDesignModel(ModelParams()), DT, {"formulation": "sparse"}
        ).settings.backend
        == "osqp"
    )


def test_an_exact_primal_pays_on_osqp_only_with_its_implied_duals():
    """The oracle of a learned warm start: the exact U (from DAQP) and the duals it implies."""
    from vaisdc_mj.controllers.mpc import _implied_dual

    rng = np.random.default_rng(5)
    cold, primal, both = [], [], []
    for _ in range(30):
        obs = Observation(
            0.0, rng.normal(0.0, [0.05, 0.15, 0.1, 0.5]), float(rng.uniform(0.5, 8.0))
        )
        d = make_controller("mpc", PaperDesignModel(ModelParams()), DT, {"warm_start": "none"})
        d.record_solution = True
        d(obs)
        x, y_daqp = d._w
        ct = {"solver": "osqp", "check_termination": 1}
        c = make_controller(
            "mpc", PaperDesignModel(ModelParams()), DT, {**ct, "warm_start": "none"}
        )
        cold.append(c(obs)[1].iterations)
        f = c._form
        y = _implied_dual(f._P_data, f._q, x, f.D, -10.0, 10.0)
        np.testing.assert_allclose(y, y_daqp, atol=1e-8)  # KKT gives DAQP's duals back
        for dual, out in ((np.zeros_like(y), primal), (y, both)):
            w = make_controller(
                "mpc", PaperDesignModel(ModelParams()), DT, {**ct, "warm_start": "previous"}
            )
            w._prepare(obs)
            w._qp.warm_start(x, dual)
            out.append(w._qp.solve()[1])
    assert np.mean(primal) > 0.8 * np.mean(cold)  # the primal alone buys little
    assert max(both) <= 2  # primal and dual: OSQP stops at its first checks
