"""Zero-order-hold discretisation of the linearised model, in closed form.

``A(f)`` has one force-dependent block, so ``expm(A(f) h)`` has a closed form
in the functions ``phi_j(lam) = sum_k lam^k h^(2k+j) / (2k+j)!`` with
``lam = f (M + m) / (M m l)`` (``cosh``/``sinh`` for ``lam > 0``, ``cos``/``sin``
for ``lam < 0``). With ``c = f / M``, ``b = 1 / (M l)``:

    Ad = [[1, -c phi2, h, -c phi3],
          [0,  phi0,   0,  phi1 ],
          [0, -c phi1, 1, -c phi2],
          [0, lam phi1, 0,  phi0]]
    Bd = [h^2/(2M) + c b phi4, -b phi2, h/M + c b phi3, -b phi1]

This is exact (tested against ``scipy.linalg.expm``) and vectorised over the
forces of a whole horizon, so the MPC never calls ``expm`` online.
"""

from __future__ import annotations

import math

import numpy as np

from vaisdc_mj.model.params import ModelParams

__all__ = ["phi_functions", "PhiEvaluator", "zoh", "zoh_batch"]

# Series are used while |lam h^2| <= _MU_SERIES; 16 terms leave < 1e-20 there.
_MU_SERIES = 4.0
_N_TERMS = 16


def _series_coefficients(h: float) -> np.ndarray:
    """Coefficients (K, 2) so that ``[phi3, phi4] = mu**arange(K) @ C`` with ``mu = lam h^2``."""
    k = np.arange(_N_TERMS)
    c3 = np.array([h**3 / math.factorial(2 * i + 3) for i in k])
    c4 = np.array([h**4 / math.factorial(2 * i + 4) for i in k])
    return np.stack([c3, c4], axis=1)


class PhiEvaluator:
    """Evaluates ``phi0..phi4`` for an array of ``lam`` at a fixed step ``h``.

    Args:
        h: The discretisation step (s), > 0.
    """

    def __init__(self, h: float) -> None:
        self.h = float(h)
        self._coef = _series_coefficients(self.h)
        self._powers = np.arange(_N_TERMS)

    def __call__(self, lam: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return ``(phi0, phi1, phi2, phi3, phi4)`` for each entry of ``lam``."""
        h = self.h
        lam = np.asarray(lam, dtype=float)
        mu = lam * (h * h)
        if np.max(np.abs(mu), initial=0.0) <= _MU_SERIES:
            p34 = np.power.outer(mu, self._powers) @ self._coef
            phi3, phi4 = p34[..., 0], p34[..., 1]
        else:
            phi3, phi4 = self._mixed(lam, mu)
        phi2 = 0.5 * h * h + lam * phi4
        phi1 = h + lam * phi3
        phi0 = 1.0 + lam * phi2
        return phi0, phi1, phi2, phi3, phi4

    def _mixed(self, lam: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = self.h
        small = np.abs(mu) <= _MU_SERIES
        p34 = np.power.outer(np.where(small, mu, 0.0), self._powers) @ self._coef
        phi3, phi4 = p34[..., 0].copy(), p34[..., 1].copy()
        big = ~small
        lb = lam[big]
        r = np.sqrt(np.abs(lb))
        pos = lb > 0
        phi0 = np.where(pos, np.cosh(r * h), np.cos(r * h))
        phi1 = np.where(pos, np.sinh(r * h), np.sin(r * h)) / r
        phi2 = (phi0 - 1.0) / lb
        phi3[big] = (phi1 - h) / lb
        phi4[big] = (phi2 - 0.5 * h * h) / lb
        return phi3, phi4


def phi_functions(lam: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """Return ``(phi0, ..., phi4)`` at ``lam`` for step ``h`` (see the module docstring)."""
    return PhiEvaluator(h)(lam)


def zoh_batch(
    params: ModelParams, forces: np.ndarray, h: float, phi: PhiEvaluator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Return ZOH ``(Ad, Bd)`` of shapes (N, 4, 4) and (N, 4) for each force in ``forces``."""
    f = np.atleast_1d(np.asarray(forces, dtype=float))
    lam = params.theta_gain * f
    c = f / params.M
    b = params.input_gain
    p0, p1, p2, p3, p4 = (phi or PhiEvaluator(h))(lam)
    n = f.shape[0]
    Ad = np.zeros((n, 4, 4))
    Ad[:, 0, 0] = 1.0
    Ad[:, 0, 1] = -c * p2
    Ad[:, 0, 2] = h
    Ad[:, 0, 3] = -c * p3
    Ad[:, 1, 1] = p0
    Ad[:, 1, 3] = p1
    Ad[:, 2, 1] = -c * p1
    Ad[:, 2, 2] = 1.0
    Ad[:, 2, 3] = -c * p2
    Ad[:, 3, 1] = lam * p1
    Ad[:, 3, 3] = p0
    Bd = np.stack(
        [h * h / (2 * params.M) + c * b * p4, -b * p2, h / params.M + c * b * p3, -b * p1], axis=1
    )
    return Ad, Bd


def zoh(params: ModelParams, f: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ZOH ``(Ad (4, 4), Bd (4, 1))`` of the model linearised at force ``f``."""
    Ad, Bd = zoh_batch(params, np.array([f]), h)
    return Ad[0], Bd[0][:, None]
