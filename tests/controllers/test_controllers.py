import math

import numpy as np
import pytest

from vaisdc_mj.controllers import CONTROLLERS, make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.lqr import LQR, LQRSettings
from vaisdc_mj.controllers.mpc import MPC, MPCSettings
from vaisdc_mj.controllers.pid import PID, fair_settings, fair_tuning, paper_literal_settings
from vaisdc_mj.controllers.riccati import riccati, riccati_table
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario, get_scenario
from vaisdc_mj.sim.simulation import simulate

DT = 0.02
Q = np.diag([100.0, 1.0, 1000.0, 1.0])


def test_mpc_long_horizon_unconstrained_equals_lqr(params):
    table = riccati_table(params, Q, 0.1, DT)
    f = table.forces[40]  # a grid node: the terminal cost is the exact Riccati solution
    tight = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200000, "polishing": True}
    mpc = make_controller("mpc", PaperDesignModel(params), DT, {"horizon": 40, **tight})
    _, K = riccati(params, f, Q, 0.1, DT)
    rng = np.random.default_rng(1)
    for _ in range(5):
        z = rng.normal(scale=[0.002, 0.002, 0.002, 0.002])
        u, info = mpc(Observation(0.0, z, f))
        u_lqr = -float(K[0] @ z)
        assert info.status == "solved"
        assert abs(u_lqr) < 5.0  # bounds inactive
        assert u == pytest.approx(u_lqr, rel=1e-5, abs=1e-8)


def test_mpc_equals_lqr_for_any_horizon_with_riccati_terminal(params):
    table = riccati_table(params, Q, 0.1, DT)
    f = table.forces[60]
    _, K = riccati(params, f, Q, 0.1, DT)
    z = np.array([0.001, -0.002, 0.0005, 0.001])
    for N in (1, 5, 10):
        mpc = make_controller(
            "mpc",
            PaperDesignModel(params),
            DT,
            {"horizon": N, "eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100000},
        )
        u, _ = mpc(Observation(0.0, z, f))
        assert u == pytest.approx(-float(K[0] @ z), rel=1e-4)


def test_riccati_table_interpolation_close_to_exact(params):
    table = riccati_table(params, Q, 0.1, DT)
    for i in (10, 70, 150):
        f = 0.5 * (table.forces[i] + table.forces[i + 1])
        P_int, K_int = table.at(f)
        P, K = riccati(params, f, Q, 0.1, DT)
        np.testing.assert_allclose(P_int, P, rtol=2e-3)
        np.testing.assert_allclose(K_int, K[0], rtol=2e-3)


@pytest.mark.parametrize("name", ["mpc", "mpc-preview", "mpc-literal", "mpc-scipy", "lqr", "pid"])
def test_inputs_never_leave_bounds(params, name):
    sc = Scenario(force=ConstantForce(1.0), initial_state=(0.0, 0.6, 0.0, 0.0), duration=2.0)
    tr = simulate(PaperPlant(params), make_controller(name, PaperDesignModel(params), DT), sc)
    assert np.max(np.abs(tr.u)) <= 10.0
    if name != "mpc-literal":  # the literal MPC asks for little and lets the tool fall
        assert np.max(np.abs(tr.u)) == pytest.approx(10.0)  # the bound was active


@pytest.mark.parametrize("scenario", ["linear", "runout"])
@pytest.mark.parametrize("theta0", [-0.3, -0.1, 0.15, 0.3])
@pytest.mark.parametrize("name", ["mpc", "lqr"])
def test_mpc_and_lqr_regulate_from_03_rad(params, scenario, theta0, name):
    import dataclasses

    sc = dataclasses.replace(get_scenario(scenario), initial_state=(0.0, theta0, 0.0, 0.0))
    tr = simulate(PaperPlant(params), make_controller(name, PaperDesignModel(params), DT), sc)
    m = compute_metrics(tr)
    assert tr.completed and m["qp_failures"] == 0
    assert m["settling_time"] is not None and m["settling_time"] < 3.0
    assert np.max(np.abs(tr.z[tr.t > 3.0, 1])) < 0.01


def test_literal_mpc_lets_theta_fall(params):
    # The paper's literal settings (Np = Nc = 10 at 0.02 s, no terminal cost).
    tr = simulate(
        PaperPlant(params),
        make_controller("mpc-literal", PaperDesignModel(params), DT),
        get_scenario("linear"),
    )
    m = compute_metrics(tr)
    assert m["collapsed"] and not m["stable"]
    first = tr.t[np.argmax(np.abs(tr.z[:, 1]) >= math.pi / 2)]
    assert first < 1.0  # "theta falls within a second"


def test_public_and_fast_osqp_paths_agree(params):
    sc = get_scenario("linear")
    sc = Scenario(force=sc.force, initial_state=sc.initial_state, duration=2.0)
    osqp = MPCSettings(force_model="preview", solver="osqp")
    a = simulate(PaperPlant(params), MPC(params, DT, osqp), sc)
    fast_off = MPC(params, DT, osqp, fast_osqp=False)
    assert not fast_off._qp.fast
    b = simulate(PaperPlant(params), fast_off, sc)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.iterations, b.iterations)


