"""The prediction model along the MPC horizon: ZOH entries of ``Ad(f_k)``, ``Bd``.

The entries come from the `DesignModel`. For the paper's model every ZOH entry
is an entire function of ``mu = f (M+m)/(M m l) dt^2``; the entries of all
horizon steps are one Vandermonde-times-coefficients product (exact to 1e-16
for ``|mu| <= 2``, the design model's closed form beyond), not ``expm`` calls.
A design model without such a series is evaluated by its `discrete_batch`.
"""

from __future__ import annotations

import math

import numpy as np

from vaisdc_mj.model.design import SERIES_TERMS, DesignModel, design_model, series_coefficients
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.params import ModelParams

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


_II = [i for i, _ in AD_PATTERN]
_JJ = [j for _, j in AD_PATTERN]


class HorizonModel:
    """ZOH entries of the design model at the forces along a horizon.

    Args:
        model: The design model (`ModelParams` are taken as the paper's).
        dt: Control period (s).
    """

    def __init__(self, model: DesignModel | ModelParams, dt: float) -> None:
        self.design, self.dt = design_model(model), dt
        series = self.design.horizon_series(dt)
        if series is None:
            # No series: the kernels' range check always fails (mu is NaN) and every
            # new force is evaluated by the design model itself.
            self.mu_per_f, self.G = math.nan, np.zeros((SERIES_TERMS + 1, N_ENTRIES))
            self._check_pattern()
        else:
            self.mu_per_f, self.G = series
        self.powers = np.arange(self.G.shape[0], dtype=float)

    def _check_pattern(self) -> None:
        Ad, _ = self.design.discrete_batch(np.array([0.5, 2.0, 8.0]), self.dt)
        mask = np.ones((4, 4), dtype=bool)
        mask[_II, _JJ] = False
        if np.any(np.abs(Ad[:, mask]) > 1e-12 * max(1.0, float(np.abs(Ad).max()))):
            raise ConfigError(
                f"design model {self.design.kind!r} has Ad entries outside the structure "
                "the MPC's kernels use (controllers.horizon_model.AD_PATTERN)"
            )

    def entries(self, forces: np.ndarray) -> np.ndarray:
        """Entries (N, 15) at each force: ``Ad`` at `AD_PATTERN`, then ``Bd``."""
        f = np.asarray(forces, dtype=float)
        mu = self.mu_per_f * f
        if np.abs(mu).max() <= MU_MAX:
            return np.power.outer(mu, self.powers) @ self.G
        Ad, Bd = self.design.discrete_batch(f, self.dt)
        return np.concatenate([Ad[:, _II, _JJ], Bd], axis=1)

    def matrices(self, forces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (N, 4, 4), Bd (N, 4))`` at each force."""
        return self.design.discrete_batch(np.asarray(forces, dtype=float), self.dt)
