"""Output feedback: a state-feedback controller on the Kalman filter's estimate.

The controller reads only what its sensors measure, ``y = H z`` (plus the scenario's
sensor noise, which the closed loop adds to ``z``), and the measured force; the
filter (`controllers.kalman`) estimates ``z`` from them and the inputs it gave; the
inner controller (the LQR: LQG; or the MPC) acts on the estimate as if it were the
state. All are designed on the same design model.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vaisdc_mj.controllers.base import (
    BatchLaw,
    BatchReport,
    ControlInfo,
    Controller,
    Observation,
    check_state,
)
from vaisdc_mj.controllers.kalman import FORCE_SENSOR, KalmanFilter, KalmanSettings
from vaisdc_mj.controllers.lqr import LQR, LQRSettings
from vaisdc_mj.controllers.mpc import MPC, MPCSettings
from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.model.params import ModelParams

__all__ = ["Estimated", "EstimatedSettings", "EstimatedLaw"]

#: The inner controllers, by their settings' type.
_INNER: dict[type, type[Controller]] = {LQRSettings: LQR, MPCSettings: MPC}


@dataclass(frozen=True)
class EstimatedSettings:
    """The inner controller's and the filter's settings.

    Attributes:
        inner: The state-feedback law's settings: `LQRSettings` (LQG) or `MPCSettings`.
        kalman: Sensors and noise of the filter.
    """

    inner: Any = field(default_factory=LQRSettings)
    kalman: KalmanSettings = field(default_factory=KalmanSettings)

    def __post_init__(self) -> None:
        if isinstance(self.kalman, Mapping | tuple):  # a config's table ({setting: value})
            table = dict(self.kalman)
            fields = {f.name for f in dataclasses.fields(KalmanSettings)}
            unknown = sorted(set(table) - fields)
            if unknown:
                raise ConfigError(
                    f"unknown setting kalman.{unknown[0]}; allowed: {', '.join(sorted(fields))}"
                )
            vals = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
            object.__setattr__(self, "kalman", KalmanSettings(**vals))
        if type(self.inner) not in _INNER or not isinstance(self.kalman, KalmanSettings):
            raise ConfigError(
                "estimated settings: inner must be LQRSettings or MPCSettings, kalman "
                "KalmanSettings"
            )


class Estimated(Controller):
    """The inner controller on the Kalman filter's estimate ``z_hat`` of the design state.

    Args:
        model: The design model (`DesignModel`; `ModelParams` are taken as the paper's).
        dt: Control period (s).
        settings: The inner controller's and the filter's settings.

    Example:
        >>> import numpy as np
        >>> from vaisdc_mj.model.design import PaperDesignModel
        >>> c = Estimated(PaperDesignModel(), 0.02)
        >>> u, info = c(Observation(t=0.0, z=np.array([0.0, 0.1, 0.0, 0.0]), f_measured=2.0))
        >>> c.estimate.round(3).tolist()
        [0.0, 0.1, 0.0, 0.0]
    """

    def __init__(
        self, model: DesignModel | ModelParams, dt: float, settings: EstimatedSettings | None = None
    ) -> None:
        self.settings = s = settings or EstimatedSettings()
        self.inner = _INNER[type(s.inner)](model, dt, s.inner)
        if getattr(self.inner, "history", False):
            raise ConfigError(
                "an estimated controller on a history design model: its state is the readings "
                "themselves; run lqr on it"
            )
        # On a full-state model (the oracle's) the filter estimates the plant's full state
        # about its equilibrium, and the inner LQR acts on x0(f) plus that estimate.
        self.full = bool(getattr(self.inner, "full_state", False))
        self.design = self.inner.design
        self.dt = check_positive("dt", dt)
        self.preview_steps = self.inner.preview_steps
        self.filter = KalmanFilter(self.design, dt, s.kalman)
        self.sensors = (*s.kalman.sensors, FORCE_SENSOR)  # (the closed loop reads these)
        # The inner law on the estimate without a second check (`LQR.act`, `MPC.act`):
        # a 4-state inner controller with the held force.
        self._direct = not (self.full or self.preview_steps or getattr(self.inner, "history", 0))
        self._from_z = bool((self.filter.reads < 2).all())  # (encoder, chord: entries of z)
        self._u = 0.0
        self._started = False
        self.estimate = np.zeros(4)
        self.estimates = []

    def reset(self) -> None:
        """Forget the estimate, the last input and the inner controller's memory."""
        self._u, self._started = 0.0, False
        self.estimates: list[np.ndarray] = []
        self.inner.reset()

    def run_statistics(self, true_states: np.ndarray) -> dict[str, Any]:
        """The run's estimation: the error against ``true_states`` and the innovations.

        Args:
            true_states: The plant's design states at the samples (a trajectory's ``z``).

        Returns:
            The RMS estimation error per entry of ``z`` (over the samples it estimated)
            and the filter's `KalmanFilter.innovation_statistics`.
        """
        est = np.array(self.estimates)
        n = min(len(est), len(true_states))
        err = est[:n] - np.asarray(true_states)[:n] if n else np.zeros((0, 4))
        rms = np.sqrt(np.mean(err**2, axis=0)) if n else np.full(4, np.nan)
        return {
            "sensors": list(self.settings.kalman.sensors),
            "estimation_rms": dict(
                zip(("x", "theta", "xdot", "thetadot"), (float(v) for v in rms), strict=True)
            ),
            "innovation": self.filter.innovation_statistics(),
        }

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Estimate from the sensors' readings, then the inner controller on the estimate."""
        z = obs.z
        # (a dot product is the cheap finiteness test: a NaN or an inf makes it so)
        if not (isinstance(z, np.ndarray) and z.shape == (4,) and math.isfinite(z @ z)):
            z = check_state(z, obs.t)  # its one-line error, also for an entry no sensor reads
        try:
            f = float(obs.f_measured)  # (a NaN: the inner controller's check ends the episode)
        except (TypeError, ValueError):
            f = self._finite_force(obs)  # (its one-line error)
        fresh = None
        if obs.y is not None:  # the sensor channels, through their models
            y = obs.y[self.filter.reads]
            if obs.y_fresh is not None and not obs.y_fresh.all():
                fresh = obs.y_fresh[self.filter.reads]
        elif self._from_z:
            y = z[self.filter.reads]  # (no channels given: the entries of z they read)
        else:
            raise ConfigError(
                f"{self.name or 'the estimating controller'} reads "
                f"{', '.join(self.settings.kalman.sensors)}: it needs the sensor channels "
                "(Observation.y), which the closed loop gives"
            )
        zh = self.advance(y, f, fresh)
        if self._direct and math.isfinite(f) and math.isfinite(zh @ zh):
            u, info = self.inner.act(zh, f)  # (both checked here: no second check)
        elif self.full:
            x = self.design.equilibrium(f) + self.filter.z
            inner = Observation(t=obs.t, z=zh, f_measured=f, x=x)
            u, info = self.inner(inner)
        else:
            inner = Observation(t=obs.t, z=zh, f_measured=f, f_preview=obs.f_preview)
            u, info = self.inner(inner)  # (its checks end the episode on a NaN)
        self._u = float(u)  # (the filter predicts with the input given, as the plant gets it)
        return u, info

    def advance(self, y: np.ndarray, f: float, fresh: np.ndarray | None = None) -> np.ndarray:
        """The filter's estimate from the sensors' readings ``y`` (its `reads`), recorded."""
        if self._started:
            zh = self.filter.update(y, f, self._u, fresh)
        else:
            zh, self._started = self.filter.reset(y, f), True
        if self.full:  # (recorded as the design state it means)
            zh = self.design.C @ zh
        return self.record(zh)

    def record(self, zh: np.ndarray) -> np.ndarray:
        """Keep ``zh`` as this sample's estimate of the design state (`estimates`)."""
        self.estimate = zh
        self.estimates.append(zh)
        return zh

    def batch_key(self) -> Hashable | None:
        """Estimating LQRs with one gain table, one filter table and equal settings.

        None for an inner controller without a batch law (the MPC: one QP per episode).
        """
        key = self.inner.batch_key()
        if key is None or self.preview_steps or self.full:
            return None
        return ("estimated", key, id(self.filter.gains), self.settings.kalman)

    def batch_law(self, group: Sequence[Controller]) -> BatchLaw:
        """Each row's filter step (its own compiled call), then the inner law over the rows."""
        return EstimatedLaw(group)


class EstimatedLaw(BatchLaw):
    """`Estimated`'s law for a group: every row's filter advanced, then one inner law call.

    It reads the sensor channels (``reads_sensors``): the closed loop hands it each
    row's readings ``y`` (all channels) and which are fresh, instead of ``z``.

    Args:
        group: The group's controllers (one batch key).
    """

    reads_sensors = True

    def __init__(self, group: Sequence[Controller]) -> None:
        self.group = list(group)
        self.reads = self.group[0].filter.reads
        inner = [c.inner for c in self.group]
        self.inner = inner[0].batch_law(inner)

    def __call__(
        self, rows: np.ndarray, y: np.ndarray, f: np.ndarray, fresh: np.ndarray | None = None
    ) -> np.ndarray:
        """Inputs for the rows' readings ``y`` (m, channels) and measured forces ``f``."""
        est = np.empty((rows.size, 4))
        yy = y[:, self.reads]
        members = [self.group[r] for r in rows.tolist()]
        # Rows on a tabulated model with every sensor fresh: one compiled call for all.
        fast = [
            j
            for j, c in enumerate(members)
            if c._started
            and c.filter.tables is not None
            and (fresh is None or fresh[j, self.reads].all())
        ]
        if fast:
            kfs = [members[j].filter for j in fast]
            inn = np.empty((len(fast), yy.shape[1]))
            out = np.empty((len(fast), 4))
            Z = np.array([kf.z for kf in kfs])
            U = np.array([members[j]._u for j in fast])
            kfs[0].step_rows(Z, U, np.array([kf.f for kf in kfs]), f[fast], yy[fast], out, inn)
            for n, j in enumerate(fast):
                members[j].record(kfs[n].accept(out[n], float(f[j]), inn[n]))
            est[fast] = out
        done = set(fast)
        for j, c in enumerate(members):
            if j not in done:
                ok = None if fresh is None or fresh[j, self.reads].all() else fresh[j, self.reads]
                est[j] = c.advance(yy[j], float(f[j]), ok)
        u = self.inner(rows, est, f)
        for j, r in enumerate(rows.tolist()):
            self.group[r]._u = float(u[j])
        return u

    def report(self) -> BatchReport | None:
        """The inner law's report of the last call (an MPC's iterations, status, plans)."""
        return self.inner.report()