def test_qp_failure_is_counted_and_falls_back(params):
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0.0, 0.2, 0.0, 0.0), duration=1.0)
    ctrl = make_controller(
        "mpc", PaperDesignModel(params), DT, {"max_iter": 3, "check_termination": 1}
    )
    tr = simulate(PaperPlant(params), ctrl, sc)
    m = compute_metrics(tr)
    assert m["qp_failures"] > 0
    assert m["qp_failures"] == m["fallbacks"]
    assert set(tr.fallback) <= {"", "shifted", "lqr"} and "lqr" in set(tr.fallback)
    assert set(tr.status) - {"solved"}  # the statuses themselves are kept
    assert np.max(np.abs(tr.u)) <= 10.0


def test_scipy_baseline_matches_osqp(params):
    sc = Scenario(force=ConstantForce(2.0), initial_state=(0.0, 0.2, 0.0, 0.0), duration=1.0)
    tight = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000, "polishing": True}
    a = simulate(
        PaperPlant(params), make_controller("mpc", PaperDesignModel(params), DT, tight), sc
    )
    b = simulate(
        PaperPlant(params),
        make_controller("mpc-scipy", PaperDesignModel(params), DT, {"gradient": "exact"}),
        sc,
    )
    np.testing.assert_allclose(a.u, b.u, atol=2e-3)


def test_continuous_lqr_chatters_at_the_sample_rate(params):
    # The paper's solve_continuous_are gains, sampled at 0.02 s, bang between the bounds.
    tr = simulate(
        PaperPlant(params),
        make_controller("lqr-continuous", PaperDesignModel(params), DT),
        get_scenario("linear"),
    )
    late = tr.u[tr.t[:-1] > 5.0]
    assert np.mean(np.abs(late) >= 10.0 - 1e-9) > 0.5
    tr2 = simulate(
        PaperPlant(params),
        make_controller("lqr", PaperDesignModel(params), DT),
        get_scenario("linear"),
    )
    assert np.max(np.abs(tr2.u[tr2.t[:-1] > 5.0])) < 1.0


def test_lqr_schedule_and_fixed_design(params):
    sched = LQR(params, DT, LQRSettings())
    fixed = LQR(params, DT, LQRSettings(schedule=False, design_force=2.0))
    z = np.array([0.0, 0.01, 0.0, 0.0])
    u2, _ = fixed(Observation(0.0, z, 2.0))
    u5, _ = fixed(Observation(0.0, z, 5.0))
    assert u2 == u5
    assert sched(Observation(0.0, z, 5.0))[0] != sched(Observation(0.0, z, 2.0))[0]


def test_pid_literal_is_unsaturated_and_lightly_damped(params):
    tr = simulate(
        PaperPlant(params),
        make_controller("pid-literal", PaperDesignModel(params), DT),
        get_scenario("linear"),
    )
    m = compute_metrics(tr)
    assert m["peak_u"] > 100.0  # hundreds of newtons, as in the paper's Figs. 7 and 13
    assert tr.u.min() < -100.0 and tr.u.max() > 100.0
    assert m["settling_time"] is not None and m["settling_time"] > 3.0
    zero_crossings = np.sum(np.diff(np.sign(tr.z[:, 1])) != 0)
    assert zero_crossings > 20  # it rings


def test_pid_anti_windup_limits_the_integrator(params):
    s = fair_settings()
    pid_aw = PID(params, DT, s)
    import dataclasses

    pid_no = PID(params, DT, dataclasses.replace(s, anti_windup=False))
    z = np.array([0.0, 0.5, 0.0, 0.0])
    for k in range(100):
        pid_aw(Observation(k * DT, z, 2.0))
        pid_no(Observation(k * DT, z, 2.0))
    assert abs(pid_aw._ith) < abs(pid_no._ith) / 10


