"""The MPC's QP in sparse form: states and inputs are both decision variables.

Variables ``w = [z_0, ..., z_Np, u_0, ..., u_{Nc-1}]``; equality rows hold
``z_0 = z_measured`` and ``z_{k+1} - Ad(f_k) z_k - Bd(f_k) u_{min(k, Nc-1)} = 0``,
box rows the input bounds. Each step writes only the force-dependent entries of
the equality block, the terminal block of ``P`` and the measured state (in the
bounds). Its size grows linearly with the horizon, so it suits long horizons;
for the paper's ``Np = 10`` the condensed form (`controllers.qp_condensed`) is
faster.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from vaisdc_mj.controllers.horizon_model import AD_PATTERN, MU_MAX
from vaisdc_mj.controllers.osqp_access import csc_with_order, ruiz_equilibrate, scale_csc
from vaisdc_mj.controllers.qp_base import UPDATE_FAILED, QPFormulation

if TYPE_CHECKING:
    from vaisdc_mj.controllers.mpc_settings import MPCSettings

__all__ = ["SparseQP"]


class SparseQP(QPFormulation):
    """Sparse LTV-MPC QP on OSQP, scaled once (Ruiz) and updated in place.

    Arguments as `controllers.qp_base.QPFormulation`.
    """

    DEFAULT_RHO = 30.0
    # Fixed rho by default: adapting it made this form slower on the paper scenarios.
    ADAPTIVE_RHO = False

    def _build(
        self, s: MPCSettings, Q: np.ndarray, R: float, osqp_settings: dict[str, Any], fast_osqp
    ) -> None:
        """The sparse QP's matrices for this horizon.

        Long: the sparse QP's blocks built in one pass over the horizon.
        """
        model, table = self.model, self.table
        Np, Nc = self.Np, self.Nc
        self.nz = nz = 4 * (Np + 1)
        n = m = nz + Nc
        # Cost: OSQP minimises 1/2 w'Pw, so P holds twice the weights of eq. 14. The
        # terminal block is dense (a Riccati matrix) so its pattern never changes.
        blocks = [np.zeros((4, 4))] + [2 * Q] * (Np - 1)
        blocks.append(2 * (table.P[0] if s.terminal == "riccati" else Q))
        blocks += [np.array([[2 * R]])] * Nc
        P = sp.triu(sp.block_diag(blocks, format="coo"), format="coo")
        t0 = 4 * Np
        keep = (P.data != 0) | ((P.row >= t0) & (P.row < t0 + 4) & (P.col < t0 + 4))
        P = sp.coo_matrix((P.data[keep], (P.row[keep], P.col[keep])), shape=(n, n))
        P_csc, p_order = csc_with_order(P.row, P.col, P.data, (n, n))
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
        # A generic force for the set-up, so that no entry is a numerical zero.
        var0 = -model.entries(np.array([1.0]))[0]
        data0 = np.concatenate([vals, np.tile(var0, Np)])
        A_csc, a_order = csc_with_order(rows_a, cols_a, data0, (m, n))

        # Scale once; every later update writes scaled values through fixed factors.
        D, E, c = ruiz_equilibrate(P_csc, A_csc)
        self.D, self.E, self.c = D, E, c
        scale_csc(P_csc, c * D, D)
        scale_csc(A_csc, E, D)
        self._P_data = P_csc.data.copy()
        self._A_data = A_csc.data.copy()
        self._A_pos = a_order[n_fixed:]
        fac = (E[rows_a[n_fixed:]] * D[cols_a[n_fixed:]]).reshape(Np, -1)
        # The equality rows hold -Ad, -Bd. With a held force all steps share mu, so
        # one product mu^k @ G_held gives every entry of the horizon.
        self._G = -model.G
        self._G_held = np.tile(self._G, (1, Np)) * fac.ravel()
        self._A_fac = fac
        self._term_pos = (
            np.array([p_order[i] for i in term_slots]) if s.terminal == "riccati" else None
        )
        if s.terminal == "riccati":
            ti, tj = t0 + iu[0], t0 + iu[1]
            nodes = 2 * table.P[:, iu[0], iu[1]] * (c * D[ti] * D[tj])
            fs = np.asarray(table.forces)
            # Linear interpolation as node + (f - f_i) * slope_i: one fused update per step.
            self._term_nodes = nodes
            self._term_slopes = np.diff(nodes, axis=0) / np.diff(fs)[:, None]
        self.reset()
        self._E0 = E[:4]
        self._Du = D[nz:]
        self._q = np.zeros(n)
        self._l = np.concatenate([np.zeros(nz), E[nz:] * s.u_min])
        self._u = np.concatenate([np.zeros(nz), E[nz:] * s.u_max])
        self._setup(P_csc, A_csc, self._l, self._u, osqp_settings, fast_osqp)

    def reset(self) -> None:  # noqa: D102
        self._last_f: float | np.ndarray | None = None
        self._last_fN: float | None = None

    def forces(self) -> np.ndarray:  # noqa: D102
        f = self._last_f
        return np.full(self.Np, f) if np.ndim(f) == 0 else f.copy()

    def _fill_A(self, f: float | np.ndarray) -> None:
        mdl = self.model
        if np.ndim(f) == 0:
            mu = mdl.mu_per_f * float(f)
            if abs(mu) <= MU_MAX:
                self._A_data[self._A_pos] = (mu**mdl.powers) @ self._G_held
                return
            f = np.full(self.Np, float(f))
        vals = -mdl.entries(f)
        self._A_data[self._A_pos] = (vals * self._A_fac).ravel()

    def prepare(self, forces: np.ndarray, z: np.ndarray) -> bool:  # noqa: D102
        if forces.shape[0] == 1:
            f = fN = float(forces[0])
            changed = f != self._last_f
        else:
            f = forces[: self.Np]
            fN = float(f[-1])
            changed = self._last_f is None or not np.array_equal(f, self._last_f)
            f = f.copy()
        if changed:
            self._fill_A(f)
            self._last_f = f
            Px = None
            if self._term_pos is not None and fN != self._last_fN:
                tab = self.table
                i, w = tab._locate(fN)
                df = w * (tab.forces[i + 1] - tab.forces[i])
                self._P_data[self._term_pos] = self._term_nodes[i] + df * self._term_slopes[i]
                Px = self._P_data
                self._last_fN = fN
            if not self.qp.update_mat(Px, self._A_data):
                self.failure = UPDATE_FAILED
                self.reset()
                return False
        self.set_state(z)
        return True

    def set_state(self, z: np.ndarray) -> None:
        """Write the measured state (the initial-state rows' bounds)."""
        zs = self._E0 * z
        self._l[:4] = zs
        self._u[:4] = zs
        self.qp.update_bounds(self._l, self._u)

    def set_linear_cost(self, q_u: np.ndarray) -> None:  # noqa: D102
        self._q[self.nz :] = q_u * self.c * self._Du
        self.qp.update_q(self._q)
