"""Metrics of one closed-loop trajectory.

Every metric is defined on the control samples ``t_k`` (the input is held over
each period). Integrals of the state use the trapezoidal rule; integrals of
the input are exact for the held input. A value that does not exist (a run
that never settles) is ``None``, never a made-up number. Wall-clock timings
are kept apart (`timings`) because no seed can make them reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.model.params import U_MAX
from vaisdc_mj.sim.simulation import Trajectory

__all__ = [
    "contact_metrics",
    "MetricSettings",
    "compute_metrics",
    "timings",
    "settling_time",
    "cumulative_integral",
    "cost_weights",
    "quadratic_cost",
]

# Status values that mean the controller's own answer was used (no solver failure).
_OK_STATUS = ("solved", "explicit", "amortized", "random")


@dataclass(frozen=True)
class MetricSettings:
    """Thresholds used by the metrics.

    Attributes:
        settling_band: Absolute band on ``|theta|`` (rad) for the settling time.
        stable_band: ``|theta|`` (rad) the run must stay within over the last
            ``stable_window`` seconds to count as stable.
        stable_window: Length of that final window (s).
        u_limit: Actuator limit (N); ``|u|`` at or beyond it counts as saturated.
        cost_Q: The cost's state weight on ``z`` (4 diagonal entries or a flattened 4x4);
            None: the paper's (`vaisdc_mj.controllers.lqr.PAPER_Q`).
        cost_R: The cost's input weight; None: the paper's (``PAPER_R``).
    """

    settling_band: float = 0.01
    stable_band: float = 0.05
    stable_window: float = 1.0
    u_limit: float = U_MAX
    cost_Q: tuple[float, ...] | None = None
    cost_R: float | None = None

    def __post_init__(self) -> None:
        for name in ("settling_band", "stable_band", "stable_window", "u_limit"):
            check_positive(f"metrics.{name}", getattr(self, name))
        if self.cost_R is not None:
            check_positive("metrics.cost_R", self.cost_R)
        if self.cost_Q is not None and len(self.cost_Q) not in (4, 16):
            raise ConfigError(
                f"metrics.cost_Q has {len(self.cost_Q)} entries; expected 4 (a diagonal) "
                "or 16 (a 4x4 matrix)"
            )


def quadratic_cost(z: np.ndarray, u: np.ndarray, Q: np.ndarray, R: float) -> float:
    """``sum_k z_k' Q z_k + R u_k^2`` over the ``len(u)`` control periods.

    Example:
        >>> quadratic_cost(np.array([[1.0, 0, 0, 0], [0, 0, 0, 0]]), np.array([2.0]),
        ...                np.diag([100.0, 1, 1000, 1]), 0.1)
        100.4
    """
    zk = np.asarray(z, dtype=float)[: len(u)]
    u = np.asarray(u, dtype=float)
    return float(np.einsum("ki,ij,kj->", zk, Q, zk) + R * np.dot(u, u))


def cost_weights(s: MetricSettings) -> tuple[np.ndarray, float]:
    """``(Q (4, 4), R)``: the weights of ``J`` under ``s`` (the paper's where ``s`` sets none)."""
    from vaisdc_mj.controllers.lqr import PAPER_Q, PAPER_R  # (the one place they live)

    q = np.asarray(PAPER_Q if s.cost_Q is None else s.cost_Q, dtype=float)
    Q = np.diag(q) if q.size == 4 else q.reshape(4, 4)
    return Q, float(PAPER_R if s.cost_R is None else s.cost_R)


def settling_time(t: np.ndarray, theta: np.ndarray, band: float) -> float | None:
    """First time after which ``|theta|`` stays within ``band`` to the end; None if never.

    python-control's ``step_info`` measures settling relative to the final value,
    which for regulation to zero is meaningless; this uses an absolute band.
    """
    outside = np.flatnonzero(np.abs(theta) > band)
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last == theta.size - 1:
        return None
    return float(t[last + 1])


def cumulative_integral(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral of ``y`` over ``t`` (same length, starting at 0)."""
    out = np.zeros_like(np.asarray(y, dtype=float))
    if len(t) > 1:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def _f(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def compute_metrics(tr: Trajectory, settings: MetricSettings | None = None) -> dict[str, Any]:
    """Return the metrics of ``tr`` (all deterministic for a given seed).

    Keys:
        settling_time: `settling_time` of theta with ``settling_band`` (s), None if never.
        overshoot: Largest excursion of theta to the side opposite ``theta_0`` (rad).
        overshoot_pct: ``overshoot`` as a percentage of ``|theta_0|``.
        iae: ``int |theta| dt`` (rad s).
        ise: ``int theta^2 dt`` (rad^2 s).
        itae: ``int t |theta| dt`` (rad s^2).
        max_abs_theta: ``max |theta|`` (rad).
        final_abs_x: ``|x|`` at the last sample (m).
        energy: Input energy ``int u^2 dt`` (N^2 s).
        cost: The quadratic cost the LQR and the MPC minimise, ``J = sum_k z_k' Q z_k +
            R u_k^2`` over the control periods (``z_k`` the design state at the period's
            start, as measured from the plant; ``u_k`` its input), with the settings'
            weights (the paper's by default). A bound in J is a bound in this metric,
            not in the IAE.
        work: Mechanical work ``int |u xdot| dt`` (J), xdot averaged over each period.
        input_tv: Input total variation ``sum |u_k+1 - u_k|`` (N).
        peak_u: ``max |u|`` (N).
        saturated_fraction: Fraction of periods with ``|u| >= u_limit``.
        collapsed: Whether ``|theta|`` reached the scenario's ``theta_fail``.
        stable: Completed, never collapsed, and ``|theta| <= stable_band`` over the
            final ``stable_window``.
        iterations_mean: Mean optimiser iterations per step.
        qp_failures: Steps whose optimiser status was not success.
        fallbacks: Steps whose input came from a fallback.
        input_clipped: Steps whose command the plant's actuator range clipped.
        contact_fraction: Fraction of samples at which the tool touched the tissue (None:
            a plant without a tissue body).
        contact_lost_at: Time of the first sample without contact (None: never lost).
        contact_kept: Contact at every sample (None without a tissue body): a verdict
            of its own beside ``stable``; a run that loses contact measures a tool in
            free air, not disturbance rejection.
        felt_force_rms_error: RMS over the samples of the force the tool felt
            (``f_felt``: the contact force) minus the scenario's ``f`` (N); None for a
            trajectory without ``f_felt``. 0 on a plant that applies ``f`` itself.
        completed: Whether the run reached the scenario's end.
        termination: Why the run ended.
        duration: Simulated time (s).

    Long: one metric after another, each a line or two over the same trajectory arrays.
    """
    s = settings or MetricSettings()
    t, z, u = tr.t, tr.z, tr.u
    th = z[:, 1]
    dt = tr.dt
    th0 = float(th[0])
    fail = float(tr.scenario.get("theta_fail", math.pi / 2))
    abs_th = np.abs(th)
    if th0 != 0:
        over = max(0.0, float(np.max(-math.copysign(1.0, th0) * th)))
        over_pct = 100.0 * over / abs(th0)
    else:
        over, over_pct = float(np.max(abs_th)), None
    collapsed = bool(np.any(abs_th >= fail))
    window = t >= t[-1] - s.stable_window
    stable = tr.completed and not collapsed and bool(np.all(abs_th[window] <= s.stable_band))
    xdot_mid = 0.5 * (z[1:, 2] + z[:-1, 2])
    du = np.diff(u)
    ok = np.isin(tr.status, _OK_STATUS)
    return {
        "settling_time": settling_time(t, th, s.settling_band) if tr.completed else None,
        "overshoot": _f(over),
        "overshoot_pct": None if over_pct is None else _f(over_pct),
        "iae": _f(np.trapezoid(abs_th, t)),
        "ise": _f(np.trapezoid(th**2, t)),
        "itae": _f(np.trapezoid(t * abs_th, t)),
        "max_abs_theta": _f(np.max(abs_th)),
        "final_abs_x": _f(abs(z[-1, 0])),
        "energy": _f(np.sum(u**2) * dt),
        "cost": _f(quadratic_cost(z, u, *cost_weights(s))),
        "work": _f(np.sum(np.abs(u * xdot_mid)) * dt),
        "input_tv": _f(np.sum(np.abs(du))),
        "peak_u": _f(np.max(np.abs(u))) if u.size else None,
        "saturated_fraction": _f(np.mean(np.abs(u) >= s.u_limit - 1e-9)) if u.size else None,
        "collapsed": collapsed,
        "stable": stable,
        "iterations_mean": _f(np.mean(tr.iterations)) if u.size else 0.0,
        "qp_failures": int(np.sum(~ok)),
        "fallbacks": int(np.sum(tr.fallback != "")),
        "input_clipped": int(tr.input_clipped),
        **contact_metrics(tr),
        "felt_force_rms_error": None
        if tr.f_felt is None
        else _f(np.sqrt(np.mean((tr.f_felt - tr.f) ** 2))),
        "completed": tr.completed,
        "termination": tr.termination,
        "duration": _f(t[-1]),
    }


def contact_metrics(tr: Trajectory) -> dict[str, Any]:
    """``contact_fraction``, ``contact_lost_at`` and ``contact_kept`` of ``tr`` (see above)."""
    c = tr.contact
    if c is None or not c.size:
        return {"contact_fraction": None, "contact_lost_at": None, "contact_kept": None}
    lost = np.flatnonzero(~c)
    return {
        "contact_fraction": _f(np.mean(c)),
        "contact_lost_at": _f(tr.t[lost[0]]) if lost.size else None,
        "contact_kept": not lost.size,
    }


def timings(tr: Trajectory) -> dict[str, float | None]:
    """Wall-clock timings of the controller (median and p99, microseconds)."""
    if tr.n_steps == 0:
        return {"solve_time_median_us": None, "solve_time_p99_us": None}
    return {
        "solve_time_median_us": _f(np.median(tr.solve_time) * 1e6),
        "solve_time_p99_us": _f(np.percentile(tr.solve_time, 99) * 1e6),
        "step_time_median_us": _f(np.median(tr.step_time) * 1e6),
        "step_time_p99_us": _f(np.percentile(tr.step_time, 99) * 1e6),
    }
