"""Linear time-varying MPC on OSQP (the paper's eq. 14, solved as a sparse QP).

Decision variables ``w = [z_0, ..., z_Np, u_0, ..., u_{Nc-1}]``; the input is
held at ``u_{Nc-1}`` after the control horizon. The QP

    min  sum_{i=1}^{Np-1} z_i' Q z_i + z_Np' Q_N z_Np + sum_{j<Nc} R u_j^2
    s.t. z_0 = z_measured,  z_{k+1} = Ad(f_k) z_k + Bd(f_k) u_{min(k, Nc-1)},
         u_min <= u_j <= u_max

is set up once; each step only the force-dependent entries of the equality
block, the measured state and (with a Riccati terminal cost) the terminal block
change, and OSQP is updated in place and warm-started. ``Q_N`` is ``Q`` in the
paper-literal variant and the discrete Riccati solution at the last predicted
force otherwise.

Every ZOH entry is an entire function of ``mu = f (M+m)/(M m l) dt^2``; the
entries of all horizon steps are one Vandermonde-times-coefficients product
(exact to 1e-16 for ``|mu| <= 2``, the closed form beyond), not ``expm`` calls.

Any OSQP status other than ``solved`` is counted and handled by a fallback: the
shifted previous plan while one lasts, else the saturated discrete LQR.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from controllers.base import ControlInfo, Controller, Observation, check_bounds, check_state
from controllers.lqr import PAPER_Q, PAPER_R
from controllers.riccati import check_weights, riccati_table
from vaisdc_mj.discretize import zoh_batch
from vaisdc_mj.errors import ConfigError, check_choice, check_positive
from vaisdc_mj.params import ModelParams

__all__ = ["MPC", "MPCSettings", "AD_PATTERN", "PlanFallback", "ruiz_equilibrate"]

#: Structurally nonzero entries of ``Ad(f)`` (row, column).
AD_PATTERN = (
    (0, 0),
    (0, 1),
    (0, 2),
    (0, 3),
    (1, 1),
    (1, 3),
    (2, 1),
    (2, 2),
    (2, 3),
    (3, 1),
    (3, 3),
)
_N_SERIES = 10
_MU_MAX = 2.0


@dataclass(frozen=True)
class MPCSettings:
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
        eps_abs: OSQP absolute tolerance.
        eps_rel: OSQP relative tolerance.
        max_iter: OSQP iteration limit.
        check_termination: OSQP's interval between termination checks.
        polishing: OSQP solution polishing.
        warm_start: ``"previous"`` (OSQP keeps the last solution), ``"shifted"``
            (the previous plan shifted by one step) or ``"none"`` (cold start).
        rho: OSQP's initial ADMM step.
        adaptive_rho: Let OSQP adapt ``rho`` during a solve (costs refactorisations).
    """

    horizon: int = 10
    control_horizon: int | None = None
    Q: tuple[float, ...] = PAPER_Q
    R: float = PAPER_R
    terminal: str = "riccati"
    force_model: str = "held"
    u_min: float = -10.0
    u_max: float = 10.0
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    check_termination: int = 5
    polishing: bool = False
    warm_start: str = "previous"
    rho: float = 30.0
    adaptive_rho: bool = False

    def __post_init__(self) -> None:
        for name in ("horizon", "max_iter", "check_termination"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"mpc.{name}={v!r}; expected an integer >= 1")
        nc = self.control_horizon
        if nc is not None:
            if isinstance(nc, bool) or not isinstance(nc, int) or nc < 1:
                raise ConfigError(f"mpc.control_horizon={nc!r}; expected an integer >= 1")
            if nc > self.horizon:
                raise ConfigError(
                    f"mpc.control_horizon={nc!r} exceeds mpc.horizon={self.horizon!r}; "
                    "expected Nc <= Np"
                )
        check_weights(self.Q, self.R, "mpc")
        check_choice("mpc.terminal", self.terminal, ("riccati", "none"))
        check_choice("mpc.force_model", self.force_model, ("held", "preview"))
        check_choice("mpc.warm_start", self.warm_start, ("previous", "shifted", "none"))
        check_bounds(self.u_min, self.u_max, "mpc")
        if not (math.isfinite(self.u_min) and math.isfinite(self.u_max)):
            raise ConfigError("mpc.u_min and mpc.u_max must be finite")
        for name in ("eps_abs", "eps_rel", "rho"):
            check_positive(f"mpc.{name}", getattr(self, name))

    @property
    def nc(self) -> int:
        """The control horizon ``Nc``."""
        return self.horizon if self.control_horizon is None else self.control_horizon


