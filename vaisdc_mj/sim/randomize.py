"""Domain randomisation: the chain's parameters drawn per episode from stated distributions.

A randomisation is a table ``{parameter: [kind, lo, hi]}``, e.g.
``{"bending_stiffness": ["uniform", 0.2, 0.3], "tissue_stiffness": ["loguniform", 1e3, 4e3]}``.
Each episode of a suite task draws every parameter from the task's random state
(after its force profile and initial state, so a task without randomisation draws
what it always drew), in the order of `PARAMETERS`. The chain's parameters are
`ChainSettings` fields: the episode's chain is the one `MujocoPlant` builds with the
drawn values, compiled, and every model field in which it differs from the task's
nominal chain (the stiffnesses, damping and solver references, and the constants
MuJoCo derives from them) is copied into the task's model, and into one row of a
batch (``mujoco.batch.Batch.expand``). ``force_scale`` multiplies the episode's
tissue-force profile. The number of segments is a task option, not a per-episode
draw: a different N is a different model topology, which one batch cannot step.

Example:
    >>> spec = check_randomization({"bending_stiffness": ["uniform", 0.2, 0.3]})
    >>> import numpy as np
    >>> d = draw_parameters(spec, np.random.RandomState(0))
    >>> 0.2 <= d["bending_stiffness"] <= 0.3
    True
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError

__all__ = [
    "PARAMETERS",
    "KINDS",
    "Distribution",
    "check_randomization",
    "parse_randomization",
    "draw_parameters",
    "episode_fields",
]

#: The parameters a randomisation may draw: what each is, and whether 0 is allowed.
PARAMETERS: dict[str, tuple[str, bool]] = {
    "bending_stiffness": ("EI of the tool (N m^2)", False),
    "damping_ratio": ("first-mode damping ratio of the tool clamped at its base", True),
    "tissue_stiffness": ("contact stiffness (N/m)", False),
    "tissue_damping": ("contact damping (N s/m)", True),
    "tissue_friction": ("sliding friction coefficient", True),
    "force_scale": ("factor on the tissue-force profile", False),
}
#: Distributions: uniform on [lo, hi], or log-uniform (lo > 0).
KINDS = ("uniform", "loguniform")


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution (validated: finite bounds, ``lo <= hi``, in range).

    Attributes:
        kind: One of `KINDS`.
        lo: Lower bound.
        hi: Upper bound.
    """

    kind: str
    lo: float
    hi: float

    def draw(self, rng: np.random.RandomState) -> float:
        """One draw from ``rng`` (a dm_control task's random state)."""
        if self.kind == "uniform":
            return float(rng.uniform(self.lo, self.hi))
        return float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))

    def to_list(self) -> list[Any]:
        """``[kind, lo, hi]``: the form a task option takes."""
        return [self.kind, self.lo, self.hi]


def check_randomization(
    spec: Mapping[str, Any] | None, settings: Any = None
) -> dict[str, Distribution]:
    """The distributions of ``spec`` (``{name: [kind, lo, hi]}``), or a one-line `ConfigError`.

    With ``settings`` (the task's `ChainSettings`), both bounds of every chain parameter
    are checked as that chain's values (a rung that refuses one is refused here).
    """
    out = _check(spec)
    for name, d in out.items():
        if settings is not None and name != "force_scale":
            for v in (d.lo, d.hi):
                try:
                    dataclasses.replace(settings, **{name: v})
                except ConfigError as e:
                    raise ConfigError(f"randomize.{name}: {e}") from None
    return out


