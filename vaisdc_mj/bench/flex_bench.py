"""Benchmark ``vaisdc-mj bench flex``.

A flex tissue block's error against contact mechanics, and its cost, per mesh.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.model.provenance import environment

#: The deformable block's goals (issue: a flex rung): Hertz within 10% and the physics
#: at least as fast as real time, at one mesh.
FLEX_TARGETS = {"hertz_error_max": 0.10, "real_time_factor_min": 1.0}


def bench_flex(
    *,
    finest: tuple[float, ...] = (0.004, 0.003, 0.002, 0.0015),
    forces: tuple[float, ...] = (0.05, 0.1, 0.15),
    repeats: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """A flex tissue block's error against contact mechanics, and its cost, per mesh.

    Per mesh (the finest edge at the contact point; the scene's growth away from it):
    the tip sphere's indentation at rest against Hertz at ``forces`` (small
    indentations: ``delta / R <= 0.1`` at the scene's E), the force error that
    indentation implies (``(delta / delta_Hertz)^(3/2) - 1``), degrees of freedom, ms per
    2 ms physics step and the real-time factor, with MuJoCo's warnings. Beside it: the
    block's material against ``E A / H`` under a flat frictionless press (``nu = 0``,
    where that is exact), the same indentation with a soft contact (MuJoCo's usual
    ``solref``), and the RK4 and Euler integrators, which flex elasticity in MuJoCo 4
    does not support implicitly.

    Long: one flex mesh per row, each built, pressed at three forces and timed; the checks
    against Hertz and the flat press read the same runs.
    """
    from dataclasses import asdict, replace

    from vaisdc_mj.sim.plants.flex_block import flat_press, flex_block, indentation

    say = progress or (lambda _m: None)
    block = flex_block()
    rows = []

    def row(label: str, probes, **extra: Any) -> dict[str, Any]:
        ratios = [p.ratio for p in probes]
        f_err = [abs(r**-1.5 - 1.0) if np.isfinite(r) and r > 0 else math.inf for r in ratios]
        ms = float(np.median([p.ms_per_step for p in probes]))
        return {
            "case": label,
            **extra,
            "dof": probes[0].dof,
            "delta_over_hertz": ratios,
            "force_error_max": max(f_err),
            "ms_per_step": ms,
            "real_time_factor": 2.0 / ms if ms > 0 else None,
            "warnings": sum(p.warnings for p in probes),
            "settled": all(p.settled for p in probes),
        }

    for fin in finest:
        b = replace(block, finest=fin)
        say(f"flex mesh, finest edge {fin * 1e3:g} mm")
        best = None
        for _ in range(repeats):
            r = row(f"finest {fin * 1e3:g} mm", indentation(b, forces), finest=fin)
            best = r if best is None or r["ms_per_step"] < best["ms_per_step"] else best
        rows.append(best)
    say("flex: soft contact, RK4, Euler")
    soft = replace(block, contact_solref=(0.002, 1.0))
    rows.append(
        row("soft contact (solref 0.002 1)", indentation(soft, forces), finest=block.finest)
    )
    for integ in ("RK4", "Euler"):
        rows.append(
            row(
                f"{integ}, 1 ms",
                indentation(block, forces, timestep=0.001, integrator=integ),
                finest=block.finest,
            )
        )
    material = {}
    for nu in (0.0, block.poisson):
        p = flat_press(replace(block, poisson=nu), 0.5)
        material[f"nu={nu:g}"] = {
            "stiffness_over_EA_H": 1.0 / p.ratio,
            "settled": p.settled,
            "warnings": p.warnings,
        }
    ok = [r for r in rows if r["case"].startswith("finest")]
    met = any(
        r["force_error_max"] <= FLEX_TARGETS["hertz_error_max"]
        and (r["real_time_factor"] or 0) >= FLEX_TARGETS["real_time_factor_min"]
        for r in ok
    )
    return {
        "benchmark": "flex",
        "block": asdict(block),
        "forces": list(forces),
        "results": {"meshes": rows, "flat_press": material},
        "targets": FLEX_TARGETS,
        "met": {"hertz_and_real_time_at_one_mesh": met},
        **environment(),
    }