def test_fair_tuning_record_is_reproducible(params):
    from vaisdc_mj.studies.designing.tuning import lqr_matched_pid, objective, training_scenarios

    rec = fair_tuning()
    scs = training_scenarios()
    # The committed objective is what the committed gains actually score ...
    assert objective(fair_settings(), params, scs) == pytest.approx(rec["objective"], rel=1e-9)
    # ... and the optimisation improved on its start.
    start = lqr_matched_pid(params, DT)
    assert objective(start, params, scs) == pytest.approx(rec["initial_objective"], rel=1e-9)
    assert rec["objective"] < rec["initial_objective"]


def test_literal_pid_settings_are_unbounded():
    s = paper_literal_settings()
    assert s.u_min == -math.inf and s.u_max == math.inf and not s.anti_windup


@pytest.mark.parametrize(
    "name, overrides, word",
    [
        ("mpc", {"horizon": 5, "control_horizon": 6}, "control_horizon"),
        ("mpc", {"Q": [1.0, -1.0, 1.0, 1.0]}, "positive semi-definite"),
        ("mpc", {"Q": [1.0, 1.0]}, "entries"),
        ("mpc", {"R": 0.0}, "mpc.R"),
        ("mpc", {"R": -1.0}, "mpc.R"),
        ("mpc", {"u_min": 10.0, "u_max": 10.0}, "u_min"),
        ("mpc", {"horizon": 0}, "horizon"),
        ("mpc", {"terminal": "lqr"}, "terminal"),
        ("mpc", {"bogus": 1}, "unknown setting controllers.mpc.bogus"),
        ("mpc", {"horizon": "ten"}, "wrong type"),
        ("lqr", {"R": float("nan")}, "lqr.R"),
        ("lqr", {"u_min": 5.0, "u_max": -5.0}, "u_min"),
        ("pid", {"tau_d": -1.0}, "tau_d"),
        ("mpc-scipy", {"horizon": 3, "control_horizon": 4}, "control_horizon"),
    ],
)
def test_bad_controller_settings(params, name, overrides, word):
    with pytest.raises(ConfigError) as e:
        make_controller(name, PaperDesignModel(params), DT, overrides)
    assert word in str(e.value) and "\n" not in str(e.value)


def test_unknown_controller(params):
    with pytest.raises(ConfigError, match="unknown controller 'mpcc'; expected one of"):
        make_controller("mpcc", PaperDesignModel(params), DT)


@pytest.mark.parametrize("dt", [0.0, -0.02, float("nan")])
def test_bad_control_period(params, dt):
    with pytest.raises(ConfigError, match="dt"):
        make_controller("mpc", PaperDesignModel(params), dt)


@pytest.mark.parametrize("name", sorted(n for n in CONTROLLERS if not n.startswith("vae")))
def test_nan_state_is_detected(params, name):  # the VAE variants: tests/controllers/test_vae.py
    from vaisdc_mj.model.errors import NumericalError

    ctrl = make_controller(name, _model_for(name, params), DT)
    with pytest.raises(NumericalError, match="not finite"):
        ctrl(Observation(0.0, np.array([0.0, float("nan"), 0.0, 0.0]), 2.0, np.full(10, 2.0)))


def _model_for(name, params):
    # The paper's model, or for a controller reading the base moment (which the paper's
    # pinned link has none of) its ZOH tabulated with a base-moment row.
    from vaisdc_mj.model.design import TabulatedDesignModel

    paper = PaperDesignModel(params)
    if name != "lqg-strain":
        return paper
    forces = np.array([0.5, 2.0, 8.0, 40.0])
    Ad, Bd = paper.discrete_batch(forces, DT)
    rows = np.tile([0.0, 1.4, 0.0, 0.01], (4, 1))
    return TabulatedDesignModel(forces, Ad, Bd, DT, outputs={"base-moment": rows})


