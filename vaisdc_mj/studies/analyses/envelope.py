"""Stability envelopes: how much disturbance, noise and delay a controller survives.

For each controller on a plant variant, found by bisection on "the run is
stable" (`compute_metrics`'s ``stable``: completed, no collapse, ``|theta| <=
0.05`` rad over the last second):

* the largest force slope ``a`` of the linear scenario ``f = a t + 1`` (10 s);
* the largest jump ``J`` of a runout ``1 N -> 1 + J N`` at 2 s (6 s);
* the largest sensor noise on theta (std, rad; the rate gets ten times it) on
  the runout preset;
* the largest input delay (control periods, 0 to 6) on the runout preset;
* and, not a bisection, the constant forces at which it fails: a 10 s run from
  ``theta0 = 0.2`` rad at each force of `CONSTANT_FORCES` (0.5 to 5 N, finer over
  2.3-2.6 N, where the chain's buckling load lies), so that a narrow band of
  forces a gain schedule cannot hold shows up however the searches above fare.

The search range grows (doubling) until the controller fails, so that every
value is a limit, not a censored range; it stops at a stated physical bound
(`BOUNDS`: the press actuator's 1000 N for forces, half a radian of noise, a
second of delay), and a value there is reported as a lower bound with that bound
named. A controller that fails at the bottom gets ``None``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Generator, Sequence
from typing import Any

import numpy as np

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.scenarios import ConstantForce, LinearForce, RunoutForce, Scenario, get_scenario
from vaisdc_mj.sim.simulation import simulate

__all__ = [
    "largest",
    "envelope",
    "envelope_markdown",
    "run_envelopes",
    "plant_envelopes",
    "RANGES",
    "CONSTANT_FORCES",
    "constant_force_scan",
    "stable_runs",
]

RANGES = {"slope": (0.0, 4.0), "jump": (0.0, 20.0), "noise": (0.0, 0.05), "delay": (0, 6)}
#: The constant-force scan: every 0.25 N from 0.5 to 5 N, and every 0.02 N over 2.3-2.6 N.
CONSTANT_FORCES = tuple(
    sorted(
        {float(round(v, 4)) for v in [*np.arange(0.5, 5.0001, 0.25), *np.arange(2.3, 2.6001, 0.02)]}
    )
)
_SCAN_THETA0, _SCAN_T = 0.2, 10.0  # the scan's initial chord angle (rad) and run length (s)
#: How far each range may grow, and why there: (bound, reason).
BOUNDS = {
    "slope": (99.9, "f = 1 + 10 a reaches the press actuator's 1000 N"),
    "jump": (999.0, "1 + J reaches the press actuator's 1000 N"),
    "noise": (0.5, "a theta noise std of 0.5 rad"),
    "delay": (50, "one second of delay"),
}


def _largest_search(
    lo: float, hi: float, iterations: int, bound: tuple[float, str] | None
) -> Generator[float, bool, tuple[float | None, str]]:
    # The search of `largest` as a generator: it yields each x to try, is sent ok(x),
    # and returns (value, note); many searches then advance in lockstep (one batch per round).
    if not (yield lo):
        return None, "fails at the bottom of the range"
    while (yield hi):
        if bound is None:
            return hi, "survives the whole range (a lower bound)"
        if hi >= bound[0]:
            return hi, f"survives up to the stated bound: {bound[1]} (a lower bound)"
        lo, hi = hi, min(2.0 * hi, bound[0])
    a, b = lo, hi
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if (yield mid) else (a, mid)
    return a, ""


def _delay_search(lo: int, hi: int) -> Generator[int, bool, tuple[int | None, str]]:
    # Delays one by one from lo: the largest that is still stable.
    best, why = None, "fails with no delay"
    for d in range(lo, hi + 1):
        if not (yield d):
            break
        best = d
        why = (
            f"survives up to the stated bound: {BOUNDS['delay'][1]} (a lower bound)"
            if d == hi
            else ""
        )
    return best, why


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

    Example:
        >>> largest(lambda x: x <= 1.234, 0.0, 4.0, iterations=10)[0]
        1.23046875
    """
    search = _largest_search(lo, hi, iterations, bound)
    try:
        x = next(search)
        while True:
            x = search.send(ok(x))
    except StopIteration as done:
        return done.value


@dataclasses.dataclass
class _Search:
    controller: str
    column: str
    seed: int  # index of the randomised search (0 for the single one)
    gen: Generator[Any, bool, tuple[Any, str]]
    scenario: Callable[[Any], Scenario]


