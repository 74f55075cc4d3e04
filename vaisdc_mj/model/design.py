"""Design models: what a controller is designed on, as data.

A controller never sees the plant; it sees a `DesignModel`: the linear(ised)
dynamics ``z' = A(f) z + B(f) u`` scheduled on the measured tissue force ``f``,
their zero-order hold at the control period, and the input bound. LQR, both
MPC formulations, the Riccati tables and the scipy baseline take one. The
paper's linearised model (`PaperDesignModel`) is the default kind of
``DESIGN_MODELS`` (`vaisdc_mj.model.design_files`, which also reads and writes
the files); identified or linearised models are further kinds, and nothing in
the controllers changes for them.

A design model may offer its ZOH entries as polynomials in ``mu = mu_per_f * f``
(`DesignModel.horizon_series`): the MPC's compiled kernels evaluate those by
Horner's rule. One that does not is evaluated through `discrete_batch` at every
new force (correct, slower).

Example:
    >>> from vaisdc_mj.model.design import PaperDesignModel, design_model
    >>> model = design_model(None)  # the paper's, default parameters
    >>> Ad, Bd = model.discrete(2.0, 0.02)
    >>> Ad.shape, Bd.shape
    ((4, 4), (4, 1))
"""

from __future__ import annotations

import abc
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

from vaisdc_mj.model.discretize import PhiEvaluator, zoh_batch
from vaisdc_mj.model.dynamics import input_matrix, linearize
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.params import U_MAX, ModelParams

__all__ = [
    "DesignModel",
    "PaperDesignModel",
    "design_model",
    "TabulatedDesignModel",
    "FullStateDesignModel",
    "HistoryDesignModel",
    "ModelSet",
    "model_set",
    "history_states",
    "history_rate_map",
    "series_coefficients",
    "interpolate_tables",
    "SERIES_TERMS",
    "STATE_SENSORS",
]

#: The sensors that read an entry of the design state ``z = [x, theta, xdot, thetadot]``.
STATE_SENSORS: dict[str, int] = {"encoder": 0, "chord": 1}

#: Terms of the polynomial-in-mu series of the ZOH entries.
SERIES_TERMS = 10


