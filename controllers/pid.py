"""The paper's "double closed loop" PID: an outer loop on ``x``, an inner loop on ``theta``.

The outer loop turns the base-position error into a deflection set-point
``theta_ref``; the inner loop turns the deflection error into the base force:

    theta_ref = sat_ref(kp_x e_x + ki_x I_x + kd_x Dx),   e_x = x - x_ref
    u         = sat(kp_th e_th + ki_th I_th + kd_th Dth), e_th = theta - theta_ref

Errors are "measured minus reference": positive ``theta`` (tip towards +x) needs a
push towards +x. ``Dx``, ``Dth`` are derivatives of the *measurements* (no
derivative kick on set-point changes), filtered by a first-order low pass of
time constant ``tau_d``. Anti-windup: an integrator is frozen while its output
is saturated and its error would drive it further into saturation (conditional
integration). Only positions ``x`` and ``theta`` are used, as a PID on the
measured outputs would.
"""

from __future__ import annotations

import json
import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from importlib import resources

import numpy as np

from vaisdc_mj.controllers.base import (
    BatchLaw,
    ControlInfo,
    Controller,
    Observation,
    check_bounds,
    check_state,
)
from vaisdc_mj.model.design import DesignModel, design_model
from vaisdc_mj.model.errors import ConfigError, check_finite, check_positive
from vaisdc_mj.model.params import U_MAX, ModelParams

__all__ = ["PID", "PIDLaw", "PIDSettings", "fair_tuning", "paper_literal_settings"]


@dataclass(frozen=True)
class PIDSettings:
    """Gains and limits of the cascaded PID.

    Attributes:
        kp_theta: Inner proportional gain (N/rad).
        ki_theta: Inner integral gain (N/(rad s)).
        kd_theta: Inner derivative gain (N s/rad).
        kp_x: Outer proportional gain (rad/m).
        ki_x: Outer integral gain (rad/(m s)).
        kd_x: Outer derivative gain (rad s/m).
        tau_d: Time constant of the derivative filter (s), >= 0 (0: raw difference).
        theta_ref_limit: Bound on the outer loop's set-point (rad), > 0 (inf: none).
        x_ref: Base-position set-point (m).
        anti_windup: Conditional integration when saturated.
        u_min: Lower input bound (N); -inf for an unsaturated variant.
        u_max: Upper input bound (N); inf for an unsaturated variant.
    """

    kp_theta: float = 85.0
    ki_theta: float = 0.0
    kd_theta: float = 14.0
    kp_x: float = -0.03
    ki_x: float = 0.0
    kd_x: float = -0.14
    tau_d: float = 0.02
    theta_ref_limit: float = 0.3
    x_ref: float = 0.0
    anti_windup: bool = True
    u_min: float = -U_MAX
    u_max: float = U_MAX

    def __post_init__(self) -> None:
        for name in ("kp_theta", "ki_theta", "kd_theta", "kp_x", "ki_x", "kd_x", "x_ref"):
            check_finite(f"pid.{name}", getattr(self, name))
        check_positive("pid.tau_d", self.tau_d, allow_zero=True)
        if not (self.theta_ref_limit > 0):
            raise ConfigError(f"pid.theta_ref_limit={self.theta_ref_limit!r}; expected > 0")
        check_bounds(self.u_min, self.u_max, "pid")


def _load_tuning(name: str) -> dict:
    text = resources.files("vaisdc_mj").joinpath("data", name).read_text()
    return json.loads(text)


def fair_tuning() -> dict:
    """Return the committed record of the fair tuning (gains, objective, provenance).

    Produced by ``vaisdc-mj tune-pid`` (``vaisdc_mj.studies.designing.tuning``).
    """
    return _load_tuning("pid_fair.json")


def fair_settings() -> PIDSettings:
    """Return the fair PID settings from the committed tuning record."""
    return PIDSettings(**fair_tuning()["gains"])


def paper_literal_settings() -> PIDSettings:
    """Settings that reproduce the paper's PID behaviour (Figs. 7 and 13).

    Unsaturated, no anti-windup, raw-difference derivative, a stiff and lightly
    damped inner loop. The paper gives no gains; these were picked from a random
    search (log-uniform gains, both presets) for an unsaturated cascade that stays
    bounded with peak inputs of a few hundred newtons, as the paper's PID input
    "swinging between -400 and 200" does. From the default 0.2 rad it commands
    about -220 to +210 N and rings for about 6 s on both presets.
    """
    return PIDSettings(
        kp_theta=900.0,
        ki_theta=20.0,
        kd_theta=40.0,
        kp_x=-0.12,
        ki_x=0.0,
        kd_x=-0.04,
        tau_d=0.0,
        theta_ref_limit=math.inf,
        anti_windup=False,
        u_min=-math.inf,
        u_max=math.inf,
    )