_UNITS = {"slope": "N/s", "jump": "N", "noise": "rad (theta std)", "delay": "control periods"}


def _force_bounds(plant: Any) -> dict[str, tuple[float, str]]:
    # The searches' bounds; a plant whose forces end below the press's (the elastic rung's
    # law, fitted to 5 N) bounds the slope and jump searches there instead.
    lay = getattr(plant, "layout", None)
    hi = float(lay.force_range[1]) if lay is not None and lay.elastic is not None else math.inf
    out = dict(BOUNDS)
    if hi < 1.0 + 10.0 * BOUNDS["slope"][0]:
        law = f"the elastic tissue's law range, {hi:g} N"
        out["slope"] = ((hi - 1.0) / 10.0, f"f = 1 + 10 a reaches {law}")
        out["jump"] = (hi - 1.0, f"1 + J reaches {law}")
    return out


def _searches(
    controller: str,
    iterations: int,
    theta0: float,
    noise_seed: int | None,
    seed: int,
    duration: float | None = None,
    bounds: dict[str, tuple[float, str]] | None = None,
):
    """The four searches of one envelope (one controller, one initial deflection).

    ``duration``: every search's run length (s); None: 10 s (the jump search 6 s, the
    runout search the preset's).
    """
    base = Scenario(initial_state=(0.0, theta0, 0.0, 0.0), duration=duration or 10.0)
    jump_sc = dataclasses.replace(base, duration=duration or 6.0)
    runout = get_scenario("runout")
    if duration is not None:
        runout = dataclasses.replace(runout, duration=duration)
    if noise_seed is not None:  # a randomised search: its own deflection and noise seed
        runout = dataclasses.replace(runout, initial_state=(0.0, theta0, 0.0, 0.0), seed=noise_seed)
    r = dataclasses.replace

    lim = bounds or BOUNDS

    def bisect(col: str) -> Generator[float, bool, tuple[float | None, str]]:
        lo, hi = RANGES[col]
        return _largest_search(lo, min(hi, lim[col][0]), iterations, lim[col])

    return [
        _Search(
            controller,
            "slope",
            seed,
            bisect("slope"),
            lambda a: r(base, force=LinearForce(a=a, b=1.0)),
        ),
        _Search(
            controller,
            "jump",
            seed,
            bisect("jump"),
            lambda j: r(jump_sc, force=RunoutForce(times=(0.0, 2.0), levels=(1.0, 1.0 + j))),
        ),
        _Search(
            controller,
            "noise",
            seed,
            bisect("noise"),
            lambda s: r(runout, sensor_noise=(0.0, s, 0.0, 10.0 * s)),
        ),
        _Search(
            controller,
            "delay",
            seed,
            _delay_search(RANGES["delay"][0], BOUNDS["delay"][0]),
            lambda d: r(runout, input_delay=d),
        ),
    ]


def _drive(
    searches: list[_Search],
    stable: Callable[[list[tuple[str, Scenario]]], list[bool]],
    progress: Callable[[str], None] | None,
) -> list[tuple[Any, str]]:
    """Advance every search in lockstep: each round runs all their next trials at once."""
    results: list[tuple[Any, str] | None] = [None] * len(searches)
    pending: dict[int, Any] = {}
    for i, s in enumerate(searches):
        pending[i] = next(s.gen)
    rounds = 0
    while pending:
        rounds += 1
        if progress:
            progress(f"envelope round {rounds}: {len(pending)} runs")
        trials = [(searches[i].controller, searches[i].scenario(x)) for i, x in pending.items()]
        oks = stable(trials)
        after = {}
        for (i, _x), ok in zip(pending.items(), oks, strict=True):
            try:
                after[i] = searches[i].gen.send(bool(ok))
            except StopIteration as done:
                results[i] = done.value
        pending = after
    return results  # type: ignore[return-value]


