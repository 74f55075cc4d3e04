"""Evaluating a controller (or the random floor) as a policy on a suite task.

Each episode is recorded like a closed-loop run (`Trajectory`), so the
foundation's metrics apply per episode, next to the episode return.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.metrics import compute_metrics, timings
from vaisdc_mj.simulation import Trajectory

__all__ = ["evaluate", "run_episode", "split_task"]


def split_task(text: str) -> tuple[str, str]:
    """``"domain/task"`` to ``(domain, task)``."""
    from vaisdc_mj.errors import ConfigError

    parts = text.split("/")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"--task {text!r} is not DOMAIN/TASK, e.g. soft_tool/runout_force")
    return parts[0], parts[1]


def run_episode(env, policy) -> tuple[float, Trajectory]:
    """Run one episode of ``policy`` on ``env``; return its return and trajectory."""
    from vaisdc_mj.policies import observation_to_design

    policy.reset()
    ts = env.reset()
    dt = float(env.control_timestep())
    t, z, fm, u, rewards_, iters, status, fallback, solve = [], [], [], [], [], [], [], [], []
    zk, fk = observation_to_design(ts.observation)
    t.append(float(env.physics.data.time))
    z.append(zk)
    total = 0.0
    termination = "completed"
    step_time = []
    while not ts.last():
        t0 = time.perf_counter()
        action = policy(ts)
        step_time.append(time.perf_counter() - t0)
        info = policy.last_info
        fm.append(fk)
        u.append(policy.last_u)
        iters.append(info.iterations if info else 0)
        status.append(info.status if info else "")
        fallback.append(info.fallback if info else "")
        solve.append(info.solve_time if info else 0.0)
        ts = env.step(action)
        total += float(ts.reward or 0.0)
        rewards_.append(float(ts.reward or 0.0))
        zk, fk = observation_to_design(ts.observation)
        t.append(float(env.physics.data.time))
        z.append(zk)
    if ts.discount is not None and ts.discount == 0.0:
        termination = f"collapsed at t={t[-1]:.4g}"
    n = len(u)
    tr = Trajectory(
        t=np.array(t),
        z=np.array(z),
        f=np.array([*fm, fk]),
        f_measured=np.array(fm),
        u=np.array(u),
        iterations=np.array(iters, dtype=np.int64),
        status=np.array(status if n else [], dtype=str),
        fallback=np.array(fallback if n else [], dtype=str),
        solve_time=np.array(solve),
        step_time=np.array(step_time),
        termination=termination,
        controller=getattr(getattr(policy, "controller", None), "name", "random"),
        scenario={"theta_fail": float(np.pi / 2)},
        dt=dt,
    )
    return total, tr


def evaluate(
    domain: str,
    task: str,
    controller: str,
    *,
    episodes: int = 5,
    seed: int = 0,
    task_kwargs: dict[str, Any] | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate ``controller`` (a name from `controllers.CONTROLLERS`, or ``"random"``).

    Returns ``(results, timings)``: the deterministic record (returns, per-episode
    metrics) and the wall-clock timings kept apart.
    """
    from controllers import CONTROLLERS
    from vaisdc_mj import suite
    from vaisdc_mj.errors import check_choice
    from vaisdc_mj.policies import ControllerPolicy, RandomPolicy

    check_choice("controller", controller, ("random", *CONTROLLERS))
    kwargs = {"random": seed, **(task_kwargs or {})}
    env = suite.load(domain, task, task_kwargs=kwargs)
    if controller == "random":
        policy = RandomPolicy(seed=seed)
    else:
        policy = ControllerPolicy.for_env(controller, env)
    returns, per_episode, times = [], [], []
    for k in range(episodes):
        ret, tr = run_episode(env, policy)
        returns.append(ret)
        per_episode.append({"return": ret, "metrics": compute_metrics(tr)})
        times.append(timings(tr))
        if progress:
            progress(k + 1, ret)
    r = np.asarray(returns)
    results = {
        "task": f"{domain}/{task}",
        "controller": controller,
        "episodes": episodes,
        "seed": seed,
        "task_kwargs": {k: v for k, v in kwargs.items() if k != "random"},
        "return": {"mean": float(r.mean()), "std": float(r.std()), "min": float(r.min())},
        "per_episode": per_episode,
    }
    return results, {"per_episode": times}
