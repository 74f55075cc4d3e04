"""The fair PID tuning: a documented optimisation on training scenarios.

Objective: the MPC's own quadratic cost (eq. 14 weights, ``Q = diag(100, 1,
1000, 1)``, ``R = 0.1``) integrated over two *training* scenarios that differ
from the evaluation presets (a seeded runout and a linear force with other
coefficients and initial deflections), with the same +-10 N saturation the MPC
has. A run that does not complete or collapses costs a large penalty. So the
PID is tuned for exactly what the MPC optimises, on data the evaluation does
not use.

Search: Nelder-Mead over the logarithms of the four PD gains and of the two
integral times ``T_i = kp / ki`` (the integral gains keep the sign of their
proportional gains), started from the PID that matches the discrete LQR gains
at 2 N (``u = -K z`` read as ``kp_th = -K1``, ``kd_th = -K3``, ``kp_x = -K0 / K1``,
``kd_x = -K2 / K1``) with weak integral action (``T_i = 20 s``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import minimize

from vaisdc_mj.controllers.lqr import PAPER_Q, PAPER_R
from vaisdc_mj.controllers.pid import PID, PIDSettings
from vaisdc_mj.controllers.riccati import riccati
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import LinearForce, RunoutForce, Scenario
from vaisdc_mj.sim.simulation import simulate

__all__ = ["training_scenarios", "objective", "lqr_matched_pid", "tune_pid", "PENALTY"]

#: Cost of a run that collapses or fails, per scenario.
PENALTY = 1e6


def training_scenarios() -> list[Scenario]:
    """The two training scenarios (not the evaluation presets)."""
    return [
        Scenario(
            name="train-runout",
            force=RunoutForce.from_seed(20240607, 8.0),
            initial_state=(0.0, 0.15, 0.0, 0.0),
            duration=8.0,
            seed=20240607,
        ),
        Scenario(
            name="train-linear",
            force=LinearForce(a=0.3, b=1.5),
            initial_state=(0.05, -0.25, 0.0, 0.0),
            duration=8.0,
        ),
    ]


def quadratic_cost(z: np.ndarray, u: np.ndarray, dt: float) -> float:
    """``sum_k (z_k' Q z_k + R u_k^2) dt`` with the paper's weights."""
    q = np.asarray(PAPER_Q)
    return float((np.sum(z[1:] ** 2 * q) + PAPER_R * np.sum(u**2)) * dt)


def objective(settings: PIDSettings, params: ModelParams, scenarios: list[Scenario]) -> float:
    """Sum of `quadratic_cost` over ``scenarios``, with `PENALTY` for a failed run."""
    total = 0.0
    for sc in scenarios:
        tr = simulate(PaperPlant(params), PID(params, sc.dt, settings), sc)
        if not tr.completed or np.any(np.abs(tr.z[:, 1]) >= sc.theta_fail):
            total += PENALTY * (2.0 - tr.t[-1] / sc.duration)
        else:
            total += quadratic_cost(tr.z, tr.u, sc.dt)
    return total


def lqr_matched_pid(params: ModelParams, dt: float, f: float = 2.0) -> PIDSettings:
    """The PD gains that reproduce the discrete LQR law at force ``f`` (see module doc)."""
    _, K = riccati(params, f, np.diag(PAPER_Q), PAPER_R, dt)
    k = K[0]
    kp_th, kd_th = -k[1], -k[3]
    kp_x, kd_x = -k[0] / k[1], -k[2] / k[1]
    return PIDSettings(
        kp_theta=kp_th,
        ki_theta=kp_th / 20.0,
        kd_theta=kd_th,
        kp_x=kp_x,
        ki_x=kp_x / 20.0,
        kd_x=kd_x,
    )


def _to_settings(p: np.ndarray, base: PIDSettings) -> PIDSettings:
    kp_th, kd_th = base.kp_theta * math.exp(p[0]), base.kd_theta * math.exp(p[1])
    kp_x, kd_x = base.kp_x * math.exp(p[2]), base.kd_x * math.exp(p[3])
    ti_th, ti_x = 20.0 * math.exp(p[4]), 20.0 * math.exp(p[5])
    return dataclasses.replace(
        base,
        kp_theta=kp_th,
        kd_theta=kd_th,
        kp_x=kp_x,
        kd_x=kd_x,
        ki_theta=kp_th / ti_th,
        ki_x=kp_x / ti_x,
    )


def tune_pid(
    params: ModelParams | None = None,
    *,
    max_evals: int = 400,
    progress: Callable[[int, float], None] | None = None,
) -> dict[str, Any]:
    """Run the optimisation; return the record stored in ``data/pid_fair.json``."""
    params = params or ModelParams()
    scenarios = training_scenarios()
    dt = scenarios[0].dt
    base = lqr_matched_pid(params, dt)
    count = [0]

    def f(p: np.ndarray) -> float:
        count[0] += 1
        v = objective(_to_settings(p, base), params, scenarios)
        if progress:
            progress(count[0], v)
        return v

    p0 = np.zeros(6)
    j0 = objective(base, params, scenarios)
    res = minimize(
        f,
        p0,
        method="Nelder-Mead",
        options={
            "maxfev": max_evals,
            "xatol": 1e-3,
            "fatol": 1e-6 * max(j0, 1.0),
            "initial_simplex": None,
        },
    )
    best = _to_settings(res.x, base)
    gains = {
        k: float(getattr(best, k))
        for k in ("kp_theta", "ki_theta", "kd_theta", "kp_x", "ki_x", "kd_x")
    }
    return {
        "gains": gains,
        "objective": float(res.fun),
        "initial_objective": float(j0),
        "initial_gains": {k: float(getattr(base, k)) for k in gains},
        "evaluations": int(res.nfev),
        "optimizer": "scipy.optimize.minimize(method='Nelder-Mead')",
        "max_evals": max_evals,
        "fixed": {
            "tau_d": base.tau_d,
            "theta_ref_limit": base.theta_ref_limit,
            "u_min": base.u_min,
            "u_max": base.u_max,
        },
        "training_scenarios": [sc.to_dict() for sc in scenarios],
        "model": dataclasses.asdict(params),
        "note": "Produced by `vaisdc-mj tune-pid`; objective: the MPC's quadratic cost "
        "(see vaisdc_mj/studies/designing/tuning.py).",
    }
