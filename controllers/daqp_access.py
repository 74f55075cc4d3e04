"""DAQP (a dual active-set QP solver) behind the interface the MPC uses for OSQP.

For the condensed QP (box constraints only) an active-set method reaches the
exact optimum in a handful of iterations, each a small dense factorisation
update, and can be warm-started from a working set. `DAQPAccess` keeps one
``daqp.Model`` workspace (allocated once: no heap allocation while solving) and
offers the calls of `controllers.osqp_access.OSQPAccess` that the MPC makes.

The working set: DAQP marks a bound active with ``sense`` flag 1 (the upper
bound) or 1 | 2 (the lower); its duals are positive at an active upper bound
and negative at an active lower one.
"""

from __future__ import annotations

from typing import Any

import daqp
import numba
import numpy as np

__all__ = ["DAQPAccess", "DAQP_STATUS"]

_ACTIVE, _LOWER = 1, 2
#: DAQP exit flags (its documentation) and the status strings the MPC records.
DAQP_STATUS = {
    1: "solved",
    2: "solved (soft constraints violated)",
    -1: "primal infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit reached",
    -5: "non-convex problem",
    -6: "initial working set overdetermined",
}


class DAQPAccess:
    """A box-constrained QP ``min 0.5 x'Hx + f'x, lo <= x <= hi`` on a DAQP workspace.

    Args:
        P_data: Upper triangle of ``H``, column by column (the condensed QP's layout).
        n: Number of variables.
        lo: Lower bounds.
        hi: Upper bounds.
        settings: DAQP settings (``primal_tol``, ``dual_tol``, ``iter_limit``, ...).
        warm: Keep the last working set for the next solve (False: cold every solve).
    """

    fast = True

    def __init__(
        self,
        P_data: np.ndarray,
        n: int,
        lo: np.ndarray,
        hi: np.ndarray,
        settings: dict[str, Any] | None = None,
        warm: bool = True,
    ) -> None:
        self.n = n
        self.H = np.zeros((n, n))
        self.f = np.zeros(n)
        self.lo, self.hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        self.sense = np.zeros(n, dtype=np.intc)
        self.warm = warm
        self._lam = np.zeros(n)
        self._fill(P_data)
        self.model = daqp.Model()
        self.model.setup(self.H, self.f, np.zeros((0, n)), self.hi, self.lo, self.sense)
        for k, v in (settings or {}).items():
            self.model.settings = {k: v}
        self._dirty_H = self._dirty_b = self._dirty_s = False

    def _fill(self, P_data: np.ndarray) -> None:
        _unpack(P_data, self.H)

    def update_mat(self, Px: np.ndarray | None, Ax: np.ndarray | None) -> bool:
        """Write new values of ``H`` (upper triangle); always accepted (checked at solve)."""
        if Px is not None:
            self._fill(Px)
            self._dirty_H = True
        return True

    def update_q(self, q: np.ndarray) -> None:
        """Write a new linear cost."""
        self.f[:] = q

    def update_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        """Write new bounds."""
        self.lo[:], self.hi[:] = l, u
        self._dirty_b = True

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        """Start the next solve from a working set: the active bounds of ``y`` (or of ``x``).

        Zero duals and a primal inside the box give the empty working set (a cold start).
        """
        y = np.asarray(y, dtype=float)
        if np.any(y != 0):
            up, low = y > 0, y < 0
        else:
            x = np.asarray(x, dtype=float)
            tol = 1e-9 * np.maximum(1.0, np.abs(self.hi))
            up, low = x >= self.hi - tol, x <= self.lo + tol
        s = self.sense
        s[:] = 0
        s[up] = _ACTIVE
        s[low] = _ACTIVE | _LOWER
        self._dirty_s = True

    def dual(self) -> np.ndarray:
        """The last solve's duals of the bounds."""
        return self._lam.copy()

    def solve(self) -> tuple[str, int, np.ndarray]:
        """Solve; ``(status, iterations, primal)``."""
        if not self.warm:
            self.sense[:] = 0
            self._dirty_s = True
        # Positional: update(H, f, A, bupper, blower, sense); None leaves an entry as it is.
        b = self._dirty_b
        self.model.update(
            self.H if self._dirty_H else None,
            self.f,
            None,
            self.hi if b else None,
            self.lo if b else None,
            self.sense if self._dirty_s else None,
        )
        self._dirty_H = self._dirty_b = self._dirty_s = False
        x, _, flag, info = self.model.solve()
        self._lam = np.asarray(info["lam"], dtype=float)
        return DAQP_STATUS.get(int(flag), f"daqp exit flag {int(flag)}"), int(info["iterations"]), x


@numba.njit(cache=True)
def _unpack(P_data: np.ndarray, H: np.ndarray) -> None:
    # The packed upper triangle, column by column, into the full symmetric matrix.
    k = 0
    for j in range(H.shape[0]):
        for i in range(j + 1):
            H[i, j] = P_data[k]
            H[j, i] = P_data[k]
            k += 1
