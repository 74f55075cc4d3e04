"""Saturated LQR from the Riccati equation (the paper uses ``solve_continuous_are``)."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from vaisdc_mj.controllers.base import (
    BatchLaw,
    ControlInfo,
    Controller,
    Observation,
    check_bounds,
    check_state,
)
from vaisdc_mj.controllers.riccati import check_weights, riccati, riccati_table
from vaisdc_mj.controllers.robust import robust_gain, robust_table
from vaisdc_mj.model.design import DesignModel, HistoryDesignModel, ModelSet, design_model
from vaisdc_mj.model.errors import ConfigError, NumericalError, all_finite, check_positive
from vaisdc_mj.model.params import U_MAX, ModelParams

__all__ = ["LQR", "LQRSettings", "PAPER_Q", "PAPER_R"]

#: The paper's weights (eq. 14 and the text after it).
PAPER_Q: tuple[float, ...] = (100.0, 1.0, 1000.0, 1.0)
PAPER_R: float = 0.1


@dataclass(frozen=True)
class LQRSettings:
    """Settings of the LQR.

    Attributes:
        Q: State weight, 4 diagonal entries or a flattened symmetric 4x4 matrix.
        R: Input weight, > 0.
        discrete: Solve the discrete ARE of the ZOH model at the control period (the
            default: the law runs sampled); False gives the paper's continuous ARE, whose
            gains are too high for a 0.02 s sampled loop (it chatters at the bounds).
        schedule: Re-evaluate the gain at the measured force each step (interpolated
            from a table); if False the gain is designed once at ``design_force``.
        design_force: Force (N) of the fixed design when ``schedule`` is False.
        u_min: Lower input bound (N).
        u_max: Upper input bound (N).
    """

    Q: tuple[float, ...] = PAPER_Q
    R: float = PAPER_R
    discrete: bool = True
    schedule: bool = True
    design_force: float = 2.0
    u_min: float = -U_MAX
    u_max: float = U_MAX

    def __post_init__(self) -> None:
        check_weights(self.Q, self.R, "lqr")
        check_bounds(self.u_min, self.u_max, "lqr")
        check_positive("lqr.design_force", self.design_force)


class LQR(Controller):
    """``u = sat(-K(f) z)``, with ``K`` from the Riccati equation at the measured force.

    On a full-state design model (`FullStateDesignModel`, the oracle) the law is
    ``u = sat(-K(f) (x - x0(f)))`` on the plant's full state ``x`` (``Observation.x``),
    with the state weight ``C' Q C``: the same weights on ``z = C (x - x0)``.

    Args:
        model: The design model (`DesignModel`; `ModelParams` are taken as the paper's).
        dt: Control period (s).
        settings: LQR settings.
    """

    def __init__(
        self, model: DesignModel | ModelParams, dt: float, settings: LQRSettings | None = None
    ):
        self.design = design = design_model(model)
        self.dt = check_positive("dt", dt)
        self.settings = s = settings or LQRSettings()
        Q, R = check_weights(s.Q, s.R, "lqr")
        # An ARX model's shift state is built here from the readings and inputs (`_history`);
        # another model of more than 4 states is a plant's full state (Observation.x).
        self.history = isinstance(design, HistoryDesignModel)
        self.full_state = design.n_states != 4 and not self.history
        self._past: list[np.ndarray] = []
        if design.n_states != 4:
            if not s.discrete:
                raise ConfigError(
                    f"lqr.discrete=False needs a 4-state design model; {design.kind!r} is "
                    "a full-state model of one control period"
                )
            Q = design.C.T @ Q @ design.C  # the weights on z, through z = C (x - x0)
            # Tabulated over the model's own force range (it holds nothing beyond).
            fs = design.forces
            span = (float(fs[0]), float(fs[-1]) if fs[-1] > fs[0] else 2.0 * float(fs[0]))
            try:
                self._table = riccati_table(design, Q, R, dt, span, n=64)
            except (NumericalError, np.linalg.LinAlgError) as e:
                raise ConfigError(
                    f"lqr: the {design.kind} design model {design.source or ''}"
                    f"{' ' if design.source else ''}has no stabilising Riccati solution over "
                    f"{span[0]:g}-{span[1]:g} N ({e}): it is not stabilisable there"
                ) from None
        elif isinstance(design, ModelSet):  # one gain for every member (min-max)
            if not s.discrete:
                raise ConfigError("lqr.discrete=False: a model set's robust design is discrete")
            self._table = robust_table(design, Q, R, dt)
        else:
            self._table = riccati_table(design, Q, R, dt if s.discrete else None)
        self._fixed = None
        if not s.schedule and isinstance(design, ModelSet):
            mats = [m.discrete(s.design_force, dt) for m in design.members]
            self._fixed = robust_gain(mats, Q, R).K
        elif not s.schedule:
            self._fixed = riccati(design, s.design_force, Q, R, dt if s.discrete else None)[1][0]

    def reset(self) -> None:
        """LQR is memoryless (on an ARX model, it forgets the readings and inputs it kept)."""
        self._past = []

    def gain(self, f: float) -> np.ndarray:
        """Return the gain row ``K`` (4,), or (nx,) on a full-state model, used at force ``f``."""
        return self._fixed if self._fixed is not None else self._table.gain(f)

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Return the saturated LQR input."""
        if self.full_state:
            return self._full(obs)
        if self.history:
            return self._history(obs)
        return self.act(check_state(obs.z, obs.t), self._finite_force(obs))

    def act(self, z: np.ndarray, f: float) -> tuple[float, ControlInfo]:
        """`__call__` on a 4-state ``z`` and measured force ``f`` already checked (finite).

        For a caller that made ``z`` itself and checked it (the Kalman filter's estimate
        in `controllers.estimated`): the same arithmetic without a second check.
        """
        K = self.gain(f)
        # The products summed in a fixed order (not BLAS's dot): what `LQRLaw` computes per row.
        u = -float(K[0] * z[0] + K[1] * z[1] + K[2] * z[2] + K[3] * z[3])
        s = self.settings
        return min(max(u, s.u_min), s.u_max), ControlInfo(status="explicit")

    def _history(self, obs: Observation) -> tuple[float, ControlInfo]:
        # The ARX model's state from the last readings of x and theta and the inputs given:
        # before the run's first sample, the tool is taken as at rest there, with no input.
        z = check_state(obs.z, obs.t)
        f = self._finite_force(obs)
        lags = self.design.lags
        y = z[:2].copy()
        if not self._past:  # (kept: y_{t-1} .. y_{t-lags+1}, then u_{t-1} .. u_{t-lags+1})
            self._past = [y] * (lags - 1) + [np.zeros(1)] * (lags - 1)
        ys, us = [y, *self._past[: lags - 1]], self._past[lags - 1 :]
        x = np.concatenate([*ys, *us])
        u = -float(self.gain(f) @ x)
        s = self.settings
        u = min(max(u, s.u_min), s.u_max)
        self._past = [*ys[: lags - 1], *([np.array([u]), *us][: lags - 1])]
        return u, ControlInfo(status="explicit")

    def _full(self, obs: Observation) -> tuple[float, ControlInfo]:
        # The oracle's law on the plant's full state, about the equilibrium at the force.
        f = self._finite_force(obs)
        if obs.x is None:
            raise ConfigError(
                "lqr on a full-state design model needs the plant's full state; "
                "this plant offers none"
            )
        x = np.asarray(obs.x, dtype=float)
        if x.shape != (self.design.n_states,):
            raise ConfigError(
                f"full state has shape {x.shape}; the design model "
                f"{self.design.source or ''!s} has {self.design.n_states} states"
            )
        if not all_finite(x):
            raise NumericalError(f"full state at t={obs.t:.6g} is not finite")
        u = -float(self.gain(f) @ (x - self.design.equilibrium(f)))
        s = self.settings
        return min(max(u, s.u_min), s.u_max), ControlInfo(status="explicit")

    def batch_key(self) -> Hashable:
        """LQRs with one gain table (shared by equal designs) and equal settings.

        None for a subclass with its own law (`LQRLaw` computes this class's) and
        on a full-state model (called one episode at a time).
        """
        if type(self).__call__ is not LQR.__call__ or self.full_state or self.history:
            return None
        return ("lqr", id(self._table), self.settings)

    def batch_law(self, group: Sequence[Controller]) -> BatchLaw:
        """The saturated law of the group, evaluated as one product over its rows."""
        return LQRLaw(self)


class LQRLaw(BatchLaw):
    """`LQR`'s law for a group of episodes: ``sat(-K(f) z)`` row by row (memoryless).

    Args:
        lqr: One of the group (they share the gain table and the settings).
    """

    def __init__(self, lqr: LQR) -> None:
        self.lqr = lqr  # (the force is checked even with a fixed gain, as `LQR.__call__` does)

    def __call__(self, rows: np.ndarray, z: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Inputs for the rows' states ``z`` and measured forces ``f``."""
        c = self.lqr
        K = np.broadcast_to(c._fixed, z.shape) if c._fixed is not None else c._table.gains(f)
        u = -(K[:, 0] * z[:, 0] + K[:, 1] * z[:, 1] + K[:, 2] * z[:, 2] + K[:, 3] * z[:, 3])
        s = c.settings
        return np.minimum(np.maximum(u, s.u_min), s.u_max)
