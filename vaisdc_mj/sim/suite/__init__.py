"""A dm_control-style suite of soft-tool tasks.

``load`` and ``ALL_TASKS`` work as in ``dm_control.suite``.

The off-screen GL backend is chosen when ``vaisdc_mj`` is imported (`vaisdc_mj.sim.gl`),
before dm_control picks one.
"""

from __future__ import annotations

import inspect
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.suite import soft_tool

__all__ = ["load", "ALL_TASKS", "BENCHMARKING", "TASKS_BY_DOMAIN", "DOMAINS"]

DOMAINS = {"soft_tool": soft_tool}

ALL_TASKS = tuple((name, task) for name, mod in DOMAINS.items() for task in mod.SUITE)
BENCHMARKING = tuple(
    (name, task) for name, mod in DOMAINS.items() for task in mod.SUITE.tagged("benchmarking")
)
TASKS_BY_DOMAIN = {name: tuple(mod.SUITE) for name, mod in DOMAINS.items()}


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
