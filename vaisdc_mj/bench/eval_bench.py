"""Benchmark ``vaisdc-mj bench eval``.

Episodes per second, batched against one at a time and against the physics floor, in
interleaved rounds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.provenance import environment
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.simulation import simulate

EVAL_TARGETS = {
    "eval_1000_episodes_max_s": 60.0,
    "batch_over_single_rate_min": 1.8,
    "suite_3x200_episodes_max_s": 60.0,
    "batch_over_floor_max": 1.2,
}


def _physics_floor(plant: Any, scenarios: list) -> float:
    """Wall time of the physics alone for ``scenarios``: the same rows, steps and threads.

    A fresh ``mujoco.batch.Batch`` over every CPU, each row in its episode's initial
    state with the press at 1 N, stepped all its physics steps in one call: no
    controller, force profile, observer or recording. The batched evaluation's wall time
    over this is its cost above the engine's own.
    """
    import mujoco

    m, lay = plant.model, plant.layout
    b = mujoco.batch.Batch(m, len(scenarios), 0, persistent=True)
    rows = {name: b.bind(name) for name in ("qpos", "qvel", "ctrl")}
    for i, sc in enumerate(scenarios):
        plant.reset(sc)
        for name, arr in rows.items():
            arr[i] = getattr(plant.data, name)
    rows["ctrl"][:, lay.press] = -1.0 / lay.press_gear
    steps = round(scenarios[0].duration / plant.timestep)
    t0 = time.perf_counter()
    b.step(None, steps, 0)
    return time.perf_counter() - t0


def _eval_scenarios(n: int, seed: int, duration: float) -> list:
    from vaisdc_mj.sim.scenarios import RunoutForce, Scenario

    rng = np.random.default_rng(seed)
    return [
        Scenario(
            name=f"episode-{i}",
            force=RunoutForce.from_seed(int(rng.integers(2**31 - 1)), duration),
            initial_state=(0.0, float(rng.uniform(-0.15, 0.15)), 0.0, 0.0),
            duration=duration,
        )
        for i in range(n)
    ]


#: The suite benchmark's task: the short chain it has always timed (the tasks' default is
#: now N = 10), with the base named rather than left to the default.
_SUITE_BENCH = {"segments": 1, "base": "clamped"}


def _bench_suite_eval(episodes: int, say: Callable[[str], None]) -> dict[str, Any]:
    import json
    import os

    from vaisdc_mj.studies.runs.evaluate import evaluate_many

    names, workers = ("pid", "lqr", "mpc"), os.cpu_count() or 1
    few = max(1, episodes // 10)
    say(f"suite: {len(names)} x {few} episodes one at a time, {workers} workers")
    t0 = time.perf_counter()
    kw = dict(_SUITE_BENCH)
    one, _ = evaluate_many(
        "soft_tool",
        "runout_force",
        names,
        episodes=few,
        workers=workers,
        batch=False,
        task_kwargs=kw,
    )
    t_one = time.perf_counter() - t0
    say(f"suite: {len(names)} x {episodes} episodes batched, {workers} workers")
    t0 = time.perf_counter()
    many, _ = evaluate_many(
        "soft_tool", "runout_force", names, episodes=episodes, workers=workers, task_kwargs=kw
    )
    t_many = time.perf_counter() - t0
    same = all(
        json.dumps(one["controllers"][n]["per_episode"], sort_keys=True)
        == json.dumps(many["controllers"][n]["per_episode"][:few], sort_keys=True)
        for n in names
    )
    return {
        "task": f"soft_tool/runout_force (N = {kw['segments']}, {kw['base']} base, contact, 10 s)",
        "controllers": list(names),
        "workers": workers,
        "episodes_per_controller": episodes,
        "batched_wall_s": t_many,
        "batched_episodes_per_s": len(names) * episodes / t_many,
        "one_at_a_time_episodes_per_controller": few,
        "one_at_a_time_episodes_per_s": len(names) * few / t_one,
        "identical": bool(same),
        "return_iqm": {n: many["controllers"][n]["return"]["iqm"] for n in names},
    }


def bench_eval(
    *,
    repeats: int = 1,
    episodes: int = 1000,
    single_episodes: int = 40,
    suite_episodes: int = 200,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Episodes per second: batched against one at a time, in the same run.

    The N = 10 contact chain: ``episodes`` randomised 10 s runout episodes run batched
    (every CPU) and ``single_episodes`` of them one at a time, for the ratio of rates;
    LQR (the physics-bound case) and MPC. The episodes are split into ``repeats``
    rounds, each a one-at-a-time share and then its batched share back to back, so
    that the machine's drift affects both sides of each round's ratio alike; the
    ratio reported is the median over the rounds. The suite task: `evaluate` of PID,
    LQR and MPC on ``soft_tool/runout_force`` with ``suite_episodes`` each, batched on
    a pool of every CPU, against a tenth of them one at a time through the
    dm_control environment on the same pool (the issue's evaluation command). Each
    round's batch is also timed against its physics floor (`_physics_floor`).

    Long: batched and one-at-a-time evaluation interleaved round by round against their
    floor; the rounds must stay in one loop for the ratios to be fair.
    """
    import os

    from vaisdc_mj.sim.batch import simulate_batch
    from vaisdc_mj.sim.plants import make_plant, plant_settings

    say = progress or (lambda _m: None)
    settings = plant_settings("mujoco", {"segments": 10})
    plant = make_plant("mujoco", settings)
    scs = _eval_scenarios(episodes, 0, 10.0)
    rounds = max(1, min(repeats, single_episodes, episodes))
    cut_b = np.linspace(0, episodes, rounds + 1).round().astype(int)
    cut_s = np.linspace(0, single_episodes, rounds + 1).round().astype(int)
    results: dict[str, Any] = {}
    for name in ("lqr", "mpc"):
        t_single = t_batch = t_floor = 0.0
        n_single, same, stable, ratios_r, floor_r = 0, True, [], [], []
        for r in range(rounds):
            part = scs[cut_b[r] : cut_b[r + 1]]
            ns = min(int(cut_s[r + 1] - cut_s[r]), len(part))
            say(f"{name}, round {r + 1}/{rounds}: {ns} episodes one at a time, {len(part)} batched")
            t0 = time.perf_counter()
            single = [
                simulate(plant, make_controller(name, plant.design_model, 0.02), sc)
                for sc in part[:ns]
            ]
            ts = time.perf_counter() - t0
            t0 = time.perf_counter()
            ctrls = [make_controller(name, plant.design_model, 0.02) for _ in part]
            batch = simulate_batch(settings, ctrls, part)
            tb = time.perf_counter() - t0
            t_single, t_batch, n_single = t_single + ts, t_batch + tb, n_single + ns
            ratios_r.append((len(part) / tb) / (ns / ts))
            tf = _physics_floor(plant, part)
            t_floor += tf
            floor_r.append(tb / tf)
            same = same and all(
                np.array_equal(a.z, b.z) and np.array_equal(a.u, b.u)
                for a, b in zip(single, batch, strict=False)
            )
            stable += [compute_metrics(tr)["stable"] for tr in batch]
        results[name] = {
            "single_episodes_per_s": n_single / t_single,
            "batch_episodes_per_s": episodes / t_batch,
            "batch_wall_s": t_batch,
            "episodes": episodes,
            "rounds": rounds,
            "round_ratios": ratios_r,
            "physics_floor_s": t_floor,
            "round_batch_over_floor": floor_r,
            "identical_to_single": bool(same),
            "stable_fraction": float(np.mean(stable)),
        }
    ratios = {
        f"{n}_batch_over_single": float(np.median(r["round_ratios"])) for n, r in results.items()
    }
    for n, r in list(results.items()):
        ratios[f"{n}_batch_over_physics_floor"] = float(np.median(r["round_batch_over_floor"]))
    suite = _bench_suite_eval(suite_episodes, say)
    ratios["suite_batched_over_one_at_a_time"] = (
        suite["batched_episodes_per_s"] / suite["one_at_a_time_episodes_per_s"]
    )
    met = {
        "eval_1000_episodes_max_s": results["lqr"]["batch_wall_s"] * 1000 / episodes
        <= EVAL_TARGETS["eval_1000_episodes_max_s"],
        # The 1.8x is the N = 10 chain's, with LQR and with MPC (not the suite's).
        "batch_over_single_rate_min": min(
            ratios["lqr_batch_over_single"], ratios["mpc_batch_over_single"]
        )
        >= EVAL_TARGETS["batch_over_single_rate_min"],
        "identical": all(r["identical_to_single"] for r in results.values()) and suite["identical"],
        # In every round, not only the median: the LQR's (the physics-bound case) and the
        # MPC's (whose QPs, one per episode, may cost more than the physics).
        "batch_over_floor_max": max(results["lqr"]["round_batch_over_floor"])
        <= EVAL_TARGETS["batch_over_floor_max"],
        "mpc_batch_over_floor_max": max(results["mpc"]["round_batch_over_floor"])
        <= EVAL_TARGETS["batch_over_floor_max"],
        "suite_3x200_episodes_max_s": suite["batched_wall_s"] * 600 / (3 * suite_episodes)
        <= EVAL_TARGETS["suite_3x200_episodes_max_s"],
    }
    results["suite"] = suite
    return {
        "benchmark": "eval",
        "results": results,
        "ratios": ratios,
        "targets": EVAL_TARGETS,
        "met": met,
        "setup": {
            "plant": "mujoco N = 10, contact, the MJCF's integrator and step",
            "cpus": os.cpu_count(),
            "duration_s": 10.0,
        },
        **environment(),
    }
