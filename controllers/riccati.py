"""Riccati solutions of the linearised model, tabulated over the tissue force.

``A(f)`` changes with the force, so LQR gains and the MPC's terminal cost are
scheduled on it. Solving a Riccati equation costs about a millisecond here, so
the solutions are computed once on a geometric force grid and interpolated
linearly (tested against the exact solution between nodes), with the grid refined
where a gain changes fast between nodes (a loss of controllability: `_refine`). Near ``f = 0`` the
tip position ``x + l theta`` is uncontrollable (it obeys ``p'' = f theta / m``),
so forces below the grid's floor use the floor's solution.
"""

from __future__ import annotations

import bisect
import functools
import warnings
from dataclasses import dataclass

import numba
import numpy as np
from scipy.linalg import solve_continuous_are, solve_discrete_are

from vaisdc_mj.model.design import DesignModel, design_model
from vaisdc_mj.model.errors import ConfigError, NumericalError
from vaisdc_mj.model.params import ModelParams

__all__ = [
    "RiccatiTable",
    "riccati_table",
    "check_weights",
    "riccati",
    "dare_doubling",
    "locate",
]


@numba.njit(cache=True)
def locate(fs: np.ndarray, f: float) -> tuple[int, float]:  # pragma: no cover
    """The node ``i`` and weight ``w`` of ``f`` between ``fs[i]`` and ``fs[i + 1]``.

    Clamped to the ends (``w`` 0 below the first node, 1 above the last): the rule of
    `RiccatiTable.at`, for the compiled kernels that interpolate tables (the MPC's
    terminal weight, the Kalman filter's gain).
    """
    n = fs.shape[0]
    if f <= fs[0]:
        return 0, 0.0
    if f >= fs[n - 1]:
        return n - 2, 1.0
    # np.searchsorted(fs, f, side="right") - 1, as a loop (it compiles 5x faster)
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if fs[mid] <= f:
            lo = mid + 1
        else:
            hi = mid
    i = lo - 1
    return i, (f - fs[i]) / (fs[i + 1] - fs[i])


def check_weights(Q: tuple[float, ...], R: float, where: str) -> tuple[np.ndarray, float]:
    """Validate ``Q`` (4 diagonal entries or 16 entries of a symmetric PSD matrix) and ``R``."""
    q = np.asarray(Q, dtype=float)
    if q.size == 4:
        q = np.diag(q)
    elif q.size == 16:
        q = q.reshape(4, 4)
    else:
        raise ConfigError(f"{where}.Q has {q.size} entries; expected 4 (diagonal) or 16 (4x4)")
    if not np.all(np.isfinite(q)):
        raise ConfigError(f"{where}.Q={list(Q)!r} is not finite")
    if not np.allclose(q, q.T):
        raise ConfigError(f"{where}.Q={list(Q)!r} is not symmetric")
    emin = float(np.linalg.eigvalsh(q).min())
    if emin < -1e-12 * max(1.0, float(np.abs(q).max())):
        raise ConfigError(
            f"{where}.Q={list(Q)!r} is not positive semi-definite (eigenvalue {emin:.3g})"
        )
    if isinstance(R, bool) or not isinstance(R, int | float) or not np.isfinite(R) or R <= 0:
        raise ConfigError(f"{where}.R={R!r} is invalid; expected a finite value > 0")
    return q, float(R)


