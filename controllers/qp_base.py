"""What the MPC needs of a QP formulation (`controllers.qp_condensed`, `controllers.qp_sparse`)."""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any

import numpy as np
import osqp

from vaisdc_mj.controllers.horizon_model import HorizonModel
from vaisdc_mj.controllers.osqp_access import OSQPAccess
from vaisdc_mj.controllers.riccati import RiccatiTable

if TYPE_CHECKING:
    from vaisdc_mj.controllers.mpc_settings import MPCSettings

__all__ = ["QPFormulation", "UPDATE_FAILED"]

#: Status of a step whose new QP matrices OSQP could not factorise (no solve ran).
UPDATE_FAILED = "matrix update failed (KKT not quasidefinite)"


class QPFormulation(abc.ABC):
    """One formulation of the MPC's QP on OSQP, set up once and updated in place.

    OSQP sees a scaled QP: primal ``x = w / D``, dual ``y = c v / E`` of the
    unscaled ``(w, v)``; the inputs are the last ``Nc`` entries of ``w`` after
    ``nz`` state entries (0 when the states are eliminated).

    Args:
        model: The prediction model's entries along the horizon.
        settings: The MPC settings.
        Q: State weight (4, 4).
        R: Input weight, prior weight included.
        table: Riccati solutions for the terminal cost.
        osqp_settings: OSQP's settings (``scaling=0``: the QP arrives scaled).
        fast_osqp: Call OSQP's compiled solver directly (None: when available).
    """

    #: OSQP's initial ADMM step tuned for this formulation's scaling.
    DEFAULT_RHO: float
    #: Whether OSQP adapts rho by default.
    ADAPTIVE_RHO: bool

    nz: int
    n: int
    m: int
    D: np.ndarray
    E: np.ndarray
    c: float
    prob: osqp.OSQP | None
    qp: Any
    #: Why the last `prepare` returned False (a status for the step).
    failure: str = ""

    def __init__(
        self,
        model: HorizonModel,
        settings: MPCSettings,
        Q: np.ndarray,
        R: float,
        table: RiccatiTable,
        osqp_settings: dict[str, Any],
        fast_osqp: bool | None,
    ) -> None:
        self.model, self.table = model, table
        self.Np, self.Nc = settings.horizon, settings.nc
        self.solver = settings.backend
        self._warm = settings.warm_start != "none"
        self._daqp_settings = {"primal_tol": settings.daqp_tol, "iter_limit": settings.max_iter}
        self._build(settings, Q, R, osqp_settings, fast_osqp)

    @abc.abstractmethod
    def _build(
        self, s: MPCSettings, Q: np.ndarray, R: float, osqp_settings: dict[str, Any], fast_osqp
    ) -> None:
        """Build the QP and set it up (`_setup`)."""

    def _setup(self, P, A, l: np.ndarray, u: np.ndarray, osqp_settings, fast_osqp) -> None:
        self.n, self.m = A.shape[1], A.shape[0]
        if self.solver == "daqp":  # box constraints only (the condensed form): A is I
            from vaisdc_mj.controllers.daqp_access import DAQPAccess

            self.prob = None
            self.qp = DAQPAccess(P.data, self.n, l, u, self._daqp_settings, warm=self._warm)
            return
        self.prob = osqp.OSQP()
        self.prob.setup(P, np.zeros(self.n), A, l, u, **osqp_settings)
        self.qp = OSQPAccess(self.prob, fast_osqp)

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget the model in the QP: the next step writes it anew."""

    @abc.abstractmethod
    def forces(self) -> np.ndarray:
        """The forces along the horizon of the model in the QP (Np,)."""

    @abc.abstractmethod
    def prepare(self, forces: np.ndarray, z: np.ndarray) -> bool:
        """Write the model at ``forces`` (one held force, or >= Np) and the state ``z``.

        Returns False when OSQP could not take the new matrices (see
        `OSQPAccess.update_mat`); the model is then forgotten, so that the next
        step writes it again.
        """

    @abc.abstractmethod
    def set_linear_cost(self, q_u: np.ndarray) -> None:
        """Set an unscaled linear cost on the inputs (the prior's ``-2 lambda U_ref``)."""