def _law_cases(params):
    import dataclasses

    fair = fair_settings()
    return {
        "lqr": lambda: make_controller("lqr", PaperDesignModel(params), DT),
        "lqr-fixed": lambda: LQR(params, DT, LQRSettings(schedule=False)),
        "lqr-continuous": lambda: make_controller("lqr-continuous", PaperDesignModel(params), DT),
        "pid": lambda: make_controller("pid", PaperDesignModel(params), DT),
        "pid-literal": lambda: make_controller("pid-literal", PaperDesignModel(params), DT),
        # Saturating limits and integral action, so that the anti-windup branches run.
        "pid-windup": lambda: PID(
            params,
            DT,
            dataclasses.replace(
                fair, ki_theta=40.0, ki_x=-0.5, theta_ref_limit=0.05, u_min=-3.0, u_max=3.0
            ),
        ),
        "mpc": lambda: make_controller("mpc", PaperDesignModel(params), DT),
        "mpc-osqp": lambda: make_controller("mpc-osqp", PaperDesignModel(params), DT),
        "mpc-literal": lambda: make_controller("mpc-literal", PaperDesignModel(params), DT),
        "mpc-shifted": lambda: make_controller(
            "mpc", PaperDesignModel(params), DT, {"warm_start": "shifted"}
        ),
        "mpc-cold": lambda: make_controller(
            "mpc-osqp", PaperDesignModel(params), DT, {"warm_start": "none"}
        ),
        # Np = 60: the condensed QP is too ill-conditioned to solve at the larger forces,
        # so the shifted-plan and LQR fallbacks run.
        "mpc-long": lambda: make_controller("mpc", PaperDesignModel(params), DT, {"horizon": 60}),
    }


_LAW_CASES = [
    "lqr",
    "lqr-fixed",
    "lqr-continuous",
    "pid",
    "pid-literal",
    "pid-windup",
    "mpc",
    "mpc-osqp",
    "mpc-literal",
    "mpc-shifted",
    "mpc-cold",
    "mpc-long",
]


@pytest.mark.parametrize("case", _LAW_CASES)
def test_batch_laws_equal_the_controllers_call_by_call(params, case):
    """A group's `BatchLaw` gives each row the input its controller gives, bit for bit,
    with rows dropping out and coming back (episodes of a batch end at different times);
    an optimiser's report gives each row its call's iterations, status, fallback and plan,
    and each row's solver state (warm start, failure count) advances as its call's."""
    make = _law_cases(params)[case]
    n = 6
    group, alone = [make() for _ in range(n)], [make() for _ in range(n)]
    for c in group + alone:
        c.reset()
    assert len({c.batch_key() for c in group}) == 1 and group[0].batch_key() is not None
    law = group[0].batch_law(group)
    rng = np.random.default_rng(3)
    saturated, fallbacks = 0, set()
    for k in range(80):
        rows = np.flatnonzero(rng.random(n) < 0.8)
        z = rng.normal(0.0, [0.02, 0.3, 0.1, 2.0], (rows.size, 4))
        f = rng.uniform(0.0, 45.0, rows.size)  # beyond the gain table's ends too
        if k % 9 == 4:
            f[0] = 600.0  # beyond the MPC's series: its closed-form model
        u = law(rows, z, f)
        rep = law.report()
        for j, i in enumerate(rows):
            ui, info = alone[i](Observation(k * DT, z[j], float(f[j])))
            assert u[j] == ui, (case, k, i)
            saturated += abs(ui) >= 3.0
            if rep is None:
                assert info.status == "explicit"
                continue
            assert (rep.iterations[j], rep.status[j], rep.fallback[j]) == (
                info.iterations,
                info.status,
                info.fallback,
            ), (case, k, i)
            assert (rep.plans[j] is None) == (info.plan is None)
            assert info.plan is None or np.array_equal(rep.plans[j], info.plan)
            fallbacks.add(info.fallback)
    if case == "pid-windup":
        assert saturated > 20  # the saturated branches were exercised
    if case.startswith("mpc"):
        assert [c.qp_failures for c in group] == [c.qp_failures for c in alone]
    if case == "mpc-long":
        assert fallbacks == {"", "shifted", "lqr"}


def _refined_table(solve):
    from vaisdc_mj.controllers.riccati import RiccatiTable, _refine

    nodes = {float(f): solve(float(f)) for f in np.geomspace(0.25, 40.0, 160)}
    added = _refine(nodes, solve)
    fs = sorted(nodes)
    K = np.array([nodes[f][1][0] for f in fs])
    return RiccatiTable(tuple(fs), np.array([nodes[f][0] for f in fs]), K), added