class DesignModel(abc.ABC):
    """The linear design model ``z' = A(f) z + B(f) u`` with ``u_min <= u <= u_max``.

    Subclasses are frozen dataclasses (hashable: Riccati tables are cached per model).
    """

    #: Registry name of the kind of model.
    kind: str = ""
    #: Dimension of the state the model acts on: 4 (the design state z), or a plant's
    #: full state (`FullStateDesignModel`).
    n_states: int = 4
    u_min: float = -U_MAX
    u_max: float = U_MAX

    @property
    def source(self) -> str | None:
        """The file the model was read from (None: built in memory)."""
        return None

    @abc.abstractmethod
    def continuous(self, f: float) -> tuple[np.ndarray, np.ndarray]:
        """``(A (4, 4), B (4, 1))`` of the continuous-time model at force ``f``."""

    def discrete(self, f: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (4, 4), Bd (4, 1))``: the exact zero-order hold at period ``dt``."""
        A, B = self.continuous(f)
        aug = np.zeros((5, 5))
        aug[:4, :4], aug[:4, 4:] = A * dt, B * dt
        E = expm(aug)
        return E[:4, :4], E[:4, 4:]

    def discrete_batch(self, forces: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (N, 4, 4), Bd (N, 4))`` at each force."""
        mats = [self.discrete(float(f), dt) for f in np.atleast_1d(forces)]
        return np.array([a for a, _ in mats]), np.array([b[:, 0] for _, b in mats])

    def horizon_series(self, dt: float) -> tuple[float, np.ndarray] | None:
        """``(mu_per_f, G)``: ZOH entries as polynomials in ``mu = mu_per_f f`` (None: none).

        ``G`` is (SERIES_TERMS + 1, 15): the 11 structural entries of ``Ad`` (see
        `controllers.horizon_model.AD_PATTERN`) then the 4 of ``Bd``, valid for
        ``|mu| <= 2``.
        """
        return None

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (kind and parameters)."""
        return {"kind": self.kind, "u_min": self.u_min, "u_max": self.u_max}

    def output_row(self, sensor: str, f: float) -> np.ndarray | None:
        """The row ``c`` (4,) with which sensor ``sensor`` reads ``c z`` at force ``f``.

        ``encoder`` and ``chord`` read entries of ``z`` on every 4-state model; other
        sensors (``base-moment``) only on a model that carries their rows (an
        identified one, `TabulatedDesignModel.outputs`). None: the model cannot
        express the sensor.
        """
        if self.n_states != 4 or sensor not in STATE_SENSORS:
            return None
        row = np.zeros(4)
        row[STATE_SENSORS[sensor]] = 1.0
        return row


@dataclass(frozen=True)
class PaperDesignModel(DesignModel):
    """The paper's model linearised about the upright (corrected eq. 13), ``|u| <= U_MAX``.

    ``A(f)`` is affine in ``f``; every ZOH entry is an entire function of
    ``mu = f (M+m)/(M m l) dt^2``, evaluated by its series or closed form.

    Attributes:
        params: Masses and length.
        u_min: Lower input bound (N).
        u_max: Upper input bound (N).
    """

    params: ModelParams = field(default_factory=ModelParams)
    u_min: float = -U_MAX
    u_max: float = U_MAX
    kind = "paper"

    def continuous(self, f: float) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return linearize(self.params, f), input_matrix(self.params)

    def discrete_batch(self, forces: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return zoh_batch(self.params, forces, dt, _phi(float(dt)))

    def discrete(self, f: float, dt: float) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        Ad, Bd = self.discrete_batch(np.array([f]), dt)
        return Ad[0], Bd[0][:, None]

    def horizon_series(self, dt: float) -> tuple[float, np.ndarray]:  # noqa: D102
        return self.params.theta_gain * dt * dt, series_coefficients(self.params, dt)

    def describe(self) -> dict[str, Any]:  # noqa: D102
        p = self.params
        return {**super().describe(), "params": {"M": p.M, "m": p.m, "l": p.l}}


@functools.lru_cache(maxsize=16)
def _phi(dt: float) -> PhiEvaluator:
    return PhiEvaluator(dt)


def series_coefficients(params: ModelParams, h: float) -> np.ndarray:
    """Coefficients (K+1, 15): the 11 ``Ad`` and 4 ``Bd`` entries as polynomials in mu."""
    a, M, b = params.theta_gain, params.M, params.input_gain
    K = SERIES_TERMS
    deg = K + 1

    def phi(j: int) -> np.ndarray:
        c = np.zeros(deg)
        c[:K] = [h**j / math.factorial(2 * k + j) for k in range(K)]
        return c

    def shift(c: np.ndarray) -> np.ndarray:  # multiply by mu
        return np.concatenate([[0.0], c[:-1]])

    def const(v: float) -> np.ndarray:
        c = np.zeros(deg)
        c[0] = v
        return c

    cf = 1.0 / (a * h * h * M)  # c = f / M = cf * mu
    p0, p1, p2, p3, p4 = (phi(j) for j in range(5))
    cols = [
        const(1.0),  # (0,0)
        -cf * shift(p2),  # (0,1)
        const(h),  # (0,2)
        -cf * shift(p3),  # (0,3)
        p0,  # (1,1)
        p1,  # (1,3)
        -cf * shift(p1),  # (2,1)
        const(1.0),  # (2,2)
        -cf * shift(p2),  # (2,3)
        shift(p1) / (h * h),  # (3,1): lam phi1
        p0,  # (3,3)
        const(h * h / (2 * M)) + cf * b * shift(p4),  # Bd0
        -b * p2,  # Bd1
        const(h / M) + cf * b * shift(p3),  # Bd2
        -b * p1,  # Bd3
    ]
    return np.stack(cols, axis=1)


class _Tables:
    # The maps of a model given as tables over force nodes, for one control period
    # (`TabulatedDesignModel`, `FullStateDesignModel`): interpolated between nodes.
    forces: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    dt: float
    kind: str
    meta: dict[str, Any]

    def check_period(self, dt: float) -> None:
        """Raise a one-line `ConfigError` unless ``dt`` is the control period of the maps."""
        if abs(float(dt) - self.dt) > 1e-12 * self.dt:
            src = self.meta.get("source")
            where = f" {src!r}" if src else ""
            raise ConfigError(
                f"the {self.kind} design model{where} was made for dt={self.dt!r} s; "
                f"the scenario's control period is dt={float(dt)!r} s"
            )

    def discrete_batch(self, forces: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (N, n, n), Bd (N, n))`` at each force, interpolated between the nodes."""
        self.check_period(dt)
        Ad, Bd = interpolate_tables(self.forces, forces, self.Ad, self.Bd)
        return Ad, Bd

    def discrete(self, f: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (n, n), Bd (n, 1))`` at force ``f``."""
        Ad, Bd = self.discrete_batch(np.array([f]), dt)
        return Ad[0], Bd[0][:, None]

    @property
    def source(self) -> str | None:
        """The file the model was read from (None: built in memory)."""
        src = self.meta.get("source")
        return None if src is None else str(src)


@dataclass(frozen=True, eq=False)
class TabulatedDesignModel(_Tables, DesignModel):
    """A design model given as data: ``Ad(f)``, ``Bd(f)`` at force nodes, for one period.

    Between nodes the entries are interpolated linearly; beyond the ends the end
    node is used (as the Riccati tables do). Identified and linearised models are
    of this kind; they exist only at the control period they were made for.

    Attributes:
        forces: Force nodes (N), increasing.
        Ad: State maps at the nodes (n, 4, 4).
        Bd: Input maps at the nodes (n, 4).
        dt: The control period of the maps (s).
        kind: ``"identified"`` or ``"linearized"``.
        u_min: Lower input bound (N).
        u_max: Upper input bound (N).
        meta: Where it came from (plant config and hash, seed, versions, fit quality).
        outputs: Output rows of sensors that read no single entry of ``z`` (the plant's
            ``base-moment``): ``{sensor: (n, 4)}``, one row per force node; the reading
            is ``row(f) z`` (`output_row`).
    """

    forces: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    dt: float
    kind: str = "identified"
    u_min: float = -U_MAX
    u_max: float = U_MAX
    meta: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, np.ndarray] = field(default_factory=dict)

    def output_row(self, sensor: str, f: float) -> np.ndarray | None:  # noqa: D102
        if sensor in self.outputs:
            return interpolate_tables(self.forces, np.array([f]), self.outputs[sensor])[0][0]
        return super().output_row(sensor, f)

    def continuous(self, f: float) -> tuple[np.ndarray, np.ndarray]:
        """The continuous model whose ZOH is the table's (matrix logarithm)."""
        from scipy.linalg import logm

        Ad, Bd = self.discrete(f, self.dt)
        aug = np.eye(5)
        aug[:4, :4], aug[:4, 4:] = Ad, Bd
        L = np.real(logm(aug)) / self.dt
        return L[:4, :4], L[:4, 4:]

    def describe(self) -> dict[str, Any]:  # noqa: D102
        return {
            **super().describe(),
            "dt": self.dt,
            "forces": self.forces.tolist(),
            "source": self.meta.get("source"),
        }