def _series_entries(params: ModelParams, h: float) -> np.ndarray:
    """Coefficients G (K+1, 15): the 11 ``Ad`` and 4 ``Bd`` entries as polynomials in mu."""
    a, M, b = params.theta_gain, params.M, params.input_gain
    K = _N_SERIES
    deg = K + 1

    def phi(j: int) -> np.ndarray:
        c = np.zeros(deg)
        c[:K] = [h**j / math.factorial(2 * k + j) for k in range(K)]
        return c

    def shift(c: np.ndarray) -> np.ndarray:  # multiply by mu
        return np.concatenate([[0.0], c[:-1]])

    def const(v: float) -> np.ndarray:
        c = np.zeros(deg)
        c[0] = v
        return c

    cf = 1.0 / (a * h * h * M)  # c = f / M = cf * mu
    p0, p1, p2, p3, p4 = (phi(j) for j in range(5))
    cols = [
        const(1.0),  # (0,0)
        -cf * shift(p2),  # (0,1)
        const(h),  # (0,2)
        -cf * shift(p3),  # (0,3)
        p0,  # (1,1)
        p1,  # (1,3)
        -cf * shift(p1),  # (2,1)
        const(1.0),  # (2,2)
        -cf * shift(p2),  # (2,3)
        shift(p1) / (h * h),  # (3,1): lam phi1
        p0,  # (3,3)
        const(h * h / (2 * M)) + cf * b * shift(p4),  # Bd0
        -b * p2,  # Bd1
        const(h / M) + cf * b * shift(p3),  # Bd2
        -b * p1,  # Bd3
    ]
    return np.stack(cols, axis=1)


def ruiz_equilibrate(
    P: sp.csc_matrix, A: sp.csc_matrix, iterations: int = 15
) -> tuple[np.ndarray, np.ndarray, float]:
    """Return ``(D, E, c)`` that equilibrate the KKT matrix of ``(P, A)`` (Ruiz).

    The scaled problem has ``c D P D`` and ``E A D``. OSQP does the same at set-up,
    but redoes it on every matrix update; here it is done once, for data that
    change little from step to step.
    """
    n, m = P.shape[0], A.shape[0]
    Pf = (P + sp.triu(P, 1).T).tocsc()
    D, E = np.ones(n), np.ones(m)
    for _ in range(iterations):
        Ps = sp.diags(D) @ Pf @ sp.diags(D)
        As = sp.diags(E) @ A @ sp.diags(D)
        col = np.maximum(
            abs(Ps).max(axis=0).toarray().ravel(), abs(As).max(axis=0).toarray().ravel()
        )
        row = abs(As).max(axis=1).toarray().ravel()
        D *= 1.0 / np.sqrt(np.clip(col, 1e-4, 1e4))
        E *= 1.0 / np.sqrt(np.clip(row, 1e-4, 1e4))
    Ps = sp.diags(D) @ Pf @ sp.diags(D)
    mean_col = float(np.mean(abs(Ps).max(axis=0).toarray()))
    c = 1.0 / min(max(mean_col, 1e-4), 1e4)
    return D, E, c


