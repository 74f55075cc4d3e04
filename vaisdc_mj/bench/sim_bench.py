"""Benchmark ``vaisdc-mj bench sim``.

Physics steps per second and closed-loop real-time factors on the MuJoCo plant, per
chain and tissue rung, against bare ``mj_step`` in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.provenance import environment
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate

#: The default physics (the MJCF's integrator and step) must run the closed loop at least 10x
#: faster than real time at N = 10; 200x is the stretch goal over any physics preset.
SIM_TARGETS = {"rtf_mpc_contact_n10_min": 200.0, "rtf_default_physics_n10_min": 10.0}

#: The closed loop's physics rate may fall at most this far below its own run's physics
#: replayed in one call, per row and controller (issue 38's goal: one physics call per
#: control period).
OVER_BARE_GOAL = 1.2


def _over_replay(rows: dict[str, Any]) -> dict[str, Any]:
    # Each row's closed loops against their own runs replayed, the worst of them, the goal.
    ratios = {
        f"{key}/{name}": loop["over_replay"]
        for key, r in rows.items()
        for name, loop in r["closed_loop"].items()
    }
    worst = max(ratios, key=ratios.get)
    return {
        "goal_max": OVER_BARE_GOAL,
        "best": min(ratios.values()),
        "worst": ratios[worst],
        "worst_row": worst,
        "met": ratios[worst] <= OVER_BARE_GOAL,
    }


#: The elastic rung's physics may cost at most this many times the fixed rung's per step.
ELASTIC_COST_GOAL = 1.5


def _elastic_over_fixed(rows: dict[str, Any]) -> dict[str, Any] | None:
    # The fixed rung's physics steps per second over the elastic rung's (N = 10): bare
    # mj_step and each closed loop, from the same run; the goal is at most 1.5.
    el, fx = rows.get("N10-elastic"), rows.get("N10-fixed")
    if el is None or fx is None:
        return None
    ratios = {"bare_mj_step": fx["bare_mj_step_per_s"] / el["bare_mj_step_per_s"]}
    for name, loop in el["closed_loop"].items():
        ratios[name] = fx["closed_loop"][name]["physics_steps_per_s"] / loop["physics_steps_per_s"]
    return {
        "ratios": ratios,
        "goal_max": ELASTIC_COST_GOAL,
        "met": all(r <= ELASTIC_COST_GOAL for r in ratios.values()),
    }


def _closed_loop(plant: Any, name: str, sc: Any, repeats: int, bare: list[float]) -> dict:
    """One controller's closed loop on ``plant``: its rate against the same physics alone.

    Each repeat runs the loop keeping its per-step inputs, then replays them from the same
    start in one rollout call (`chain.rollout_inputs`): the physics of that very run with
    no Python between the steps, the floor a closed loop's rate is held to.
    """
    from vaisdc_mj.sim.plants.chain import rollout_inputs

    m, d = plant.model, plant.data
    walls, ctrl_share, replays, same = [], [], [], True
    for _ in range(repeats):
        ctrl = make_controller(name, plant.design_model, sc.dt)
        inputs = plant.keep_inputs()
        t0 = time.perf_counter()
        tr = simulate(plant, ctrl, sc)
        wall = time.perf_counter() - t0
        plant.keep_inputs(False)
        end = d.qpos.copy()
        walls.append(wall)
        ctrl_share.append(float(np.sum(tr.step_time)) / wall)
        plant.reset(sc)
        start = plant.snapshot()
        steps = np.concatenate([c[0] for c in inputs])
        t0 = time.perf_counter()
        rollout_inputs(m, d, start, steps)
        replays.append(steps.shape[0] / (time.perf_counter() - t0))
        same = same and bool(np.array_equal(d.qpos, end))
    w = float(np.median(walls))
    steps_per_s = sc.n_steps * round(sc.dt / m.opt.timestep) / w
    replay = float(np.median(replays))
    return {
        "wall_s": w,
        "real_time_factor": sc.duration / w,
        "physics_steps_per_s": steps_per_s,
        # The closed loop's physics rate against bare mj_step in the same run (another
        # state: the reset's) and against its own run's physics replayed in one call.
        "over_bare_mj_step": float(np.median(bare)) / steps_per_s,
        "replay_steps_per_s": replay,
        "over_replay": replay / steps_per_s,
        "replay_identical": same,
        "controller_share": float(np.median(ctrl_share)),
        "completed": tr.completed,
        "termination": tr.termination,
    }


def bench_sim(
    *,
    segments: tuple[int, ...] = (1, 5, 10, 20),
    repeats: int = 3,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Physics steps per second and closed-loop real-time factors on the MuJoCo plant.

    Long: one row per chain and rung, each timing bare physics and both closed loops in the
    same run, so that every ratio is taken at one moment.
    """
    import mujoco

    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
    from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant

    say = progress or (lambda _m: None)
    sc = get_scenario("linear")
    rows: dict[str, Any] = {}
    cases = [(f"N{N}", N, {}) for N in segments]
    # The faster physics preset, for the target row (N = 10).
    cases.append(("N10-implicitfast-5ms", 10, {"integrator": "implicitfast", "timestep": 0.005}))
    cases.append(("N10-fixed", 10, {"tissue": "fixed"}))  # a row per tissue rung
    cases.append(("N10-elastic", 10, {"tissue": "elastic"}))
    for key, N, extra in cases:
        say(f"{key}")
        plant = MujocoPlant(ChainSettings(segments=N, **{"tissue": "axial", **extra}))
        m, d = plant.model, plant.data
        n_steps = 5000
        bare = []
        for _ in range(repeats):
            mujoco.mj_resetData(m, d)
            d.ctrl[plant.layout.press] = 1.0
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, nstep=n_steps)
            bare.append(n_steps / (time.perf_counter() - t0))
        loops = {name: _closed_loop(plant, name, sc, repeats, bare) for name in ("lqr", "mpc")}
        rows[key] = {
            "segments": N,
            "tissue": plant.settings.tissue,
            "timestep": float(m.opt.timestep),
            "integrator": mujoco.mjtIntegrator(m.opt.integrator).name,
            "bare_mj_step_per_s": float(np.median(bare)),
            "closed_loop": loops,
        }
    # The target is judged on completed runs only: a run that ended early (a MuJoCo
    # warning, a collapse) simulated less and would look faster than it is.
    judged = {
        k: r["closed_loop"]["mpc"]["real_time_factor"]
        for k, r in rows.items()
        if r["segments"] == 10 and r["tissue"] == "axial" and r["closed_loop"]["mpc"]["completed"]
    }
    rtf = max(judged.values(), default=None)
    best = None if rtf is None else next(k for k, v in judged.items() if v == rtf)
    default = rows.get("N10", {}).get("closed_loop", {})
    # The slower of LQR and MPC on the template's physics, completed runs only.
    rtf_default = (
        min(v["real_time_factor"] for v in default.values())
        if default and all(v["completed"] for v in default.values())
        else None
    )
    elastic = _elastic_over_fixed(rows)
    return {
        "benchmark": "sim",
        "scenario": "linear",
        "tissue": "axial (each row names its rung)",
        "elastic_over_fixed": elastic,
        "closed_loop_over_replay": _over_replay(rows),
        "results": rows,
        "targets": SIM_TARGETS,
        "judged_on": {"rtf_mpc_contact_n10_min": best, "rtf_default_physics_n10_min": "N10"},
        "not_judged": sorted(
            k
            for k, r in rows.items()
            if r["segments"] == 10
            and r["tissue"] == "axial"
            and not r["closed_loop"]["mpc"]["completed"]
        ),
        "met": {
            "rtf_mpc_contact_n10_min": None
            if rtf is None
            else rtf >= SIM_TARGETS["rtf_mpc_contact_n10_min"],
            "rtf_default_physics_n10_min": None
            if rtf_default is None
            else rtf_default >= SIM_TARGETS["rtf_default_physics_n10_min"],
        },
        "rtf_default_physics_n10": rtf_default,
        **environment(),
    }
