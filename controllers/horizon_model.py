"""The prediction model along the MPC horizon: ZOH entries of ``Ad(f_k)``, ``Bd``.

Every ZOH entry is an entire function of ``mu = f (M+m)/(M m l) dt^2``; the
entries of all horizon steps are one Vandermonde-times-coefficients product
(exact to 1e-16 for ``|mu| <= 2``, the closed form of
`vaisdc_mj.discretize.zoh_batch` beyond), not ``expm`` calls.
"""

from __future__ import annotations

import math

import numpy as np

from vaisdc_mj.discretize import zoh_batch
from vaisdc_mj.params import ModelParams

__all__ = ["AD_PATTERN", "MU_MAX", "N_ENTRIES", "HorizonModel", "series_coefficients"]

#: Structurally nonzero entries of ``Ad(f)`` (row, column); ``Bd``'s 4 entries follow.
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
#: Entries per step: the 11 of ``Ad`` then the 4 of ``Bd``.
N_ENTRIES = len(AD_PATTERN) + 4
#: Largest ``|mu|`` for which the truncated series is used.
MU_MAX = 2.0
_N_SERIES = 10


def series_coefficients(params: ModelParams, h: float) -> np.ndarray:
    """Coefficients (K+1, 15): the 11 ``Ad`` and 4 ``Bd`` entries as polynomials in mu."""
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


class HorizonModel:
    """ZOH entries of the design model at the forces along a horizon.

    Args:
        params: Design-model parameters.
        dt: Control period (s).
    """

    def __init__(self, params: ModelParams, dt: float) -> None:
        self.params, self.dt = params, dt
        self.mu_per_f = params.theta_gain * dt * dt
        self.G = series_coefficients(params, dt)
        self.powers = np.arange(self.G.shape[0], dtype=float)

    def entries(self, forces: np.ndarray) -> np.ndarray:
        """Entries (N, 15) at each force: ``Ad`` at `AD_PATTERN`, then ``Bd``."""
        f = np.asarray(forces, dtype=float)
        mu = self.mu_per_f * f
        if np.abs(mu).max() <= MU_MAX:
            return np.power.outer(mu, self.powers) @ self.G
        Ad, Bd = zoh_batch(self.params, f, self.dt)
        ii = [i for i, _ in AD_PATTERN]
        jj = [j for _, j in AD_PATTERN]
        return np.concatenate([Ad[:, ii, jj], Bd], axis=1)

    def matrices(self, forces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (N, 4, 4), Bd (N, 4))`` at each force."""
        return zoh_batch(self.params, np.asarray(forces, dtype=float), self.dt)
