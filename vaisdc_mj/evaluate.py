"""Evaluating a controller (or the random floor) on a suite task.

Each episode runs through the one closed loop (`simulate`) on a `SuitePlant`,
so it is recorded like any closed-loop run (`Trajectory`): the prescribed and
the measured force apart, the applied input, the task's reward per step. The
foundation's metrics apply per episode, next to the episode return.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import ControlInfo, Controller, Observation
from vaisdc_mj.errors import ConfigError, check_choice
from vaisdc_mj.metrics import compute_metrics, timings
from vaisdc_mj.simulation import Trajectory, simulate
from vaisdc_mj.stats import summary

__all__ = [
    "evaluate",
    "evaluate_many",
    "performance_profile_figure",
    "run_episode",
    "split_task",
    "RandomController",
]


def split_task(text: str) -> tuple[str, str]:
    """``"domain/task"`` to ``(domain, task)``."""
    parts = text.split("/")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"--task {text!r} is not DOMAIN/TASK, e.g. soft_tool/runout_force")
    return parts[0], parts[1]


class RandomController(Controller):
    """Uniform random base force over the actuator's range, seeded: the floor.

    Args:
        u_range: The actuator's force range ``(lo, hi)`` (N).
        seed: Seed of the generator (restarted by `reset`).
    """

    name = "random"

    def __init__(self, u_range: tuple[float, float], seed: int = 0) -> None:
        self.lo, self.hi = (float(v) for v in u_range)
        if not (np.isfinite(self.lo) and np.isfinite(self.hi)):
            raise ConfigError("the random policy needs a plant with a finite input range")
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the generator."""
        self._rng = np.random.default_rng(self.seed)

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """A uniform draw in the input range."""
        return float(self._rng.uniform(self.lo, self.hi)), ControlInfo(status="random")


def run_episode(
    plant: Any, controller: Controller, name: str = "episode"
) -> tuple[float, Trajectory]:
    """Run one episode of ``controller`` on a `SuitePlant`; return its return and trajectory."""
    tr = simulate(plant, controller, plant.begin_episode(name))
    total = float(np.sum(tr.reward)) if tr.reward is not None else 0.0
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
    design_file: str | Path | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate ``controller`` (a name from `controllers.CONTROLLERS`, or ``"random"``).

    ``design_file``: a design-model file the controller is designed on (default: the
    paper model with the task's design values).

    Returns ``(results, timings)``: the deterministic record (returns, per-episode
    metrics) and the wall-clock timings kept apart.
    """
    from controllers import CONTROLLERS, make_controller
    from vaisdc_mj.suite.plant import SuitePlant

    check_choice("controller", controller, ("random", *CONTROLLERS))
    kwargs = {"random": seed, **(task_kwargs or {})}
    plant = SuitePlant.load(domain, task, kwargs)
    env = plant.env
    if controller == "random":
        ctrl: Controller = RandomController(plant.input_limits, seed=seed)
    else:
        from vaisdc_mj.design import load_design_model

        design = plant.design_params if design_file is None else load_design_model(design_file)
        ctrl = make_controller(controller, design, float(env.control_timestep()))
    returns, per_episode, times = [], [], []
    for k in range(episodes):
        ret, tr = run_episode(plant, ctrl, f"{domain}/{task} episode {k}")
        returns.append(ret)
        per_episode.append({"return": ret, "metrics": compute_metrics(tr)})
        times.append(timings(tr))
        if progress:
            progress(k + 1, ret)
    results = {
        "task": f"{domain}/{task}",
        "controller": controller,
        "episodes": episodes,
        "seed": seed,
        "task_kwargs": {k: v for k, v in kwargs.items() if k != "random"},
        "design_file": None if design_file is None else str(design_file),
        # Mean, median and IQM with 95% bootstrap intervals (vaisdc_mj.stats).
        "return": summary(returns, seed=seed),
        "per_episode": per_episode,
    }
    return results, {"per_episode": times}


def evaluate_many(
    domain: str,
    task: str,
    controllers: Sequence[str],
    *,
    episodes: int = 100,
    seed: int = 0,
    task_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str, int, float], None] | None = None,
    design_file: str | Path | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate several controllers on the same episodes (the same task seed).

    Returns ``(results, timings)``: per controller its `evaluate` record, and for each
    ordered pair the probability of improvement ``P(return_a > return_b)``.
    """
    from vaisdc_mj.stats import probability_of_improvement

    per: dict[str, Any] = {}
    times: dict[str, Any] = {}
    for name in controllers:
        cb = (lambda k, r, name=name: progress(name, k, r)) if progress else None
        dm = None if name == "random" else design_file
        kw = {"task_kwargs": task_kwargs, "progress": cb, "design_file": dm}
        per[name], times[name] = evaluate(domain, task, name, episodes=episodes, seed=seed, **kw)
    rets = {n: [e["return"] for e in r["per_episode"]] for n, r in per.items()}
    poi = {f"{a} > {b}": probability_of_improvement(rets[a], rets[b], seed=seed)
           for a in controllers for b in controllers if a != b}  # fmt: skip
    results = {"task": f"{domain}/{task}", "episodes": episodes, "seed": seed,
               "controllers": per, "probability_of_improvement": poi}  # fmt: skip
    return results, times


def performance_profile_figure(results: dict[str, Any], path: Path) -> Path:
    """Fraction of episodes whose return exceeds each threshold, per controller (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vaisdc_mj.stats import performance_profile

    rets = {n: [e["return"] for e in r["per_episode"]] for n, r in results["controllers"].items()}
    hi = max(max(v) for v in rets.values())
    taus = np.linspace(0.0, hi, 200)
    prof = performance_profile(rets, taus)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for name, frac in prof.items():
        ax.plot(taus, frac, label=name)
    title = f"Performance profile: {results['task']}, {results['episodes']} episodes"
    ax.set(
        xlabel="episode return tau", ylabel="fraction of episodes with return > tau", title=title
    )
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path
