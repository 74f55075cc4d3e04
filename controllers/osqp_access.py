"""OSQP plumbing shared by the MPC's QP formulations.

Thin, fast access to a set-up OSQP problem (`OSQPAccess`), CSC helpers that keep
track of where each entry lands, and a one-off Ruiz equilibration.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

__all__ = ["OSQPAccess", "csc_with_order", "ruiz_equilibrate", "scale_csc"]


class OSQPAccess:
    """Thin access to an OSQP problem's update and solve calls.

    The public ``OSQP.update``/``OSQP.solve`` wrappers add about 40 us per step here
    (clipping copies, a derivative cache, an info namespace rebuilt per solve) to a
    solve of about 15 us. When the installed osqp exposes its compiled solver
    object, its methods are called directly; otherwise the public API is used.
    Both paths are exercised by the tests.
    """

    def __init__(self, prob: osqp.OSQP, fast: bool | None = None) -> None:
        self.prob = prob
        raw = self._solver = getattr(prob, "_solver", None)
        has = all(hasattr(raw, a) for a in ("update_data_vec", "update_data_mat", "solve"))
        self.fast = has if fast is None else (fast and has)
        self._raw = raw if self.fast else None

    def update_mat(self, Px: np.ndarray | None, Ax: np.ndarray | None) -> bool:
        """Write new values of ``P`` and/or ``A`` (same pattern); OSQP refactorises.

        Returns False when the refactorisation failed (OSQP: "new KKT matrix is not
        quasidefinite"): OSQP then keeps the old factorisation and would go on to
        report "solved" for a problem it did not solve, so the caller must not
        solve. OSQP's public ``update`` drops this return code; matrices therefore
        always go through the compiled solver object when it exists.
        """
        solver = self._solver
        if solver is None:  # pragma: no cover - every osqp 1.x has one
            kw = {k: v for k, v in (("Px", Px), ("Ax", Ax)) if v is not None}
            self.prob.update(**kw)
            return True
        return solver.update_data_mat(Px, None, Ax, None) == 0  # P_x, P_i, A_x, A_i

    def update_q(self, q: np.ndarray) -> None:
        """Write a new linear cost."""
        if self._raw is not None:
            self._raw.update_data_vec(q, None, None)  # positional: q, l, u
        else:
            self.prob.update(q=q)

    def update_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        """Write new constraint bounds."""
        if self._raw is not None:
            self._raw.update_data_vec(None, l, u)
        else:
            self.prob.update(l=l, u=u)

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        """Start the next solve at ``(x, y)`` (scaled variables)."""
        if self._raw is not None:
            self._raw.warm_start(x, y)
        else:
            self.prob.warm_start(x=x, y=y)

    def dual(self) -> np.ndarray:
        """The last solve's dual (scaled)."""
        if self._raw is not None:
            return np.array(self._raw.solution.y)
        return np.array(self._last.y)

    def solve(self) -> tuple[str, int, np.ndarray]:
        """Solve; return ``(status, iterations, primal)`` (scaled primal, a copy)."""
        raw = self._raw
        if raw is not None:
            raw.solve()
            info = raw.info
            return info.status, info.iter, raw.solution.x  # .x is a fresh copy
        res = self._last = self.prob.solve(raise_error=False)
        return res.info.status, int(res.info.iter), np.asarray(res.x)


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


def scale_csc(M: sp.csc_matrix, row_scale: np.ndarray, col_scale: np.ndarray) -> None:
    """Scale ``M`` in place to ``diag(row_scale) M diag(col_scale)``, keeping its pattern."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    M.data *= row_scale[M.indices] * col_scale[cols]


def csc_with_order(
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
