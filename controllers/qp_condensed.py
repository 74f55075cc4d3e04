"""The MPC's QP in condensed form: the states are eliminated, the inputs remain.

With ``z_k = Phi_k z_0 + Gamma_k U`` (``U = [u_0, ..., u_{Nc-1}]``, the input held
after ``Nc``) the cost of eq. 14 becomes ``U' H U + 2 z_0' F' U + const`` with

    H = R I + sum_k Gamma_k' Q_k Gamma_k,   F = sum_k Gamma_k' Q_k Phi_k,

``Q_k = Q`` for ``k < Np`` and the terminal weight at ``k = Np``; the only
constraints left are the input bounds. The QP has ``Nc`` variables instead of
``4 (Np + 1) + Nc``, and OSQP's iterations cost about a quarter as much and
converge in fewer steps. Condensing costs ``O(Np Nc^2)`` flops: a few
microseconds for the paper's horizon in compiled code (numba; the same loops in
numpy cost about 250 us of interpreter overhead), but it grows faster than the
sparse form's ``O(Np)``, and condensing an unstable model squares its growth
over the horizon into ``H`` (see `COND_MAX`): the sparse form is the one for
long horizons.

The variables are scaled once, at set-up, by ``D = 1/sqrt(diag H)`` at zero
force, so that the QP OSQP sees has unit-order diagonal whatever the weights.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numba
import numpy as np
import scipy.sparse as sp

from vaisdc_mj.controllers.horizon_model import AD_PATTERN, MU_MAX, N_ENTRIES
from vaisdc_mj.controllers.qp_base import UPDATE_FAILED, QPFormulation
from vaisdc_mj.controllers.riccati import locate

if TYPE_CHECKING:
    from vaisdc_mj.controllers.mpc_settings import MPCSettings

_MU_MAX = MU_MAX
#: Largest conditioning estimate of the scaled condensed P that is solved. Condensing an
#: unstable model over a long horizon squares its growth into P: at Np = 10 the estimate
#: stays below 1e4 up to 20 N, at Np = 60 it passes 1e11 near 5 N and closed-loop results
#: degrade, at Np = 80 it is infinite (P numerically indefinite) near 10 N. Above it the
#: step is a counted failure; the sparse formulation is the one for long horizons.
COND_MAX = 1e10
ILL_CONDITIONED = "condensed QP ill-conditioned (long horizon: use formulation='sparse')"

__all__ = ["CondensedQP", "CondensedRows", "condensed_cost", "COND_MAX", "ILL_CONDITIONED"]


@numba.njit(cache=True)
def _series(mu_per_f: float, forces: np.ndarray, G: np.ndarray, ent: np.ndarray) -> bool:
    # Horner on the series of every entry; False when a |mu| is beyond the series' range.
    K = G.shape[0] - 1
    Np = ent.shape[0]
    rows = 1 if forces.shape[0] == 1 else Np  # one held force: one row, copied
    for k in range(rows):
        m = mu_per_f * forces[k]
        if not abs(m) <= _MU_MAX:
            return False
        for e in range(G.shape[1]):
            acc = G[K, e]
            for p in range(K - 1, -1, -1):
                acc = acc * m + G[p, e]
            ent[k, e] = acc
    for k in range(rows, Np):  # (loops, not slices: a slice copy compiles numba's
        for e in range(ent.shape[1]):  # shape-error formatting, seconds per fresh clone)
            ent[k, e] = ent[0, e]
    return True


@numba.njit(cache=True)
def _terminal(tf: np.ndarray, tP: np.ndarray, fN: float, out: np.ndarray) -> None:
    # The same clamped linear interpolation as RiccatiTable.at.
    i, w = locate(tf, fN)
    for a in range(4):
        for b in range(4):
            out[a, b] = (1.0 - w) * tP[i, a, b] + w * tP[i + 1, a, b]


@numba.njit(cache=True)
def _condense(
    ent: np.ndarray, nc: int, Q: np.ndarray, QN: np.ndarray, H: np.ndarray, F: np.ndarray
) -> None:
    # H (upper triangle, without R) and F of the module docstring.
    """The condensed QP's matrices for this horizon.

    Long: the condensed QP's blocks built in one pass over the horizon.
    """
    Np = ent.shape[0]
    A = np.zeros((4, 4))
    Phi = np.zeros((4, 4))  # the identity (np.eye compiles for a second here)
    for i in range(4):
        Phi[i, i] = 1.0
    G = np.zeros((4, nc))
    T = np.zeros(4)
    Tm = np.zeros((4, 4))
    QG = np.zeros((4, nc))
    QPhi = np.zeros((4, 4))
    H.fill(0.0)
    F.fill(0.0)
    for k in range(Np):
        A[0, 0] = ent[k, 0]
        A[0, 1] = ent[k, 1]
        A[0, 2] = ent[k, 2]
        A[0, 3] = ent[k, 3]
        A[1, 1] = ent[k, 4]
        A[1, 3] = ent[k, 5]
        A[2, 1] = ent[k, 6]
        A[2, 2] = ent[k, 7]
        A[2, 3] = ent[k, 8]
        A[3, 1] = ent[k, 9]
        A[3, 3] = ent[k, 10]
        jn = min(k, nc - 1) + 1  # inputs that reach z_{k+1}
        for j in range(jn):  # Gamma_{k+1} = A Gamma_k + B e_{min(k, Nc-1)}
            for i in range(4):
                T[i] = A[i, 0] * G[0, j] + A[i, 1] * G[1, j] + A[i, 2] * G[2, j] + A[i, 3] * G[3, j]
            for i in range(4):
                G[i, j] = T[i]
        for i in range(4):
            G[i, jn - 1] += ent[k, 11 + i]
        for i in range(4):
            for j in range(4):
                Tm[i, j] = (
                    A[i, 0] * Phi[0, j]
                    + A[i, 1] * Phi[1, j]
                    + A[i, 2] * Phi[2, j]
                    + A[i, 3] * Phi[3, j]
                )
        for i in range(4):
            for j in range(4):
                Phi[i, j] = Tm[i, j]
        W = QN if k == Np - 1 else Q
        for i in range(4):
            for j in range(jn):
                QG[i, j] = (
                    W[i, 0] * G[0, j] + W[i, 1] * G[1, j] + W[i, 2] * G[2, j] + W[i, 3] * G[3, j]
                )
            for j in range(4):
                QPhi[i, j] = (
                    W[i, 0] * Phi[0, j]
                    + W[i, 1] * Phi[1, j]
                    + W[i, 2] * Phi[2, j]
                    + W[i, 3] * Phi[3, j]
                )
        for a in range(jn):
            for b in range(a, jn):
                H[a, b] += (
                    G[0, a] * QG[0, b]
                    + G[1, a] * QG[1, b]
                    + G[2, a] * QG[2, b]
                    + G[3, a] * QG[3, b]
                )
            for j in range(4):
                F[a, j] += (
                    G[0, a] * QPhi[0, j]
                    + G[1, a] * QPhi[1, j]
                    + G[2, a] * QPhi[2, j]
                    + G[3, a] * QPhi[3, j]
                )


@numba.njit(cache=True)
def _write_qp(
    ent: np.ndarray,
    fN: float,
    terminal: bool,
    tf: np.ndarray,
    tP: np.ndarray,
    Q: np.ndarray,
    R: float,
    D: np.ndarray,
    Pdata: np.ndarray,
    Fs: np.ndarray,
) -> float:
    # Condense and write OSQP's scaled P (upper triangle, CSC order) and 2 D F; return
    # the conditioning estimate of P (`_conditioning`).
    nc = D.shape[0]
    QN = Q.copy()
    if terminal:
        _terminal(tf, tP, fN, QN)
    H = np.empty((nc, nc))
    F = np.empty((nc, 4))
    _condense(ent, nc, Q, QN, H, F)
    idx = 0
    for b in range(nc):
        for a in range(b + 1):
            h = H[a, b] + (R if a == b else 0.0)
            Pdata[idx] = 2.0 * D[a] * D[b] * h
            idx += 1
        for j in range(4):
            Fs[b, j] = 2.0 * D[b] * F[b, j]
    return _conditioning(Pdata, nc)


@numba.njit(cache=True)
def _conditioning(Pdata: np.ndarray, nc: int) -> float:
    # (max L_jj / min L_jj)^2 of the Cholesky factor of P: a lower bound on cond(P),
    # inf when P is not numerically positive definite.
    L = np.zeros((nc, nc))
    idx = 0
    for b in range(nc):
        for a in range(b + 1):
            L[b, a] = Pdata[idx]  # the lower triangle of symmetric P
            idx += 1
    lo, hi = np.inf, 0.0
    for j in range(nc):
        d = L[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return np.inf
        d = np.sqrt(d)
        L[j, j] = d
        lo, hi = min(lo, d), max(hi, d)
        for i in range(j + 1, nc):
            v = L[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    return (hi / lo) ** 2


@numba.njit(cache=True)
def _linear_cost(Fs: np.ndarray, z: np.ndarray, q_lin: np.ndarray, q: np.ndarray) -> None:
    for a in range(Fs.shape[0]):
        q[a] = Fs[a, 0] * z[0] + Fs[a, 1] * z[1] + Fs[a, 2] * z[2] + Fs[a, 3] * z[3] + q_lin[a]


@numba.njit(cache=True)
def _step(
    forces: np.ndarray,
    z: np.ndarray,
    series: bool,
    last_f: np.ndarray,
    mu_per_f: float,
    Gc: np.ndarray,
    ent: np.ndarray,
    terminal: bool,
    tf: np.ndarray,
    tP: np.ndarray,
    Q: np.ndarray,
    R: float,
    D: np.ndarray,
    Pdata: np.ndarray,
    Fs: np.ndarray,
    q_lin: np.ndarray,
    q: np.ndarray,
) -> int:
    # One call per control step: 0 model unchanged, 1 P rewritten, 2 needs the closed form,
    # 3 P rewritten but too ill-conditioned to solve (see COND_MAX). series=False: the
    # caller has put the entries in ent (the closed form, after a 2).
    # last_f holds the forces of the model in P (a NaN after a reset: never equal).
    Np = ent.shape[0]
    n = 1 if forces.shape[0] == 1 else Np
    changed = False
    for k in range(n):
        if forces[k] != last_f[k]:
            changed = True
            break
    code = 0
    if changed:
        if series and not _series(mu_per_f, forces, Gc, ent):
            last_f[0] = np.nan
            return 2
        for k in range(n):
            last_f[k] = forces[k]
        cond = _write_qp(ent, forces[n - 1], terminal, tf, tP, Q, R, D, Pdata, Fs)
        code = 1 if cond <= COND_MAX else 3
    _linear_cost(Fs, z, q_lin, q)
    return code


@numba.njit(cache=True)
def _step_rows(
    rows: np.ndarray, forces: np.ndarray, z: np.ndarray, args: tuple, codes: np.ndarray
) -> None:
    # `_step` of each row's QP (its held force forces[j], its state z[j]): one call per
    # period. args: `_step`'s arguments after `series`, the per-row ones stacked by rows.
    last_f, mu_per_f, Gc, ent, terminal, tf, tP, Q, R, D, Pdata, Fs, q_lin, q = args
    for j in range(rows.shape[0]):
        r = rows[j]
        codes[j] = _step(
            forces[j : j + 1],
            z[j],
            True,
            last_f[r],
            mu_per_f,
            Gc,
            ent[r],
            terminal,
            tf,
            tP,
            Q,
            R,
            D,
            Pdata[r],
            Fs[r],
            q_lin[r],
            q[r],
        )


def condensed_cost(
    Ad: np.ndarray, Bd: np.ndarray, nc: int, Q: np.ndarray, QN: np.ndarray, R: float
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(H, F)`` of the condensed cost for the models ``Ad (Np, 4, 4)``, ``Bd (Np, 4)``.

    ``H`` is symmetric (Nc, Nc) with ``R`` on its diagonal, ``F`` is (Nc, 4); ``Ad``
    must have the structure of the design model (zeros off `AD_PATTERN`).
    """
    ii = [i for i, _ in AD_PATTERN]
    jj = [j for _, j in AD_PATTERN]
    ent = np.ascontiguousarray(np.concatenate([Ad[:, ii, jj], Bd], axis=1))
    H, F = np.zeros((nc, nc)), np.zeros((nc, 4))
    _condense(ent, nc, np.ascontiguousarray(Q, float), np.ascontiguousarray(QN, float), H, F)
    H = np.triu(H) + np.triu(H, 1).T + R * np.eye(nc)
    return H, F


