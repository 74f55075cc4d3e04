"""Controllers designed on the paper's linearised model, behind one interface.

`make_controller` builds a named variant; ``CONTROLLERS`` lists them with a
one-line description. Settings overrides are checked: an unknown setting or a
wrong type is a one-line `ConfigError`.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.model.plugins import GROUPS, Registry, resolve

if TYPE_CHECKING:
    from vaisdc_mj.controllers.base import Controller
    from vaisdc_mj.model.design import DesignModel

__all__ = [
    "Controller",
    "ControllerEntry",
    "ControlInfo",
    "Observation",
    "CONTROLLERS",
    "register_controller",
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

# The classes are imported when first named (PEP 562): the registry's names and
# descriptions need none of them, so `vaisdc-mj list` and a refused name import no numba.
_LAZY = {
    "Controller": "base",
    "ControlInfo": "base",
    "Observation": "base",
    "PID": "pid",
    "PIDSettings": "pid",
    "fair_settings": "pid",
    "paper_literal_settings": "pid",
    "LQR": "lqr",
    "LQRSettings": "lqr",
    "Estimated": "estimated",
    "EstimatedSettings": "estimated",
    "KalmanSettings": "kalman",
    "MPC": "mpc",
    "MPCSettings": "mpc",
    "ScipyMPC": "mpc_scipy",
    "ScipyMPCSettings": "mpc_scipy",
    "VAEMPC": "vae_mpc",
    "VAEMPCSettings": "vae_mpc",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(resolve(f"vaisdc_mj.controllers.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclasses.dataclass(frozen=True)
class ControllerEntry:
    """One registered controller: how to build it, its settings, one line for ``list``.

    Attributes:
        factory: ``factory(model, dt)``, or with ``settings`` ``factory(model, dt,
            settings)``: a `Controller` (anything meeting the contract of
            `vaisdc_mj.controllers.base.Controller`). A ``"module:attr"`` string is
            imported on first use.
        settings: A zero-argument callable giving the default settings (a frozen
            dataclass: a config's ``[controllers.NAME]`` table overrides its fields,
            checked), a ``"module:attr"`` string naming one, or None (no settings).
        description: One line for ``vaisdc-mj list``.
        overrides: Fields set on the default settings for this variant.

    Example:
        >>> lqr = "vaisdc_mj.controllers.lqr"
        >>> ControllerEntry(f"{lqr}:LQR", f"{lqr}:LQRSettings", "LQR").cls.__name__
        'LQR'
    """

    factory: Callable[..., Any] | str
    settings: Callable[[], Any] | str | None = None
    description: str = ""
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def cls(self) -> Any:
        """The factory itself (a `Controller` subclass for the built-ins), imported."""
        return resolve(self.factory) if isinstance(self.factory, str) else self.factory

    def default_settings(self) -> Any:
        """The variant's settings (None for an entry without settings)."""
        if self.settings is None:
            return None
        make = resolve(self.settings) if isinstance(self.settings, str) else self.settings
        base = make()
        return dataclasses.replace(base, **dict(self.overrides)) if self.overrides else base


def _entry(module: str, cls: str, settings: str, description: str, **overrides: Any):
    here = f"vaisdc_mj.controllers.{module}"
    return ControllerEntry(f"{here}:{cls}", f"{here}:{settings}", description, overrides)


def _kalman_settings(*sensors: str) -> Callable[[], Any]:
    def make() -> Any:
        from vaisdc_mj.controllers.estimated import EstimatedSettings
        from vaisdc_mj.controllers.kalman import KalmanSettings

        return EstimatedSettings(kalman=KalmanSettings(sensors=sensors))

    return make


def _mpc_kf_settings() -> Any:
    from vaisdc_mj.controllers.estimated import EstimatedSettings
    from vaisdc_mj.controllers.mpc import MPCSettings

    return EstimatedSettings(inner=MPCSettings())


_EST = "vaisdc_mj.controllers.estimated:Estimated"

_BUILTIN: dict[str, ControllerEntry] = {
    "pid": _entry(
        "pid", "PID", "fair_settings", "cascaded PID, fair tuning (optimised, saturated)"
    ),
    "pid-literal": _entry(
        "pid", "PID", "paper_literal_settings", "cascaded PID reproducing the paper's (unsaturated)"
    ),
    "lqr": _entry("lqr", "LQR", "LQRSettings", "saturated discrete-time LQR, gain scheduled on f"),
    "lqr-continuous": _entry(
        "lqr",
        "LQR",
        "LQRSettings",
        "saturated LQR from the continuous ARE (the paper's solve_continuous_are)",
        discrete=False,
    ),
    "lqg": _entry(
        "estimated",
        "Estimated",
        "EstimatedSettings",
        "LQG: the LQR on a Kalman filter's estimate from the base encoder and the chord",
    ),
    "lqg-encoder": ControllerEntry(
        _EST, _kalman_settings("encoder"), "LQG from the base encoder alone"
    ),
    "lqg-strain": ControllerEntry(
        _EST,
        _kalman_settings("encoder", "base-moment"),
        "LQG from the base encoder and a strain gauge at the base (the base moment: a "
        "design model identified from the plant)",
    ),
    "mpc-kf": ControllerEntry(
        _EST,
        _mpc_kf_settings,
        "the MPC on a Kalman filter's estimate from the base encoder and the chord",
    ),
    "mpc": _entry(
        "mpc", "MPC", "MPCSettings", "LTV-MPC on DAQP, paper weights, Riccati terminal cost"
    ),
    "mpc-osqp": _entry(
        "mpc",
        "MPC",
        "MPCSettings",
        "the same LTV-MPC on OSQP (ADMM, to its tolerance) instead of DAQP",
        solver="osqp",
    ),
    "mpc-preview": _entry(
        "mpc", "MPC", "MPCSettings", "LTV-MPC with a preview of f(t)", force_model="preview"
    ),
    "mpc-literal": _entry(
        "mpc",
        "MPC",
        "MPCSettings",
        "LTV-MPC with the paper's literal settings (Np = Nc = 10, no terminal cost)",
        terminal="none",
    ),
    "mpc-scipy": _entry(
        "mpc_scipy",
        "ScipyMPC",
        "ScipyMPCSettings",
        "the same MPC minimised by scipy.optimize.minimize",
    ),
    "vae-mpc": _entry(
        "vae_mpc", "VAEMPC", "VAEMPCSettings", "VAE-MPC: the decoder's sequence warm-starts the MPC"
    ),
    "vae-mpc-prior": _entry(
        "vae_mpc",
        "VAEMPC",
        "VAEMPCSettings",
        "VAE-MPC with the learned prior in the cost (lambda ||U - U_vae||^2)",
        mode="prior",
    ),
    "vae-mpc-amortized": _entry(
        "vae_mpc",
        "VAEMPC",
        "VAEMPCSettings",
        "the decoder's sequence applied without a QP (measurement only)",
        mode="amortized",
    ),
}


