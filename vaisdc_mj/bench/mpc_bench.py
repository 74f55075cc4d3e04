"""Benchmarks (``vaisdc-mj bench ...``): speed targets live here, not in tests.

``bench mpc`` measures, in one run and on one machine, the time of one control
step for the OSQP LTV-MPC (force preview, so ``A_k`` varies along the
horizon; the default condensed QP, and the sparse one beside it), the scipy
baseline (finite-difference and exact gradients), LQR, and
OSQP's own floor (a solve started at the exact solution of the same problem).
Every controller replays the same recorded sequence of observations from a
closed-loop run, so all see the same problems; the closed-loop wall time of a
10 s MPC run on the paper plant is measured too. Medians and ratios are what
count on a shared, noisy machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.bench.timing import summary_us
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.mpc import MPC
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.model.provenance import environment
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate

TARGETS = {
    "osqp_step_median_us_max": 60.0,
    # The active-set step at most this fraction of the OSQP condensed step, same run.
    "daqp_over_osqp_max": 0.5,
    # Every replayed DAQP plan within this of the exact box-QP optimum (bvls), N.
    "daqp_exact_error_max_n": 1e-6,
    "speedup_vs_scipy_min": 30.0,
    "closed_loop_10s_max_s": 0.2,
    # The Kalman filter in front of the MPC (mpc-kf) adds at most this to its step, same run.
    "kf_over_mpc_max": 1.3,
}


def _iterations(ctrl, observations: list[Observation]) -> float:
    ctrl.reset()
    return float(np.median([ctrl(o)[1].iterations for o in observations]))


def exact_plan(ctrl) -> np.ndarray:
    """The exact optimum of the box QP now in a condensed-form MPC, by bounded least squares.

    An independent method (scipy's bvls on the Cholesky factor of the condensed
    Hessian), against which both solvers' plans are checked.
    """
    from scipy.optimize import lsq_linear

    form = ctrl._form
    n = form.n
    rows = np.concatenate([np.arange(j + 1) for j in range(n)])
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
    H = np.zeros((n, n))
    H[rows, cols] = form._P_data
    H = H + np.triu(H, 1).T
    L = np.linalg.cholesky(H)
    lo, hi = ctrl.settings.u_min / form.D, ctrl.settings.u_max / form.D
    r = lsq_linear(L.T, -np.linalg.solve(L, form._q), bounds=(lo, hi), method="bvls", tol=1e-14)
    return form.D * r.x


def _exactness(params: ModelParams, dt: float, observations: list[Observation]) -> dict[str, float]:
    """Largest distance (N) of each solver's replayed plans from the exact box-QP optimum."""
    out = {}
    for solver in ("osqp", "daqp"):
        c = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": solver})
        c.reset()
        worst = 0.0
        for o in observations:
            _, info = c(o)
            worst = max(worst, float(np.max(np.abs(info.plan - exact_plan(c)))))
        out[f"{solver}_max"] = worst
    return out


