"""A dm_control-style suite of soft-tool tasks.

``load`` and ``ALL_TASKS`` work as in ``dm_control.suite``.

The off-screen GL backend is chosen when ``vaisdc_mj`` is imported (`vaisdc_mj.sim.gl`),
before dm_control picks one.
"""

from __future__ import annotations

import inspect
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.plugins import GROUPS, Lazy, Registry

__all__ = [
    "load",
    "ALL_TASKS",
    "BENCHMARKING",
    "TASKS_BY_DOMAIN",
    "REWARD_VIZ",
    "NO_REWARD_VIZ",
    "DOMAINS",
    "register_domain",
    "task_names",
]


def _as_domain(name: str, obj: Any) -> Any:
    # A domain is what dm_control's suite holds: a module (or object) with a tagged SUITE.
    suite = getattr(obj, "SUITE", None)
    if suite is None or not hasattr(suite, "tagged"):
        raise ConfigError(
            f"task domain {name!r} ({type(obj).__name__}) has no SUITE; expected a module "
            "with a dm_control containers.TaggedTasks named SUITE"
        )
    return obj


#: The task door: domains by name (``soft_tool``), `register_domain` additions and the
#: entry points of group ``vaisdc_mj.tasks`` (each a module with a tagged ``SUITE``).
DOMAINS: Registry[Any] = Registry(
    "task",
    GROUPS["task"],
    {
        "soft_tool": Lazy(
            "vaisdc_mj.sim.suite.soft_tool",
            "the soft tool against a tissue force",
            names=("linear_force", "runout_force", "impulse_force"),  # its SUITE's (tested)
        )
    },
    _as_domain,
)


def task_names(domain: str) -> tuple[str, ...]:
    """The tasks of ``domain`` (a built-in's without importing it: no MuJoCo).

    Example:
        >>> task_names("soft_tool")
        ('linear_force', 'runout_force', 'impulse_force')
    """
    return DOMAINS.names_in(domain, lambda mod: tuple(mod.SUITE))


def register_domain(name: str, domain: Any) -> None:
    """Add a task domain for this process: a module or object with a tagged ``SUITE``."""
    DOMAINS.register(name, domain)


def __getattr__(name: str) -> Any:
    # Computed when asked for, so that a plug-in domain registered later is included.
    if name == "ALL_TASKS":
        return tuple((d, task) for d in DOMAINS for task in DOMAINS[d].SUITE)
    if name == "BENCHMARKING":
        return tuple((d, t) for d in DOMAINS for t in DOMAINS[d].SUITE.tagged("benchmarking"))
    if name == "NO_REWARD_VIZ":
        return tuple(
            (d, t) for d in DOMAINS for t in DOMAINS[d].SUITE.tagged("no_reward_visualization")
        )
    if name == "REWARD_VIZ":  # (as dm_control defines it)
        no = set(__getattr__("NO_REWARD_VIZ"))
        return tuple(sorted(set(__getattr__("ALL_TASKS")) - no))
    if name == "TASKS_BY_DOMAIN":
        return {d: tuple(DOMAINS[d].SUITE) for d in DOMAINS}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load(
    domain_name: str,
    task_name: str,
    task_kwargs: dict[str, Any] | None = None,
    environment_kwargs: dict[str, Any] | None = None,
):
    """Return the environment ``domain_name/task_name``, like ``dm_control.suite.load``.

    ``task_kwargs`` go to the task factory (``time_limit``, ``random``, ``segments``,
    ``tissue``); ``environment_kwargs`` to ``control.Environment``.
    """
    if domain_name not in DOMAINS:
        raise ConfigError(f"unknown domain {domain_name!r}; expected one of: {', '.join(DOMAINS)}")
    suite = DOMAINS[domain_name].SUITE
    if task_name not in suite:
        raise ConfigError(
            f"unknown task '{domain_name}/{task_name}'; expected one of: {', '.join(suite)}"
        )
    factory = suite[task_name]
    kwargs = dict(task_kwargs or {})
    allowed = set(inspect.signature(factory).parameters) - {"environment_kwargs"}
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown task argument {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}"
        )
    if environment_kwargs is not None:
        kwargs["environment_kwargs"] = environment_kwargs
    return factory(**kwargs)
