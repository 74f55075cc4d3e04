"""A robust LQR gain table: one gain per force for every model of a set (min-max).

The LQR on a `ModelSet` (identified models of one plant family at the vertices of a
parameter range, nominal first) designs one gain ``K(f)`` that holds on every member.
At each force node the gain minimises the worst member's LQR cost,

    ``J(K) = max_i trace P_i(K)``,  ``(A_i - B_i K)' P_i (A_i - B_i K) - P_i + Q + K' R K = 0``,

the cost-to-go of the closed loop from a unit spread of initial states, over the
gains that make every member's closed loop stable (spectral radius below 1). Where no
gain does (between the members' buckling loads: below its own a chain needs a position
gain of one sign, above it of the other), the node gives up the base position: its
gain is min-max over the other states with no position feedback, so that the base
comes to rest where the disturbance left it while the tool's bending is held (the
base integrates its rate and feeds nothing else; its mode stays at 1). Where even
that fails, the gain with the smallest worst radius. Such nodes are flagged
(`RobustTable.stabilised`, `RobustTable.base_free`): the band is reported, not hidden.

The search is Nelder-Mead from the nominal's own LQR gain and the previous node's
robust gain (continuation over the force grid), then from each member's LQR gain
where those do not stabilise every member (not again inside a band). The table
interpolates between nodes like a Riccati table; a node is added at an interval's
midpoint where the interpolated gain is worse than both ends (`_refine`).

Example:
    >>> import numpy as np
    >>> from vaisdc_mj.controllers.robust import robust_gain
    >>> A = np.array([[1.0, 0.02], [0.0, 1.0]])
    >>> mats = [(A, np.array([[0.0], [0.02]])), (A, np.array([[0.0], [0.03]]))]
    >>> g = robust_gain(mats, np.eye(2), 0.1)
    >>> g.stabilised, bool(g.radius < 1)
    (True, True)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import minimize

from vaisdc_mj.controllers.riccati import RiccatiTable
from vaisdc_mj.model.design import ModelSet
from vaisdc_mj.model.errors import ConfigError

__all__ = [
    "RobustGain",
    "RobustTable",
    "closed_loop_radii",
    "robust_gain",
    "robust_table",
    "ROBUST_NODES",
]

#: Force nodes of a robust table before refinement (geometric over the members' range).
ROBUST_NODES = 24
#: A cost above this (relative to the nominal's own LQR cost) counts as unstable.
_CAP = 1e8
#: Midpoint refinements per interval at most.
_DEPTH = 3
#: Nelder-Mead iterations per start at most: the N = 10 chain's nodes converge within
#: 500 (the same gains to the last bit as with 1500); a start that does not is one that
#: wanders among gains no member holds.
_ITERATIONS = 600


@dataclass(frozen=True)
class RobustGain:
    """One node's robust gain.

    Attributes:
        K: The gain row (4,).
        cost: Its worst member's cost ``max_i trace P_i`` (inf where not stabilised).
        radius: Its worst member's closed-loop spectral radius.
        stabilised: Whether every member's closed loop is stable with it.
        base_free: Whether it gives up the base position (no gain holds every member).
    """

    K: np.ndarray
    cost: float
    radius: float
    stabilised: bool
    base_free: bool = False


@dataclass(frozen=True)
class RobustTable(RiccatiTable):
    """A `RiccatiTable` of robust gains.

    ``P`` is the worst member's cost-to-go with the node's gain, NaN at a node whose gain
    does not hold every member (the LQR reads only ``K``; the MPC refuses a set).

    Attributes:
        radius: Each node's worst closed-loop radius over the members.
        stabilised: Whether each node's gain stabilises every member.
        base_free: Whether each node gives up the base position.
        labels: The members.
    """

    radius: np.ndarray
    stabilised: np.ndarray
    base_free: np.ndarray
    labels: tuple[str, ...]


def _lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
    Rm = np.array([[R]])
    try:
        P = solve_discrete_are(A, B, Q, Rm)
    except (ValueError, np.linalg.LinAlgError):
        return np.zeros(A.shape[0])  # (not stabilisable: no start from this member)
    return np.linalg.solve(Rm + B.T @ P @ B, B.T @ P @ A)[0]


def closed_loop_radii(K: np.ndarray, mats) -> np.ndarray:
    """Each member's closed-loop spectral radius with ``u = -K z`` (one batched call).

    ``mats``: pairs ``(Ad (n, n), Bd (n, 1))``, or their stacks ``(As, Bs)``.
    """
    As, Bs = mats if isinstance(mats, tuple) else _stack(mats)
    return np.abs(np.linalg.eigvals(As - Bs[:, :, None] * K[None, None, :])).max(axis=1)


def _radius(K: np.ndarray, mats) -> float:
    # The worst member's closed-loop spectral radius.
    return float(closed_loop_radii(K, mats).max())


def _stack(mats) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.ascontiguousarray([A for A, _ in mats], dtype=float),
        np.ascontiguousarray([B[:, 0] for _, B in mats], dtype=float),
    )


def _cost(K: np.ndarray, mats, Q: np.ndarray, R: float) -> tuple[float, np.ndarray]:
    # The worst member's trace P and that P; inf where a member's loop is not stable.
    As, Bs = mats if isinstance(mats, tuple) else _stack(mats)
    P = np.empty(Q.shape)
    worst = _worst_cost(As, Bs, np.asarray(K, dtype=float), Q, float(R), P)
    if not np.isfinite(worst):
        return np.inf, np.full_like(Q, np.nan)
    return worst, 0.5 * (P + P.T)


@numba.njit(cache=True)
def _worst_cost(As, Bs, K, Q, R, P_out):  # pragma: no cover
    # Per member: the closed loop Acl = A - B K; the discrete Lyapunov equations
    # Acl' P Acl - P + W = 0 for W = Q + R K K' (the cost) and W = I (stability: Acl is
    # stable iff that P is positive definite), by Gaussian elimination on their
    # Kronecker form. The worst member's trace P (to P_out), inf if any is not stable.
    """The worst vertex's cost of a gain, and its gradient.

    Long: the worst model's cost and its gradient computed together over the vertices.
    """
    n = K.shape[0]
    nn = n * n
    worst = -1.0
    for m in range(As.shape[0]):
        Acl = As[m].copy()
        for i in range(n):
            for j in range(n):
                Acl[i, j] -= Bs[m, i] * K[j]
        M = np.zeros((nn, nn))
        rhs = np.zeros((nn, 2))
        for i in range(n):
            for j in range(n):
                r = i * n + j
                M[r, r] += 1.0
                for k in range(n):
                    for l in range(n):  # noqa: E741
                        M[r, k * n + l] -= Acl[k, i] * Acl[l, j]
                rhs[r, 0] = Q[i, j] + R * K[i] * K[j]
                rhs[r, 1] = 1.0 if i == j else 0.0
        for c in range(nn):  # elimination with partial pivoting
            p = c
            for r in range(c + 1, nn):
                if abs(M[r, c]) > abs(M[p, c]):
                    p = r
            if abs(M[p, c]) < 1e-14:
                return np.inf
            if p != c:
                for k in range(nn):
                    M[c, k], M[p, k] = M[p, k], M[c, k]
                rhs[c, 0], rhs[p, 0] = rhs[p, 0], rhs[c, 0]
                rhs[c, 1], rhs[p, 1] = rhs[p, 1], rhs[c, 1]
            for r in range(c + 1, nn):
                g = M[r, c] / M[c, c]
                if g != 0.0:
                    for k in range(c, nn):
                        M[r, k] -= g * M[c, k]
                    rhs[r, 0] -= g * rhs[c, 0]
                    rhs[r, 1] -= g * rhs[c, 1]
        x = np.zeros((nn, 2))
        for r in range(nn - 1, -1, -1):
            for q in range(2):
                acc = rhs[r, q]
                for k in range(r + 1, nn):
                    acc -= M[r, k] * x[k, q]
                x[r, q] = acc / M[r, r]
        L = np.zeros((n, n))  # Cholesky of the stability test's P
        for i in range(n):
            for j in range(i + 1):
                acc = 0.5 * (x[i * n + j, 1] + x[j * n + i, 1])
                for k in range(j):
                    acc -= L[i, k] * L[j, k]
                if i == j:
                    if not acc > 0.0:
                        return np.inf
                    L[i, i] = np.sqrt(acc)
                else:
                    L[i, j] = acc / L[j, j]
        t = 0.0
        for i in range(n):
            t += x[i * n + i, 0]
        if not (t >= 0.0 and t < np.inf):
            return np.inf
        if t > worst:
            worst = t
            for i in range(n):
                for j in range(n):
                    P_out[i, j] = x[i * n + j, 0]
    return worst


def robust_gain(
    mats,
    Q: np.ndarray,
    R: float,
    starts: tuple[np.ndarray, ...] = (),
    *,
    base: bool = True,
    others: bool = True,
) -> RobustGain:
    """The min-max gain over the models ``mats`` (pairs ``(Ad (n, n), Bd (n, 1))``).

    Long: the min-max search's starts, iterations and checks share the vertex set.

    Args:
        mats: Each member's ZOH at the force.
        Q: State weight (4, 4).
        R: Input weight.
        starts: Gains to start from besides the first member's LQR gain (the previous
            node's); each member's own LQR gain is tried when none of these stabilises.
        base: Whether the base (its position and rate, states 0 and 2) may be given up
            where no gain holds every member (see the module docstring).
        others: Whether each member's own LQR gain is tried as a start when the first
            starts find no gain that holds every member (the table passes False inside
            a band, where the previous node already gave up the base).

    Returns:
        The gain, its worst cost and radius, and whether it stabilises every member.
    """
    first = [_lqr(*mats[0], Q, R), *starts]
    scale = _cost(first[0], mats[:1], Q, R)[0]  # (the nominal's own LQR cost: J's unit)
    scale = scale if np.isfinite(scale) and scale > 0 else 1.0

    stacked = _stack(mats)

    def objective(K: np.ndarray) -> float:
        c = _cost(K, stacked, Q, R)[0] / scale
        if c < _CAP:
            return c
        # Above every stable gain's value, and at a scale where Nelder-Mead's tolerance
        # can end a search that finds no stable gain (the radius stuck at 1).
        return _CAP + _radius(K, stacked)

    def search(k0: np.ndarray):
        return minimize(
            objective,
            k0,
            method="Nelder-Mead",
            options={"maxiter": _ITERATIONS, "xatol": 1e-7, "fatol": 1e-7},
        )

    best = min((search(k) for k in first), key=lambda r: r.fun)
    if best.fun >= _CAP and others:  # none stabilises every member: each member's own gain
        more = [search(_lqr(A, B, Q, R)) for A, B in mats[1:]]
        best = min([best, *more], key=lambda r: r.fun)
    K = np.asarray(best.x, dtype=float)
    base_free = False
    keep, drop = [1, 3], [0, 2]
    if best.fun >= _CAP and base and all(not A[np.ix_(keep, drop)].any() for A, _ in mats):
        # No gain holds every member: give up the base (its position and rate feed
        # nothing of the tool's bending), min-max over the bending's states alone.
        sub = robust_gain(
            [(A[np.ix_(keep, keep)], B[keep]) for A, B in mats],
            Q[np.ix_(keep, keep)],
            R,
            (K[keep],),
            base=False,
        )
        if sub.stabilised:
            K, base_free = np.zeros(4), True
            K[keep] = sub.K
    if best.fun >= _CAP and not base_free:  # the smallest worst radius
        r = minimize(
            lambda k: _radius(k, mats),
            K,
            method="Nelder-Mead",
            options={"maxiter": 2000, "xatol": 1e-9, "fatol": 1e-10},
        )
        K = np.asarray(r.x, dtype=float)
    cost, _ = _cost(K, mats, Q, R)
    return RobustGain(K, cost, _radius(K, mats), bool(np.isfinite(cost)), base_free)


def _at(model: ModelSet, f: float, dt: float):
    return [m.discrete(f, dt) for m in model.members]


@functools.lru_cache(maxsize=16)
def _table(model: ModelSet, q: tuple[float, ...], R: float, dt: float, n: int) -> RobustTable:
    Q = np.asarray(q).reshape(4, 4)
    lo = max(float(m.forces[0]) for m in model.members)
    hi = min(float(m.forces[-1]) for m in model.members)
    if not lo < hi:
        raise ConfigError(
            f"lqr on the model set {model.source or ''}: its members share no force range "
            f"(from {lo:g} to {hi:g} N)"
        )
    nodes: dict[float, RobustGain] = {}
    prev: tuple[np.ndarray, ...] = ()
    for f in np.geomspace(lo, hi, n):
        # (Inside a band, where the previous node already gave up the base, the
        # members' own gains are not tried again as starts.)
        free = bool(prev) and nodes[max(nodes)].base_free
        g = robust_gain(_at(model, float(f), dt), Q, R, prev, others=not free)
        nodes[float(f)] = g
        prev = (g.K,)
    _refine(model, nodes, Q, R, dt)
    fs = sorted(nodes)
    K = np.array([nodes[f].K for f in fs])
    P = np.array([_cost(nodes[f].K, _at(model, f, dt), Q, R)[1] for f in fs])
    radius = np.array([nodes[f].radius for f in fs])
    ok = np.array([nodes[f].stabilised for f in fs])
    free = np.array([nodes[f].base_free for f in fs])
    for a in (K, P, radius, ok, free):
        a.setflags(write=False)
    return RobustTable(tuple(fs), P, K, radius, ok, free, model.labels)


def _refine(model: ModelSet, nodes: dict[float, RobustGain], Q, R: float, dt: float) -> None:
    # A node at an interval's midpoint where the interpolated gain's worst radius is
    # above 1 and above both ends' (the nodes' gains from different basins), up to _DEPTH.
    for _ in range(_DEPTH):
        fs = sorted(nodes)
        added = False
        for a, b in zip(fs[:-1], fs[1:], strict=True):
            mid = 0.5 * (a + b)
            k = 0.5 * (nodes[a].K + nodes[b].K)
            r = _radius(k, _at(model, mid, dt))
            if r >= 1.0 and r > max(nodes[a].radius, nodes[b].radius) + 1e-6:
                nodes[mid] = robust_gain(_at(model, mid, dt), Q, R, (nodes[a].K, nodes[b].K))
                added = True
        if not added:
            return


def robust_table(
    model: ModelSet, Q: np.ndarray, R: float, dt: float, n: int = ROBUST_NODES
) -> RobustTable:
    """The (cached) robust gain table of ``model`` over its members' common force range.

    Forces beyond the range use the end node's gain (as a Riccati table's do).
    """
    model.check_period(dt)
    q = tuple(float(v) for v in np.asarray(Q, dtype=float).ravel())
    return _table(model, q, float(R), float(dt), int(n))