class MPC(Controller):
    """LTV-MPC on OSQP (see the module docstring).

    Args:
        params: Design-model parameters.
        dt: Control period (s).
        settings: MPC settings.
    """

    def __init__(
        self,
        params: ModelParams,
        dt: float,
        settings: MPCSettings | None = None,
        *,
        fast_osqp: bool | None = None,
        prior_weight: float = 0.0,
    ):
        self.params = params
        self.prior_weight = check_positive("prior_weight", prior_weight, allow_zero=True)
        self.record_solution = False
        self.dt = check_positive("dt", dt)
        self.settings = s = settings or MPCSettings()
        self.Np, self.Nc = s.horizon, s.nc
        self.preview_steps = self.Np if s.force_model == "preview" else 0
        Q, R = check_weights(s.Q, s.R, "mpc")
        self._Q, self._R = Q, R
        self._lqr_table = riccati_table(params, Q, R, dt)
        self._mu_per_f = params.theta_gain * dt * dt
        self._G = -_series_entries(params, dt)  # the equality rows hold -Ad, -Bd
        self._powers = np.arange(self._G.shape[0], dtype=float)
        self._nz = 4 * (self.Np + 1)
        self._build(fast_osqp)
        self._fb = PlanFallback(self._lqr_table, self.Nc, s.u_min, s.u_max)
        self.reset()

    # -- set-up -----------------------------------------------------------------------------
    def _build(self, fast_osqp: bool | None) -> None:
        s, Np, Nc, nz = self.settings, self.Np, self.Nc, self._nz
        n, m = nz + Nc, nz + Nc
        # Cost: OSQP minimises 1/2 w'Pw, so P holds twice the weights of eq. 14. The
        # terminal block is dense (a Riccati matrix) so its pattern never changes.
        blocks = [np.zeros((4, 4))] + [2 * self._Q] * (Np - 1)
        term = 2 * (self._lqr_table.P[0] if s.terminal == "riccati" else self._Q)
        blocks.append(term)
        blocks += [np.array([[2 * (self._R + self.prior_weight)]])] * Nc
        P = sp.triu(sp.block_diag(blocks, format="coo"), format="coo")
        t0 = 4 * Np
        keep = (P.data != 0) | ((P.row >= t0) & (P.row < t0 + 4) & (P.col < t0 + 4))
        P = sp.coo_matrix((P.data[keep], (P.row[keep], P.col[keep])), shape=(n, n))
        P_csc, p_order = _csc_with_order(P.row, P.col, P.data, (n, n))
        iu = np.triu_indices(4)
        lookup = {(int(r), int(c)): i for i, (r, c) in enumerate(zip(P.row, P.col, strict=True))}
        term_slots = [lookup.get((t0 + int(r), t0 + int(c)), -1) for r, c in zip(*iu, strict=True)]

        # Constraints: fixed entries first, then one slot per force-dependent entry.
        rows, cols, vals = list(range(4)), list(range(4)), [1.0] * 4
        for k in range(Np):
            r0 = 4 * (k + 1)
            rows += [r0 + i for i in range(4)]  # +z_{k+1}
            cols += [r0 + i for i in range(4)]
            vals += [1.0] * 4
        rows += [nz + j for j in range(Nc)]
        cols += [nz + j for j in range(Nc)]
        vals += [1.0] * Nc
        n_fixed = len(rows)
        for k in range(Np):
            r0 = 4 * (k + 1)
            for i, j in AD_PATTERN:
                rows.append(r0 + i)
                cols.append(4 * k + j)
            uc = nz + min(k, Nc - 1)
            rows += [r0 + i for i in range(4)]
            cols += [uc] * 4
        rows_a, cols_a = np.array(rows), np.array(cols)
        # Generic force for the set-up, so that no entry is a numerical zero.
        var0 = (self._mu_per_f**self._powers) @ self._G
        data0 = np.concatenate([vals, np.tile(var0, Np)])
        A_csc, a_order = _csc_with_order(rows_a, cols_a, data0, (m, n))

        # Scale once; every later update writes scaled values through fixed factors.
        D, E, c = ruiz_equilibrate(P_csc, A_csc)
        self._D, self._E, self._c = D, E, c
        _scale_csc(P_csc, c * D, D)
        _scale_csc(A_csc, E, D)
        self._P_data = P_csc.data.copy()
        self._A_data = A_csc.data.copy()
        self._A_pos = a_order[n_fixed:]
        fac = (E[rows_a[n_fixed:]] * D[cols_a[n_fixed:]]).reshape(Np, -1)
        # Scaled coefficients: with a held force all steps share mu, so one product
        # mu^k @ G_held gives every entry of the horizon.
        self._G_held = np.tile(self._G, (1, Np)) * fac.ravel()
        self._A_fac = fac
        self._term_pos = (
            np.array([p_order[i] for i in term_slots]) if s.terminal == "riccati" else None
        )
        if s.terminal == "riccati":
            ti, tj = t0 + iu[0], t0 + iu[1]
            tfac = c * D[ti] * D[tj]
            nodes = 2 * self._lqr_table.P[:, iu[0], iu[1]] * tfac
            fs = np.asarray(self._lqr_table.forces)
            # Linear interpolation as node + (f - f_i) * slope_i: one fused update per step.
            self._term_nodes = nodes
            self._term_slopes = np.diff(nodes, axis=0) / np.diff(fs)[:, None]
        self._E0 = E[:4]
        self._Du = D[nz:]
        self._l = np.concatenate([np.zeros(nz), E[nz:] * s.u_min])
        self._u = np.concatenate([np.zeros(nz), E[nz:] * s.u_max])
        self.solver = osqp.OSQP()
        self.solver.setup(
            P_csc,
            np.zeros(n),
            A_csc,
            self._l,
            self._u,
            verbose=False,
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            max_iter=s.max_iter,
            check_termination=s.check_termination,
            polishing=s.polishing,
            warm_starting=s.warm_start != "none",
            rho=s.rho,
            adaptive_rho=s.adaptive_rho,
            scaling=0,  # done above, once (see ruiz_equilibrate)
        )
        self._n, self._m = n, m
        self._qp = _QP(self.solver, fast_osqp)

    def _fill_A(self, f: float | np.ndarray) -> None:
        if np.ndim(f) == 0:
            mu = self._mu_per_f * float(f)
            if abs(mu) <= _MU_MAX:
                self._A_data[self._A_pos] = (mu**self._powers) @ self._G_held
                return
            f = np.full(self.Np, float(f))
        mu = self._mu_per_f * f
        if np.abs(mu).max() <= _MU_MAX:
            vals = np.power.outer(mu, self._powers) @ self._G
        else:
            Ad, Bd = zoh_batch(self.params, f, self.dt)
            ii = [i for i, _ in AD_PATTERN]
            jj = [j for _, j in AD_PATTERN]
            vals = -np.concatenate([Ad[:, ii, jj], Bd], axis=1)
        self._A_data[self._A_pos] = (vals * self._A_fac).ravel()

    def reset(self) -> None:
        """Drop the previous plan and the solver's warm start."""
        self._fb.reset()
        self._w: np.ndarray | None = None
        self._last_f: float | np.ndarray | None = None
        self._last_fN: float | None = None
        self.qp_failures = 0
        self.solver.warm_start(x=np.zeros(self._n), y=np.zeros(self._m))

    # -- online -----------------------------------------------------------------------------
    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Solve the QP for ``obs`` and return its first input."""
        z, f0, t0 = self._prepare(obs)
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
            forces = np.asarray(fp[: self.Np], dtype=float)
            changed = self._last_f is None or not np.array_equal(forces, self._last_f)
            f0, fN = float(forces[0]), float(forces[-1])
        else:
            forces = f0 = fN = self._finite_force(obs)
            changed = forces != self._last_f
        qp = self._qp
        if changed:
            self._fill_A(forces)
            self._last_f = forces
            Px = None
            if self._term_pos is not None and fN != self._last_fN:
                i, w = self._lqr_table._locate(fN)
                df = w * (self._lqr_table.forces[i + 1] - self._lqr_table.forces[i])
                self._P_data[self._term_pos] = self._term_nodes[i] + df * self._term_slopes[i]
                Px = self._P_data
                self._last_fN = fN
            qp.update_mat(Px, self._A_data)
        zs = self._E0 * z
        self._l[:4] = zs
        self._u[:4] = zs
        qp.update_bounds(self._l, self._u)
        return z, f0, t0

    def _solve(self, z: np.ndarray, f0: float, t0: float) -> tuple[float, ControlInfo]:
        """Solve the prepared QP; the plan, or the fallback when OSQP does not solve it."""
        s, qp = self.settings, self._qp
        status, iters, x = qp.solve()
        solve_time = time.perf_counter() - t0
        if status == "solved":
            plan = (self._Du * x[self._nz :]).clip(s.u_min, s.u_max)
            self._fb.store(plan)
            if s.warm_start == "shifted" or self.record_solution:
                self._w = (x, qp.dual())
            return float(plan[0]), ControlInfo(solve_time, iters, status, "", plan)
        self.qp_failures += 1
        return self._fallback(z, f0, solve_time, iters, status)

    def last_solution(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last solved QP's primal and dual solution, unscaled (``record_solution``)."""
        if self._w is None:
            return None
        x, y = self._w
        return self._D * x, self._E * y / self._c

    def predicted_states(self, z: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States ``z_0..z_Np`` (Np+1, 4) the current model predicts under the sequence ``U``."""
        Ad, Bd = self._model_matrices()
        Z = np.empty((self.Np + 1, 4))
        Z[0] = z
        for k in range(self.Np):
            Z[k + 1] = Ad[k] @ Z[k] + Bd[k] * U[min(k, self.Nc - 1)]
        return Z

    def _model_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        f = self._last_f
        forces = np.full(self.Np, f) if np.ndim(f) == 0 else np.asarray(f)
        return zoh_batch(self.params, forces, self.dt)

    def warm_start_sequence(self, z: np.ndarray, U: np.ndarray) -> None:
        """Warm-start OSQP at ``U`` with the states it predicts; the dual: the shifted last one."""
        w = np.concatenate([self.predicted_states(z, U).ravel(), U])
        y = self._shifted(*self._w)[1] if self._w is not None else np.zeros(self._m)
        self._qp.warm_start(w / self._D, y)

    def set_prior(self, U_ref: np.ndarray) -> None:
        """Linear cost term of ``prior_weight * ||U - U_ref||^2`` (its quadratic part is in P)."""
        q = np.zeros(self._n)
        q[self._nz :] = -2.0 * self.prior_weight * np.asarray(U_ref) * self._c * self._Du
        self._qp.update_q(q)

    def _shifted(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shift a scaled primal-dual solution one step forward (last stage repeated)."""
        nz, D, E, c = self._nz, self._D, self._E, self._c
        w = D * x
        ws = np.empty_like(w)
        ws[: nz - 4] = w[4:nz]
        ws[nz - 4 : nz] = w[nz - 4 : nz]
        ws[nz:-1] = w[nz + 1 :]
        ws[-1] = w[-1]
        v = E * y / c
        vs = np.empty_like(v)
        vs[: nz - 4] = v[4:nz]
        vs[nz - 4 : nz] = v[nz - 4 : nz]
        vs[nz:-1] = v[nz + 1 :]
        vs[-1] = v[-1]
        return ws / D, vs * c / E

    def _fallback(
        self, z: np.ndarray, f: float, solve_time: float, iters: int, status: str
    ) -> tuple[float, ControlInfo]:
        return self._fb.step(z, f, solve_time, iters, status)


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


def _scale_csc(M: sp.csc_matrix, row_scale: np.ndarray, col_scale: np.ndarray) -> None:
    """Scale ``M`` in place to ``diag(row_scale) M diag(col_scale)``, keeping its pattern."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    M.data *= row_scale[M.indices] * col_scale[cols]


def _csc_with_order(
    rows: np.ndarray, cols: np.ndarray, data: np.ndarray, shape: tuple[int, int]
) -> tuple[sp.csc_matrix, np.ndarray]:
    """Return the CSC matrix and, for each input entry, its position in ``csc.data``."""
    rows, cols = np.asarray(rows), np.asarray(cols)
    ids = np.arange(1, rows.size + 1, dtype=float)
    M_id = sp.csc_matrix((ids, (rows, cols)), shape=shape)
    M_id.sort_indices()
    if M_id.nnz != rows.size:
        raise RuntimeError("duplicate entries in a QP matrix")  # pragma: no cover
    order = np.empty(rows.size, dtype=np.int64)
    order[(M_id.data - 1).astype(np.int64)] = np.arange(rows.size)
    data_csc = np.empty(rows.size)
    data_csc[order] = data
    return sp.csc_matrix((data_csc, M_id.indices, M_id.indptr), shape=shape), order


class _QP:
    """Thin access to an OSQP problem's update and solve calls.

    The public ``OSQP.update``/``OSQP.solve`` wrappers add about 40 us per step here
    (clipping copies, a derivative cache, an info namespace rebuilt per solve) to a
    solve of about 15 us. When the installed osqp exposes its compiled solver
    object, its methods are called directly; otherwise the public API is used.
    Both paths are exercised by the tests.
    """

    def __init__(self, prob: osqp.OSQP, fast: bool | None = None) -> None:
        self.prob = prob
        raw = getattr(prob, "_solver", None)
        has = all(hasattr(raw, a) for a in ("update_data_vec", "update_data_mat", "solve"))
        self.fast = has if fast is None else (fast and has)
        self._raw = raw if self.fast else None

    def update_mat(self, Px: np.ndarray | None, Ax: np.ndarray) -> None:
        if self._raw is not None:
            self._raw.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        elif Px is None:
            self.prob.update(Ax=Ax)
        else:
            self.prob.update(Px=Px, Ax=Ax)

    def update_q(self, q: np.ndarray) -> None:
        if self._raw is not None:
            self._raw.update_data_vec(q=q, l=None, u=None)
        else:
            self.prob.update(q=q)

    def update_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        if self._raw is not None:
            self._raw.update_data_vec(q=None, l=l, u=u)
        else:
            self.prob.update(l=l, u=u)

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        if self._raw is not None:
            self._raw.warm_start(x, y)
        else:
            self.prob.warm_start(x=x, y=y)

    def dual(self) -> np.ndarray:
        if self._raw is not None:
            return np.array(self._raw.solution.y)
        return np.array(self._last.y)

    def solve(self) -> tuple[str, int, np.ndarray]:
        if self._raw is not None:
            self._raw.solve()
            info = self._raw.info
            return info.status, int(info.iter), np.array(self._raw.solution.x)
        res = self._last = self.prob.solve(raise_error=False)
        return res.info.status, int(res.info.iter), np.asarray(res.x)