def _replay(ctrl, observations: list[Observation], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        ctrl.reset()
        for obs in observations:
            t0 = time.perf_counter()
            ctrl(obs)
            out.append(time.perf_counter() - t0)
    return out


def bench_mpc(
    *, repeats: int = 3, scipy_steps: int = 100, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the MPC benchmark and return its JSON-ready record.

    Long: every MPC formulation and solver timed in one interleaved loop, so that their
    ratios come from the same moments of a noisy machine; split, the rounds would no longer
    interleave.
    """
    say = progress or (lambda _m: None)
    params = ModelParams()
    sc = get_scenario("linear")
    dt = sc.dt
    say("recording observations (mpc-preview on the linear preset)")
    rec = simulate(
        PaperPlant(params), make_controller("mpc-preview", PaperDesignModel(params), dt), sc
    )
    fs = sc.force.values(rec.t[0] + dt * np.arange(len(rec.t) + 10))
    obs = [
        Observation(
            t=float(rec.t[k]),
            z=rec.z[k].copy(),
            f_measured=float(rec.f[k]),
            f_preview=fs[k : k + 10],
        )
        for k in range(rec.n_steps)
    ]
    results: dict[str, Any] = {}
    osqp_ctrl = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": "osqp"})
    say(f"osqp ltv-mpc ({osqp_ctrl.settings.formulation} QP)")
    results["osqp_mpc"] = summary_us(_replay(osqp_ctrl, obs, repeats))
    results["osqp_mpc"]["iterations_median"] = _iterations(osqp_ctrl, obs)
    say("osqp ltv-mpc, sparse QP (states as variables)")
    sparse = make_controller("mpc-preview", PaperDesignModel(params), dt, {"formulation": "sparse"})
    results["osqp_mpc_sparse"] = summary_us(_replay(sparse, obs, repeats))
    results["osqp_mpc_sparse"]["iterations_median"] = _iterations(sparse, obs)
    say("osqp ltv-mpc through the public osqp API")
    pub = MPC(params, dt, osqp_ctrl.settings, fast_osqp=False)
    results["osqp_mpc_public_api"] = summary_us(_replay(pub, obs, repeats))

    say("osqp floor (solve started at the exact solution)")
    floor = []
    ctrl = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": "osqp"})
    for o in obs:
        ctrl(o)
        qp = ctrl._qp
        t0 = time.perf_counter()
        qp.solve()
        floor.append(time.perf_counter() - t0)
    results["osqp_floor"] = summary_us(floor)

    for warm in ("previous", "shifted", "none"):
        say(f"daqp ltv-mpc (active set, warm start {warm})")
        dq = make_controller(
            "mpc-preview", PaperDesignModel(params), dt, {"solver": "daqp", "warm_start": warm}
        )
        key = "daqp_mpc" if warm == "previous" else f"daqp_mpc_{warm}"
        results[key] = summary_us(_replay(dq, obs, repeats))
        results[key]["iterations_median"] = _iterations(dq, obs)
    say("daqp floor (its bare solve, the data already written)")
    floor = []
    dq = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": "daqp"})
    for o in obs:
        dq(o)
        t0 = time.perf_counter()
        dq._qp.model.solve()
        floor.append(time.perf_counter() - t0)
    results["daqp_floor"] = summary_us(floor)
    say("exactness: both solvers against the bounded least-squares optimum")
    results["exact_error_n"] = _exactness(params, dt, obs)

    say("lqr")
    results["lqr"] = summary_us(
        _replay(make_controller("lqr", PaperDesignModel(params), dt), obs, repeats)
    )

    say("the observer: mpc-kf against mpc, measured force, interleaved rounds")
    measured = [Observation(t=o.t, z=o.z, f_measured=o.f_measured) for o in obs]
    plain = make_controller("mpc", PaperDesignModel(params), dt)
    kf = make_controller("mpc-kf", PaperDesignModel(params), dt)
    rounds: dict[str, list[float]] = {"mpc_measured": [], "mpc_kf": []}
    ratio_rounds = []
    for _ in range(repeats):
        a, b = _replay(plain, measured, 1), _replay(kf, measured, 1)
        rounds["mpc_measured"] += a
        rounds["mpc_kf"] += b
        ratio_rounds.append(float(np.median(b) / np.median(a)))
    for key, samples in rounds.items():
        results[key] = summary_us(samples)
    results["kf_over_mpc_rounds"] = ratio_rounds

    step = max(1, len(obs) // scipy_steps)
    sub = obs[::step]
    for grad in ("finite-difference", "exact"):
        say(f"scipy baseline ({grad} gradient, {len(sub)} steps)")
        c = make_controller(
            "mpc-scipy", PaperDesignModel(params), dt, {"force_model": "preview", "gradient": grad}
        )
        results[f"scipy_mpc_{grad.replace('-', '_')}"] = summary_us(_replay(c, sub, 1))

    say("closed loop: 10 s, mpc on the paper plant")
    walls = []
    for _ in range(repeats):
        c = make_controller("mpc", PaperDesignModel(params), dt)
        t0 = time.perf_counter()
        simulate(PaperPlant(params), c, sc)
        walls.append(time.perf_counter() - t0)
    results["closed_loop_10s_mpc_s"] = {"median_s": float(np.median(walls)), "runs": walls}

    med = results["osqp_mpc"]["median_us"]
    ratios = {
        "scipy_fd_over_osqp": results["scipy_mpc_finite_difference"]["median_us"] / med,
        "scipy_exact_over_osqp": results["scipy_mpc_exact"]["median_us"] / med,
        "osqp_over_floor": med / results["osqp_floor"]["median_us"],
        "public_api_over_fast": results["osqp_mpc_public_api"]["median_us"] / med,
        "sparse_over_condensed": results["osqp_mpc_sparse"]["median_us"] / med,
        "daqp_over_osqp": results["daqp_mpc"]["median_us"] / med,
        "daqp_p99_over_osqp_p99": results["daqp_mpc"]["p99_us"] / results["osqp_mpc"]["p99_us"],
        "daqp_over_floor": results["daqp_mpc"]["median_us"] / results["daqp_floor"]["median_us"],
        "kf_over_mpc": results["mpc_kf"]["median_us"] / results["mpc_measured"]["median_us"],
    }
    checks = {
        "osqp_step_median_us_max": med <= TARGETS["osqp_step_median_us_max"],
        "speedup_vs_scipy_min": ratios["scipy_fd_over_osqp"] >= TARGETS["speedup_vs_scipy_min"],
        "speedup_vs_scipy_exact_gradient_min": ratios["scipy_exact_over_osqp"]
        >= TARGETS["speedup_vs_scipy_min"],
        "closed_loop_10s_max_s": results["closed_loop_10s_mpc_s"]["median_s"]
        <= TARGETS["closed_loop_10s_max_s"],
        "daqp_over_osqp_max": ratios["daqp_over_osqp"] <= TARGETS["daqp_over_osqp_max"],
        "daqp_exact_error_max_n": results["exact_error_n"]["daqp_max"]
        <= TARGETS["daqp_exact_error_max_n"],
        "kf_over_mpc_max": ratios["kf_over_mpc"] <= TARGETS["kf_over_mpc_max"],
    }
    return {
        "benchmark": "mpc",
        "results": results,
        "ratios": ratios,
        "targets": TARGETS,
        "met": checks,
        "setup": {
            "scenario": sc.to_dict(),
            "force_model": "preview",
            "replayed_steps": len(obs),
            "repeats": repeats,
            "mpc_settings": {
                **{
                    k: getattr(osqp_ctrl.settings, k)
                    for k in (
                        "horizon",
                        "formulation",
                        "eps_abs",
                        "eps_rel",
                        "check_termination",
                        "warm_start",
                    )
                },
                "rho": osqp_ctrl.rho,
            },
        },
        **environment(),
    }