class CondensedQP(QPFormulation):
    """Condensed LTV-MPC QP on OSQP (see the module docstring).

    Arguments as `controllers.qp_base.QPFormulation`.
    """

    DEFAULT_RHO = 0.05  # for the unit-order diagonal of the scaled P
    # Adapt rho by default: with active bounds a fixed rho converges very slowly.
    ADAPTIVE_RHO = True

    def _build(
        self, s: MPCSettings, Q: np.ndarray, R: float, osqp_settings: dict[str, Any], fast_osqp
    ) -> None:
        model, table = self.model, self.table
        Np, Nc = self.Np, self.Nc
        self.nz = 0
        self._terminal = s.terminal == "riccati"
        self._Q = np.ascontiguousarray(Q, dtype=float)
        self._R = float(R)
        self._tf = np.asarray(table.forces, dtype=float)
        self._tP = np.ascontiguousarray(table.P, dtype=float)
        self._Gc = np.ascontiguousarray(model.G)
        self._ent = np.zeros((Np, N_ENTRIES))
        self._last_f = np.full(Np, np.nan)
        self._P_data = np.zeros(Nc * (Nc + 1) // 2)
        self._Fs = np.zeros((Nc, 4))
        self._q = np.zeros(Nc)
        self._q_lin = np.zeros(Nc)
        self._z = np.zeros(4)
        # Scale from the cost at zero force: diag(D H D) = 1.
        self._set_scaling(np.ones(Nc))
        self._compute(np.zeros(1), self._z)
        diag = self._P_data[[(j * (j + 1)) // 2 + j for j in range(Nc)]]
        self._set_scaling(1.0 / np.sqrt(0.5 * diag))
        self.reset()
        self._compute(np.zeros(1), self._z)
        rows = np.concatenate([np.arange(j + 1) for j in range(Nc)])
        ptr = np.concatenate([[0], np.cumsum(np.arange(1, Nc + 1))])
        P = sp.csc_matrix((self._P_data.copy(), rows, ptr), shape=(Nc, Nc))
        A = sp.identity(Nc, format="csc")
        self._setup(P, A, s.u_min / self.D, s.u_max / self.D, osqp_settings, fast_osqp)

    def _set_scaling(self, D: np.ndarray) -> None:
        self.D, self.E, self.c = D, 1.0 / D, 1.0
        # The kernel's fixed arguments, looked up once rather than on every step.
        self._kargs = (
            self._last_f,
            self.model.mu_per_f,
            self._Gc,
            self._ent,
            self._terminal,
            self._tf,
            self._tP,
            self._Q,
            self._R,
            D,
            self._P_data,
            self._Fs,
            self._q_lin,
            self._q,
        )

    def reset(self) -> None:  # noqa: D102
        self._last_f[:] = np.nan

    def forces(self) -> np.ndarray:  # noqa: D102
        f = self._last_f
        return np.full(self.Np, f[0]) if self._held else f.copy()

    def _compute(self, forces: np.ndarray, z: np.ndarray) -> int:
        return self._closed_form(_step(forces, z, True, *self._kargs), forces, z)

    def _closed_form(self, code: int, forces: np.ndarray, z: np.ndarray) -> int:
        # After the series kernel's step (its `code`): the closed form where it gave up.
        self._z = z
        self._held = forces.shape[0] == 1
        if code == 2:  # beyond the series: the closed form (forces of hundreds of N)
            fz = np.full(self.Np, forces[0]) if self._held else forces[: self.Np]
            self._ent[:] = self.model.entries(fz)
            code = _step(forces, z, False, *self._kargs)
        return code

    def prepare(self, forces: np.ndarray, z: np.ndarray) -> bool:  # noqa: D102
        return self.finish(_step(forces, z, True, *self._kargs), forces, z)

    def finish(self, code: int, forces: np.ndarray, z: np.ndarray) -> bool:
        """`prepare` after its compiled step (``code``, from `_step` or `step_rows`)."""
        code = self._closed_form(code, forces, z)
        if code == 3:
            self.failure = ILL_CONDITIONED
            self.reset()
            return False
        if code and not self.qp.update_mat(self._P_data, None):
            self.failure = UPDATE_FAILED
            self.reset()
            return False
        self.qp.update_q(self._q)
        return True

    def set_linear_cost(self, q_u: np.ndarray) -> None:  # noqa: D102
        self._q_lin[:] = q_u * self.c * self.D
        _linear_cost(self._Fs, self._z, self._q_lin, self._q)
        self.qp.update_q(self._q)


class CondensedRows:
    """The condensed QPs of a group of MPCs with one layout, their data stacked by rows.

    Each form's arrays become one row of a stacked array (the form keeps working on
    its row), so that one compiled call writes every row's QP (`step`); each form
    then finishes its own step (`CondensedQP.finish`) and solves on its own solver.

    Args:
        forms: The group's QPs: one model, weights, horizon and scaling.
    """

    _STACKED = ("_last_f", "_ent", "_P_data", "_Fs", "_q_lin", "_q")

    def __init__(self, forms: list[CondensedQP]) -> None:
        f0 = forms[0]
        for f in forms[1:]:  # one kernel call uses the first form's fixed data for all
            same = (f.Np, f.Nc, f._terminal, f._R) == (f0.Np, f0.Nc, f0._terminal, f0._R)
            pairs = ((f.D, f0.D), (f._Q, f0._Q), (f._Gc, f0._Gc), (f._tf, f0._tf), (f._tP, f0._tP))
            same = same and all(np.array_equal(x, y) for x, y in pairs)
            if not same:
                raise ValueError("CondensedRows: the forms differ in horizon, weights or model")
        a = {}
        for name in self._STACKED:
            a[name] = np.ascontiguousarray(np.stack([getattr(f, name) for f in forms]))
            for j, f in enumerate(forms):
                setattr(f, name, a[name][j])
        for f in forms:
            f._set_scaling(f.D)  # the kernel's arguments: now the rows
        fixed = (f0.model.mu_per_f, f0._Gc)
        shared = (f0._terminal, f0._tf, f0._tP, f0._Q, f0._R, f0.D)
        self._args = (
            a["_last_f"],
            *fixed,
            a["_ent"],
            *shared,
            a["_P_data"],
            a["_Fs"],
            a["_q_lin"],
            a["_q"],
        )

    def step(self, rows: np.ndarray, forces: np.ndarray, z: np.ndarray) -> np.ndarray:
        """`_step` of rows ``rows`` at their held ``forces`` (m,) and states ``z`` (m, 4).

        Returns each row's code, for its form's `CondensedQP.finish`.
        """
        codes = np.empty(rows.shape[0], dtype=np.int64)
        _step_rows(rows, forces, z, self._args, codes)
        return codes