class PID(Controller):
    """Cascaded PID (see the module docstring).

    Args:
        model: The design model (unused by the law; kept for one factory signature).
        dt: Control period (s).
        settings: Gains and limits.
    """

    def __init__(
        self, model: DesignModel | ModelParams, dt: float, settings: PIDSettings | None = None
    ):
        self.design = design_model(model)
        self.dt = check_positive("dt", dt)
        self.settings = settings or PIDSettings()
        s = self.settings
        self._alpha = s.tau_d / (s.tau_d + self.dt)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators and the derivative filters."""
        self._ix = 0.0
        self._ith = 0.0
        self._dx = 0.0
        self._dth = 0.0
        self._prev: tuple[float, float] | None = None

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Return the cascaded PID input."""
        z = check_state(obs.z, obs.t)
        s, dt, a = self.settings, self.dt, self._alpha
        x, th = float(z[0]), float(z[1])
        if self._prev is not None:
            px, pth = self._prev
            self._dx = a * self._dx + (1 - a) * (x - px) / dt
            self._dth = a * self._dth + (1 - a) * (th - pth) / dt
        self._prev = (x, th)

        ex = x - s.x_ref
        ref_raw = s.kp_x * ex + s.ki_x * self._ix + s.kd_x * self._dx
        ref = min(max(ref_raw, -s.theta_ref_limit), s.theta_ref_limit)
        eth = th - ref
        u_raw = s.kp_theta * eth + s.ki_theta * self._ith + s.kd_theta * self._dth
        u = min(max(u_raw, s.u_min), s.u_max)

        # Conditional integration: freeze an integrator whose output is saturated and
        # whose error pushes further into saturation.
        if not s.anti_windup or ref == ref_raw or (ref_raw - ref) * s.ki_x * ex < 0:
            self._ix += ex * dt
        if not s.anti_windup or u == u_raw or (u_raw - u) * s.ki_theta * eth < 0:
            self._ith += eth * dt
        return u, ControlInfo(status="explicit")

    def batch_key(self) -> Hashable:
        """PIDs with equal settings and control period.

        None for a subclass with its own law: `PIDLaw` computes this class's.
        """
        if type(self).__call__ is not PID.__call__:
            return None
        return ("pid", self.settings, self.dt)

    def batch_law(self, group: Sequence[Controller]) -> BatchLaw:
        """The cascaded law of the group, its integrators and filters held as arrays."""
        return PIDLaw(group)


class PIDLaw(BatchLaw):
    """`PID`'s law for a group of episodes: the same update as `PID.__call__`, row by row.

    It starts from the controllers' state and holds the group's state as arrays
    while the loop runs (the controller objects keep the state they had).

    Args:
        group: The controllers (equal settings and period).
    """

    uses_force = False

    def __init__(self, group: Sequence[Controller]) -> None:
        pids = [p for p in group if isinstance(p, PID)]
        if len(pids) != len(group):
            raise TypeError("PIDLaw needs PID controllers")
        first = pids[0]
        self.settings, self.dt, self.alpha = first.settings, first.dt, first._alpha
        self.ix = np.array([p._ix for p in pids])
        self.ith = np.array([p._ith for p in pids])
        self.dx = np.array([p._dx for p in pids])
        self.dth = np.array([p._dth for p in pids])
        self.has_prev = np.array([p._prev is not None for p in pids])
        self.px = np.array([p._prev[0] if p._prev else 0.0 for p in pids])
        self.pth = np.array([p._prev[1] if p._prev else 0.0 for p in pids])

    def __call__(self, rows: np.ndarray, z: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Inputs for the rows' states ``z`` (``f`` is not used)."""
        s, dt, a = self.settings, self.dt, self.alpha
        x, th = z[:, 0], z[:, 1]
        dx, dth = self.dx[rows], self.dth[rows]
        prev = self.has_prev[rows]
        new_dx = a * dx + (1 - a) * (x - self.px[rows]) / dt
        new_dth = a * dth + (1 - a) * (th - self.pth[rows]) / dt
        dx = np.where(prev, new_dx, dx)
        dth = np.where(prev, new_dth, dth)
        self.dx[rows], self.dth[rows] = dx, dth
        self.px[rows], self.pth[rows], self.has_prev[rows] = x, th, True

        ix, ith = self.ix[rows], self.ith[rows]
        ex = x - s.x_ref
        ref_raw = s.kp_x * ex + s.ki_x * ix + s.kd_x * dx
        ref = np.minimum(np.maximum(ref_raw, -s.theta_ref_limit), s.theta_ref_limit)
        eth = th - ref
        u_raw = s.kp_theta * eth + s.ki_theta * ith + s.kd_theta * dth
        u = np.minimum(np.maximum(u_raw, s.u_min), s.u_max)
        # Conditional integration, as `PID.__call__`.
        free = not s.anti_windup
        grow_x = free | (ref == ref_raw) | ((ref_raw - ref) * s.ki_x * ex < 0)
        grow_th = free | (u == u_raw) | ((u_raw - u) * s.ki_theta * eth < 0)
        self.ix[rows] = np.where(grow_x, ix + ex * dt, ix)
        self.ith[rows] = np.where(grow_th, ith + eth * dt, ith)
        return u
