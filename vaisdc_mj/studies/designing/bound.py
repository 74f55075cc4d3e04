"""The clairvoyant bound: the least cost any input sequence reaches on the plant itself.

For a known force ``f(t)`` and initial state, the input sequence ``u_0..u_{n-1}``
minimising the cost every design minimises, ``J = sum_k z_k' Q z_k + R u_k^2``
(`vaisdc_mj.sim.metrics.quadratic_cost`, the paper's weights), with ``|u| <= u_limit``,
found on the plant (MuJoCo's chain, not its linearisation) by iLQR: Gauss-Newton
backward passes on the plant's own derivatives (`Plant.period_jacobian`: MuJoCo's
``mjd_transitionFD`` chained over a control period), forward passes that run the
plant with the new feedback about the last trajectory, kept only when they lower J.

Started from several input sequences (the rows' own inputs, which the plant replays
bit for bit, and zero), it ends below each: the bound is a cost some input sequence
reaches on the plant (an achievable cost, found locally; no controller without the
future reaches it), below every row it was started from by construction. Its
optimality measure is the gradient of J in the inputs (projected on the box) and the
last iterations' change. On a linear model the same iterations reach the convex
problem's exact optimum (`linear_optimum`; tested).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError, NumericalError, check_positive
from vaisdc_mj.sim.metrics import quadratic_cost

__all__ = ["BoundSettings", "Bound", "Rollout", "clairvoyant", "linear_optimum"]


@dataclass(frozen=True)
class BoundSettings:
    """How hard the search for the bound tries.

    Attributes:
        iterations: Most iLQR iterations per start.
        rtol: Stop when an iteration lowers J by less than this fraction.
        u_limit: The input bound ``|u| <= u_limit`` (N).
    """

    iterations: int = 40
    rtol: float = 1e-7
    u_limit: float = 10.0

    def __post_init__(self) -> None:
        if (
            isinstance(self.iterations, bool)
            or not isinstance(self.iterations, int)
            or self.iterations < 1
        ):
            raise ConfigError(f"bound.iterations={self.iterations!r}; expected an integer >= 1")
        check_positive("bound.rtol", self.rtol)
        check_positive("bound.u_limit", self.u_limit)


@dataclass
class Rollout:
    """One run of the plant with an input sequence (the iLQR's trajectory).

    Attributes:
        u: The inputs applied (n,).
        x: The plant's states at the control instants (n+1, nx).
        z: The design states there (n+1, 4).
        contact: Whether the tool touched the tissue there (n+1,); None: no tissue body.
        snaps: The plant's snapshots at the control instants (`Plant.snapshot`).
        cost: ``J`` over the n periods (inf when the run failed).
        failure: Why the run ended early ("" for none).
    """

    u: np.ndarray
    x: np.ndarray
    z: np.ndarray
    contact: np.ndarray | None
    snaps: list[Any]
    cost: float
    failure: str = ""

    @property
    def contact_fraction(self) -> float | None:
        """The share of the samples with the tool on the tissue (None: no tissue body)."""
        return None if self.contact is None else float(np.mean(self.contact))


@dataclass
class Bound:
    """The clairvoyant bound of one plant and scenario (`clairvoyant`).

    Attributes:
        cost: The least ``J`` found.
        u: Its input sequence (n,).
        z: Its design-state trajectory (n+1, 4).
        contact_fraction: Its samples' share with the tool on the tissue (None: no tissue).
        start: The start it was reached from.
        starts: Per start: its own cost, the cost reached, iterations, final gradient.
        gradient: The projected gradient of ``J`` in the inputs at the bound: its
            largest entry and its 2-norm, and the same at the start it came from.
        last_changes: The relative decrease of ``J`` of the last iterations (newest last).
        peak_u: ``max |u|`` of the bound (N); the box is active where it equals the limit.
        wall_s: Time taken (s).
    """

    cost: float
    u: np.ndarray
    z: np.ndarray
    contact_fraction: float | None
    start: str
    starts: dict[str, dict[str, Any]]
    gradient: dict[str, float]
    last_changes: list[float]
    peak_u: float
    wall_s: float
    settings: BoundSettings = field(default_factory=BoundSettings)

    def summary(self) -> dict[str, Any]:
        """A JSON-ready description (no arrays)."""
        return {
            "cost": self.cost,
            "contact_fraction": self.contact_fraction,
            "start": self.start,
            "starts": self.starts,
            "gradient": self.gradient,
            "last_changes": self.last_changes,
            "peak_u": self.peak_u,
            "u_limit": self.settings.u_limit,
            "wall_s": self.wall_s,
        }


def rollout(
    plant: Any,
    scenario: Any,
    u: np.ndarray,
    Q: np.ndarray,
    R: float,
    u_limit: float,
    feedback: tuple[Rollout, np.ndarray, np.ndarray, float] | None = None,
) -> Rollout:
    """Run ``plant`` through ``scenario`` with inputs ``u``, or about a trajectory.

    ``feedback = (ref, d, K, alpha)``: ``u_k = ref.u_k + alpha d_k + K_k (x_k - ref.x_k)``
    (the iLQR's forward pass); without it ``u`` is applied as it is. Inputs are clipped
    to ``|u| <= u_limit``.
    """
    n = len(u)
    state = plant.reset(scenario)
    xs, zs, cs, snaps, us = [], [], [], [], np.empty(n)
    failure = ""
    for k in range(n + 1):
        x = state.z if state.x is None else state.x
        xs.append(np.asarray(x, dtype=float))
        zs.append(np.asarray(state.z, dtype=float))
        cs.append(state.contact)
        if k == n:
            break
        snaps.append(plant.snapshot())
        uk = float(u[k])
        if feedback is not None:
            ref, d, K, alpha = feedback
            uk = float(ref.u[k] + alpha * d[k] + K[k] @ (xs[k] - ref.x[k]))
        us[k] = min(max(uk, -u_limit), u_limit)
        try:
            state = plant.step(us[k])
        except NumericalError as e:
            failure = str(e)
            break
    m = len(snaps)
    z = np.array(zs)
    ok = not failure and np.isfinite(z).all() and np.abs(z).max() < 1e6
    cost = quadratic_cost(z[:m], us[:m], Q, R) if ok else math.inf
    contact = None if cs[0] is None else np.array([bool(c) for c in cs])
    return Rollout(
        us[:m], np.array(xs), z, contact, snaps, cost, failure or ("" if ok else "diverged")
    )


def _derivatives(plant: Any, ro: Rollout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # The plant's maps along the trajectory: A (n, nx, nx), B (n, nx), G = dz/dx (n, 4, nx).
    A, B, G = [], [], []
    for k, snap in enumerate(ro.snaps):
        plant.restore(snap)
        a, b = plant.period_jacobian(float(ro.u[k]))
        A.append(a)
        B.append(b)
        G.append(plant.design_jacobian())
    return np.array(A), np.array(B), np.array(G)


def _gradient(ro: Rollout, A, B, G, Q, R, u_limit) -> np.ndarray:
    # dJ/du_k by the adjoint of the maps, projected on the box (zero where the bound holds
    # the input and the gradient pushes it out).
    n = len(ro.u)
    lam = np.zeros(A.shape[1])
    g = np.empty(n)
    for k in range(n - 1, -1, -1):
        g[k] = 2 * R * ro.u[k] + B[k] @ lam
        lam = 2 * G[k].T @ (Q @ ro.z[k]) + A[k].T @ lam
    hi, lo = ro.u >= u_limit, ro.u <= -u_limit
    g[(hi & (g < 0)) | (lo & (g > 0))] = 0.0
    return g


def _backward(ro: Rollout, A, B, G, Q, R, u_limit, mu: float):
    # Gauss-Newton backward pass (no terminal cost: J ends at the last period's start);
    # a step that would leave the box is clipped to it, with no feedback there.
    n, nx = A.shape[0], A.shape[1]
    Vx, Vxx = np.zeros(nx), np.zeros((nx, nx))
    d, K = np.zeros(n), np.zeros((n, nx))
    expected = 0.0
    for k in range(n - 1, -1, -1):
        Gk, a, b = G[k], A[k], B[k]
        GQ = Gk.T @ Q
        Qx = 2 * GQ @ ro.z[k] + a.T @ Vx
        Qu = 2 * R * ro.u[k] + b @ Vx
        Vb = Vxx @ b
        Qxx = 2 * GQ @ Gk + a.T @ Vxx @ a
        Quu = 2 * R + b @ Vb + mu
        Qux = Vb @ a
        dk, Kk = -Qu / Quu, -Qux / Quu
        target = ro.u[k] + dk
        if abs(target) > u_limit:
            dk, Kk = math.copysign(u_limit, target) - ro.u[k], np.zeros(nx)
        d[k], K[k] = dk, Kk
        expected += dk * Qu + 0.5 * dk * dk * Quu
        Vx = Qx + Kk * (Quu * dk + Qu) + Qux * dk
        Vxx = Qxx + Quu * np.outer(Kk, Kk) + np.outer(Kk, Qux) + np.outer(Qux, Kk)
        Vxx = 0.5 * (Vxx + Vxx.T)
    return d, K, expected


def _descend(
    plant, scenario, ro: Rollout, Q, R, s: BoundSettings
) -> tuple[Rollout, dict[str, Any]]:
    # iLQR from ``ro`` until J stops falling by rtol or the iterations run out.
    changes: list[float] = []
    mu, done, g0 = 0.0, 0, None
    for done in range(1, s.iterations + 1):  # noqa: B007 (the count is reported)
        A, B, G = _derivatives(plant, ro)
        g = _gradient(ro, A, B, G, Q, R, s.u_limit)
        g0 = g if g0 is None else g0
        d, K, expected = _backward(ro, A, B, G, Q, R, s.u_limit, mu)
        best = None
        for alpha in 0.5 ** np.arange(10):
            new = rollout(plant, scenario, ro.u, Q, R, s.u_limit, (ro, d, K, float(alpha)))
            if new.cost < ro.cost:
                best = new
                break
        if best is None:
            if mu > 1e6:
                break
            mu = max(10 * mu, 1e-3 * 2 * R)  # (a damped step before giving up)
            changes.append(0.0)
            continue
        changes.append((ro.cost - best.cost) / ro.cost)
        ro, mu = best, 0.0
        if changes[-1] < s.rtol:
            break
    A, B, G = _derivatives(plant, ro)
    g = _gradient(ro, A, B, G, Q, R, s.u_limit)
    g0 = g if g0 is None else g0
    info = {
        "iterations": done,
        "gradient_max": float(np.abs(g).max()),
        "gradient_norm": float(np.linalg.norm(g)),
        "start_gradient_max": float(np.abs(g0).max()),
        "changes": changes[-3:],
    }
    return ro, info


def clairvoyant(
    plant: Any,
    scenario: Any,
    starts: Mapping[str, np.ndarray],
    Q: np.ndarray,
    R: float,
    settings: BoundSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> Bound:
    """The least ``J`` found on ``plant`` for ``scenario``'s known force, from each start.

    Long: the iLQR's starts, iterations and line search share the plant's snapshots and the
    best plan found so far.

    Args:
        plant: A plant with `snapshot`, `restore`, `period_jacobian` and
            `design_jacobian` (the MuJoCo chain, the paper ODE).
        scenario: The scenario (force, initial state, period, length).
        starts: Input sequences to start from, by name (each ``scenario.n_steps`` long;
            the rows' own inputs, zero).
        Q: The cost's state weight (4, 4).
        R: The cost's input weight.
        settings: Iterations, tolerance and the input bound.
        progress: Called with one line per start.

    Returns:
        The best start's result (`Bound`), with every start's in ``starts``.

    Example:
        >>> import dataclasses
        >>> from vaisdc_mj.model.params import ModelParams
        >>> from vaisdc_mj.sim.plants import PaperPlant
        >>> from vaisdc_mj.sim.scenarios import get_scenario
        >>> sc = dataclasses.replace(get_scenario("linear"), duration=0.4)
        >>> b = clairvoyant(PaperPlant(ModelParams()), sc, {"zero": np.zeros(sc.n_steps)},
        ...                 np.diag([100.0, 1000, 1, 1]), 0.1)
        >>> b.cost < b.starts["zero"]["start_cost"]
        True
    """
    s = settings or BoundSettings()
    t0 = time.perf_counter()
    if not starts:
        raise ValueError("clairvoyant needs at least one start")
    best: tuple[Rollout, str, dict[str, Any]] | None = None
    report: dict[str, dict[str, Any]] = {}
    for name, u in starts.items():
        u = np.asarray(u, dtype=float)
        if u.shape != (scenario.n_steps,):
            raise ValueError(f"start {name!r} has {u.shape} inputs; expected ({scenario.n_steps},)")
        ro = rollout(plant, scenario, u, Q, R, s.u_limit)
        start_cost = ro.cost
        if not math.isfinite(start_cost):
            report[name] = {"start_cost": None, "cost": None, "failure": ro.failure}
            continue
        ro, info = _descend(plant, scenario, ro, Q, R, s)
        report[name] = {"start_cost": start_cost, "cost": ro.cost, **info}
        if progress:
            progress(
                f"bound from {name}: J {start_cost:.6g} -> {ro.cost:.6g} in "
                f"{info['iterations']} iterations"
            )
        if best is None or ro.cost < best[0].cost:
            best = (ro, name, info)
    if best is None:
        raise NumericalError("clairvoyant: every start failed on the plant")
    ro, name, info = best
    return Bound(
        cost=ro.cost,
        u=ro.u,
        z=ro.z,
        contact_fraction=ro.contact_fraction,
        start=name,
        starts=report,
        gradient={k: info[k] for k in ("gradient_max", "gradient_norm", "start_gradient_max")},
        last_changes=info["changes"],
        peak_u=float(np.abs(ro.u).max()),
        wall_s=time.perf_counter() - t0,
        settings=s,
    )


def linear_optimum(
    A: np.ndarray,
    B: np.ndarray,
    c: np.ndarray,
    C: np.ndarray,
    e: np.ndarray,
    x0: np.ndarray,
    Q: np.ndarray,
    R: float,
    u_limit: float,
) -> tuple[float, np.ndarray]:
    """The exact optimum of ``J`` on an affine time-varying model, with ``|u| <= u_limit``.

    ``x_{k+1} = A_k x_k + B_k u_k + c_k``, ``z_k = C_k x_k + e_k``: ``z`` is affine in
    the inputs, so ``J`` is a convex least-squares problem in them, solved by bounded
    least squares (`scipy.optimize.lsq_linear`, to its tolerance).

    Returns:
        ``(J, u)``.
    """
    from scipy.optimize import lsq_linear

    n, nx = A.shape[0], A.shape[1]
    # z_k = F_k u + h_k, built forwards: S_k = dx_k/du (nx, n), x_k's value at u = 0.
    S, xk = np.zeros((nx, n)), np.asarray(x0, dtype=float)
    F, h = np.zeros((n, 4, n)), np.zeros((n, 4))
    for k in range(n):
        F[k], h[k] = C[k] @ S, C[k] @ xk + e[k]
        S = A[k] @ S
        S[:, k] += B[k]
        xk = A[k] @ xk + c[k]
    W = np.linalg.cholesky(Q).T  # z'Qz = |W z|^2
    M = np.vstack([np.einsum("ij,kjn->kin", W, F).reshape(4 * n, n), math.sqrt(R) * np.eye(n)])
    rhs = np.concatenate([-(h @ W.T).ravel(), np.zeros(n)])
    sol = lsq_linear(M, rhs, bounds=(-u_limit, u_limit), method="bvls", tol=1e-12)
    u = sol.x
    return float(np.sum((M @ u - rhs) ** 2)), u
