"""Identifying a 4-state design model of a plant from excited data.

Per force level, short open-loop bursts from small random initial deflections
are run on the plant with a seeded pseudo-random binary input (amplitude
``amplitude`` N, switching every control period with probability 1/2), and
the design state ``z = [x, theta, xdot, thetadot]`` is recorded at the control
period. A structured least-squares fit gives

    z+ = Ad z + Bd u,   Ad = [[1, a01, dt, a03], [0, a11, 0, a13],
                               [0, a21, 1,  a23], [0, a31, 0, a33]],

the structure of any plant whose dynamics do not depend on the base's position
or velocity (a free slider: translation and Galilean invariance), which is the
structure the MPC's kernels use. Each row's parameters get standard errors from
the least-squares covariance (95% intervals ``+- 1.96 s``); one burst in five is
held out, and the holdout's normalised residual ``||z+ - z+_hat|| / ||z+ - mean||``
(one step ahead, per row) is reported with the model. The result is a
`TabulatedDesignModel` (`vaisdc_mj.model.design`), written as a versioned file.

The effective-force form of the paper model is reported too: the force
``f_eff`` at which the paper's ``A(f)[3, 1]`` equals the identified model's
(from its matrix logarithm); below the chain's buckling load it is negative.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel
from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.sim.plants.contract import Plant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario
from vaisdc_mj.sim.sensors import CURVATURE

__all__ = [
    "IdentifySettings",
    "identify",
    "fit_structured",
    "fit_output",
    "fit_history",
    "history_maps",
    "identify_order",
    "order_markdown",
    "order_residual",
    "check_order",
    "ORDERS",
]

#: Regressors of every row: theta, thetadot, u (x and xdot enter only kinematically).
_ROWS = ("x", "theta", "xdot", "thetadot")


@dataclass(frozen=True)
class IdentifySettings:
    """How the plant is excited and the model fitted.

    Attributes:
        forces: Force levels (N), increasing, > 0.
        bursts: Bursts per force level (one in five held out).
        burst_steps: Control periods per burst.
        amplitude: Input amplitude (N) of the binary excitation.
        theta0: Largest initial chord angle (rad) of a burst (uniform in +-theta0).
        dt: Control period (s).
        seed: Seed of the initial states and inputs.
    """

    forces: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
    bursts: int = 30
    burst_steps: int = 10
    amplitude: float = 0.3
    theta0: float = 0.01
    dt: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        fs = tuple(float(v) for v in self.forces)
        if (
            not fs
            or not all(f > 0 for f in fs)
            or any(b <= a for a, b in zip(fs, fs[1:], strict=False))
        ):
            raise ConfigError(
                f"identify forces {list(self.forces)!r}; expected increasing values > 0"
            )
        object.__setattr__(self, "forces", fs)
        for name in ("bursts", "burst_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (5 if name == "bursts" else 2):
                raise ConfigError(
                    f"identify {name}={v!r}; expected an integer >= {5 if name == 'bursts' else 2}"
                )
        for name in ("amplitude", "theta0", "dt"):
            check_positive(f"identify {name}", getattr(self, name))


def _bursts(plant: Plant, f: float, s: IdentifySettings, rng: np.random.Generator):
    for _ in range(s.bursts):
        th0 = float(rng.uniform(-s.theta0, s.theta0))
        sc = Scenario(
            name="identify",
            force=ConstantForce(value=f),
            initial_state=(0.0, th0, 0.0, 0.0),
            duration=s.burst_steps * s.dt,
            dt=s.dt,
        )
        state = plant.reset(sc)
        Z, U, M = [state.z], [], [_moment(state)]
        u = float(rng.choice((-1.0, 1.0))) * s.amplitude
        for _ in range(s.burst_steps):
            if rng.random() < 0.5:
                u = -u
            state = plant.step(u)
            U.append(u)
            Z.append(state.z)
            M.append(_moment(state))
        yield np.array(Z), np.array(U), np.array(M)


def _split(plant: Plant, f: float, s: IdentifySettings, rng: np.random.Generator):
    # The bursts at force f, one in five held out: (train, test).
    data = list(_bursts(plant, f, s, rng))
    held = set(range(0, len(data), 5))
    return (
        [b for i, b in enumerate(data) if i not in held],
        [b for i, b in enumerate(data) if i in held],
    )


def _stack(bursts):
    # The one-step pairs of bursts: (z_k, u_k, z_k+1) stacked.
    Z0 = np.concatenate([Z[:-1] for Z, _, _ in bursts])
    Z1 = np.concatenate([Z[1:] for Z, _, _ in bursts])
    return Z0, np.concatenate([U for _, U, _ in bursts]), Z1


#: The sensors beyond z whose output rows `identify` fits where the plant has them.
GAUGES: tuple[str, ...] = ("base-moment", *CURVATURE)


def _moment(state: Any) -> np.ndarray:
    # The readings of `GAUGES` (NaN where the plant has no such sensor).
    m = math.nan if state.base_moment is None else float(state.base_moment)
    c = np.full(len(CURVATURE), np.nan) if state.curvature is None else state.curvature
    return np.concatenate([[m], c])


def fit_output(
    Z: np.ndarray, y: np.ndarray, Zt: np.ndarray, yt: np.ndarray, rate: bool = True
) -> dict[str, Any]:
    """Least squares of a sensor's reading ``y = c1 theta + c3 thetadot`` (no x, xdot).

    The bending moment at the base and a gauge's curvature depend on the tool's shape,
    not on where the base is or how fast it moves (translation and Galilean invariance,
    as `fit_structured`'s rows). ``rate=False`` fits ``c1 theta`` alone: a curvature is
    the shape itself, and a rate term would only absorb the higher modes, which a
    filter reading two stations then takes for a rate (CHANGELOG.md). Returns the row ``c`` (4,)
    and the holdout's normalised residual ``||yt - Zt c|| / ||yt - mean||`` on
    ``(Zt, yt)``.
    """
    cols = [1, 3] if rate else [1]
    coef, *_ = np.linalg.lstsq(Z[:, cols], y, rcond=None)
    row = np.zeros(4)
    row[cols] = coef
    res = np.linalg.norm(yt - Zt @ row) / max(np.linalg.norm(yt - yt.mean()), 1e-300)
    return {"row": row, "holdout_normalised_residual": float(res)}


def fit_structured(Z0: np.ndarray, U: np.ndarray, Z1: np.ndarray, dt: float) -> dict[str, Any]:
    """Least squares of ``z+ = Ad z + Bd u`` with the structure of the module docstring.

    Returns ``Ad``, ``Bd`` and per row the parameters' standard errors.
    """
    X = np.column_stack([Z0[:, 1], Z0[:, 3], U])  # theta, thetadot, u
    known = np.zeros_like(Z1)
    known[:, 0] = Z0[:, 0] + dt * Z0[:, 2]  # x+ = x + dt xdot + (fitted)
    known[:, 2] = Z0[:, 2]  # xdot+ = xdot + (fitted)
    Ad, Bd = np.zeros((4, 4)), np.zeros(4)
    Ad[0, 0], Ad[0, 2], Ad[2, 2] = 1.0, dt, 1.0
    stderr = np.zeros((4, 3))
    XtX_inv = np.linalg.inv(X.T @ X)
    for r in range(4):
        y = Z1[:, r] - known[:, r]
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        res = y - X @ coef
        dof = max(len(y) - 3, 1)
        stderr[r] = np.sqrt(np.maximum(np.diag(XtX_inv) * float(res @ res) / dof, 0.0))
        Ad[r, 1], Ad[r, 3], Bd[r] = coef
    return {"Ad": Ad, "Bd": Bd, "stderr": stderr}


def identify(
    make_plant: Callable[[], Plant],
    settings: IdentifySettings | None = None,
    meta: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> TabulatedDesignModel:
    """Excite plants from ``make_plant`` and fit the design model (see the module docstring)."""
    s = settings or IdentifySettings()
    rng = np.random.default_rng(s.seed)
    plant = make_plant()
    paper = PaperDesignModel(plant.design_params)
    per_force = []
    for f in s.forces:
        if progress:
            progress(f"identify: f = {f:g} N")
        per_force.append(_fit_force(f, *_split(plant, f, s, rng), s, paper))
    return _structured_model(s, per_force, meta)


@dataclass(frozen=True)
class ForceFit:
    """One force's structured fit (`fit_structured`), its report, and its output rows.

    Attributes:
        fit: ``Ad``, ``Bd`` and their standard errors at the force.
        report: What ``meta["fit"]`` records of it (holdout residuals, parameters, poles).
        rows: The output rows of the plant's sensors beyond ``z`` (`GAUGES`) it has.
    """

    fit: dict[str, Any]
    report: dict[str, Any]
    rows: dict[str, np.ndarray]


def _fit_force(
    f: float, train: list, test: list, s: IdentifySettings, paper: PaperDesignModel
) -> ForceFit:
    # One force's structured fit, its report and its sensors' output rows.
    Z0, U, Z1 = _stack(train)
    fit = fit_structured(Z0, U, Z1, s.dt)
    T0, TU, T1 = _stack(test)
    pred = T0 @ fit["Ad"].T + np.outer(TU, fit["Bd"])
    nres = [
        float(
            np.linalg.norm(T1[:, r] - pred[:, r])
            / max(np.linalg.norm(T1[:, r] - T1[:, r].mean()), 1e-300)
        )
        for r in range(4)
    ]
    model1 = TabulatedDesignModel(np.array([f]), fit["Ad"][None], fit["Bd"][None], s.dt)
    Ac, _ = model1.continuous(f)
    a_paper = paper.continuous(1.0)[0][3, 1]  # A[3,1] per newton
    poles = np.linalg.eigvals(Ac)
    poles = poles[np.abs(poles) > 1e-6]  # the base's free double integrator sits at 0
    report = {
        "force": f,
        "holdout_normalised_residual": dict(zip(_ROWS, nres, strict=True)),
        "parameters": {
            r: {
                "theta": [float(fit["Ad"][i, 1]), 1.96 * float(fit["stderr"][i, 0])],
                "thetadot": [float(fit["Ad"][i, 3]), 1.96 * float(fit["stderr"][i, 1])],
                "u": [float(fit["Bd"][i]), 1.96 * float(fit["stderr"][i, 2])],
            }
            for i, r in enumerate(_ROWS)
        },
        "poles": sorted(([float(p.real), float(p.imag)] for p in poles), key=lambda v: -v[0]),
        "f_eff": float(Ac[3, 1] / a_paper),
    }
    # The output rows of the sensors beyond z (`GAUGES`) that the plant has.
    rows = {}
    Zs = [np.concatenate([Z for Z, _, _ in b]) for b in (train, test)]
    Ms = [np.concatenate([M for _, _, M in b]) for b in (train, test)]
    for g, name in enumerate(GAUGES):
        y, yt = Ms[0][:, g], Ms[1][:, g]
        if np.isfinite(y).all() and np.isfinite(yt).all() and np.abs(y).max() > 0:
            out = fit_output(Zs[0], y, Zs[1], yt, rate=name == "base-moment")
            rows[name] = out["row"]
            report.setdefault("outputs", {})[name] = {
                "row": out["row"].tolist(),
                "holdout_normalised_residual": out["holdout_normalised_residual"],
            }
    return ForceFit(fit, report, rows)


def _structured_model(
    s: IdentifySettings, per_force: list[ForceFit], meta: dict[str, Any] | None
) -> TabulatedDesignModel:
    # The identified model of `_fit_force`'s results, one per force of the settings.
    info = {
        **(meta or {}),
        "settings": {k: getattr(s, k) for k in s.__dataclass_fields__},
        "fit": [p.report for p in per_force],
        "method": "structured least squares, one step ahead",
    }
    # (a sensor's rows only when every force has one)
    outputs = {
        name: np.array([p.rows[name] for p in per_force])
        for name in GAUGES
        if all(name in p.rows for p in per_force)
    }
    return TabulatedDesignModel(
        np.array(s.forces),
        np.array([p.fit["Ad"] for p in per_force]),
        np.array([p.fit["Bd"] for p in per_force]),
        s.dt,
        "identified",
        meta=info,
        outputs=outputs,
    )


#: The orders ``identify --order`` offers: 4, the structured model above, and the ARX
#: models of 1 to 6 lags in their shift state (`HistoryDesignModel`: 3 lags - 1 states).
HISTORY_LAGS = (1, 2, 3, 4, 5, 6)
ORDERS: tuple[int, ...] = tuple(sorted({4, *(3 * k - 1 for k in HISTORY_LAGS)}))
#: ``auto`` takes the smallest order whose holdout residual is within this factor of the
#: best order's, or below `AUTO_FLOOR` (0.1% of the outputs' variation: differences below
#: it are at the data's floor, not the model's).
AUTO_WITHIN = 1.10
AUTO_FLOOR = 1e-3


def check_order(order: str | int, s: IdentifySettings) -> str | int:
    """``auto`` or one of `ORDERS` the settings' bursts can fit, else a one-line error."""
    if order == "auto":
        return order
    try:
        n = int(order)
    except (TypeError, ValueError):
        n = None
    if n is None or str(order).strip() != str(n) or n not in ORDERS:
        raise ConfigError(
            f"--order {order!r}; expected auto or one of {', '.join(map(str, ORDERS))} (4: the "
            "structured model; 3 k - 1: the ARX model of k lags)"
        )
    if n != 4:
        lags = (n + 1) // 3
        rows = (s.bursts - len(range(0, s.bursts, 5))) * (s.burst_steps - lags + 1)
        if lags >= s.burst_steps or rows < 2 * 3 * lags:
            raise ConfigError(
                f"--order {n} ({lags} lags) needs more data than {s.bursts} bursts of "
                f"{s.burst_steps} periods give ({rows} equations for {3 * lags} unknowns per "
                f"output); use a lower order"
            )
    return n


def fit_history(bursts: Sequence[tuple[np.ndarray, np.ndarray, Any]], lags: int) -> np.ndarray:
    """Least squares of the ARX model of ``lags`` periods on the outputs ``y = [x, theta]``.

    Returns the coefficients (3 lags, 2): the rows multiply ``y_t, ..., y_{t-lags+1}``
    (two each) then ``u_t, ..., u_{t-lags+1}``; each burst's first ``lags - 1`` samples
    only enter as history.
    """
    X, Y = [], []
    for Z, U, _ in bursts:
        y = Z[:, :2]
        for t in range(lags - 1, len(U)):
            X.append(
                np.concatenate([*(y[t - i] for i in range(lags)), U[t - lags + 1 : t + 1][::-1]])
            )
            Y.append(y[t + 1])
    coef, *_ = np.linalg.lstsq(np.array(X), np.array(Y), rcond=None)
    return coef


def history_maps(coef: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of the ARX coefficients (`fit_history`) in the shift state (`HistoryDesignModel`)."""
    k, n = lags, 3 * lags - 1
    A, B = np.zeros((n, n)), np.zeros(n)
    A[:2, : 2 * k] = coef[: 2 * k].T
    A[:2, 2 * k :] = coef[2 * k + 1 :].T  # u_{t-1} .. u_{t-k+1}
    B[:2] = coef[2 * k]
    for i in range(2 * k - 2):  # the outputs shift back one period
        A[2 + i, i] = 1.0
    if k > 1:
        B[2 * k] = 1.0  # this period's input becomes u_{t-1}
        for i in range(1, k - 1):
            A[2 * k + i, 2 * k + i - 1] = 1.0
    return A, B


def _free_run(order: int, fit: Any, Z: np.ndarray, U: np.ndarray, t0: int) -> np.ndarray:
    # The outputs a model predicts from sample t0 on with the burst's inputs, from what it
    # needs of the burst up to t0 (the 4-state model: z; an ARX model: its lags).
    y = list(Z[: t0 + 1, :2])
    if order == 4:
        z = Z[t0].copy()
        for t in range(t0, len(U)):
            z = fit["Ad"] @ z + fit["Bd"] * U[t]
            y.append(z[:2])
        return np.array(y)
    lags = (order + 1) // 3
    for t in range(t0, len(U)):
        reg = np.concatenate([*(y[t - i] for i in range(lags)), U[t - lags + 1 : t + 1][::-1]])
        y.append(reg @ fit)
    return np.array(y)


def order_residual(order: int, fit: Any, test: Sequence[Any], t0: int) -> float:
    """The holdout's free-run residual of the outputs from sample ``t0`` on.

    ``||y - y_hat|| / ||y - mean||`` per output (x, theta) over the held-out bursts,
    averaged over the two: how well the model predicts the rest of a burst from its
    start and the inputs, not one step ahead.
    """
    err = np.concatenate(
        [Z[t0 + 1 :, :2] - _free_run(order, fit, Z, U, t0)[t0 + 1 :] for Z, U, _ in test]
    )
    ref = np.concatenate([Z[t0 + 1 :, :2] for Z, _, _ in test])
    return float(
        np.mean(
            np.linalg.norm(err, axis=0)
            / np.maximum(np.linalg.norm(ref - ref.mean(axis=0), axis=0), 1e-300)
        )
    )


def identify_order(
    make_plant: Callable[[], Plant],
    order: str | int,
    settings: IdentifySettings | None = None,
    meta: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """The design model of ``order`` (or the best by the holdout: ``auto``) and the order table.

    Every order is fitted to the same bursts (`_bursts`, one in five held out) and scored
    by `order_residual` from sample ``max lags - 1`` on; per order the table has the
    residual at each force and its worst. ``auto`` picks the smallest order within
    `AUTO_WITHIN` of the best worst-case residual. Order 4 returns `identify`'s model
    (the same bursts, so the same bytes); others a `HistoryDesignModel`.

    Long: each candidate order is fitted, checked on the holdout and recorded in one loop;
    the best is chosen from the same records.

    Returns:
        ``(model, table)``; ``table``: ``{"orders", "residual": {order: [per force]},
        "worst": {order: worst}, "chosen", "rule"}``.
    """
    from vaisdc_mj.model.design import HistoryDesignModel, history_rate_map, history_states

    s = settings or IdentifySettings()
    order = check_order(order, s)
    orders = [o for o in ORDERS if o == 4 or _fits(o, s)] if order == "auto" else [order]
    lag_max = max(((o + 1) // 3 for o in orders if o != 4), default=1)
    t0 = max(lag_max - 1, 0)
    rng = np.random.default_rng(s.seed)
    plant = make_plant()
    paper = PaperDesignModel(plant.design_params)
    structured = []  # (order 4's per-force fits: its model, if chosen, from these bursts)
    residual: dict[int, list[float]] = {o: [] for o in orders}
    steerable: dict[int, list[bool]] = {o: [] for o in orders}
    maps: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {o: [] for o in orders if o != 4}
    for f in s.forces:
        if progress:
            progress(f"identify --order: f = {f:g} N")
        train, test = _split(plant, f, s, rng)
        for o in orders:
            if o == 4:
                structured.append(_fit_force(f, train, test, s, paper))
                fit = structured[-1].fit
                steerable[o].append(stabilisable(fit["Ad"], fit["Bd"]))
            else:
                fit = fit_history(train, (o + 1) // 3)
                maps[o].append(history_maps(fit, (o + 1) // 3))
                steerable[o].append(stabilisable(*maps[o][-1]))
            residual[o].append(order_residual(o, fit, test, t0))
    worst = {o: max(v) for o, v in residual.items()}
    best = min(worst.values())
    ok = [o for o in orders if all(steerable[o])]
    best = min((worst[o] for o in ok), default=best)
    bar = max(AUTO_WITHIN * best, AUTO_FLOOR)
    if order != "auto":
        chosen = order
    elif not ok:
        raise ConfigError(
            "identify --order auto: no order gives a stabilisable model at every "
            f"force of {list(s.forces)}; see a fixed --order's table"
        )
    else:
        chosen = min(o for o in ok if worst[o] <= bar)
    table = {
        "orders": orders,
        "forces": list(s.forces),
        "from_sample": t0,
        "residual": {str(o): v for o, v in residual.items()},
        "worst": {str(o): w for o, w in worst.items()},
        "chosen": chosen,
        "unsteerable_at": {
            str(o): [f for f, ok_f in zip(s.forces, v, strict=True) if not ok_f]
            for o, v in steerable.items()
        },
        "rule": f"the smallest stabilisable order within {AUTO_WITHIN:g}x of the best "
        f"worst-case holdout free-run residual or below {AUTO_FLOOR:g}"
        if order == "auto"
        else "as asked",
    }
    info = {**(meta or {}), "order": table}
    if chosen == 4:  # (the same bursts as `identify`'s: the same model)
        return _structured_model(s, structured, info), table
    lags = (chosen + 1) // 3
    Ad = np.array([a for a, _ in maps[chosen]])
    Bd = np.array([b for _, b in maps[chosen]])
    n = 3 * lags - 1
    info |= {
        "settings": {k: getattr(s, k) for k in s.__dataclass_fields__},
        "method": f"ARX least squares, {lags} lags, in its shift state",
    }
    model = HistoryDesignModel(
        np.array(s.forces),
        Ad,
        Bd,
        np.zeros((len(s.forces), n)),
        history_rate_map(lags, s.dt),
        s.dt,
        history_states(lags),
        meta=info,
        lags=lags,
    )
    return model, table


#: A mode on or outside the unit circle with a PBH margin below this cannot be steered.
UNSTEERABLE = 1e-8


def stabilisable(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether every mode of ``A`` on or outside the unit circle can be moved by ``B`` (PBH).

    An ARX fit of too many lags can carry a spurious common factor of its output and
    input polynomials: a mode the input never reaches, unstable at a poorly excited
    force. No controller can design on such a model.
    """
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1.0 - 1e-9:
            M = np.hstack([lam * np.eye(n) - A, B.reshape(n, -1).astype(complex)])
            if np.linalg.svd(M, compute_uv=False)[-1] < UNSTEERABLE:
                return False
    return True


def _fits(order: int, s: IdentifySettings) -> bool:
    try:
        check_order(order, s)
    except ConfigError:
        return False
    return True


def order_markdown(table: dict[str, Any]) -> str:
    """The order table: per order its holdout residual per force and its worst."""
    fs = table["forces"]
    head = " | ".join(f"{f:g} N" for f in fs)
    lines = [
        "### Model order: holdout free-run residual of x and theta",
        "",
        f"From sample {table['from_sample']} of each held-out burst on; 4: the structured "
        "4-state model; 3 k - 1: the ARX model of k lags. Chosen: "
        f"**{table['chosen']}** ({table['rule']}).",
        "",
        f"| order | {head} | worst | a mode no input reaches, unstable, at |",
        "|---|" + "---|" * (len(fs) + 2),
    ]
    for o in table["orders"]:
        r = table["residual"][str(o)]
        cells = " | ".join(f"{v:.3g}" for v in r)
        bad = table["unsteerable_at"][str(o)]
        where = ", ".join(f"{f:g} N" for f in bad) if bad else "-"
        lines.append(f"| {o} | {cells} | {table['worst'][str(o)]:.3g} | {where} |")
    return "\n".join(lines) + "\n"


def check_forces(values: Sequence[float]) -> tuple[float, ...]:
    """Force levels: one or more increasing numbers > 0."""
    return IdentifySettings(forces=tuple(values)).forces
