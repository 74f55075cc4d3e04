"""The controller contract, checked: what the package's own tests ask of every controller.

A controller (built-in or plug-in) is built by ``factory(model, dt)`` from the design
model it may know and the control period, and offers:

- ``reset()``: forget everything before a run;
- ``obs -> (u, info)``: the base force ``u`` (N, a finite float) for an `Observation`,
  and a `ControlInfo` (solve time, iterations, status, fallback, plan);
- ``preview_steps`` (int >= 0: future forces wanted in ``obs.f_preview``), ``full_state``
  (bool: reads ``obs.x``), ``sensors`` (a tuple of channel names read from ``obs.y``);
- on a state that is not finite, a `NumericalError` (``check_state`` does it) or a
  non-finite ``u``: either ends the episode; a finite ``u`` would hide the NaN;
- after ``reset()``, the same inputs for the same run (no state leaks across runs).

`check_controller` runs these checks on the paper plant and returns what it checked;
``vaisdc-mj check-controller NAME`` prints the same.

Example:
    >>> report = check_controller("lqr", duration=0.4)
    >>> report.passed
    True
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import ControlInfo, Observation
from vaisdc_mj.model.design import DesignModel, PaperDesignModel
from vaisdc_mj.model.errors import NumericalError
from vaisdc_mj.sim.plants import make_plant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.sensors import CHANNELS
from vaisdc_mj.sim.simulation import simulate

__all__ = ["ContractReport", "ControllerContractError", "check_controller", "assert_conforms"]


class ControllerContractError(AssertionError):
    """A controller breaks its contract; the message lists every failed check."""


@dataclass
class ContractReport:
    """The checks run on one controller: ``(check, passed, detail)`` rows."""

    name: str
    rows: list[tuple[str, bool, str]] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Whether every check passed."""
        return all(ok for _, ok, _ in self.rows)

    def text(self) -> str:
        """One line per check: PASS or FAIL, the check, its detail."""
        lines = [
            f"{'PASS' if ok else 'FAIL'}  {check}: {detail}" for check, ok, detail in self.rows
        ]
        verdict = "conforms" if self.passed else "does not conform"
        return "\n".join([*lines, f"controller {self.name!r} {verdict} to the contract"])


def _build(target: str | Callable[..., Any], model: DesignModel, dt: float) -> Any:
    if isinstance(target, str):
        return make_controller(target, model, dt)
    return target(model, dt)


def check_controller(
    target: str | Callable[..., Any],
    *,
    model: DesignModel | None = None,
    dt: float = 0.02,
    duration: float = 1.0,
) -> ContractReport:
    """Run the contract's checks on controller ``target`` (a registered name or a factory).

    Long: the contract's checks in the order a user reads their report, each a few lines.

    Args:
        target: A name in `vaisdc_mj.controllers.CONTROLLERS`, or ``factory(model, dt)``.
        model: The design model it is built on (default: the paper's).
        dt: The control period (s).
        duration: Length of the two closed-loop runs on the paper plant (s).

    Returns:
        The report; ``report.passed`` is whether every check held.
    """
    model = model or PaperDesignModel()
    name = target if isinstance(target, str) else getattr(target, "__name__", "factory")
    rep = ContractReport(str(name))
    add = rep.rows.append
    try:
        ctrl = _build(target, model, dt)
    except Exception as e:  # what a broken factory raises is the finding
        add(("builds", False, f"factory(model, dt) raised {type(e).__name__}: {e}"))
        return rep
    add(("builds", True, f"a {type(ctrl).__name__}"))
    missing = [a for a in ("reset", "__call__") if not callable(getattr(ctrl, a, None))]
    lacks = f"; missing {', '.join(missing)}" if missing else ""
    add(("interface", not missing, "reset() and __call__(obs)" + lacks))
    if missing:
        return rep
    ps = getattr(ctrl, "preview_steps", 0)
    fs = getattr(ctrl, "full_state", False)
    se = getattr(ctrl, "sensors", ())
    ok = isinstance(ps, int) and not isinstance(ps, bool) and ps >= 0
    ok = ok and isinstance(fs, bool) and isinstance(se, tuple) and all(s in CHANNELS for s in se)
    add(("attributes", ok, f"preview_steps={ps!r}, full_state={fs!r}, sensors={se!r}"))
    z0 = np.array([0.0, 0.1, 0.0, 0.0])
    obs = Observation(0.0, z0, 2.0, np.full(max(ps, 1), 2.0) if ps else None)
    try:
        ctrl.reset()
        out = ctrl(obs)
        u, info = out
        ok = isinstance(u, float | int | np.floating) and math.isfinite(float(u))
        ok = ok and isinstance(info, ControlInfo)
        add(("one call", ok, f"returned u={u!r} and a {type(info).__name__}"))
    except Exception as e:
        add(("one call", False, f"raised {type(e).__name__}: {e}"))
    bad = Observation(0.0, np.array([0.0, float("nan"), 0.0, 0.0]), 2.0, obs.f_preview)
    try:
        ctrl.reset()
        u, _ = ctrl(bad)
        ok = not math.isfinite(float(u))
        add(("NaN state", ok, f"returned u={u!r}" + ("" if ok else ": a finite input hides it")))
    except NumericalError:
        add(("NaN state", True, "raised NumericalError"))
    except Exception as e:
        add(("NaN state", False, f"raised {type(e).__name__} (expected NumericalError): {e}"))
    rep.rows.extend(_closed_loop(ctrl, duration))
    return rep


def _closed_loop(ctrl: Any, duration: float) -> list[tuple[str, bool, str]]:
    # Two runs on the paper plant through the runout scenario, reset between them.
    import dataclasses

    sc = dataclasses.replace(get_scenario("runout"), duration=duration)
    runs = []
    try:
        for _ in range(2):
            runs.append(simulate(make_plant("paper"), ctrl, sc))
    except Exception as e:
        return [("closed loop", False, f"raised {type(e).__name__}: {e}")]
    a, b = runs
    done = a.termination == "completed" and bool(np.all(np.isfinite(a.u)))
    rows = [("closed loop", done, f"{duration:g} s of runout on the paper plant: {a.termination}")]
    same = np.array_equal(a.u, b.u)
    gap = 0.0 if same else float(np.nanmax(np.abs(a.u - b.u)))
    detail = "the same inputs after reset()" if same else f"inputs differ by up to {gap:.3g} N"
    rows.append(("reset", same, detail))
    return rows


def assert_conforms(target: str | Callable[..., Any], **kwargs: Any) -> ContractReport:
    """`check_controller`, raising `ControllerContractError` on any failed check (for tests).

    Example (in a plug-in's tests)::

        from vaisdc_mj.sim.conformance import assert_conforms

        def test_my_controller_conforms():
            assert_conforms("pd-theta")
    """
    rep = check_controller(target, **kwargs)
    if not rep.passed:
        raise ControllerContractError(rep.text())
    return rep
