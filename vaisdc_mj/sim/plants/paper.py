"""The paper plant: the nonlinear ODE integrated between control samples.

The input is held over each control period (zero-order hold). The tissue
force is, by ``force_sampling``:

* ``"continuous"``: ``f(t)`` evaluated inside the integrator (the paper's
  ``solve_ivp`` set-up); the interval is split at the profile's jumps;
* ``"substep"``: held over each of ``substeps`` equal sub-intervals, as a
  MuJoCo plant with ``timestep = dt / substeps`` sees it (docs/physics.md:
  discretise the disturbance the same way in both plants when comparing).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import ode, solve_ivp

from vaisdc_mj.model.dynamics import accelerations
from vaisdc_mj.model.errors import (
    ConfigError,
    NumericalError,
    all_finite,
    check_choice,
    check_positive,
)
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants.contract import Plant, PlantState
from vaisdc_mj.sim.scenarios import Scenario
from vaisdc_mj.sim.sensors import CURVATURE_STATIONS

__all__ = ["PaperPlant", "PaperPlantSettings"]

# "dop853" is Hairer's DOP853 through scipy.integrate.ode (Fortran): the same scheme as
# solve_ivp's "DOP853" at about a quarter of the per-interval overhead (70 us against
# 300 us here), which dominates a 0.02 s interval. The solve_ivp methods stay selectable.
_INTEGRATORS = (
    "dop853",
    "solve_ivp-DOP853",
    "solve_ivp-RK45",
    "solve_ivp-LSODA",
    "solve_ivp-Radau",
)


@dataclass(frozen=True)
class PaperPlantSettings:
    """Integrator settings of the paper plant.

    Attributes:
        integrator: ``"dop853"`` (scipy.integrate.ode) or ``"solve_ivp-<method>"``.
        rtol: Relative tolerance.
        atol: Absolute tolerance.
        force_sampling: ``"continuous"`` or ``"substep"`` (see the module docstring).
        substeps: Sub-intervals per control period for ``"substep"``.
    """

    integrator: str = "dop853"
    rtol: float = 1e-9
    atol: float = 1e-10
    force_sampling: str = "continuous"
    substeps: int = 10

    def __post_init__(self) -> None:
        check_choice("plant.integrator", self.integrator, _INTEGRATORS)
        check_positive("plant.rtol", self.rtol)
        check_positive("plant.atol", self.atol)
        check_choice("plant.force_sampling", self.force_sampling, ("continuous", "substep"))
        if (
            isinstance(self.substeps, bool)
            or not isinstance(self.substeps, int)
            or self.substeps < 1
        ):
            raise ConfigError(f"plant.substeps={self.substeps!r}; expected an integer >= 1")


class PaperPlant(Plant):
    """The paper's nonlinear bending model (corrected eq. 9) as a simulated plant.

    Args:
        params: Masses and length.
        settings: Integrator settings.
    """

    kind = "paper"

    def __init__(
        self, params: ModelParams | None = None, settings: PaperPlantSettings | None = None
    ):
        self.params = params or ModelParams()
        self.settings = settings or PaperPlantSettings()
        self._scenario: Scenario | None = None
        self._t = 0.0
        self._k = 0
        self._z = np.zeros(4)
        self._u = 0.0
        self._force = None
        self._ode = None
        if self.settings.integrator == "dop853":
            s = self.settings
            self._ode = ode(self._rhs).set_integrator(
                "dop853", rtol=s.rtol, atol=s.atol, nsteps=100000
            )

    def _rhs(self, t: float, y: np.ndarray) -> list[float]:
        # Python floats: the same IEEE arithmetic as numpy scalars, at a third of the cost
        # (the integrator calls this about 15 times per control period).
        _, th, xd, thd = y.tolist()
        xdd, thdd = accelerations(self.params, th, thd, self._u, self._force(t))
        return [xd, thd, xdd, thdd]

    @property
    def design_params(self) -> ModelParams:
        """The model parameters (the plant *is* the design model)."""
        return self.params

    def describe(self) -> dict[str, Any]:
        """Return plant kind, parameters and integrator settings."""
        p, s = self.params, self.settings
        return {
            "kind": self.kind,
            "params": {"M": p.M, "m": p.m, "l": p.l},
            "integrator": {
                "integrator": s.integrator,
                "rtol": s.rtol,
                "atol": s.atol,
                "force_sampling": s.force_sampling,
                "substeps": s.substeps,
            },
        }

    def _state(self) -> PlantState:
        assert self._scenario is not None
        f = float(self._scenario.force(self._t))
        # (a pinned rigid link: its pivot carries no moment, and it does not bend)
        return PlantState(
            t=self._t,
            z=self._z.copy(),
            f_measured=f,
            f_true=f,
            base_moment=0.0,
            curvature=np.zeros(CURVATURE_STATIONS),
        )

    def reset(self, scenario: Scenario) -> PlantState:
        """Start ``scenario`` from its initial state at ``t = 0``."""
        self._scenario = scenario
        self._t = 0.0
        self._k = 0
        self._z = np.array(scenario.initial_state, dtype=float)
        return self._state()

    def _integrate(self, z: np.ndarray, t0: float, t1: float, u: float, force) -> np.ndarray:
        self._u = u
        self._force = force
        s = self.settings
        if self._ode is not None:
            self._ode.set_initial_value(z, t0)
            with warnings.catch_warnings():
                # The failure is reported below as a NumericalError, not as a warning.
                warnings.simplefilter("ignore", UserWarning)
                y = self._ode.integrate(t1)
            if not self._ode.successful():
                raise NumericalError(
                    f"paper plant: dop853 failed at t={t0:.6g} (code {self._ode.get_return_code()})"
                )
            return np.array(y)
        method = s.integrator.split("-", 1)[1]
        sol = solve_ivp(self._rhs, (t0, t1), z, method=method, rtol=s.rtol, atol=s.atol)
        if not sol.success:
            raise NumericalError(f"paper plant: solve_ivp failed at t={t0:.6g}: {sol.message}")
        return sol.y[:, -1]

    def step(self, u: float) -> PlantState:
        """Advance one control period with ``u`` held."""
        sc, u = self._begin_step(u)
        t0 = self._k * sc.dt
        t1 = (self._k + 1) * sc.dt
        z = self._z
        if self.settings.force_sampling == "continuous":
            edges = [t0, *sc.force.breakpoints(t0, t1), t1]
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                mid = 0.5 * (a + b)
                # Inside a piece the profile is smooth; evaluate jumps from the piece's side.
                force = sc.force if len(edges) == 2 else _piece(sc.force, a, b, mid)
                z = self._integrate(z, a, b, u, force)
        else:
            n = self.settings.substeps
            h = (t1 - t0) / n
            for i in range(n):
                a = t0 + i * h
                fa = float(sc.force(a))
                z = self._integrate(z, a, a + h, u, lambda _t, fa=fa: fa)
        if not all_finite(z):
            raise NumericalError(f"paper plant: state is not finite at t={t1:.6g}")
        self._z = np.asarray(z, dtype=float)
        self._k += 1
        self._t = t1
        return self._state()

    # --- What an optimiser on the plant itself needs (`vaisdc_mj.studies.designing.bound`) ---

    def snapshot(self) -> tuple[np.ndarray, float, int]:
        """The plant's state, time and period count (`restore` returns to them)."""
        return self._z.copy(), self._t, self._k

    def restore(self, snap: tuple[np.ndarray, float, int]) -> None:
        """Return to a `snapshot` of the running scenario."""
        z, self._t, self._k = snap
        self._z = np.array(z, dtype=float)

    def period_jacobian(self, u: float, eps: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of one control period from the current state: ``dz+ = A dz + B du``.

        Central differences of `step` itself (``eps`` in each state and in ``u``); the
        state is left as it was.
        """
        snap = self.snapshot()

        def ahead(z: np.ndarray, uu: float) -> np.ndarray:
            self.restore((z, snap[1], snap[2]))
            return self.step(uu).z

        z0 = snap[0]
        A = np.empty((4, 4))
        for i in range(4):
            e = np.zeros(4)
            e[i] = eps
            A[:, i] = (ahead(z0 + e, u) - ahead(z0 - e, u)) / (2 * eps)
        B = (ahead(z0, u + eps) - ahead(z0, u - eps)) / (2 * eps)
        self.restore(snap)
        return A, B

    def design_jacobian(self) -> np.ndarray:
        """``dz / dx``: the identity (the paper plant's state is the design state)."""
        return np.eye(4)


def _piece(force, a: float, b: float, mid: float):
    """Return ``force`` restricted to ``[a, b]``: clamps ``t`` into the open piece."""
    eps = 1e-12 * max(1.0, abs(b))

    def f(t: float) -> float:
        return force(min(max(t, a + eps), b - eps))

    return f