def riccati(
    model: DesignModel | ModelParams, f: float, Q: np.ndarray, R: float, dt: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(P, K)`` at force ``f``: discrete (ZOH at ``dt``) or continuous (dt None).

    ``u = -K z`` is the LQR law; ``z' P z`` its cost-to-go.
    """
    model = design_model(model)
    Rm = np.array([[R]])
    if dt is None:
        A, B = model.continuous(f)
        P = solve_continuous_are(A, B, Q, Rm)
        K = np.linalg.solve(Rm, B.T @ P)
    else:
        A, B = model.discrete(f, dt)
        # A full-state chain's fast modes leave A nearly singular and the symplectic pencil
        # too ill-conditioned for the Schur method (N = 20: 44 states), and an absurd model
        # (a 1e300 kg base) makes its QZ step fail with only a warning: the Schur solution
        # is judged by its residual, and the doubling iteration (no inverse of A) takes
        # over where it fails or is not a solution.
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            try:
                P = solve_discrete_are(A, B, Q, Rm)
            except (ValueError, np.linalg.LinAlgError):
                P = None
            solved = P is not None and _residual(A, B, Q, Rm, P) <= SCHUR_RESIDUAL
        if not solved:
            P = dare_doubling(A, B, Q, Rm)
        K = np.linalg.solve(Rm + B.T @ P @ B, B.T @ P @ A)
    return 0.5 * (P + P.T), K


#: The largest residual of the DARE, relative to ``max(1, |P|)``, at which the Schur
#: method's solution is kept (room for the ill-conditioned oracle tables near buckling;
#: beyond it the doubling algorithm solves).
SCHUR_RESIDUAL = 1e-4


def _dare_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray):
    # Q + A'PA - A'PB (R + B'PB)^-1 B'PA - P: zero at a solution.
    S = R + B.T @ P @ B
    return Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(S, B.T @ P @ A) - P


def _residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray) -> float:
    # The residual relative to max(1, |P|) (max norms); inf if not finite.
    if not np.all(np.isfinite(P)):
        return np.inf
    r = float(np.abs(_dare_residual(A, B, Q, R, P)).max() / max(1.0, float(np.abs(P).max())))
    return r if np.isfinite(r) else np.inf


def dare_doubling(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-12, iters: int = 100
) -> np.ndarray:
    """The stabilising solution of the discrete ARE by the structure-preserving doubling algorithm.

    ``P = Q + A' P A - A' P B (R + B' P B)^-1 B' P A``: ``H_k`` converges to ``P``
    quadratically when ``(A, B)`` is stabilisable and ``(A, Q)`` detectable, without
    inverting ``A`` (Chu, Fan, Lin, Wang 2004). Raises `NumericalError` if it does not
    converge or its residual is not small.

    Example:
        >>> A, B = np.array([[1.0, 0.02], [0.0, 1.0]]), np.array([[0.0], [0.02]])
        >>> P = dare_doubling(A, B, np.eye(2), np.array([[0.1]]))
        >>> bool(np.allclose(P, solve_discrete_are(A, B, np.eye(2), np.array([[0.1]]))))
        True
    """
    n = A.shape[0]
    with np.errstate(all="ignore"):  # (a diverging iterate is reported below, not warned)
        try:
            Ak, Gk, Hk = A.copy(), B @ np.linalg.solve(R, B.T), Q.copy()
            eye = np.eye(n)
            for _ in range(iters):
                W = eye + Gk @ Hk
                V1 = np.linalg.solve(W, Ak)  # (I + G H)^-1 A
                V2 = np.linalg.solve(W, Gk)  # (I + G H)^-1 G
                H_next = Hk + V1.T @ Hk @ Ak
                Gk = Gk + Ak @ V2 @ Ak.T
                Ak = Ak @ V1
                if not np.all(np.isfinite(H_next)):
                    raise NumericalError("the doubling iteration for the DARE diverged")
                done = np.linalg.norm(H_next - Hk) <= tol * max(1.0, np.linalg.norm(H_next))
                Hk = 0.5 * (H_next + H_next.T)
                if done:
                    break
            else:
                raise NumericalError(
                    f"the doubling iteration for the DARE did not converge in {iters} steps"
                )
        except np.linalg.LinAlgError as e:
            raise NumericalError(f"the doubling iteration for the DARE failed ({e})") from None
        P = Hk
        res = np.linalg.norm(_dare_residual(A, B, Q, R, P))
        scale = max(1.0, np.linalg.norm(P))
    if not res <= 1e-8 * scale:
        raise NumericalError(f"the DARE's doubling solution has residual {res:.3g}")
    return P


@dataclass(frozen=True)
class RiccatiTable:
    """Riccati solutions ``P(f)``, gains ``K(f)`` on a geometric force grid.

    Attributes:
        forces: Grid nodes (N), increasing.
        P: Cost-to-go matrices, shape (n, nz, nz) (nz = 4, or a full-state model's).
        K: Gains, shape (n, nz).
    """

    forces: tuple[float, ...]
    P: np.ndarray
    K: np.ndarray

    def _locate(self, f: float) -> tuple[int, float]:
        fs = self.forces
        if f <= fs[0]:
            return 0, 0.0
        if f >= fs[-1]:
            return len(fs) - 2, 1.0
        i = bisect.bisect_right(fs, f) - 1
        return i, (f - fs[i]) / (fs[i + 1] - fs[i])

    def at(self, f: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(P, K)`` interpolated at force ``f`` (clamped to the grid)."""
        i, w = self._locate(float(f))
        P = (1 - w) * self.P[i] + w * self.P[i + 1]
        K = (1 - w) * self.K[i] + w * self.K[i + 1]
        return P, K

    def gain(self, f: float) -> np.ndarray:
        """Return the gain row ``K(f)`` (4,)."""
        i, w = self._locate(float(f))
        return (1 - w) * self.K[i] + w * self.K[i + 1]

    def gains(self, f: np.ndarray) -> np.ndarray:
        """Gain rows ``K(f)`` (len(f), 4) for an array of forces: `gain`'s arithmetic per row."""
        fs = np.asarray(self.forces)
        f = np.asarray(f, dtype=float)
        i = np.clip(np.searchsorted(fs, f, side="right") - 1, 0, len(fs) - 2)
        w = (f - fs[i]) / (fs[i + 1] - fs[i])
        w[f <= fs[0]] = 0.0
        w[f >= fs[-1]] = 1.0
        return (1 - w)[:, None] * self.K[i] + w[:, None] * self.K[i + 1]

    def in_range(self, f: float) -> bool:
        """Whether ``f`` lies on the grid (else the nearest end is used)."""
        return self.forces[0] <= f <= self.forces[-1]


#: Entries smaller than this fraction of their median magnitude over the table are held
#: to that floor when the change between two nodes is judged (a small entry's sign may
#: flip without a large relative error in the law; the median, not the largest, which a
#: pole makes as large as the grid lets it).
FLOOR_SHARE = 0.1
#: ... and every entry to this fraction of the table's largest: a state the law ignores
#: (the axial rung's tissue slide, 1e-15 of the largest entry) has gains of rounding noise.
NOISE_SHARE = 1e-6
#: Between two neighbouring nodes no gain entry changes by more than this fraction of its
#: size (the larger of its two values, or the floor): the linear interpolation's error is
#: a fraction of it, about a quarter at a pole's side, far less where K is smooth.
CHANGE_SHARE = 0.05
#: An interval is halved no further than this width (N, relative to f).
FLIP_WIDTH = 1e-4


def _refine(nodes: dict[float, tuple[np.ndarray, np.ndarray]], solve) -> int:
    """Bisect every node interval across which a gain entry changes by more than `CHANGE_SHARE`.

    Where the design model loses controllability (one base force cannot steer the base
    and the chord together, as at a chain's buckling load), the optimal gain runs through
    a pole and may change sign: interpolating across it would blend a gain with its
    opposite, and near it the gain changes by tens of percent between nodes of the
    geometric grid without changing sign (the oracle of the clamped N = 10 chain: 95%
    off the DARE's at 2.470 N, the closed loop's radius 0.99974 against 0.99917).
    Each such interval is halved, both halves judged again, until none changes by more
    than the share or it is `FLIP_WIDTH` wide. Returns the number of nodes added.
    """
    K = np.array([nodes[f][1][0] for f in sorted(nodes)])
    floor = np.maximum(FLOOR_SHARE * np.median(np.abs(K), axis=0), NOISE_SHARE * np.abs(K).max())

    def coarse(a: float, b: float) -> bool:
        ka, kb = nodes[a][1][0], nodes[b][1][0]
        scale = np.maximum(np.maximum(np.abs(ka), np.abs(kb)), floor)
        return bool(np.any(np.abs(kb - ka) > CHANGE_SHARE * scale))

    fs = sorted(nodes)
    todo = list(zip(fs[:-1], fs[1:], strict=True))
    added = 0
    while todo:
        lo, hi = todo.pop()
        if hi - lo > FLIP_WIDTH * hi and coarse(lo, hi):
            mid = 0.5 * (lo + hi)
            nodes[mid] = solve(mid)
            added += 1
            todo += [(lo, mid), (mid, hi)]
    return added


@functools.lru_cache(maxsize=64)
def _table(
    model: DesignModel,
    q: tuple[float, ...],
    R: float,
    dt: float | None,
    f_lo: float,
    f_hi: float,
    n: int,
) -> RiccatiTable:
    nz = round(len(q) ** 0.5)  # 4, or a full-state model's dimension
    Q = np.asarray(q).reshape(nz, nz)
    nodes = {}
    for f in np.geomspace(f_lo, f_hi, n):
        nodes[float(f)] = riccati(model, float(f), Q, R, dt)
    _refine(nodes, lambda f: riccati(model, f, Q, R, dt))
    forces = sorted(nodes)
    P_arr = np.array([nodes[f][0] for f in forces])
    K_arr = np.array([nodes[f][1][0] for f in forces])
    P_arr.setflags(write=False)
    K_arr.setflags(write=False)
    return RiccatiTable(tuple(forces), P_arr, K_arr)


def riccati_table(
    model: DesignModel | ModelParams,
    Q: np.ndarray,
    R: float,
    dt: float | None,
    force_range: tuple[float, float] = (0.25, 40.0),
    n: int = 160,
) -> RiccatiTable:
    """Return the (cached) table of Riccati solutions over ``force_range``."""
    f_lo, f_hi = force_range
    if not 0 < f_lo < f_hi:
        raise ConfigError(f"force_range={force_range!r}; expected 0 < lo < hi")
    q = tuple(float(v) for v in np.asarray(Q, dtype=float).ravel())
    dt_ = None if dt is None else float(dt)
    model = design_model(model)
    try:
        return _table(model, q, float(R), dt_, f_lo, f_hi, int(n))
    except (NumericalError, np.linalg.LinAlgError) as e:
        where = f" {model.source}" if model.source else ""
        raise ConfigError(
            f"the {model.kind} design model{where} has no stabilising Riccati solution over "
            f"{f_lo:g}-{f_hi:g} N ({e}): it is not stabilisable there"
        ) from None