def stable_runs(
    make_plant: Callable[[], Any], design: Any, chain: Any = None
) -> Callable[[list[tuple[str, Scenario]]], list[bool]]:
    """``trials -> stable?`` : one at a time on ``make_plant()``, or batched on ``chain``.

    With ``chain`` (the `ChainSettings` that ``make_plant`` builds) the trials of a round
    run together through `vaisdc_mj.sim.batch.simulate_batch`, which gives the one-at-a-time
    trajectories bit for bit, so the envelope is the same.
    """
    dm = make_plant().design_model if design is None else design

    def run(trials: list[tuple[str, Scenario]]) -> list[bool]:
        if chain is None:
            out = []
            for name, sc in trials:
                ctrl = make_controller(name, dm, sc.dt)
                out.append(bool(compute_metrics(simulate(make_plant(), ctrl, sc))["stable"]))
            return out
        from vaisdc_mj.sim.batch import simulate_batch

        ctrls = [make_controller(name, dm, sc.dt) for name, sc in trials]
        trs = simulate_batch(chain, ctrls, [sc for _, sc in trials])
        return [bool(compute_metrics(tr)["stable"]) for tr in trs]

    return run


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
    return run_envelopes([controller], make_plant, iterations, design=design, seeds=seeds)[
        controller
    ]