@dataclass(frozen=True, eq=False)
class ModelSet(TabulatedDesignModel):
    """Several identified models of one plant family, for a robust design.

    The first member is the nominal: the set's own tables (`discrete`, its output rows)
    are the nominal's, so that whatever needs one model (a Kalman filter, the closed
    loop's period check) reads the nominal; the LQR designs one gain table over every
    member (min-max: `controllers.robust`). The members are the plant at the vertices
    of a parameter range (`vaisdc-mj identify --vertices`).

    Attributes:
        members: The models, nominal first (4-state tables of one control period).
        labels: What each member is (``"nominal"``, ``"bending_stiffness=0.2"``).

    Example:
        >>> import numpy as np
        >>> a = TabulatedDesignModel(np.array([1.0]), np.eye(4)[None], np.ones((1, 4)), 0.02)
        >>> b = TabulatedDesignModel(np.array([1.0]), 0.9 * np.eye(4)[None], np.ones((1, 4)), 0.02)
        >>> s = model_set((a, b), ("nominal", "softer"))
        >>> s.kind, len(s.members), bool((s.Ad == a.Ad).all())
        ('model-set', 2, True)
    """

    members: tuple[TabulatedDesignModel, ...] = ()
    labels: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:  # noqa: D102
        return {**super().describe(), "members": list(self.labels)}


