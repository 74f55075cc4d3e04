"""Controllers designed on the paper's linearised model, behind one interface.

`make_controller` builds a named variant; ``CONTROLLERS`` lists them with a
one-line description. Settings overrides are checked: an unknown setting or a
wrong type is a one-line `ConfigError`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from controllers.base import ControlInfo, Controller, Observation
from controllers.estimated import Estimated, EstimatedSettings
from controllers.kalman import KalmanSettings
from controllers.lqr import LQR, LQRSettings
from controllers.mpc import MPC, MPCSettings
from controllers.mpc_scipy import ScipyMPC, ScipyMPCSettings
from controllers.pid import PID, PIDSettings, fair_settings, paper_literal_settings
from controllers.vae_mpc import VAEMPC, VAEMPCSettings
from vaisdc_mj.model.configtools import replace_checked
from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.errors import ConfigError, check_choice

__all__ = [
    "Controller",
    "ControlInfo",
    "Observation",
    "CONTROLLERS",
    "make_controller",
    "controller_settings",
    "PID",
    "PIDSettings",
    "LQR",
    "LQRSettings",
    "Estimated",
    "EstimatedSettings",
    "MPCSettings",
    "ScipyMPCSettings",
    "MPC",
    "ScipyMPC",
    "VAEMPC",
    "VAEMPCSettings",
]


@dataclasses.dataclass(frozen=True)
class _Variant:
    cls: type[Controller]
    settings: Callable[[], Any]
    description: str


CONTROLLERS: dict[str, _Variant] = {
    "pid": _Variant(PID, fair_settings, "cascaded PID, fair tuning (optimised, saturated)"),
    "pid-literal": _Variant(
        PID, paper_literal_settings, "cascaded PID reproducing the paper's (unsaturated)"
    ),
    "lqr": _Variant(LQR, LQRSettings, "saturated discrete-time LQR, gain scheduled on f"),
    "lqr-continuous": _Variant(
        LQR,
        lambda: LQRSettings(discrete=False),
        "saturated LQR from the continuous ARE (the paper's solve_continuous_are)",
    ),
    "lqg": _Variant(
        Estimated,
        EstimatedSettings,
        "LQG: the LQR on a Kalman filter's estimate from the base encoder and the chord",
    ),
    "lqg-encoder": _Variant(
        Estimated,
        lambda: EstimatedSettings(kalman=KalmanSettings(sensors=("encoder",))),
        "LQG from the base encoder alone",
    ),
    "lqg-strain": _Variant(
        Estimated,
        lambda: EstimatedSettings(kalman=KalmanSettings(sensors=("encoder", "base-moment"))),
        "LQG from the base encoder and a strain gauge at the base (the base moment: a "
        "design model identified from the plant)",
    ),
    "mpc-kf": _Variant(
        Estimated,
        lambda: EstimatedSettings(inner=MPCSettings()),
        "the MPC on a Kalman filter's estimate from the base encoder and the chord",
    ),
    "mpc": _Variant(MPC, MPCSettings, "LTV-MPC on DAQP, paper weights, Riccati terminal cost"),
    "mpc-osqp": _Variant(
        MPC,
        lambda: MPCSettings(solver="osqp"),
        "the same LTV-MPC on OSQP (ADMM, to its tolerance) instead of DAQP",
    ),
    "mpc-preview": _Variant(
        MPC, lambda: MPCSettings(force_model="preview"), "LTV-MPC with a preview of f(t)"
    ),
    "mpc-literal": _Variant(
        MPC,
        lambda: MPCSettings(terminal="none"),
        "LTV-MPC with the paper's literal settings (Np = Nc = 10, no terminal cost)",
    ),
    "mpc-scipy": _Variant(
        ScipyMPC, ScipyMPCSettings, "the same MPC minimised by scipy.optimize.minimize"
    ),
    "vae-mpc": _Variant(
        VAEMPC, VAEMPCSettings, "VAE-MPC: the decoder's sequence warm-starts the MPC"
    ),
    "vae-mpc-prior": _Variant(
        VAEMPC,
        lambda: VAEMPCSettings(mode="prior"),
        "VAE-MPC with the learned prior in the cost (lambda ||U - U_vae||^2)",
    ),
    "vae-mpc-amortized": _Variant(
        VAEMPC,
        lambda: VAEMPCSettings(mode="amortized"),
        "the decoder's sequence applied without a QP (measurement only)",
    ),
}


def controller_settings(name: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """Return the settings of variant ``name`` with ``overrides`` applied and checked."""
    check_choice("controller", name, CONTROLLERS)
    base = CONTROLLERS[name].settings()
    if not overrides:
        return base
    return replace_checked(base, f"controllers.{name}", **dict(overrides))


def make_controller(
    name: str,
    model: DesignModel,
    dt: float,
    overrides: Mapping[str, Any] | None = None,
) -> Controller:
    """Build controller variant ``name`` for the design ``model`` at period ``dt``.

    ``model`` is what the controller knows of the plant: a `DesignModel` (the paper's
    is ``PaperDesignModel(params)``; a plant offers its own as ``plant.design_model``).

    Raises:
        ConfigError: ``name`` is not a variant, an override is wrong, or ``model`` is
            not a `DesignModel`.

    Example:
        >>> from controllers import make_controller
        >>> from vaisdc_mj.model.design import PaperDesignModel
        >>> ctrl = make_controller("lqr", PaperDesignModel(), 0.02)
        >>> ctrl.name
        'lqr'
    """
    if not isinstance(model, DesignModel):
        raise ConfigError(
            f"make_controller({name!r}): the design model is a {type(model).__name__}; "
            "expected a DesignModel (for parameters: PaperDesignModel(params))"
        )
    settings = controller_settings(name, overrides)
    cls = CONTROLLERS[name].cls
    lqg = cls is Estimated and isinstance(settings.inner, LQRSettings)
    # More than 4 states: the LQR; on a plant's full linearisation also the LQG (its
    # filter estimates the full state), not the MPC or the PID.
    if model.n_states != 4 and not (issubclass(cls, LQR) or (lqg and model.kind == "full-state")):
        raise ConfigError(
            f"{name} needs a 4-state design model; {model.kind!r} "
            f"{model.source or ''!s} has {model.n_states} states (only lqr takes it, and the "
            "LQG a full-state one)"
        )
    # A model set is for the LQR's robust design (also behind the filter: lqg).
    if model.kind == "model-set" and not (issubclass(cls, LQR) or lqg):
        raise ConfigError(
            f"{name} designs on one model; the model set {model.source or ''!s} is for the "
            "LQR's robust design (lqr, lqg): give it one member's model"
        )
    ctrl = cls(model, dt, settings)
    ctrl.name = name
    return ctrl
