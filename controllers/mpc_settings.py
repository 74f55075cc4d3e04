"""Settings of the LTV-MPC.

Kept apart from the controller so that the QP formulations
(`controllers.qp_condensed`, `controllers.qp_sparse`) can depend on them without
importing the controller back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vaisdc_mj.controllers.base import check_bounds
from vaisdc_mj.controllers.lqr import PAPER_Q, PAPER_R
from vaisdc_mj.controllers.riccati import check_weights
from vaisdc_mj.model.errors import ConfigError, check_choice, check_positive
from vaisdc_mj.model.params import U_MAX

__all__ = ["MPCProblem", "MPCSettings", "FORMULATION_NAMES", "SOLVERS", "MAX_HORIZON", "MAX_ITER"]

#: The longest prediction horizon (steps): the condensed QP's Hessian is Np x Np and its
#: prediction matrices Np^2 / 2 blocks; 500 steps are 10 s at the 20 ms period.
MAX_HORIZON = 500
#: The most solver iterations (and the largest iteration counts of its other settings).
MAX_ITER = 1_000_000

#: The QP formulations `controllers.mpc.MPC` can use (see its module docstring).
FORMULATION_NAMES = ("condensed", "sparse")
#: The QP solvers (see `MPCSettings.solver`).
SOLVERS = ("osqp", "daqp")


@dataclass(frozen=True)
class MPCProblem:
    """The MPC's optimal-control problem: horizons, weights, terminal cost, force model, bounds.

    Shared by the QP-based MPC (`MPCSettings`) and the scipy baseline
    (`controllers.mpc_scipy.ScipyMPCSettings`); see `MPCSettings` for each field.
    """

    horizon: int = 10
    control_horizon: int | None = None
    Q: tuple[float, ...] = PAPER_Q
    R: float = PAPER_R
    terminal: str = "riccati"
    force_model: str = "held"
    u_min: float = -U_MAX
    u_max: float = U_MAX

    def check_problem(self, where: str) -> None:
        """Refuse a bad problem field in one line, its name prefixed by ``where``."""
        v = self.horizon
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_HORIZON:
            raise ConfigError(f"{where}.horizon={v!r}; expected an integer from 1 to {MAX_HORIZON}")
        nc = self.control_horizon
        if nc is not None:
            if isinstance(nc, bool) or not isinstance(nc, int) or nc < 1:
                raise ConfigError(f"{where}.control_horizon={nc!r}; expected an integer >= 1")
            if nc > self.horizon:
                raise ConfigError(
                    f"{where}.control_horizon={nc!r} exceeds {where}.horizon={self.horizon!r}; "
                    "expected Nc <= Np"
                )
        check_weights(self.Q, self.R, where)
        check_choice(f"{where}.terminal", self.terminal, ("riccati", "none"))
        check_choice(f"{where}.force_model", self.force_model, ("held", "preview"))
        check_bounds(self.u_min, self.u_max, where)
        if not (math.isfinite(self.u_min) and math.isfinite(self.u_max)):
            raise ConfigError(f"{where}.u_min and {where}.u_max must be finite")


@dataclass(frozen=True)
class MPCSettings(MPCProblem):
    """Settings of the LTV-MPC.

    Attributes:
        horizon: Prediction horizon ``Np`` (steps), >= 1.
        control_horizon: Control horizon ``Nc <= Np``; None means ``Nc = Np``.
        Q: State weight (4 diagonal entries or a flattened symmetric 4x4 matrix).
        R: Input weight, > 0.
        terminal: ``"riccati"`` (discrete Riccati cost-to-go at the last predicted
            force) or ``"none"`` (the paper's literal eq. 14).
        force_model: ``"held"`` (the measured force over the whole horizon) or
            ``"preview"`` (the scenario's future forces, an idealised preview).
        u_min: Lower input bound (N).
        u_max: Upper input bound (N).
        formulation: ``"condensed"`` (inputs only) or ``"sparse"`` (states and
            inputs); see `controllers.mpc`.
        solver: ``"daqp"`` (a dual active-set method: the exact optimum of the
            condensed QP, whose constraints are bounds only) or ``"osqp"`` (ADMM; both
            formulations); None: DAQP for the condensed form, OSQP for the sparse one
            (`backend`). DAQP is the default because `vaisdc-mj bench mpc` measures it
            faster and exact where OSQP stops at its tolerance (docs/benchmarks.md).
        daqp_tol: DAQP's primal feasibility tolerance.
        eps_abs: OSQP absolute tolerance (on the scaled QP).
        eps_rel: OSQP relative tolerance (on the scaled QP).
        max_iter: OSQP iteration limit.
        check_termination: OSQP's interval between termination checks.
        polishing: OSQP solution polishing.
        warm_start: ``"previous"`` (OSQP keeps the last solution), ``"shifted"``
            (the previous plan shifted by one step) or ``"none"`` (cold start).
        rho: OSQP's initial ADMM step; None takes the formulation's tuned value
            (condensed 0.05, sparse 30).
        adaptive_rho: Let OSQP adapt ``rho`` during a solve (each change costs a
            refactorisation); None takes the formulation's default (condensed on:
            with active bounds a fixed small ``rho`` needs 10^4-10^5 iterations,
            adapted about 25; sparse off: adapting made its solves slower here).
        adaptive_rho_interval: ADMM iterations between ``rho`` updates. Fixed, so
            that runs are reproducible (OSQP's own 0 picks it from timings).
    """

    formulation: str = "condensed"
    solver: str | None = None
    daqp_tol: float = 1e-9
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    check_termination: int = 5
    polishing: bool = False
    warm_start: str = "previous"
    rho: float | None = None
    adaptive_rho: bool | None = None
    adaptive_rho_interval: int = 25

    def __post_init__(self) -> None:
        self.check_problem("mpc")
        tops = {
            "max_iter": MAX_ITER,
            "check_termination": MAX_ITER,
            "adaptive_rho_interval": MAX_ITER,
        }
        for name, top in tops.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= top:
                raise ConfigError(f"mpc.{name}={v!r}; expected an integer from 1 to {top}")
        check_choice("mpc.warm_start", self.warm_start, ("previous", "shifted", "none"))
        check_choice("mpc.formulation", self.formulation, FORMULATION_NAMES)
        if self.solver is not None:
            check_choice("mpc.solver", self.solver, SOLVERS)
        if self.solver == "daqp" and self.formulation != "condensed":
            raise ConfigError(
                f"mpc.solver='daqp' needs mpc.formulation='condensed' (got {self.formulation!r}): "
                "the active-set backend takes box constraints only"
            )
        check_positive("mpc.daqp_tol", self.daqp_tol)
        for name in ("eps_abs", "eps_rel"):
            check_positive(f"mpc.{name}", getattr(self, name))
        if self.rho is not None:
            check_positive("mpc.rho", self.rho)

    @property
    def backend(self) -> str:
        """The QP solver in use: `solver`, or the formulation's default."""
        if self.solver is not None:
            return self.solver
        return "daqp" if self.formulation == "condensed" else "osqp"

    @property
    def nc(self) -> int:
        """The control horizon ``Nc``."""
        return self.horizon if self.control_horizon is None else self.control_horizon