def _as_entry(name: str, obj: Any) -> ControllerEntry:
    # A plug-in gives a ControllerEntry, or a factory(model, dt) whose docstring's first
    # line describes it.
    if isinstance(obj, ControllerEntry):
        return obj
    if callable(obj):
        doc = inspect.getdoc(obj) or ""
        return ControllerEntry(obj, None, doc.splitlines()[0] if doc else "(a plug-in)")
    raise ConfigError(
        f"controller {name!r} is a {type(obj).__name__}; expected a ControllerEntry or a "
        "factory(model, dt) returning a controller"
    )


#: The controller door: the built-in variants, `register_controller` additions and the
#: entry points of group ``vaisdc_mj.controllers``.
CONTROLLERS: Registry[ControllerEntry] = Registry(
    "controller", GROUPS["controller"], _BUILTIN, _as_entry
)


def register_controller(
    name: str,
    factory: Callable[..., Any] | ControllerEntry,
    description: str | None = None,
) -> None:
    """Add a controller for this process: ``factory(model, dt)`` or a `ControllerEntry`.

    Raises:
        ConfigError: ``name`` is taken or invalid, or ``factory`` is not callable.

    Example:
        >>> from vaisdc_mj.controllers import CONTROLLERS, register_controller
        >>> from vaisdc_mj.controllers.base import ControlInfo, Controller
        >>> class Zero(Controller):
        ...     def reset(self): pass
        ...     def __call__(self, obs): return 0.0, ControlInfo()
        >>> register_controller("zero-doc", lambda model, dt: Zero(), "u = 0")
        >>> CONTROLLERS["zero-doc"].description
        'u = 0'
    """
    entry = _as_entry(name, factory)
    if description is not None:
        entry = dataclasses.replace(entry, description=description)
    CONTROLLERS.register(name, entry)


def controller_settings(name: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """Return the settings of variant ``name`` with ``overrides`` applied and checked."""
    from vaisdc_mj.model.configtools import replace_checked

    check_choice("controller", name, CONTROLLERS)
    base = CONTROLLERS[name].default_settings()
    if not overrides:
        return base
    if base is None:
        raise ConfigError(
            f"controllers.{name} has no settings; {', '.join(sorted(overrides))} cannot be set"
        )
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
        >>> from vaisdc_mj.controllers import make_controller
        >>> from vaisdc_mj.model.design import PaperDesignModel
        >>> ctrl = make_controller("lqr", PaperDesignModel(), 0.02)
        >>> ctrl.name
        'lqr'
    """
    from vaisdc_mj.model.design import DesignModel

    if not isinstance(model, DesignModel):
        raise ConfigError(
            f"make_controller({name!r}): the design model is a {type(model).__name__}; "
            "expected a DesignModel (for parameters: PaperDesignModel(params))"
        )
    settings = controller_settings(name, overrides)
    entry = CONTROLLERS[name]
    if not CONTROLLERS.is_builtin(name):
        return _plug_in(name, entry, model, dt, settings)
    from vaisdc_mj.controllers.estimated import Estimated
    from vaisdc_mj.controllers.lqr import LQR, LQRSettings

    cls = entry.cls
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


def _plug_in(name: str, entry: ControllerEntry, model: Any, dt: float, settings: Any) -> Any:
    # A plug-in's controller, checked against the contract's attributes (one line each).
    from vaisdc_mj.model.errors import check_positive

    check_positive("dt", dt)
    factory = entry.cls
    ctrl = factory(model, dt) if entry.settings is None else factory(model, dt, settings)
    missing = [a for a in ("reset", "__call__") if not callable(getattr(ctrl, a, None))]
    if missing:
        raise ConfigError(
            f"controller {name!r}: its factory returned a {type(ctrl).__name__} without "
            f"{' and '.join(missing)}; a controller has reset() and __call__(obs) -> (u, info)"
        )
    for attr, default in (("preview_steps", 0), ("full_state", False), ("sensors", ())):
        if not hasattr(ctrl, attr):
            setattr(ctrl, attr, default)
    if not hasattr(ctrl, "batch_key"):
        ctrl.batch_key = lambda: None
    ctrl.name = name
    return ctrl
