"""Linear time-varying MPC on OSQP (the paper's eq. 14).

The QP over the inputs ``U = [u_0, ..., u_{Nc-1}]`` (held at ``u_{Nc-1}`` after
the control horizon) and the predicted states

    min  sum_{i=1}^{Np-1} z_i' Q z_i + z_Np' Q_N z_Np + sum_{j<Nc} R u_j^2
    s.t. z_0 = z_measured,  z_{k+1} = Ad(f_k) z_k + Bd(f_k) u_{min(k, Nc-1)},
         u_min <= u_j <= u_max

is set up once and then updated in place and warm-started each step. ``Q_N`` is
``Q`` in the paper-literal variant and the discrete Riccati solution at the last
predicted force otherwise; ``f_k`` is the measured force held over the horizon,
or a preview of the scenario's forces.

Two formulations of the same QP (``MPCSettings.formulation``):

- ``"condensed"`` (default, `controllers.qp_condensed`): the states are
  eliminated, ``Nc`` variables and box constraints; fastest for the paper's
  horizon.
- ``"sparse"`` (`controllers.qp_sparse`): states and inputs as variables, the
  dynamics as equality rows; its cost grows linearly with the horizon.

Both give the same optimum (tested); they differ in OSQP's iterates, so inputs
agree to the solver tolerance, not bit for bit.

Any OSQP status other than ``solved`` is counted and handled by a fallback: the
shifted previous plan while one lasts, else the saturated discrete LQR.
"""

from __future__ import annotations

import time
from collections.abc import Hashable, Sequence

import numba
import numpy as np

from vaisdc_mj.controllers.base import (
    BatchLaw,
    BatchReport,
    ControlInfo,
    Controller,
    Observation,
    check_state,
)
from vaisdc_mj.controllers.horizon_model import HorizonModel
from vaisdc_mj.controllers.mpc_settings import FORMULATION_NAMES, MPCSettings
from vaisdc_mj.controllers.qp_condensed import CondensedQP, CondensedRows
from vaisdc_mj.controllers.qp_sparse import SparseQP
from vaisdc_mj.controllers.riccati import check_weights, riccati_table
from vaisdc_mj.model.design import DesignModel, design_model
from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.model.params import ModelParams

__all__ = ["MPC", "MPCLaw", "MPCSettings", "PlanFallback", "FORMULATIONS"]

#: The QP formulations, by name (the names `MPCSettings.formulation` accepts).
FORMULATIONS = {"condensed": CondensedQP, "sparse": SparseQP}
if tuple(FORMULATIONS) != FORMULATION_NAMES:  # the settings' list and this table are one list
    raise ImportError("controllers.mpc: FORMULATIONS and FORMULATION_NAMES differ")


