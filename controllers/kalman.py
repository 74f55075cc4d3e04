"""A Kalman filter on the design model, scheduled on the measured force.

The design model's ZOH ``z+ = Ad(f) z + Bd(f) u + w`` with ``y = H(f) z + v``: ``H``'s
rows are the design model's output rows of the sensors (`SENSORS`; `DesignModel.output_row`:
the encoder and the chord read entries of ``z``, the base moment a row an identified
model carries), ``w`` and ``v`` are white with covariances ``Qn`` (per control period)
and ``Rn``. The ``touch`` sensor is the force the schedule reads, not an output of ``z``.
The filter is the current
(posterior) form: at each sample it predicts from the last estimate and the last input
at the force of the last sample, then corrects with the new measurement,

    z_prior = Ad(f_prev) z_prev + Bd(f_prev) u_prev
    z       = z_prior + L (y - H z_prior)

with ``L`` either the steady-state gain of the force (tabulated over a geometric force
grid, interpolated like the LQR's gains) or the time-varying gain of the covariance
recursion. A sensor set that leaves the model unobservable at some force is refused in
one line, naming the unobservable direction.

Example:
    >>> import numpy as np
    >>> from vaisdc_mj.model.design import PaperDesignModel
    >>> kf = KalmanFilter(PaperDesignModel(), 0.02, KalmanSettings(sensors=("encoder", "chord")))
    >>> kf.reset(np.array([0.0, 0.1]), 2.0).round(3).tolist()
    [0.0, 0.1, 0.0, 0.0]
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from scipy.linalg import solve_discrete_are

from vaisdc_mj.controllers.riccati import locate
from vaisdc_mj.model.design import (
    SERIES_TERMS,
    STATE_SENSORS,
    DesignModel,
    design_model,
    interpolate_tables,
)
from vaisdc_mj.model.errors import ConfigError, check_choice

__all__ = [
    "NOISE_MODELS",
    "SENSORS",
    "SENSOR_STD",
    "KalmanSettings",
    "KalmanFilter",
    "identified_settings",
    "noise_key",
    "observability",
    "steady_gain",
]

#: Sensors of the state the filter can use: ``encoder``, the base position; ``chord``, the
#: chord angle (curvature integrated along the tool, as fibre Bragg gratings give it);
#: ``base-moment``, the bending moment at the base (a strain gauge); ``curvature-1`` to
#: ``-3``, the mean curvature over each third of the tool (fibre Bragg gratings, base
#: first). Each is its channel's index in a reading ``y`` (`vaisdc_mj.sim.sensors.CHANNELS`,
#: the same order; index 3 is the touch force).
SENSORS: dict[str, int] = {
    "encoder": 0,
    "chord": 1,
    "base-moment": 2,
    "curvature-1": 4,
    "curvature-2": 5,
    "curvature-3": 6,
}
#: The tip's contact force: what the schedule reads (``f_measured``), not an output of z.
FORCE_SENSOR = "touch"
#: Each sensor's default noise standard deviation: an encoder's 0.1 mm; 2 mrad for a chord
#: angle integrated from fibre Bragg gratings' curvature; 1 mN m for a strain gauge at the
#: base (about 0.7 mrad of chord angle at the N = 10 chain's 1.4 N m/rad); 0.01 1/m for a
#: grating's curvature (about 2 mrad of chord angle at the base third's 5 (1/m)/rad).
SENSOR_STD: dict[str, float] = {
    "encoder": 1e-4,
    "chord": 2e-3,
    "base-moment": 1e-3,
    **dict.fromkeys(("curvature-1", "curvature-2", "curvature-3"), 1e-2),
}
_STATE = ("x", "theta", "xdot", "thetadot")
# The structural entries of Ad in the series' order (controllers.horizon_model.AD_PATTERN).
_II = (0, 0, 0, 0, 1, 1, 2, 2, 2, 3, 3)
_JJ = (0, 1, 2, 3, 1, 3, 1, 2, 3, 1, 3)


@dataclass(frozen=True)
class KalmanSettings:
    """Sensors and noise of the filter.

    Attributes:
        sensors: Sensor names (`SENSORS`), distinct; ``touch`` may be listed (the
            schedule always reads it) and is dropped.
        measurement_std: Standard deviation of each sensor's noise (its units: m, rad),
            > 0; one per sensor; None: each sensor's `SENSOR_STD`.
        process_std: Standard deviation of the process noise per control period on
            ``[x, theta, xdot, thetadot]``, >= 0 (what the design model misses).
        steady: Use the steady-state gain of the measured force (tabulated); False:
            the time-varying gain of the covariance recursion.
        noise: ``"assumed"``: the noise above; ``"identified"``: the process and
            measurement noise the design model carries for these sensors (its
            ``meta["noise"]``, fitted to the plant's data: `identified_settings`),
            which replace the two std fields.
    """

    sensors: tuple[str, ...] = ("encoder", "chord")
    measurement_std: tuple[float, ...] | None = None
    process_std: tuple[float, float, float, float] = (1e-5, 1e-4, 1e-3, 1e-2)
    steady: bool = True
    noise: str = "assumed"

    def __post_init__(self) -> None:
        sensors = tuple(self.sensors)
        if not sensors or len(set(sensors)) != len(sensors):
            raise ConfigError(f"kalman.sensors={list(sensors)!r}; expected distinct names")
        for s in sensors:
            check_choice("kalman sensor", s, (*SENSORS, FORCE_SENSOR))
        sensors = tuple(s for s in sensors if s != FORCE_SENSOR)  # (the schedule's)
        if not sensors:
            raise ConfigError(
                f"kalman.sensors={list(self.sensors)!r}: touch measures the force the schedule "
                f"reads, not the state; add one of {', '.join(SENSORS)}"
            )
        if self.measurement_std is None:
            object.__setattr__(self, "measurement_std", tuple(SENSOR_STD[s] for s in sensors))
        object.__setattr__(self, "measurement_std", tuple(self.measurement_std))
        object.__setattr__(self, "process_std", tuple(self.process_std))
        if len(self.measurement_std) != len(sensors):
            raise ConfigError(
                f"kalman.measurement_std has {len(self.measurement_std)} entries for "
                f"{len(sensors)} sensors; expected one per sensor"
            )
        for name, vals, zero_ok in (
            ("measurement_std", self.measurement_std, False),
            ("process_std", self.process_std, True),
        ):
            for v in vals:
                if (
                    isinstance(v, bool)
                    or not isinstance(v, int | float)
                    or not np.isfinite(v)
                    or v < 0
                    or (v == 0 and not zero_ok)
                ):
                    need = ">= 0" if zero_ok else "> 0"
                    raise ConfigError(f"kalman.{name} holds {v!r}; expected finite values {need}")
        if len(self.process_std) != 4:
            raise ConfigError(f"kalman.process_std has {len(self.process_std)} entries; expected 4")
        check_choice("kalman.noise", self.noise, NOISE_MODELS)
        object.__setattr__(self, "sensors", sensors)

    def matrices(
        self, model: DesignModel | None = None, f: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(H, Qn, Rn)``: ``H`` the sensors' output rows of ``model`` at force ``f``.

        ``model`` None: the paper's (the encoder's and the chord's rows are every
        model's). A sensor the model cannot express is a one-line `ConfigError`.
        """
        from vaisdc_mj.model.design import PaperDesignModel

        model = model or PaperDesignModel()
        H = np.zeros((len(self.sensors), model.n_states))
        for i, s in enumerate(self.sensors):
            row = model.output_row(s, f)
            if row is None:
                raise ConfigError(
                    f"the {model.kind} design model has no output row for the {s} sensor "
                    f"(the paper's model is a pinned rigid link: no base moment, no bending); "
                    f"use a design model identified from the plant (vaisdc-mj identify), or "
                    f"the sensors {', '.join(STATE_SENSORS)}"
                )
            H[i] = row
        Qn = process_noise(model, self.process_std)
        Rn = np.diag(np.square(np.asarray(self.measurement_std, dtype=float)))
        return H, Qn, Rn


#: Where a filter's noise comes from (`KalmanSettings.noise`).
NOISE_MODELS = ("assumed", "identified")


def noise_key(sensors: tuple[str, ...]) -> str:
    """The name of a sensor set in a design model's identified noise (``meta["noise"]``)."""
    return ",".join(sensors)


def identified_settings(model: DesignModel, s: KalmanSettings) -> KalmanSettings:
    """``s`` with the noise ``model`` carries for its sensors (``meta["noise"]["sets"]``).

    A model without an identified noise for the set is a one-line `ConfigError`.
    """
    import dataclasses

    fits = ((getattr(model, "meta", None) or {}).get("noise") or {}).get("sets") or {}
    fit = fits.get(noise_key(s.sensors))
    if fit is None:
        have = "; ".join(sorted(fits)) or "none"
        raise ConfigError(
            f"kalman.noise='identified': the {model.kind} design model carries no identified "
            f"noise for the sensors {noise_key(s.sensors)} (it has: {have}); identify it "
            "(vaisdc-mj sensing --noise identified writes such a model) or use "
            "kalman.noise='assumed'"
        )
    std = {
        "process_std": tuple(fit["process_std"]),
        "measurement_std": tuple(fit["measurement_std"]),
    }
    return dataclasses.replace(s, **std)


#: The floor of an n-state model's process noise (per entry, variance): keeps the filter's
#: Riccati equation regular on modes the design-state noise does not reach.
PROCESS_FLOOR = 1e-12


def process_noise(model: DesignModel, std: tuple[float, ...]) -> np.ndarray:
    """``Qn``: ``diag(std^2)`` on ``z``; on an n-state model with ``z = C x``, ``C+ diag C+'``.

    ``C+`` is the pseudo-inverse: the same noise on the design state, spread over the
    state as least-squares; plus `PROCESS_FLOOR` on every entry.
    """
    q = np.diag(np.square(np.asarray(std, dtype=float)))
    if model.n_states == 4:
        return q
    Cp = np.linalg.pinv(np.asarray(model.C, dtype=float))
    return Cp @ q @ Cp.T + PROCESS_FLOOR * np.eye(model.n_states)


def observability(A: np.ndarray, H: np.ndarray) -> tuple[float, np.ndarray]:
    """The observability of ``(A, H)``: ``(sigma, v)``.

    ``sigma``: the observability matrix's smallest singular value over its largest;
    ``v``: its right singular vector, the least observable direction of ``z``.
    """
    n = A.shape[0]
    O = np.vstack([H @ np.linalg.matrix_power(A, k) for k in range(n)])
    _, s, vt = np.linalg.svd(O)
    return float(s[-1] / s[0]), vt[-1]


def steady_gain(
    A: np.ndarray, H: np.ndarray, Qn: np.ndarray, Rn: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(L, P)``: the steady-state filter gain and the prior covariance (the dual DARE)."""
    try:
        P = solve_discrete_are(A.T, H.T, Qn, Rn)
    except (np.linalg.LinAlgError, ValueError):
        from vaisdc_mj.controllers.riccati import (
            dare_doubling,  # (large models: Schur's method fails)
        )

        P = dare_doubling(A.T, H.T, Qn, Rn)
    P = 0.5 * (P + P.T)
    L = P @ H.T @ np.linalg.inv(H @ P @ H.T + Rn)
    return L, P


#: Below this relative singular value of the observability matrix a direction counts as
#: unobservable (the paper model's x from the chord alone is exactly 0).
UNOBSERVABLE = 1e-9


@functools.lru_cache(maxsize=32)
def _table(
    model: DesignModel, dt: float, s: KalmanSettings
) -> tuple[tuple[float, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # Per force node: the steady-state gain, the innovation covariance H P H' + R, the
    # output rows H and the prior covariance P.
    forces = tuple(float(f) for f in np.geomspace(0.25, 40.0, 64))
    gains, covs, Hs, Ps = [], [], [], []
    for f in forces:
        H, Qn, Rn = s.matrices(model, f)
        A, _ = model.discrete(f, dt)
        sigma, v = observability(A, H) if model.n_states == 4 else (1.0, None)
        if sigma < UNOBSERVABLE:
            k = int(np.argmax(np.abs(v)))
            raise ConfigError(
                f"sensors {', '.join(s.sensors)} leave the design model unobservable at "
                f"f = {f:.3g} N: direction {np.round(v, 3).tolist()} (mostly {_STATE[k]}) "
                f"is never seen; add a sensor of {_STATE[k]}"
            )
        try:
            L, P = steady_gain(A, H, Qn, Rn)
        except (np.linalg.LinAlgError, ValueError) as e:
            raise ConfigError(
                f"sensors {', '.join(s.sensors)}: the filter's Riccati equation has no "
                f"solution on the {model.kind} design model at f = {f:.3g} N ({e}); a mode "
                "is not seen (detectability)"
            ) from None
        gains.append(L)
        covs.append(H @ P @ H.T + Rn)
        Hs.append(H)
        Ps.append(P)
    out = tuple(np.array(a) for a in (gains, covs, Hs, Ps))
    for a in out:
        a.setflags(write=False)
    return (forces, *out)


class KalmanFilter:
    """The force-scheduled Kalman filter of the design state (see the module docstring).

    Args:
        model: The design model (4 states).
        dt: The control period (s).
        settings: Sensors and noise.
    """

    def __init__(
        self, model: DesignModel, dt: float, settings: KalmanSettings | None = None
    ) -> None:
        self.model = design_model(model)
        #: The state's dimension: 4 (z), or an n-state model's (a plant's full state,
        #: about its equilibrium).
        self.n = n = self.model.n_states
        self.dt = float(dt)
        s = settings or KalmanSettings()
        if s.noise == "identified":
            s = identified_settings(self.model, s)
        self.settings = s
        self.H, self.Qn, self.Rn = s.matrices(self.model)  # (H at 1 N; `output_matrix`)
        forces, self.gains, self.innovation_cov, self.Hs, self.priors = _table(
            self.model, self.dt, s
        )
        # Rows that change with the force (an identified base-moment row) are interpolated;
        # the others (an entry of z) are used as they are.
        self.varying = np.array(
            [bool(np.ptp(self.Hs[:, i], axis=0).any()) for i in range(len(s.sensors))]
        )
        #: The force nodes (N) of the gain and innovation-covariance tables.
        self.forces = np.array(forces)
        #: The force nodes (N) of the output rows `Hrows` (m rows of n per node): a model
        #: with tabulated rows keeps its own nodes, so that a row is interpolated once
        #: (interpolating the 64 gain nodes' rows of an already tabulated row moved the
        #: estimates by 1e-6); otherwise the gain table's.
        self.hforces, self.Hrows = self.forces, self.Hs
        nodes = np.asarray(getattr(self.model, "forces", ()), dtype=float)
        if self.varying.any() and nodes.size >= 2:
            self.hforces = np.ascontiguousarray(nodes)
            self.Hrows = np.array([self._rows_at(float(f)) for f in nodes])
            self.Hrows.setflags(write=False)
        # The ZOH at a force: the design model's series (the MPC's kernels' Horner sums,
        # exact to 1e-16 where it converges), else its own evaluation; the last one kept.
        series = self.model.horizon_series(self.dt)
        self._mu_per_f, self._G = (0.0, None) if series is None else series
        self._powers = np.arange(SERIES_TERMS + 1, dtype=float)
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None
        #: The channels of a reading ``y`` the sensors are, in ``sensors``' order.
        self.reads = np.array([SENSORS[n] for n in s.sensors], dtype=np.int64)
        self._fast = s.steady and self._G is not None
        # A tabulated model's ZOH tables, for the compiled steady step (`_table_step`).
        self.tables = None
        if s.steady and self._G is None and len(getattr(self.model, "forces", ())) >= 2 and n == 4:
            self.model.check_period(self.dt)
            m = self.model
            self.tables = tuple(
                np.ascontiguousarray(a, dtype=float) for a in (m.forces, m.Ad, m.Bd)
            )
        self._m = len(s.sensors)
        self.z = np.zeros(n)
        self.P = np.zeros((n, n))
        self.f = 0.0
        self.log = []
        self.log_S: list[np.ndarray] = []  # the time-varying filter's own S_k per update
        self.start, self.partial_updates = (0.0, self.P.copy()), 0

    def _rows_at(self, f: float) -> np.ndarray:
        # The sensors' rows at a node of the model's own table (exact there: no blend).
        return np.array([self.model.output_row(n, f) for n in self.settings.sensors])

    def gain(self, f: float) -> np.ndarray:
        """The steady-state gain ``L`` (4, m) at force ``f`` (interpolated, clamped to the grid)."""
        i, w = locate(self.forces, float(f))
        return (1 - w) * self.gains[i] + w * self.gains[i + 1]

    def output_matrix(self, f: float) -> np.ndarray:
        """``H(f)`` (m, 4): the sensors' output rows at force ``f``."""
        if not self.varying.any():
            return self.H
        return interpolate_tables(self.hforces, np.array([f]), self.Hrows)[0][0]

    def reset(self, y: np.ndarray, f: float) -> np.ndarray:
        """Start from the first measurement: the least-squares state it gives, the rest 0."""
        y = np.asarray(y, dtype=float)
        H = self.output_matrix(f)
        n = self.n
        if n == 4 and not self.varying.any() and set(np.unique(H)) <= {0.0, 1.0}:
            self.z = H.T @ y  # (H picks entries: H' y puts each reading in its place)
            self.P = H.T @ self.Rn @ H + np.diag([0.0 if H[:, i].any() else 1.0 for i in range(4)])
        else:
            Hp = np.linalg.pinv(H)
            self.z = Hp @ y
            self.P = Hp @ self.Rn @ Hp.T + (np.eye(n) - Hp @ H)
        self.f = float(f)
        self.log: list[tuple[float, np.ndarray]] = []  # (force, innovation) per update
        self.log_S = []
        # Where the run started (for the covariance the steady gains imply) and how many
        # updates used only some sensors (their innovations are not logged).
        self.start, self.partial_updates = (self.f, self.P.copy()), 0
        return self.z.copy()

    def implied_innovation_cov(self) -> np.ndarray | None:
        """The innovation covariances ``S_k`` the steady gains imply over the logged run.

        The filter as run (the steady gain ``L_k`` of each force) from reset's covariance:
        with ``F_k = A_k (I - L_k H_k)``, the prior error covariance follows
        ``Pi_{k+1} = F_k Pi_k F_k' + A_k L_k R L_k' A_k' + Q`` and ``S_k = H_k Pi_k H_k' + R``
        (the steady table's ``S`` once the start is forgotten). It is what the innovations
        have when the model and the noise are right, the start-up included. None when
        some updates used only some sensors (their innovations are not in the log).
        """
        if self.partial_updates or not self.log:
            return None
        f_prev, P = self.start
        n = self.n
        out = np.empty((len(self.log), self._m, self._m))
        for k, (f, _) in enumerate(self.log):
            A, _ = self.zoh(f_prev)
            Pi = A @ P @ A.T + self.Qn
            H, L = self.output_matrix(f), self.gain(f)
            out[k] = H @ Pi @ H.T + self.Rn
            I_LH = np.eye(n) - L @ H
            P = I_LH @ Pi @ I_LH.T + L @ self.Rn @ L.T  # (Joseph form: any gain)
            f_prev = f
        return out

    def innovation_covariances(self) -> tuple[np.ndarray, str]:
        """``(S, which)``: each logged innovation's covariance in the filter as run, and its name.

        The time-varying filter's own ``S_k``; with steady gains the ``S_k`` they imply
        (`implied_innovation_cov`), or the steady table's at the force where some updates
        used only some sensors.
        """
        if self.log_S and len(self.log_S) == len(self.log):
            return np.array(self.log_S), "the time-varying filter's own S_k"
        if (S := self.implied_innovation_cov()) is not None:
            return S, "the S_k its steady gains imply from the start's covariance"
        fs = np.array([f for f, _ in self.log])
        S = interpolate_tables(self.forces, fs, self.innovation_cov)[0]
        return S, "the steady table's S at the force (partial updates: no implied S_k)"

    def innovation_statistics(self) -> dict[str, Any] | None:
        """How the innovations of the run since `reset` fit the filter's noise model.

        The normalised innovation squared ``nu' S^-1 nu`` (``S`` the innovation covariance
        of the filter as run: its own ``S_k`` when time-varying; with steady gains the
        ``S_k`` they imply from reset's covariance, `implied_innovation_cov`, or the
        steady table's at the force where some updates used only some sensors; which one
        is ``nis_reference``) has mean ``m`` (the sensors) when the model
        and its noise are right; its mean over ``n`` samples lies in the band with 95%
        probability (chi-square with ``n m`` degrees of freedom, over ``n``). Whiteness:
        each sensor's normalised innovations' lag-1 autocorrelation, within
        ``+-1.96 / sqrt(n)`` for white noise. None before two updates.
        """
        from scipy.stats import chi2

        n, m = len(self.log), len(self.settings.sensors)
        if n < 2:
            return None
        nu = np.array([v for _, v in self.log])
        S, ref = self.innovation_covariances()
        nis = np.einsum("ki,kij,kj->k", nu, np.linalg.inv(S), nu)
        e = nu / np.sqrt(np.einsum("kii->ki", S))
        e = e - e.mean(axis=0)
        den = np.maximum((e * e).sum(axis=0), 1e-300)
        lag1 = (e[1:] * e[:-1]).sum(axis=0) / den
        return {
            "samples": n,
            "sensors": list(self.settings.sensors),
            "nis_mean": float(nis.mean()),
            "nis_reference": ref,
            "nis_expected": m,
            "nis_mean_band95": [
                float(chi2.ppf(0.025, n * m) / n),
                float(chi2.ppf(0.975, n * m) / n),
            ],
            "lag1_autocorrelation": [float(v) for v in lag1],
            "whiteness_band95": float(1.96 / np.sqrt(n)),
        }

    def zoh(self, f: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad (4, 4), Bd (4,))`` of the design model at force ``f``."""
        if self._last is not None and self._last[0] == f:
            return self._last[1], self._last[2]
        A = B = None
        if self._G is not None:
            G, mu = self._G, self._mu_per_f * f
            if abs(mu) <= 2.0:  # (the series' range: controllers.horizon_model.MU_MAX)
                e = (mu**self._powers) @ G
                A = np.zeros((4, 4))
                A[_II, _JJ] = e[:11]
                B = e[11:]
        if A is None:
            A, Bm = self.model.discrete(f, self.dt)
            B = Bm[:, 0]
        self._last = (f, A, B)
        return A, B

    def update(
        self, y: np.ndarray, f: float, u: float, fresh: np.ndarray | None = None
    ) -> np.ndarray:
        """The estimate at a new sample: predict with the last input ``u``, correct with ``y``.

        ``fresh``: which sensors took a new sample now (None: all). A sensor that holds
        its last sample (a slower rate) is not used again: the correction uses the
        fresh ones, with the gain of the prior covariance (the steady one of the force
        in steady mode); with none fresh the estimate is the prediction.

        Long: predict and correct in the order of the equations, with their numerical
        checks; split, the covariance's intermediate products would travel between calls.
        """
        if fresh is not None and not np.all(fresh):
            return self._partial(np.asarray(y, dtype=float), float(f), float(u), fresh)
        if self._fast:  # one compiled step: the series, the gain, the correction
            mu = self._mu_per_f * self.f
            if -2.0 <= mu <= 2.0:
                z, inn = np.empty(4), np.empty(self._m)
                _steady_step(
                    self.z,
                    u,
                    mu,
                    f,
                    y,
                    self.hforces,
                    self.Hrows,
                    self.varying,
                    self._G,
                    self.forces,
                    self.gains,
                    z,
                    inn,
                )
                return self.accept(z, f, inn)  # (a new array each step)
        y = np.asarray(y, dtype=float)
        if self.tables is not None:  # one compiled step on the model's tables
            z, inn = np.empty((1, 4)), np.empty((1, self._m))
            self.step_rows(
                self.z[None],
                np.array([float(u)]),
                np.array([self.f]),
                np.array([float(f)]),
                y[None],
                z,
                inn,
            )
            return self.accept(z[0], float(f), inn[0])
        A, B = self.zoh(self.f)
        prior = A @ self.z + B * float(u)
        if self.settings.steady:
            L = self.gain(float(f))
        else:
            Pp = A @ self.P @ A.T + self.Qn
            H = self.output_matrix(float(f))
            S = H @ Pp @ H.T + self.Rn
            L = Pp @ H.T @ np.linalg.inv(S)
            I_LH = np.eye(self.n) - L @ H
            self.P = I_LH @ Pp @ I_LH.T + L @ self.Rn @ L.T  # (Joseph form)
            self.log_S.append(S)
        self.innovation = y - self.output_matrix(f) @ prior
        self.log.append((float(f), self.innovation))
        self.z = prior + L @ self.innovation
        self.f = float(f)
        return self.z.copy()

    def accept(self, z: np.ndarray, f: float, innovation: np.ndarray) -> np.ndarray:
        """Take ``z`` as the estimate at force ``f`` after ``innovation`` (logged); return it."""
        self.z, self.f, self.innovation = z, f, innovation
        self.log.append((f, innovation))
        return z

    def step_rows(
        self,
        Z: np.ndarray,
        U: np.ndarray,
        F0: np.ndarray,
        F1: np.ndarray,
        Y: np.ndarray,
        out: np.ndarray,
        inn: np.ndarray,
    ) -> None:
        """The steady step of filters like this one, row by row, on a tabulated model.

        Row ``j``: the estimate ``Z[j]`` at force ``F0[j]``, the input ``U[j]``, the new
        force ``F1[j]`` and readings ``Y[j]``; writes the estimate to ``out[j]`` and the
        innovation to ``inn[j]``. The arithmetic of each row does not depend on the
        others (a batch's rows equal one-at-a-time steps bit for bit).
        """
        mf, Ad, Bd = self.tables
        _table_rows(
            Z,
            U,
            F0,
            F1,
            Y,
            mf,
            Ad,
            Bd,
            self.forces,
            self.gains,
            self.hforces,
            self.Hrows,
            self.varying,
            out,
            inn,
        )

    def _partial(self, y: np.ndarray, f: float, u: float, fresh: np.ndarray) -> np.ndarray:
        # The correction with the fresh sensors only (see `update`); no innovation logged.
        A, B = self.zoh(self.f)
        prior = A @ self.z + B * u
        if self.settings.steady:
            Pp = interpolate_tables(self.forces, np.array([f]), self.priors)[0][0]
        else:
            Pp = A @ self.P @ A.T + self.Qn
        idx = np.flatnonzero(fresh)
        self.z, self.f = prior, f
        self.partial_updates += 1
        if idx.size:
            H, R = self.output_matrix(f)[idx], self.Rn[np.ix_(idx, idx)]
            L = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
            self.z = prior + L @ (y[idx] - H @ prior)
            Pp = (np.eye(self.n) - L @ H) @ Pp
        if not self.settings.steady:
            self.P = Pp
        return self.z.copy()


@numba.njit(cache=True)
def _steady_step(
    z, u, mu, f, y, hforces, Hs, varying, G, forces, gains, out, inn
):  # pragma: no cover
    # KalmanFilter.update's steady-state path in one compiled call (the same arithmetic
    # as its numpy path, to rounding): the ZOH entries at the last force by their series
    # (Horner), the prior, the gain interpolated at the new force, the correction.
    e = np.zeros(G.shape[1])
    for j in range(G.shape[1]):
        acc = 0.0
        for k in range(G.shape[0] - 1, -1, -1):
            acc = acc * mu + G[k, j]
        e[j] = acc
    # Ad's structural entries (AD_PATTERN) then Bd.
    p0 = e[0] * z[0] + e[1] * z[1] + e[2] * z[2] + e[3] * z[3] + e[11] * u
    p1 = e[4] * z[1] + e[5] * z[3] + e[12] * u
    p2 = e[6] * z[1] + e[7] * z[2] + e[8] * z[3] + e[13] * u
    p3 = e[9] * z[1] + e[10] * z[3] + e[14] * u
    prior = np.array([p0, p1, p2, p3])
    _correct(prior, y, f, forces, gains, hforces, Hs, varying, out, inn)


@numba.njit(cache=True)
def _correct(prior, y, f, forces, gains, hforces, Hs, varying, out, inn):  # pragma: no cover
    # The correction both compiled steps share: the output rows (on their nodes, hforces)
    # and the gain (on its nodes) interpolated at the new force f, the innovation
    # y - H prior (to inn), the estimate (to out).
    i, w = locate(hforces, f)
    for m in range(Hs.shape[1]):
        acc = 0.0
        for c in range(4):  # (a constant row as it is: an entry of z is read exactly)
            h = (1.0 - w) * Hs[i, m, c] + w * Hs[i + 1, m, c] if varying[m] else Hs[0, m, c]
            acc += h * prior[c]
        inn[m] = y[m] - acc
    i, w = locate(forces, f)
    for r in range(4):
        acc = prior[r]
        for m in range(Hs.shape[1]):
            acc += ((1.0 - w) * gains[i, r, m] + w * gains[i + 1, r, m]) * inn[m]
        out[r] = acc


@numba.njit(cache=True)
def _table_rows(
    Z, U, F0, F1, Y, mf, Ad, Bd, forces, gains, hforces, Hs, varying, out, inn
):  # pragma: no cover
    # KalmanFilter.update's steady path on a tabulated model, per row: the ZOH tables at
    # the last force, the prior, the output rows and gain at the new force, the correction.
    for j in range(Z.shape[0]):
        i, w = locate(mf, F0[j])
        prior = np.empty(4)
        for r in range(4):
            acc = ((1.0 - w) * Bd[i, r] + w * Bd[i + 1, r]) * U[j]
            for c in range(4):
                acc += ((1.0 - w) * Ad[i, r, c] + w * Ad[i + 1, r, c]) * Z[j, c]
            prior[r] = acc
        _correct(prior, Y[j], F1[j], forces, gains, hforces, Hs, varying, out[j], inn[j])