def _check(spec: Mapping[str, Any] | None) -> dict[str, Distribution]:
    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise ConfigError(f"randomize={spec!r}; expected a table {{parameter: [kind, lo, hi]}}")
    out = {}
    for name, value in spec.items():
        where = f"randomize.{name}"
        if name not in PARAMETERS:
            raise ConfigError(
                f"{where}: unknown parameter {name!r}; allowed: {', '.join(PARAMETERS)}"
            )
        if isinstance(value, Distribution):
            value = value.to_list()
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise ConfigError(f"{where}={value!r}; expected [kind, lo, hi]")
        kind, lo, hi = value
        if kind not in KINDS:
            raise ConfigError(f"{where}: kind {kind!r}; expected one of: {', '.join(KINDS)}")
        for b in (lo, hi):
            if isinstance(b, bool) or not isinstance(b, int | float) or not math.isfinite(b):
                raise ConfigError(f"{where}: bound {b!r} is not a finite number")
        zero_ok = PARAMETERS[name][1]
        if lo < 0 or (lo == 0 and (not zero_ok or kind == "loguniform")):
            need = "> 0" if not zero_ok or kind == "loguniform" else ">= 0"
            raise ConfigError(
                f"{where}: lower bound {lo!r}; expected {need} ({PARAMETERS[name][0]})"
            )
        if lo > hi:
            raise ConfigError(f"{where}: lower bound {lo!r} is above the upper bound {hi!r}")
        out[name] = Distribution(str(kind), float(lo), float(hi))
    return {k: out[k] for k in PARAMETERS if k in out}  # `PARAMETERS`' order: the draws'


def parse_randomization(text: str) -> dict[str, list[Any]]:
    """``"name=kind:lo:hi,..."`` (the command line's form) as a checked task option.

    Example:
        >>> parse_randomization("tissue_stiffness=loguniform:1000:4000")
        {'tissue_stiffness': ['loguniform', 1000.0, 4000.0]}
    """
    spec: dict[str, list[Any]] = {}
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        name, eq, rest = item.partition("=")
        parts = rest.split(":")
        if not eq or len(parts) != 3:
            raise ConfigError(f"--randomize {item!r}: expected name=kind:lo:hi")
        try:
            lo, hi = float(parts[1]), float(parts[2])
        except ValueError:
            raise ConfigError(f"--randomize {item!r}: the bounds are not numbers") from None
        spec[name.strip()] = [parts[0].strip(), lo, hi]
    if not spec:
        raise ConfigError(f"--randomize {text!r} names no parameter")
    check_randomization(spec)
    return spec


def draw_parameters(
    spec: Mapping[str, Distribution], rng: np.random.RandomState
) -> dict[str, float]:
    """One episode's parameters, drawn in `PARAMETERS`' order from ``rng``."""
    return {name: spec[name].draw(rng) for name in PARAMETERS if name in spec}


def episode_fields(
    nominal: Any, settings: Any, params: Mapping[str, float]
) -> dict[str, np.ndarray]:
    """The model fields of the episode's chain that differ from ``nominal``'s.

    Args:
        nominal: The task's compiled ``MjModel`` (its nominal chain).
        settings: The task's `ChainSettings`.
        params: The episode's draws (`draw_parameters`; ``force_scale`` is not the chain's).

    Returns:
        ``{field: values}`` for every ``MjModel`` array in which the chain built with
        ``params`` differs (its derived constants included): copied into the task's
        model, it is that chain.
    """
    from vaisdc_mj.sim.plants.mujoco_model import build_model

    chain = {k: v for k, v in params.items() if k != "force_scale"}
    if not chain:
        return {}
    model = build_model(dataclasses.replace(settings, **chain)).model
    out = {}
    for name in _array_fields(nominal):
        a, b = getattr(nominal, name), getattr(model, name)
        if a.shape != b.shape:
            raise ConfigError(f"randomize: the episode's chain changes the shape of {name}")
        if not np.array_equal(a, b):
            out[name] = np.array(b)
    return out


def _array_fields(m: Any) -> list[str]:
    import mujoco.batch

    fields = [n for n in mujoco.batch.MODEL_FIELDS if not n.startswith("opt.")]
    return [n for n in fields if isinstance(getattr(m, n, None), np.ndarray)]