class MPC(Controller):
    """LTV-MPC on OSQP (see the module docstring).

    Args:
        model: The design model (`DesignModel`; `ModelParams` are taken as the paper's).
        dt: Control period (s).
        settings: MPC settings.
        fast_osqp: Call OSQP's compiled solver object directly (None: when the
            installed osqp has one); False uses the public API.
        prior_weight: ``lambda`` of a prior term ``lambda ||U - U_ref||^2`` (VAE-MPC).
    """

    def __init__(
        self,
        model: DesignModel | ModelParams,
        dt: float,
        settings: MPCSettings | None = None,
        *,
        fast_osqp: bool | None = None,
        prior_weight: float = 0.0,
    ):
        self.design = design = design_model(model)
        self.prior_weight = check_positive("prior_weight", prior_weight, allow_zero=True)
        self.record_solution = False
        self.dt = check_positive("dt", dt)
        self.settings = s = settings or MPCSettings()
        self.Np, self.Nc = s.horizon, s.nc
        self.preview_steps = self.Np if s.force_model == "preview" else 0
        Q, R = check_weights(s.Q, s.R, "mpc")
        self._lqr_table = riccati_table(design, Q, R, dt)
        self._model = HorizonModel(design, dt)
        form = FORMULATIONS[s.formulation]
        #: The initial ADMM step and whether OSQP adapts it.
        self.rho = form.DEFAULT_RHO if s.rho is None else float(s.rho)
        self.adaptive_rho = form.ADAPTIVE_RHO if s.adaptive_rho is None else s.adaptive_rho
        osqp_settings = {
            "verbose": False,
            "eps_abs": s.eps_abs,
            "eps_rel": s.eps_rel,
            "max_iter": s.max_iter,
            "check_termination": s.check_termination,
            "polishing": s.polishing,
            "warm_starting": s.warm_start != "none",
            "rho": self.rho,
            "adaptive_rho": self.adaptive_rho,
            "adaptive_rho_interval": s.adaptive_rho_interval,
            "scaling": 0,  # each formulation scales its QP once, itself
        }
        self._form = form(
            self._model, s, Q, R + self.prior_weight, self._lqr_table, osqp_settings, fast_osqp
        )
        self._qp = self._form.qp
        self._nz = self._form.nz
        self._Du = self._form.D[self._nz :]
        self._fb = PlanFallback(self._lqr_table, self.Nc, s.u_min, s.u_max)
        self._held = np.zeros(1)  # buffer: the measured force, held over the horizon
        self.reset()

    def reset(self) -> None:
        """Drop the previous plan and the solver's warm start."""
        self._fb.reset()
        self._form.reset()
        self._w: tuple[np.ndarray, np.ndarray] | None = None
        self._prepared = False  # whether _prepare wrote a QP that can be solved
        self.qp_failures = 0
        if self.settings.warm_start != "none":
            # OSQP's warm_start also switches warm starting on: never for a cold-start MPC.
            self._qp.warm_start(np.zeros(self._form.n), np.zeros(self._form.m))
        if self._form.prob is not None:
            self._form.prob.update_settings(rho=self.rho)  # an adapted rho outlives a solve

    # -- online -----------------------------------------------------------------------------
    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Solve the QP for ``obs`` and return its first input."""
        z, f0, t0 = self._prepare(obs)
        return self._warm_solve(z, f0, t0)

    def act(self, z: np.ndarray, f0: float) -> tuple[float, ControlInfo]:
        """`__call__` on a state and measured force already checked (finite; held force).

        For a caller that made ``z`` itself and checked it (the Kalman filter's estimate
        in `controllers.estimated`): the same arithmetic without a second check.
        """
        t0 = time.perf_counter()
        self._hold(f0, z)
        return self._warm_solve(z, f0, t0)

    def _hold(self, f0: float, z: np.ndarray) -> None:
        # The held force model's QP data: the measured force over the whole horizon.
        forces = self._held
        forces[0] = f0
        self._prepared = self._form.prepare(forces, z)

    def _warm_solve(self, z: np.ndarray, f0: float, t0: float) -> tuple[float, ControlInfo]:
        # A call's tail after its QP is written (`__call__`, `MPCLaw`): warm start, solve.
        if self.settings.warm_start == "shifted" and self._w is not None:
            self._qp.warm_start(*self._shifted(*self._w))
        return self._solve(z, f0, t0)

    def _prepare(self, obs: Observation) -> tuple[np.ndarray, float, float]:
        """Write this step's data into the QP; return ``(z, f0, start time)``."""
        z = check_state(obs.z, obs.t)
        t0 = time.perf_counter()
        if self.preview_steps:
            fp = obs.f_preview
            if fp is None or len(fp) < self.Np:
                raise ConfigError("mpc with force_model='preview' needs Np preview forces")
            forces = np.asarray(fp, dtype=float)
            f0 = float(forces[0])
            self._prepared = self._form.prepare(forces, z)
        else:
            f0 = self._finite_force(obs)
            self._hold(f0, z)
        return z, f0, t0

    def _solve(self, z: np.ndarray, f0: float, t0: float) -> tuple[float, ControlInfo]:
        """Solve the prepared QP; the plan, or the fallback when OSQP does not solve it."""
        s, qp = self.settings, self._qp
        if not self._prepared:  # no valid QP to solve this step (the reason is the status)
            self.qp_failures += 1
            return self._fb.step(z, f0, time.perf_counter() - t0, 0, self._form.failure)
        status, iters, x = qp.solve()
        solve_time = time.perf_counter() - t0
        if status == "solved":
            plan = _unscale_clip(x, self._Du, self._nz, s.u_min, s.u_max)
            self._fb.store(plan)
            if s.warm_start == "shifted" or self.record_solution:
                self._w = (x, qp.dual())
            return float(plan[0]), ControlInfo(solve_time, iters, status, "", plan)
        self.qp_failures += 1
        return self._fb.step(z, f0, solve_time, iters, status)

    def batch_key(self) -> Hashable | None:
        """MPCs whose condensed QPs have one layout: one design, table and settings.

        A group's QPs are written by one compiled call per period (`MPCLaw`); each is
        still solved by its own solver, with its own warm start and fallback. None
        for the sparse formulation and for a subclass with its own call.
        """
        if type(self).__call__ is not MPC.__call__ or self._nz or self.preview_steps:
            return None
        return ("mpc", id(self._lqr_table), self.settings, self.prior_weight)

    def batch_law(self, group: Sequence[Controller]) -> BatchLaw:
        """The group's law: its QPs written together, each solved on its own (`MPCLaw`)."""
        return MPCLaw(group)

    def last_solution(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last solved QP's primal and dual solution, unscaled (``record_solution``).

        Their layout is the formulation's: condensed ``(U, box duals)``; sparse
        ``([z_0..z_Np, U], [initial-state, dynamics, box duals])``.
        """
        if self._w is None:
            return None
        x, y = self._w
        f = self._form
        return f.D * x, f.E * y / f.c

    def predicted_states(self, z: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States ``z_0..z_Np`` (Np+1, 4) the current model predicts under the sequence ``U``."""
        Ad, Bd = self._model.matrices(self._form.forces())
        Z = np.empty((self.Np + 1, 4))
        Z[0] = z
        for k in range(self.Np):
            Z[k + 1] = Ad[k] @ Z[k] + Bd[k] * U[min(k, self.Nc - 1)]
        return Z

    def warm_start_sequence(self, z: np.ndarray, U: np.ndarray, dual: str = "shifted") -> None:
        """Warm-start the solver at the proposed sequence ``U`` (sparse: with its states).

        ``dual``: ``"shifted"`` (the last solve's, shifted: OSQP's primal warm start
        with the best dual at hand), ``"zero"`` (none: DAQP then takes its working set
        from the bounds ``U`` touches) or ``"implied"`` (condensed QP only: the duals
        that make ``U`` a KKT point, ``y = -(P x + q)`` on the bounds ``U`` touches and
        0 elsewhere; exact when ``U`` is the optimum). Call after the step's data are
        written (`_prepare`).
        """
        U = np.asarray(U, dtype=float)
        form = self._form
        w = np.concatenate([self.predicted_states(z, U).ravel(), U]) if self._nz else U
        x = w / form.D
        if dual == "implied":
            if self._nz:
                raise ConfigError("implied duals need formulation='condensed'")
            y = _implied_dual(
                form._P_data, form._q, x, form.D, self.settings.u_min, self.settings.u_max
            )
        elif dual == "shifted" and self._w is not None:
            y = self._shifted_dual(self._w[1])
        else:
            y = np.zeros(form.m)
        self._qp.warm_start(x, y)

    def set_prior(self, U_ref: np.ndarray) -> None:
        """Linear cost term of ``prior_weight * ||U - U_ref||^2`` (its quadratic part is in P)."""
        self._form.set_linear_cost(-2.0 * self.prior_weight * np.asarray(U_ref, dtype=float))

    def _shifted(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shift a scaled primal-dual solution one step forward (last stage repeated)."""
        return _shift(self._form.D * x, self._nz) / self._form.D, self._shifted_dual(y)

    def _shifted_dual(self, y: np.ndarray) -> np.ndarray:
        f = self._form  # shifted unscaled: the scale factors differ from row to row
        return _shift(f.E * y / f.c, self._nz) * f.c / f.E


class MPCLaw(BatchLaw):
    """`MPC` for a group of episodes: one compiled call writes every row's QP.

    Per period, `CondensedRows.step` condenses each row's model at its measured
    force and writes its QP data (the kernel each MPC's own call runs); then each
    row finishes its step and is solved as its call would solve it: its own solver,
    warm start, fallback and failure count. The rows' `ControlInfo` is in `report`.

    Args:
        group: MPCs with one `MPC.batch_key` (they share the QP layout).
    """

    def __init__(self, group: Sequence[Controller]) -> None:
        self.mpcs: list[MPC] = list(group)  # type: ignore[arg-type]
        self._rows = CondensedRows([c._form for c in self.mpcs])
        self._report: BatchReport | None = None

    def __call__(self, rows: np.ndarray, z: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Inputs for the rows' states ``z`` and measured forces ``f``."""
        t0 = time.perf_counter()
        codes = self._rows.step(rows, f, z).tolist()
        share = (time.perf_counter() - t0) / max(rows.size, 1)  # each row's part of the kernel
        m = rows.size
        u, solve_time, iters = np.empty(m), np.empty(m), np.zeros(m, dtype=np.int64)
        status, fallback, plans = [], [], []
        for j, r in enumerate(rows.tolist()):
            c = self.mpcs[r]
            tj = time.perf_counter() - share
            f0, zj = float(f[j]), z[j]
            held = c._held
            held[0] = f0
            c._prepared = c._form.finish(codes[j], held, zj)
            u[j], info = c._warm_solve(zj, f0, tj)
            solve_time[j], iters[j] = info.solve_time, info.iterations
            status.append(info.status)
            fallback.append(info.fallback)
            plans.append(info.plan)
        self._report = BatchReport(solve_time, iters, status, fallback, plans)
        return u

    def report(self) -> BatchReport | None:
        """Each row's `ControlInfo` fields of the last call."""
        return self._report


@numba.njit(cache=True)
def _unscale_clip(x: np.ndarray, D: np.ndarray, nz: int, lo: float, hi: float) -> np.ndarray:
    # The plan from OSQP's scaled primal; one compiled call instead of three ufuncs.
    out = np.empty(D.shape[0])
    for j in range(D.shape[0]):
        out[j] = min(max(D[j] * x[nz + j], lo), hi)
    return out


@numba.njit(cache=True)
def _implied_dual(
    P_data: np.ndarray, q: np.ndarray, x: np.ndarray, D: np.ndarray, lo: float, hi: float
) -> np.ndarray:
    # KKT of min 0.5 x'Px + q'x, l <= x <= u: P x + q + y = 0, y != 0 only on active bounds.
    n = x.shape[0]
    g = q.copy()
    k = 0
    for j in range(n):
        for i in range(j + 1):
            g[i] += P_data[k] * x[j]
            if i != j:
                g[j] += P_data[k] * x[i]
            k += 1
    y = np.zeros(n)
    for i in range(n):
        u = D[i] * x[i]
        at_hi = u >= hi - 1e-9 * max(1.0, abs(hi))
        at_lo = u <= lo + 1e-9 * max(1.0, abs(lo))
        if (at_hi and -g[i] > 0) or (at_lo and -g[i] < 0):
            y[i] = -g[i]
    return y


def _shift(v: np.ndarray, nz: int) -> np.ndarray:
    """Shift ``[4-blocks of states (nz entries), inputs]`` by one stage, last repeated."""
    out = np.empty_like(v)
    if nz:
        out[: nz - 4] = v[4:nz]
        out[nz - 4 : nz] = v[nz - 4 : nz]
    out[nz:-1] = v[nz + 1 :]
    out[-1] = v[-1]
    return out


class PlanFallback:
    """The fallback of an optimising controller when its solver does not report success.

    The previous plan, shifted one step per failure, is used while it lasts; then the
    saturated discrete LQR at the measured force.
    """

    def __init__(self, table, Nc: int, u_min: float, u_max: float) -> None:
        self.table, self.Nc, self.u_min, self.u_max = table, Nc, u_min, u_max
        self.reset()

    def reset(self) -> None:
        """Forget the stored plan."""
        self.plan: np.ndarray | None = None
        self.age = 0

    def store(self, plan: np.ndarray) -> None:
        """Remember a successful plan."""
        self.plan, self.age = plan, 0

    def step(
        self, z: np.ndarray, f: float, solve_time: float, iters: int, status: str
    ) -> tuple[float, ControlInfo]:
        """Return the fallback input and its info record."""
        if self.plan is not None and self.age + 1 < self.Nc:
            self.age += 1
            u = float(self.plan[self.age])
            return u, ControlInfo(solve_time, iters, status, "shifted", self.plan)
        self.plan = None
        K = self.table.gain(f)
        u = min(max(-float(K @ z), self.u_min), self.u_max)
        return u, ControlInfo(solve_time, iters, status, "lqr", None)