def _aggregate(cells: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    from vaisdc_mj.sim.stats import summary

    vals = [c["value"] for c in cells]
    known = [float(v) for v in vals if v is not None]
    out = {
        "unit": cells[0]["unit"],
        "per_seed": vals,
        "note": "; ".join(sorted({c["note"] for c in cells if c["note"]})),
    }
    if len(known) < len(vals):  # some searches failed at the bottom: the median is not a limit
        out.update(value=None if len(known) * 2 < len(vals) else float(np.median(known)), ci95=None)
        out["note"] = (
            out["note"] + "; " if out["note"] else ""
        ) + f"{len(vals) - len(known)} of {len(vals)} fail at the bottom"
        return out
    st = summary(known, seed=seed)
    out.update(value=st["median"], ci95=st["median_ci95"])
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

    def const(e):
        if e is None:
            return "not scanned"
        bad = e["unstable"]
        if not bad:
            return f"none of {len(e['forces'])}"
        return f"{len(bad)} of {len(e['forces'])}: " + ", ".join(f"{f:g}" for f in bad)

    lines = [
        f"### Stability envelopes: {title}",
        "",
        "| controller | force slope (N/s) | runout jump (N) | theta noise std (rad) | input delay (periods) | unstable at constant f (N) |",
        "|---|---|---|---|---|---|",
    ]
    for name, env in results.items():
        lines.append(
            f"| {name} | {cell(env['slope'])} | {cell(env['jump'])} | {cell(env['noise'])} | "
            f"{cell(env['delay'])} | {const(env.get('constant'))} |"
        )
    return "\n".join(lines) + "\n"


def constant_force_scan(
    controllers: Sequence[str],
    runs: Callable[[list[tuple[str, Scenario]]], list[bool]],
    forces: Sequence[float] = CONSTANT_FORCES,
    duration: float = _SCAN_T,
) -> dict[str, dict[str, Any]]:
    """Per controller, the constant forces at which a 10 s run from 0.2 rad is not stable.

    ``runs``: ``trials -> stable?`` (`stable_runs`: one at a time or one batch);
    stable is `compute_metrics`'s (``|theta| <= 0.05`` rad over the last second).
    """
    base = dataclasses.replace(
        get_scenario("linear"),
        name="constant",
        duration=duration,
        initial_state=(0.0, _SCAN_THETA0, 0.0, 0.0),
    )
    scan = [
        (c, dataclasses.replace(base, force=ConstantForce(value=float(f))))
        for c in controllers
        for f in forces
    ]
    oks = runs(scan)
    out = {}
    for c in controllers:
        bad = [
            float(sc.force.value)
            for (name, sc), ok in zip(scan, oks, strict=True)
            if name == c and not ok
        ]
        out[c] = {
            "unstable": bad,
            "forces": [float(f) for f in forces],
            "unit": "N",
            "theta0": _SCAN_THETA0,
            "duration": duration,
        }
    return out


def run_envelopes(
    controllers: Sequence[str],
    make_plant: Callable[[], Any],
    iterations: int = 8,
    progress: Callable[[str], None] | None = None,
    design: Any = None,
    seeds: int = 0,
    chain: Any = None,
    constant_forces: Sequence[float] = CONSTANT_FORCES,
    duration: float | None = None,
) -> dict[str, dict[str, Any]]:
    """Envelopes of every controller, all their searches advanced in lockstep.

    ``duration``: every run's length (s); None: each search's own (10 s, 6 s, the runout
    preset's; the constant-force scan 10 s).

    ``chain``: the MuJoCo `ChainSettings` that ``make_plant`` builds; each round's runs
    then go through one batch (the same envelopes as one run at a time).
    ``constant_forces``: the forces of the constant-force scan (empty: none).
    """
    starts = [(0.1, None)]
    if seeds:
        rng = np.random.default_rng(seeds)
        starts = []
        for r in range(seeds):
            th0 = float(rng.uniform(0.05, 0.2)) * (1.0 if rng.random() < 0.5 else -1.0)
            starts.append((th0, r + 1))
    bounds = _force_bounds(make_plant())
    searches = [
        s
        for c in controllers
        for k, (th0, ns) in enumerate(starts)
        for s in _searches(c, iterations, th0, ns, k, duration, bounds)
    ]
    runs = stable_runs(make_plant, design, chain)
    found = _drive(searches, runs, progress)
    cells: dict[str, dict[str, list[dict[str, Any]]]] = {c: {} for c in controllers}
    for s, (value, note) in zip(searches, found, strict=True):
        cell = {"value": value, "unit": _UNITS[s.column], "note": note}
        cells[s.controller].setdefault(s.column, []).append(cell)
    if not seeds:
        out = {c: {col: v[0] for col, v in cols.items()} for c, cols in cells.items()}
    else:
        out = {
            c: {col: _aggregate(v, seeds) for col, v in cols.items()} for c, cols in cells.items()
        }
    if constant_forces:
        if progress:
            progress(f"constant forces: {len(constant_forces)} per controller")
        scan = constant_force_scan(controllers, runs, constant_forces, duration or _SCAN_T)
        for c in controllers:
            out[c]["constant"] = scan[c]
    return out


def plant_envelopes(
    controllers: Sequence[str],
    plant: str,
    settings: Any,
    iterations: int = 8,
    progress: Callable[[str], None] | None = None,
    design: DesignModel | None = None,
    seeds: int = 0,
    batch: bool = True,
    constant_forces: Sequence[float] = CONSTANT_FORCES,
    duration: float | None = None,
) -> tuple[str, dict[str, dict[str, Any]]]:
    """Envelopes on plant ``plant`` (a registry kind) with ``settings``; ``(title, results)``.

    The plant is built once first, so that bad settings fail before any run. With
    ``design`` the controllers are designed on that design model. On the MuJoCo
    plant each round of the searches runs batched unless ``batch`` is False.
    """
    from vaisdc_mj.sim.plants import make_plant

    first = make_plant(plant, settings)
    d = first.describe()
    title = f"{plant} plant" + (
        f", N = {d['chain']['segments']}, {d['tissue']}" if "chain" in d else ""
    )
    if design is not None:
        title += f", designed on the {design.kind} model"
    chain = settings if plant == "mujoco" and batch else None
    return title, run_envelopes(
        controllers,
        lambda: make_plant(plant, settings),
        iterations,
        progress,
        design,
        seeds,
        chain,
        constant_forces,
        duration,
    )


def check_envelopes(
    controllers: Sequence[str],
    plant: str,
    settings: Any,
    design: DesignModel | None = None,
    duration: float | None = None,
) -> None:
    """Refuse, before any write, what `plant_envelopes` would fail on.

    The duration (a whole number of periods, long enough for the delay search), and
    each controller on the plant for one dry control period (a design model or sensor
    the plant cannot serve).
    """
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.model.configtools import replace_checked
    from vaisdc_mj.sim.plants import make_plant
    from vaisdc_mj.studies.runs.experiment import dry_run

    if duration is not None:
        sc = replace_checked(Scenario(), "--duration", duration=duration)
        if sc.n_steps < BOUNDS["delay"][0]:
            raise ConfigError(
                f"--duration {duration:g}: the delay search reaches {BOUNDS['delay'][0]} "
                f"control periods ({BOUNDS['delay'][0] * sc.dt:g} s); give at least that"
            )
    first = make_plant(plant, settings)
    sc = get_scenario("runout")
    for name in controllers:
        dry_run(first, make_controller(name, design or first.design_model, sc.dt), sc)


def write_envelopes(out: Any, title: str, res: dict[str, Any], config: dict[str, Any]) -> str:
    """Write ``envelope.json`` and ``envelope.md`` (returned) into ``out``."""
    from vaisdc_mj.model.provenance import write_json, write_text

    write_json(out / "envelope.json", {"plant": title, "envelopes": res, "config": config})
    md = envelope_markdown(res, title)
    write_text(out / "envelope.md", md)
    return md
