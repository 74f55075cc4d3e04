"""LQG: the saturated LQR on the Kalman filter's estimate of the design state.

The controller reads only what its sensors measure, ``y = H z`` (plus the scenario's
sensor noise, which the closed loop adds to ``z``), and the measured force; the
filter (`controllers.kalman`) estimates ``z`` from them and the inputs it gave; the
LQR's scheduled gain acts on the estimate. Both are designed on the same design model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controllers.base import ControlInfo, Controller, Observation, check_state
from controllers.kalman import KalmanFilter, KalmanSettings
from controllers.lqr import LQR, LQRSettings
from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.model.params import ModelParams

__all__ = ["LQG", "LQGSettings"]


@dataclass(frozen=True)
class LQGSettings:
    """The LQR's and the filter's settings.

    Attributes:
        lqr: The state-feedback law (weights, scheduling, bounds).
        kalman: Sensors and noise of the filter.
    """

    lqr: LQRSettings = field(default_factory=LQRSettings)
    kalman: KalmanSettings = field(default_factory=KalmanSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.lqr, LQRSettings) or not isinstance(self.kalman, KalmanSettings):
            raise ConfigError("lqg settings: lqr and kalman must be LQRSettings, KalmanSettings")


class LQG(Controller):
    """``u = sat(-K(f) z_hat)`` with ``z_hat`` the Kalman filter's estimate.

    Args:
        model: The design model (`DesignModel`; `ModelParams` are taken as the paper's).
        dt: Control period (s).
        settings: LQR and filter settings.

    Example:
        >>> import numpy as np
        >>> from vaisdc_mj.model.design import PaperDesignModel
        >>> c = LQG(PaperDesignModel(), 0.02)
        >>> u, info = c(Observation(t=0.0, z=np.array([0.0, 0.1, 0.0, 0.0]), f_measured=2.0))
        >>> c.estimate.round(3).tolist()
        [0.0, 0.1, 0.0, 0.0]
    """

    def __init__(
        self, model: DesignModel | ModelParams, dt: float, settings: LQGSettings | None = None
    ) -> None:
        self.settings = s = settings or LQGSettings()
        self.lqr = LQR(model, dt, s.lqr)
        if self.lqr.full_state:
            raise ConfigError("lqg needs a 4-state design model (a full-state model is the oracle)")
        self.design = self.lqr.design
        self.dt = check_positive("dt", dt)
        self.filter = KalmanFilter(self.design, dt, s.kalman)
        self._u = 0.0
        self._started = False
        self.estimate = np.zeros(4)

    def reset(self) -> None:
        """Forget the estimate and the last input."""
        self._u, self._started = 0.0, False

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Estimate from the sensors' readings, then the saturated LQR on the estimate."""
        z = check_state(obs.z, obs.t)
        f = self._finite_force(obs)
        y = self.filter.H @ z  # what the sensors read (the closed loop's noise is in z)
        if self._started:
            zh = self.filter.update(y, f, self._u)
        else:
            zh, self._started = self.filter.reset(y, f), True
        self.estimate = zh
        K = self.lqr.gain(f)
        u = -float(K[0] * zh[0] + K[1] * zh[1] + K[2] * zh[2] + K[3] * zh[3])
        s = self.settings.lqr
        u = min(max(u, s.u_min), s.u_max)
        self._u = u
        return u, ControlInfo(status="explicit")