def model_set(
    models: tuple[TabulatedDesignModel, ...] | list[TabulatedDesignModel],
    labels: tuple[str, ...] | list[str],
    meta: dict[str, Any] | None = None,
) -> ModelSet:
    """The `ModelSet` of ``models`` (nominal first), each checked (one-line errors).

    At least two 4-state tabulated models of one control period, none a set itself,
    with distinct labels.
    """
    models, labels = tuple(models), tuple(str(v) for v in labels)
    if len(models) < 2 or len(labels) != len(models) or len(set(labels)) != len(labels):
        raise ConfigError(
            f"a model set needs at least two models with distinct labels; got {len(models)} "
            f"models labelled {list(labels)!r}"
        )
    for lab, m in zip(labels, models, strict=True):
        if not isinstance(m, TabulatedDesignModel) or isinstance(m, ModelSet):
            raise ConfigError(
                f"model set member {lab!r} is a {getattr(m, 'kind', type(m).__name__)!r} "
                "model; expected an identified or linearised 4-state table"
            )
        if abs(m.dt - models[0].dt) > 1e-12 * models[0].dt:
            raise ConfigError(
                f"model set member {lab!r} was made for dt={m.dt!r} s; the nominal for "
                f"dt={models[0].dt!r} s"
            )
    n = models[0]
    return ModelSet(
        n.forces,
        n.Ad,
        n.Bd,
        n.dt,
        "model-set",
        n.u_min,
        n.u_max,
        {**n.meta, **(meta or {})},
        n.outputs,
        models,
        labels,
    )


def interpolate_tables(forces: np.ndarray, f: np.ndarray, *tables: np.ndarray) -> list[np.ndarray]:
    """Each table (nodes first) at forces ``f``: linear between nodes, the end node's beyond."""
    f = np.clip(np.atleast_1d(np.asarray(f, dtype=float)), forces[0], forces[-1])
    if len(forces) == 1:
        return [np.repeat(a, len(f), 0) for a in tables]
    i = np.clip(np.searchsorted(forces, f, side="right") - 1, 0, len(forces) - 2)
    w = (f - forces[i]) / (forces[i + 1] - forces[i])
    out = []
    for a in tables:
        ww = w.reshape((-1,) + (1,) * (a.ndim - 1))
        out.append((1 - ww) * a[i] + ww * a[i + 1])
    return out


@dataclass(frozen=True, eq=False)
class FullStateDesignModel(_Tables, DesignModel):
    """A plant's full linearisation per force: the oracle's design model, as data.

    ``x+ - x0(f) = Ad(f) (x - x0(f)) + Bd(f) u`` over one control period, with ``x``
    the plant's full state (every joint's position and velocity: `states`), ``x0(f)``
    the straight tool preloaded by ``f``, and ``z = C (x - x0(f))`` the design state.
    Entries are linear in ``f`` between nodes, the end node's beyond the ends. A
    controller designed on it reads the plant's full state (``Observation.x``); LQR
    does (its weights act on ``z`` through ``C``), the 4-state controllers refuse it.

    Attributes:
        forces: Force nodes (N), increasing.
        Ad: State maps (n, nx, nx).
        Bd: Input maps (n, nx).
        x0: Equilibria (n, nx).
        C: Design-state map (4, nx).
        dt: The control period of the maps (s).
        states: Names of the entries of ``x``.
        u_min: Lower input bound (N).
        u_max: Upper input bound (N).
        meta: Where it came from (plant config and hash, versions).
        outputs: Rows of sensors beyond ``z`` on the state, per force node (``{sensor:
            (n, nx)}``: the base moment's, from the base hinge's spring and damping).

    Example:
        >>> import numpy as np
        >>> m = FullStateDesignModel(np.array([1.0]), np.eye(2)[None], np.ones((1, 2)),
        ...                          np.zeros((1, 2)), np.zeros((4, 2)), 0.02, ("a", "b"))
        >>> m.n_states, m.discrete(1.0, 0.02)[1].shape
        (2, (2, 1))
    """

    forces: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    x0: np.ndarray
    C: np.ndarray
    dt: float
    states: tuple[str, ...]
    u_min: float = -U_MAX
    u_max: float = U_MAX
    meta: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "full-state"

    def output_row(self, sensor: str, f: float) -> np.ndarray | None:
        """A sensor's row on the state (about the equilibrium).

        The encoder's and the chord's are ``C``'s first two rows; others (the base
        moment) come from `outputs`.
        """
        if sensor in STATE_SENSORS:
            return np.array(self.C[STATE_SENSORS[sensor]], dtype=float)
        if sensor in self.outputs:
            return interpolate_tables(self.forces, np.array([f]), self.outputs[sensor])[0][0]
        return None

    @property
    def n_states(self) -> int:  # type: ignore[override]  # noqa: D102
        return int(self.Ad.shape[1])

    def equilibrium(self, f: float) -> np.ndarray:
        """``x0(f)``: the full state of the straight tool preloaded by ``f``."""
        return interpolate_tables(self.forces, np.array([f]), self.x0)[0][0]

    def continuous(self, f: float) -> tuple[np.ndarray, np.ndarray]:
        """Not offered: the model exists only at its control period (one-line error)."""
        raise ConfigError(
            f"the full-state design model {self.source or ''!s} is discrete only "
            f"(dt={self.dt!r} s); use a discrete design (lqr, not lqr-continuous)"
        )

    def describe(self) -> dict[str, Any]:  # noqa: D102
        return {
            **super().describe(),
            "dt": self.dt,
            "forces": self.forces.tolist(),
            "states": list(self.states),
            "source": self.meta.get("source"),
        }


