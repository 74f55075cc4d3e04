"""Stability envelopes: how much disturbance, noise and delay a controller survives.

For each controller on a plant variant, found by bisection on "the run is
stable" (`compute_metrics`'s ``stable``: completed, no collapse, ``|theta| <=
0.05`` rad over the last second):

* the largest force slope ``a`` of the linear scenario ``f = a t + 1`` (10 s);
* the largest jump ``J`` of a runout ``1 N -> 1 + J N`` at 2 s (6 s);
* the largest sensor noise on theta (std, rad; the rate gets ten times it) on
  the runout preset;
* the largest input delay (control periods, 0 to 6) on the runout preset.

The search range grows (doubling) until the controller fails, so that every
value is a limit, not a censored range; it stops at a stated physical bound
(`BOUNDS`: the press actuator's 1000 N for forces, half a radian of noise, a
second of delay), and a value there is reported as a lower bound with that bound
named. A controller that fails at the bottom gets ``None``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from controllers import make_controller
from vaisdc_mj.metrics import compute_metrics
from vaisdc_mj.scenarios import LinearForce, RunoutForce, Scenario, get_scenario
from vaisdc_mj.simulation import simulate

__all__ = ["largest", "envelope", "envelope_markdown", "run_envelopes", "plant_envelopes", "RANGES"]

RANGES = {"slope": (0.0, 4.0), "jump": (0.0, 20.0), "noise": (0.0, 0.05), "delay": (0, 6)}
#: How far each range may grow, and why there: (bound, reason).
BOUNDS = {
    "slope": (99.9, "f = 1 + 10 a reaches the press actuator's 1000 N"),
    "jump": (999.0, "1 + J reaches the press actuator's 1000 N"),
    "noise": (0.5, "a theta noise std of 0.5 rad"),
    "delay": (50, "one second of delay"),
}


def largest(
    ok: Callable[[float], bool],
    lo: float,
    hi: float,
    iterations: int = 8,
    bound: tuple[float, str] | None = None,
) -> tuple[float | None, str]:
    """Largest ``x`` in ``[lo, hi]`` with ``ok(x)``, assuming ``ok`` holds below it.

    With ``bound = (limit, reason)`` the range doubles while ``ok(hi)`` holds, up to
    ``limit``; surviving there is reported as a lower bound with its reason.
    """
    if not ok(lo):
        return None, "fails at the bottom of the range"
    while ok(hi):
        if bound is None:
            return hi, "survives the whole range (a lower bound)"
        if hi >= bound[0]:
            return hi, f"survives up to the stated bound: {bound[1]} (a lower bound)"
        lo, hi = hi, min(2.0 * hi, bound[0])
    a, b = lo, hi
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if ok(mid) else (a, mid)
    return a, ""


def envelope(
    controller: str,
    make_plant: Callable[[], Any],
    iterations: int = 8,
    design: Any = None,
    seeds: int = 0,
) -> dict[str, Any]:
    """The envelope of ``controller`` on plants from ``make_plant`` (a new one per run).

    ``seeds = 0``: one search from the fixed initial deflection (0.1 rad). ``seeds = R``:
    R searches, each from a random initial deflection (0.05-0.2 rad, either sign) and
    with its own sensor-noise seed; each limit is then the median over the R searches
    with a 95% bootstrap interval (``ci95``) and the R values (``per_seed``).
    """
    if seeds:
        rng = np.random.default_rng(seeds)
        runs = []
        for r in range(seeds):
            th0 = float(rng.uniform(0.05, 0.2)) * (1.0 if rng.random() < 0.5 else -1.0)
            runs.append(_envelope_once(controller, make_plant, iterations, design, th0, r + 1))
        return {key: _aggregate([run[key] for run in runs], seeds) for key in runs[0]}
    return _envelope_once(controller, make_plant, iterations, design, 0.1, None)


def _aggregate(cells: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    from vaisdc_mj.stats import summary

    vals = [c["value"] for c in cells]
    known = [float(v) for v in vals if v is not None]
    out = {"unit": cells[0]["unit"], "per_seed": vals,
           "note": "; ".join(sorted({c["note"] for c in cells if c["note"]}))}  # fmt: skip
    if len(known) < len(vals):  # some searches failed at the bottom: the median is not a limit
        out.update(value=None if len(known) * 2 < len(vals) else float(np.median(known)), ci95=None)
        out["note"] = (
            out["note"] + "; " if out["note"] else ""
        ) + f"{len(vals) - len(known)} of {len(vals)} fail at the bottom"
        return out
    st = summary(known, seed=seed)
    out.update(value=st["median"], ci95=st["median_ci95"])
    return out


def _envelope_once(
    controller: str, make_plant: Callable[[], Any], iterations: int, design: Any,
    theta0: float, noise_seed: int | None,
) -> dict[str, Any]:  # fmt: skip
    def stable(sc: Scenario) -> bool:
        plant = make_plant()
        ctrl = make_controller(controller, plant.design_params if design is None else design, sc.dt)
        return bool(compute_metrics(simulate(plant, ctrl, sc))["stable"])

    base = Scenario(initial_state=(0.0, theta0, 0.0, 0.0), duration=10.0)
    out: dict[str, Any] = {}
    a, why = largest(lambda a: stable(dataclasses.replace(base, force=LinearForce(a=a, b=1.0))),
                     *RANGES["slope"], iterations, BOUNDS["slope"])  # fmt: skip
    out["slope"] = {"value": a, "unit": "N/s", "note": why}
    jump_sc = dataclasses.replace(base, duration=6.0)
    j, why = largest(lambda j: stable(dataclasses.replace(
        jump_sc, force=RunoutForce(times=(0.0, 2.0), levels=(1.0, 1.0 + j)))), *RANGES["jump"], iterations,
        BOUNDS["jump"])  # fmt: skip
    out["jump"] = {"value": j, "unit": "N", "note": why}
    runout = get_scenario("runout")
    if noise_seed is not None:  # a randomised search: its own deflection and noise seed
        runout = dataclasses.replace(runout, initial_state=(0.0, theta0, 0.0, 0.0), seed=noise_seed)
    s, why = largest(lambda s: stable(dataclasses.replace(runout, sensor_noise=(0.0, s, 0.0, 10.0 * s))),
                     *RANGES["noise"], iterations, BOUNDS["noise"])  # fmt: skip
    out["noise"] = {"value": s, "unit": "rad (theta std)", "note": why}
    lo, hi = RANGES["delay"][0], BOUNDS["delay"][0]
    best, why = None, "fails with no delay"
    for d in range(lo, hi + 1):
        if not stable(dataclasses.replace(runout, input_delay=d)):
            break
        best = d
        why = (
            f"survives up to the stated bound: {BOUNDS['delay'][1]} (a lower bound)"
            if d == hi
            else ""
        )
    out["delay"] = {"value": best, "unit": "control periods", "note": why}
    return out


def envelope_markdown(results: dict[str, dict[str, Any]], title: str) -> str:
    """The envelopes as a Markdown table."""

    def cell(e):
        if e["value"] is None:
            return "none"
        v = f"{e['value']:.3g}" if isinstance(e["value"], float) else str(e["value"])
        v = (">= " + v) if "lower bound" in e["note"] else v
        ci = e.get("ci95")
        return v if not ci else f"{v} [{ci[0]:.3g}, {ci[1]:.3g}]"

    lines = [f"### Stability envelopes: {title}", "",
             "| controller | force slope (N/s) | runout jump (N) | theta noise std (rad) | input delay (periods) |",
             "|---|---|---|---|---|"]  # fmt: skip
    for name, env in results.items():
        lines.append(
            f"| {name} | {cell(env['slope'])} | {cell(env['jump'])} | {cell(env['noise'])} | {cell(env['delay'])} |"
        )
    return "\n".join(lines) + "\n"


def run_envelopes(controllers: Sequence[str], make_plant: Callable[[], Any], iterations: int = 8,
                  progress: Callable[[str], None] | None = None,
                  design: Any = None, seeds: int = 0) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Envelopes of every controller."""
    out = {}
    for c in controllers:
        if progress:
            progress(f"envelope of {c}")
        out[c] = envelope(c, make_plant, iterations, design, seeds)
    return out


def plant_envelopes(
    controllers: Sequence[str],
    plant: str,
    settings: Any,
    iterations: int = 8,
    progress: Callable[[str], None] | None = None,
    design_file: str | None = None,
    seeds: int = 0,
) -> tuple[str, dict[str, dict[str, Any]]]:
    """Envelopes on plant ``plant`` (a registry kind) with ``settings``; ``(title, results)``.

    The plant is built once first, so that bad settings fail before any run. With
    ``design_file`` the controllers are designed on that design model.
    """
    from vaisdc_mj.design import load_design_model

    design = None if design_file is None else load_design_model(design_file)
    from vaisdc_mj.plants import make_plant

    first = make_plant(plant, settings)
    d = first.describe()
    title = f"{plant} plant" + (
        f", N = {d['chain']['segments']}, {d['tissue']}" if "chain" in d else ""
    )
    if design is not None:
        title += f", designed on the {design.kind} model"
    return title, run_envelopes(
        controllers, lambda: make_plant(plant, settings), iterations, progress, design, seeds
    )
