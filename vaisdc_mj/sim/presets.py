"""The scenario door: preset names, known without building a scenario.

``SCENARIOS`` holds the package's presets (built by `vaisdc_mj.sim.scenarios` when
first used), `register_scenario` additions and the entry points of group
``vaisdc_mj.scenarios`` (a `Scenario`, or a zero-argument factory returning one).
``get_scenario`` (in `vaisdc_mj.sim.scenarios`) is how a command builds one.

Example:
    >>> sorted(SCENARIOS)[:2]
    ['constant', 'impulse']
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.plugins import GROUPS, Lazy, Registry

__all__ = ["SCENARIOS", "register_scenario"]


def _as_scenario_factory(name: str, obj: Any) -> Callable[[], Any]:
    # A plug-in gives a Scenario (a dataclass with a force and a duration) or a factory.
    if dataclasses.is_dataclass(obj) and hasattr(obj, "force") and hasattr(obj, "duration"):
        return lambda: dataclasses.replace(obj, name=obj.name or name)
    if callable(obj):
        return obj
    raise ConfigError(
        f"scenario {name!r} is a {type(obj).__name__}; expected a Scenario or a "
        "zero-argument factory returning one"
    )


SCENARIOS: Registry[Callable[[], Any]] = Registry(
    "scenario",
    GROUPS["scenario"],
    {
        name: Lazy(f"vaisdc_mj.sim.scenarios:{name}_preset")
        for name in ("linear", "runout", "constant", "sinusoidal", "impulse", "respiration")
    },
    _as_scenario_factory,
)


def register_scenario(name: str, scenario: Any) -> None:
    """Add a scenario preset for this process (a `Scenario` or a factory returning one).

    Example:
        >>> from vaisdc_mj.sim.scenarios import ConstantForce, Scenario, get_scenario
        >>> register_scenario("steady-2n", Scenario(name="steady-2n", force=ConstantForce(2.0)))
        >>> get_scenario("steady-2n").force(1.0)
        2.0
    """
    SCENARIOS.register(name, scenario)