def test_a_gain_table_does_not_blend_a_sign_flip_across_a_grid_interval():
    # A gain that flips sign at 2 N over 1e-3 N (as at a loss of controllability): the
    # table bisects the interval around it, so one grid interval no longer blends +10
    # and -10 into ~0 over a whole geometric step; a smooth gain is left alone.
    from vaisdc_mj.controllers.riccati import FLIP_WIDTH

    def solve(f):
        return np.eye(4), np.array([[10.0 * np.tanh((f - 2.0) / 1e-3), 1.0, 1.0, 1.0]])

    table, _ = _refined_table(solve)
    fs = table.forces
    i = int(np.searchsorted(fs, 2.0))
    assert fs[i] - fs[i - 1] <= FLIP_WIDTH * fs[i] * 1.0001
    for f in (1.99, 2.01):  # within the old interval, away from the flip itself
        assert table.gain(f)[0] == pytest.approx(solve(f)[1][0, 0], rel=1e-3)
    _, added = _refined_table(lambda f: (np.eye(4), np.array([[f, 1.0, 1.0, 1.0]])))
    assert added == 0


def test_a_gain_table_follows_a_gain_that_changes_fast_without_changing_sign():
    # A pole's sides (K ~ 1 / |f - 2.4|, sign kept, up to 100): a flip test alone leaves
    # the geometric grid there, 30% off between nodes; changes of at most CHANGE_SHARE per interval put
    # the interpolation within a few tenths of a percent. An entry of rounding noise
    # (1e-15 of the largest) is not refined.
    from vaisdc_mj.controllers.riccati import CHANGE_SHARE

    def solve(f):
        k = np.array([[1.0 / np.hypot(f - 2.4, 1e-2), 1.0, 1e-15 * np.sin(1e3 * f), 1.0]])
        return np.eye(4), k

    table, added = _refined_table(solve)
    assert 0 < added < 400
    K = np.asarray(table.K)[:, 0]
    big = K > 2.0  # (the entry's median is about 1.3: smaller values meet the floor)
    step = np.abs(np.diff(K)) / np.maximum(K[1:], K[:-1])
    assert step[big[1:] & big[:-1]].max() <= CHANGE_SHARE
    f = np.linspace(2.41, 3.0, 97)
    exact = np.array([solve(x)[1][0, 0] for x in f])
    assert np.abs(table.gains(f)[:, 0] - exact).max() < 3e-3 * exact.max()
    assert np.abs(table.gains(f)[:, 0] / exact - 1).max() < 0.02


def test_the_oracle_gain_table_is_right_at_the_buckling_band():
    # The clamped N = 10 chain's oracle on the runout's range: at 2.465-2.49 N, just past
    # the buckling load (2.4686 N), the geometric grid's gain was 17-95% off the DARE at
    # the force and the loop's radius up to 0.0042 too large; now within 0.3% and 3e-4.
    from vaisdc_mj.controllers.lqr import LQR
    from vaisdc_mj.controllers.riccati import riccati
    from vaisdc_mj.sim.plants import table_settings
    from vaisdc_mj.studies.designing.linearize import (
        closed_loop_radius,
        force_grid,
        full_state_model,
        linearize_plant,
        loop_status,
    )
    from vaisdc_mj.studies.designing.stability import chain

    plant = chain(table_settings({"segments": 10, "base": "clamped"}, "mujoco"))
    grid, onset = force_grid(plant, 0.68, 4.17, 41)
    assert 2.46 < onset < 2.47
    model = full_state_model(plant, grid, 0.02)
    lqr = LQR(model, 0.02)
    Q = model.C.T @ np.diag(lqr.settings.Q) @ model.C
    for f in np.linspace(2.465, 2.49, 11):
        exact = riccati(model, float(f), Q, lqr.settings.R, 0.02)[1][0]
        table = lqr.gain(float(f))
        assert np.abs(table - exact).max() < 3e-3 * np.abs(exact).max(), f
        lin = linearize_plant(plant, float(f), stepped=False)
        assert closed_loop_radius(lin, table) == pytest.approx(
            closed_loop_radius(lin, exact), abs=3e-4
        )
    # At the load the buckling mode is one no input reaches, at |eig| 1 whatever the gain:
    # marginal, not unstable; stable off it, and unstable past it without control.
    at = linearize_plant(plant, onset, stepped=False)
    assert loop_status(at, lqr.gain(onset)) == (pytest.approx(1.0, abs=1e-5), "marginal")
    assert loop_status(linearize_plant(plant, 2.0, stepped=False), lqr.gain(2.0))[1] == "stable"
    past = linearize_plant(plant, 3.0, stepped=False)
    assert loop_status(past, np.zeros(len(past.states)))[1] == "unstable"
