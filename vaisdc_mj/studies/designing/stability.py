"""The closed loop's stability over a scenario's force range, on the plant's linearisation.

A run of the sweep engine whose config holds ``stability = [lo, hi]`` gets this record in
its metrics, computed in the process that ran it: there the controller's gain tables
(`controllers.riccati`) are already built, where the gap study's main process had built
every one of them again (17 of its 30 s of serial work in the main job's gap stage).
"""

from __future__ import annotations

import functools
from typing import Any

__all__ = ["STABILITY_GRID", "chain", "closed_loop_stability", "prepare"]

#: Forces of the stability grid over a scenario's range (plus the buckling load in it).
STABILITY_GRID = 200


@functools.lru_cache(maxsize=16)
def chain(settings: Any):
    """The compiled chain of MuJoCo plant ``settings`` (one per variant and process)."""
    # (compiling the MJCF costs about 4x one linearisation)
    from vaisdc_mj.sim.plants import make_plant

    return make_plant("mujoco", settings)


@functools.lru_cache(maxsize=4096)
def _linearized(settings: Any, f: float):
    # The same variant's linearisation serves every controller and design row of it (the
    # continuous model's hold: a 200-force grid per variant costs seconds, not minutes).
    from vaisdc_mj.studies.designing.linearize import linearize_plant

    return linearize_plant(chain(settings), f, stepped=False)


@functools.lru_cache(maxsize=64)
def _family(settings: Any, lo: float, hi: float) -> Any:
    # The variant's linearisation over the grid as a line in f where it is one (the axial
    # rung: `affine_family`, four linearisations instead of a grid's 200), else None.
    from vaisdc_mj.studies.designing.linearize import affine_family

    return affine_family(chain(settings), lo, hi)


@functools.lru_cache(maxsize=64)
def _grid(settings: Any, lo: float, hi: float) -> tuple[float, ...]:
    # Per variant and range (its bisection for the buckling load serves every row of it).
    from vaisdc_mj.studies.designing.linearize import force_grid

    return tuple(force_grid(chain(settings), lo, hi, STABILITY_GRID)[0])


def prepare(settings: Any, lo: float, hi: float) -> None:
    """Build the grid of ``settings``' chain over ``[lo, hi]`` and its linearisations now.

    A process that then forks its workers (the sweep's local pool) hands them over, so
    that no worker bisects for the buckling load or linearises the same grid again.
    """
    forces = _grid(settings, lo, hi)
    if _family(settings, min(forces), max(forces)) is None:
        for f in forces:
            _linearized(settings, float(f))


def _span(forces: list[float]) -> dict[str, Any]:
    return {"count": len(forces), "lo": min(forces, default=None), "hi": max(forces, default=None)}


def closed_loop_stability(compare: Any, lo: float, hi: float) -> dict[str, Any]:
    """The closed loop of ``compare``'s controller on its MuJoCo plant linearised over ``[lo, hi]``.

    `STABILITY_GRID` forces evenly over ``[lo, hi]`` plus the plant's buckling load
    when it lies there (bisection), so a band of instability narrower than the grid's
    spacing around that load is not stepped over.

    Args:
        compare: A `CompareConfig` of one controller on the MuJoCo plant.
        lo: The scenario's smallest force (N).
        hi: Its largest (N).

    Returns:
        The largest closed-loop eigenvalue magnitude; the forces where the loop is
        unstable and where it is marginal (`vaisdc_mj.studies.designing.linearize.loop_status`:
        a radius of 1 at a mode no input reaches), each as a range and count; the
        loop's ``stability`` over the grid (the worst of its forces' statuses); and the
        grid. The radius and status are None for a controller whose law has memory (PID).
    """
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.studies.designing.linearize import controller_gain, loop_status

    settings = compare.plant_settings
    name = compare.controllers[0]  # (designed as the run designs it: its design model)
    dm = compare.design_for(name, chain(settings))
    ctrl = make_controller(name, dm, compare.scenario.dt, compare.override(name))
    forces = _grid(settings, lo, hi)
    line = _family(settings, min(forces), max(forces))
    radius: list[float] | None = []
    found: dict[str, list[float]] = {"stable": [], "marginal": [], "unstable": []}
    for f in forces:
        K = controller_gain(ctrl, float(f))
        if K is None:
            radius = None
            break
        lin = line(float(f)) if line is not None else _linearized(settings, float(f))
        r, status = loop_status(lin, K)
        radius.append(r)
        found[status].append(float(f))
    worst = None
    if radius is not None:
        worst = "unstable" if found["unstable"] else "marginal" if found["marginal"] else "stable"
    return {
        "closed_loop_spectral_radius": None if radius is None else max(radius),
        "stability": worst,
        "unstable_forces": _span(found["unstable"]),
        "marginal_forces": _span(found["marginal"]),
        "stability_grid": {"lo": lo, "hi": hi, "forces": len(forces)},
    }