@dataclass(frozen=True, eq=False)
class HistoryDesignModel(FullStateDesignModel):
    """An unstructured model of any order: ARX in ``lags`` periods, in its shift state.

    Per force node, ``y+ = sum_i a_i y_{-i} + sum_i b_i u_{-i}`` (``i = 0 .. lags - 1``)
    on the outputs ``y = [x, theta]`` (base encoder and chord), realised with the state
    ``s = [y, y_-1, ..., y_-(lags-1), u_-1, ..., u_-(lags-1)]`` of ``3 lags - 1``
    entries (`states`): what the last readings and inputs were. The coordinates are
    the same at every force, so the tables interpolate between nodes. ``z = C s``:
    the outputs and their backward differences over one period (rates; none with one
    lag). A controller designed on it builds ``s`` from its own readings and inputs
    (LQR does); ``x0`` is 0.

    Attributes:
        lags: The ARX order in periods (the state has ``3 lags - 1`` entries).
    """

    lags: int = 1
    kind = "history"

    def __post_init__(self) -> None:
        n = 3 * self.lags - 1
        if self.lags < 1 or self.Ad.shape[1:] != (n, n):
            raise ConfigError(
                f"history design model: {self.lags} lags need a {n}-entry state; the maps "
                f"are {self.Ad.shape[1:]}"
            )

    def describe(self) -> dict[str, Any]:  # noqa: D102
        return {**super().describe(), "lags": self.lags}


def history_states(lags: int) -> tuple[str, ...]:
    """The names of a `HistoryDesignModel`'s state entries."""
    ys = [f"{v}[t-{i}]" if i else f"{v}[t]" for i in range(lags) for v in ("x", "theta")]
    return (*ys, *(f"u[t-{i}]" for i in range(1, lags)))


def history_rate_map(lags: int, dt: float) -> np.ndarray:
    """``C`` (4, 3 lags - 1): ``z = [x, theta, (x - x_-1) / dt, (theta - theta_-1) / dt]``."""
    C = np.zeros((4, 3 * lags - 1))
    C[0, 0] = C[1, 1] = 1.0
    if lags > 1:
        C[2, 0], C[2, 2], C[3, 1], C[3, 3] = 1.0 / dt, -1.0 / dt, 1.0 / dt, -1.0 / dt
    return C


def design_model(model: DesignModel | ModelParams | None) -> DesignModel:
    """A `DesignModel` from a design model (returned as is), ``ModelParams`` or None.

    Parameters (or None: the defaults) are turned into the paper's design model.
    """
    if isinstance(model, DesignModel):
        return model
    if model is not None and not isinstance(model, ModelParams):
        raise ConfigError(f"design model {model!r} is neither a DesignModel nor ModelParams")
    return PaperDesignModel(model or ModelParams())
