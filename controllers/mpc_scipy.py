"""Baseline MPC with ``scipy.optimize.minimize`` (the paper's solver, section 3.1).

Same cost (eq. 14, with the same terminal options), bounds and prediction model
as `controllers.mpc.MPC`, condensed onto the inputs and rebuilt every step in
numpy, then minimised with L-BFGS-B (what ``minimize`` picks for a bounded
problem) from the shifted previous plan. By default the gradient comes from
finite differences, as the paper's "default solver settings" give;
``gradient="exact"`` supplies the analytic one (a stronger baseline). It exists
for the performance comparison (``vaisdc-mj bench mpc``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from vaisdc_mj.controllers.base import (
    ControlInfo,
    Controller,
    Observation,
    check_state,
)
from vaisdc_mj.controllers.mpc import PlanFallback
from vaisdc_mj.controllers.mpc_settings import MPCProblem
from vaisdc_mj.controllers.riccati import check_weights, riccati_table
from vaisdc_mj.model.design import DesignModel, design_model
from vaisdc_mj.model.errors import ConfigError, check_choice, check_positive
from vaisdc_mj.model.params import ModelParams

__all__ = ["ScipyMPC", "ScipyMPCSettings", "condense"]


@dataclass(frozen=True)
class ScipyMPCSettings(MPCProblem):
    """Settings of the scipy baseline: the MPC's problem (`MPCProblem`) and its solver.

    Attributes:
        tol: ``minimize``'s ``tol``.
        max_iter: Iteration limit.
        gradient: ``"finite-difference"`` (the paper's defaults) or ``"exact"``.
    """

    tol: float = 1e-10
    max_iter: int = 1000
    gradient: str = "finite-difference"

    def __post_init__(self) -> None:
        self.check_problem("mpc_scipy")
        check_positive("mpc_scipy.tol", self.tol)
        check_choice("mpc_scipy.gradient", self.gradient, ("finite-difference", "exact"))

    @property
    def nc(self) -> int:
        """The control horizon ``Nc``."""
        return self.horizon if self.control_horizon is None else self.control_horizon


def condense(
    Ad: np.ndarray, Bd: np.ndarray, Nc: int, Qs: list[np.ndarray], R: float, z0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(H, g)`` with ``J(U) = U'HU + 2 g'U + const`` for the horizon's model.

    ``Ad`` (Np, 4, 4), ``Bd`` (Np, 4); ``Qs[i]`` weighs ``z_{i+1}``; inputs after ``Nc``
    repeat ``u_{Nc-1}``.
    """
    Np = Ad.shape[0]
    Phi = np.eye(4)
    Gam = np.zeros((4, Nc))
    H = R * np.eye(Nc)
    g = np.zeros(Nc)
    for k in range(Np):
        Phi = Ad[k] @ Phi
        Gam = Ad[k] @ Gam
        Gam[:, min(k, Nc - 1)] += Bd[k]
        QG = Qs[k] @ Gam
        H += Gam.T @ QG
        g += QG.T @ (Phi @ z0)
    return H, g


class ScipyMPC(Controller):
    """Condensed MPC minimised by ``scipy.optimize.minimize`` (L-BFGS-B).

    Args:
        model: The design model (`DesignModel`; `ModelParams` are taken as the paper's).
        dt: Control period (s).
        settings: Baseline settings.
    """

    def __init__(
        self,
        model: DesignModel | ModelParams,
        dt: float,
        settings: ScipyMPCSettings | None = None,
    ):
        self.design = design_model(model)
        self.dt = check_positive("dt", dt)
        self.settings = s = settings or ScipyMPCSettings()
        self.Np, self.Nc = s.horizon, s.nc
        self.preview_steps = self.Np if s.force_model == "preview" else 0
        self._Q, self._R = check_weights(s.Q, s.R, "mpc_scipy")
        self._table = riccati_table(self.design, self._Q, self._R, dt)
        self._bounds = [(s.u_min, s.u_max)] * self.Nc
        self._fb = PlanFallback(self._table, self.Nc, s.u_min, s.u_max)
        self.reset()

    def reset(self) -> None:
        """Drop the previous plan."""
        self._U = np.zeros(self.Nc)
        self._fb.reset()

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Build the condensed problem, minimise it, return the first input."""
        z = check_state(obs.z, obs.t)
        s = self.settings
        if self.preview_steps:
            if obs.f_preview is None or len(obs.f_preview) < self.Np:
                raise ConfigError("mpc_scipy with force_model='preview' needs Np preview forces")
            forces = np.asarray(obs.f_preview[: self.Np], dtype=float)
        else:
            forces = np.full(self.Np, self._finite_force(obs))
        t0 = time.perf_counter()
        Ad, Bd = self.design.discrete_batch(forces, self.dt)
        Qs = [self._Q] * self.Np
        if s.terminal == "riccati":
            Qs[-1] = self._table.at(float(forces[-1]))[0]
        H, g = condense(Ad, Bd, self.Nc, Qs, self._R, z)

        exact = s.gradient == "exact"

        def fun(U: np.ndarray):
            HU = H @ U
            J = float(U @ HU + 2 * g @ U)
            return (J, 2 * (HU + g)) if exact else J

        U0 = np.clip(np.concatenate([self._U[1:], self._U[-1:]]), s.u_min, s.u_max)
        res = minimize(
            fun,
            U0,
            jac=exact,
            method="L-BFGS-B",
            bounds=self._bounds,
            tol=s.tol,
            options={"maxiter": s.max_iter},
        )
        solve_time = time.perf_counter() - t0
        if res.success and np.all(np.isfinite(res.x)):
            plan = np.clip(res.x, s.u_min, s.u_max)
            self._U = plan
            self._fb.store(plan)
            return float(plan[0]), ControlInfo(solve_time, int(res.nit), "solved", "", plan)
        return self._fb.step(z, float(forces[0]), solve_time, int(res.nit), str(res.message))
