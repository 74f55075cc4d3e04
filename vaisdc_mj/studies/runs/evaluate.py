"""Evaluating a controller (or the random floor) on a suite task.

Each episode runs through the one closed loop (`simulate`) on a `SuitePlant`,
so it is recorded like any closed-loop run (`Trajectory`): the prescribed and
the measured force apart, the applied input, the task's reward per step. The
foundation's metrics apply per episode, next to the episode return.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.controllers.base import ControlInfo, Controller, Observation
from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.sim.metrics import compute_metrics, timings
from vaisdc_mj.sim.simulation import Trajectory, simulate
from vaisdc_mj.sim.stats import summary
from vaisdc_mj.studies.runs.fanout import fan_out

__all__ = [
    "check_controllers",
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
    from vaisdc_mj.sim.suite.plant import record_parameters

    record_parameters(tr, getattr(plant.env.task, "parameters", {}))  # (randomised tasks)
    return episode_return(tr), tr


def episode_return(tr: Trajectory) -> float:
    """The sum of the task's rewards over the episode (0 for an episode with no step)."""
    return float(np.sum(tr.reward)) if tr.reward is not None else 0.0


def episode_seed(seed: int, k: int) -> int:
    """The task seed of episode ``k`` of an evaluation seeded ``seed``.

    Each episode has its own, so that any subset of the episodes, on any worker,
    draws what it would draw in a serial run.
    """
    return int(np.random.default_rng([seed, k]).integers(2**31 - 1))


_PLANTS: dict[str, Any] = {}


def _plant(job: dict[str, Any]) -> Any:
    """The job's task as a `SuitePlant`, loaded once per process (each episode resets it)."""
    from vaisdc_mj.sim.suite.plant import SuitePlant

    key = json.dumps([job["domain"], job["task"], job["task_kwargs"], job["seed"]], sort_keys=True)
    if key not in _PLANTS:
        kwargs = {**job["task_kwargs"], "random": job["seed"]}
        _PLANTS[key] = SuitePlant.load(job["domain"], job["task"], kwargs)
    return _PLANTS[key]


def check_controllers(
    domain: str,
    task: str,
    controllers: Sequence[str],
    *,
    task_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
    design: DesignModel | None = None,
) -> None:
    """Build each controller once on the task's design model (or ``design``).

    A design model a controller cannot take is its one-line `ConfigError`, raised
    before a command writes anything.
    """
    from vaisdc_mj.controllers import make_controller

    job = {"domain": domain, "task": task, "task_kwargs": dict(task_kwargs or {}), "seed": seed}
    plant = _plant(job)
    dt = float(plant.env.control_timestep())
    for name in controllers:
        if name != "random":
            make_controller(name, design or plant.design_model, dt)


def _run_episodes(job: dict[str, Any]) -> tuple[str, list[tuple[int, float, dict, dict]]]:
    """Episodes ``job['ks']`` of one controller (a worker's share); picklable for pools."""
    from vaisdc_mj.controllers import make_controller

    domain, task, controller = job["domain"], job["task"], job["controller"]
    plant = _plant(job)
    env = plant.env
    design = job["design"] or plant.design_model
    dt = float(env.control_timestep())

    def make_one(k: int) -> Controller:
        if controller == "random":
            return RandomController(plant.input_limits, seed=episode_seed(job["seed"] + 1, k))
        return make_controller(controller, design, dt)

    ks = job["ks"]
    names = [f"{domain}/{task} episode {k}" for k in ks]
    seeds = [episode_seed(job["seed"], k) for k in ks]
    if job.get("batch", True):
        from vaisdc_mj.sim.suite.task_batch import run_batch

        ctrls = [make_one(k) for k in ks]
        trs = run_batch(plant, ctrls, seeds, names, nthread=job.get("nthread", 1))
    else:  # one at a time, through the dm_control environment
        trs = []
        for k, s, name in zip(ks, seeds, names, strict=True):
            env.task.random.seed(s)
            trs.append(run_episode(plant, make_one(k), name)[1])
    return controller, [
        (k, episode_return(tr), compute_metrics(tr), timings(tr), tr.plant.get("parameters"))
        for k, tr in zip(ks, trs, strict=True)
    ]


def evaluate(
    domain: str,
    task: str,
    controller: str,
    *,
    episodes: int = 100,
    seed: int = 0,
    task_kwargs: dict[str, Any] | None = None,
    progress: Callable[[int, float], None] | None = None,
    design: DesignModel | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    batch: bool = True,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate ``controller`` (a name from `controllers.CONTROLLERS`, or ``"random"``).

    Episode ``k`` runs on task seed `episode_seed` ``(seed, k)``, so the results do not
    depend on how the episodes are split: serially, over ``workers`` local processes,
    or on the Dask ``scheduler`` (the sweep engine's two back ends). Each share runs
    batched (`vaisdc_mj.sim.suite.task_batch.run_batch`: its episodes stepped together through
    ``mujoco.batch``) unless ``batch`` is False (one at a time through the dm_control
    environment; the same results bit for bit). ``design``: the design model the
    controller is designed on (default: the paper model with the task's design values;
    the record names its file).

    Returns ``(results, timings)``: the deterministic record (returns with their
    statistics, per-episode metrics) and the wall-clock timings kept apart.
    """
    cb = (lambda _name, k, r: progress(k, r)) if progress else None
    per, times = _evaluate_all(
        domain,
        task,
        [controller],
        episodes=episodes,
        seed=seed,
        task_kwargs=task_kwargs,
        progress=cb,
        design=design,
        workers=workers,
        scheduler=scheduler,
        batch=batch,
    )
    return per[controller], times[controller]


def _evaluate_all(
    domain: str,
    task: str,
    controllers: Sequence[str],
    *,
    episodes: int,
    seed: int,
    task_kwargs: dict[str, Any] | None,
    progress: Callable[[str, int, float], None] | None,
    design: DesignModel | None,
    workers: int,
    scheduler: str | None,
    batch: bool,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every controller's record and timings; their episodes share one pool.

    Long: every controller's episodes share one pool; their records are built as they come
    back.
    """
    from vaisdc_mj.controllers import CONTROLLERS
    from vaisdc_mj.sim import suite

    for name in controllers:
        check_choice("controller", name, ("random", *CONTROLLERS))
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    kwargs = dict(task_kwargs or {})
    suite.load(domain, task, task_kwargs={**kwargs, "random": seed})  # checked once, here
    if scheduler is not None:
        from vaisdc_mj.studies.runs.fanout import check_scheduler

        check_scheduler(scheduler)
    chunks = max(1, min(episodes, 2 * max(workers, 1) if scheduler is None else 4 * 8))
    parts = [[int(k) for k in part] for part in np.array_split(np.arange(episodes), chunks)]
    dfile = None if design is None else design.source
    jobs = [
        {
            "domain": domain,
            "task": task,
            "controller": name,
            "seed": seed,
            "task_kwargs": kwargs,
            "design": None if name == "random" else design,
            "ks": part,
            "batch": batch,
            # A single process lets the batch use every CPU; a pool's worker one each.
            "nthread": 0 if workers <= 1 and scheduler is None else 1,
        }
        for name in controllers
        for part in parts
        if part
    ]
    done: dict[str, dict[int, tuple[float, dict, dict]]] = {name: {} for name in controllers}
    # The task loaded (imports, compiled observer) before a pool forks: workers inherit it.
    warm = (lambda: _plant(jobs[0])) if jobs else None
    for _, (name, rows) in fan_out(
        _run_episodes, jobs, workers=workers, scheduler=scheduler, before_fork=warm
    ):
        for k, ret, metrics, times, params in rows:
            done[name][k] = (ret, metrics, times, params)
            if progress:
                progress(name, len(done[name]), ret)
    per, timing = {}, {}
    for name in controllers:
        ep = [done[name][k] for k in range(episodes)]
        per[name] = {
            "task": f"{domain}/{task}",
            "controller": name,
            "episodes": episodes,
            "seed": seed,
            "task_kwargs": kwargs,
            "design_file": None if name == "random" else dfile,
            # Mean, median and IQM with 95% bootstrap intervals (vaisdc_mj.sim.stats).
            "return": summary([e[0] for e in ep], seed=seed),
            # The IAE of theta over each episode's completed part (an episode the task
            # ended early, by collapse or lost contact, is counted in "ended_early").
            "iae": summary([e[1]["iae"] for e in ep], seed=seed),
            "ended_early": sum(not e[1]["completed"] for e in ep),
            "per_episode": [
                {"return": e[0], "metrics": e[1], **({"parameters": e[3]} if e[3] else {})}
                for e in ep
            ],
        }
        timing[name] = {"per_episode": [e[2] for e in ep]}
    return per, timing


def episode_rows(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per controller and episode of an `evaluate_many` record (CSV, Parquet).

    Example:
        >>> rec = {"seed": 0, "controllers": {"lqr": {"per_episode": [
        ...     {"return": 9.5, "metrics": {"iae": 0.1}}]}}}
        >>> episode_rows(rec)[0]["task_seed"] == episode_seed(0, 0)
        True
    """
    rows = []
    for name, rec in results["controllers"].items():
        for k, ep in enumerate(rec["per_episode"]):
            rows.append(
                {
                    "controller": name,
                    "episode": k,
                    "task_seed": episode_seed(results["seed"], k),
                    **ep,
                }
            )
    return rows


def _register_own(controllers: Sequence[str] | Mapping[str, Any]) -> tuple[str, ...]:
    # Names, registering the factories among them (the same factory twice is one entry).
    from vaisdc_mj.controllers import CONTROLLERS, register_controller

    if not isinstance(controllers, Mapping):
        return tuple(controllers)
    for name, value in controllers.items():
        if isinstance(value, str):
            if value != name:
                raise ConfigError(f"controllers[{name!r}]={value!r}; a name maps to itself")
            continue
        if name in CONTROLLERS and getattr(CONTROLLERS[name], "factory", None) is value:
            continue
        register_controller(name, value)
    return tuple(controllers)


def evaluate_many(
    domain: str,
    task: str,
    controllers: Sequence[str] | Mapping[str, Any],
    *,
    episodes: int = 100,
    seed: int = 0,
    task_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str, int, float], None] | None = None,
    design: DesignModel | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    batch: bool = True,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate several controllers on the same episodes (the same episode seeds).

    All their episodes share one pool (or scheduler). Returns ``(results, timings)``:
    per controller its `evaluate` record, and for each ordered pair the probability
    of improvement ``P(return_a > return_b)``.

    ``controllers``: registered names, or a mapping of names to a user's own controllers
    (``{"mine": factory}`` with ``factory(model, dt)`` returning one, or a
    `ControllerEntry`; a value that is a registered name's string keeps that name). A
    factory is registered for this process under its name (a local pool's forked
    workers inherit it; a Dask cluster's workers need it installed as a plug-in).

    Long: the options' checks, the shared episodes and the record, in one place a command
    calls.

    Example:
        >>> from vaisdc_mj.controllers import make_controller
        >>> res, _ = evaluate_many("soft_tool", "runout_force",
        ...     {"mine": lambda model, dt: make_controller("lqr", model, dt)},
        ...     episodes=1, task_kwargs={"segments": 1, "time_limit": 0.2})
        >>> sorted(res["controllers"])
        ['mine']
    """
    from vaisdc_mj.sim.stats import probability_of_improvement

    controllers = _register_own(controllers)

    per, times = _evaluate_all(
        domain,
        task,
        controllers,
        episodes=episodes,
        seed=seed,
        task_kwargs=task_kwargs,
        progress=progress,
        design=design,
        workers=workers,
        scheduler=scheduler,
        batch=batch,
    )
    rets = {n: [e["return"] for e in r["per_episode"]] for n, r in per.items()}
    poi = {
        f"{a} > {b}": probability_of_improvement(rets[a], rets[b], seed=seed)
        for a in controllers
        for b in controllers
        if a != b
    }
    results = {
        "task": f"{domain}/{task}",
        "episodes": episodes,
        "seed": seed,
        "controllers": per,
        "probability_of_improvement": poi,
    }
    return results, times


def performance_profile_figure(results: dict[str, Any], path: Path) -> Path:
    """Fraction of episodes whose return exceeds each threshold, per controller (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vaisdc_mj.sim.stats import performance_profile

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


@dataclass(frozen=True)
class EvaluationRequest:
    """One ``evaluate`` run, decoded at the command line's edge and checked once.

    Attributes:
        task: ``"domain/task"``.
        controllers: Registered names (``"random"`` too).
        episodes: Episodes per controller, the same task seeds for each.
        seed: Seed of the episodes' draws (episode ``k`` runs on `episode_seed`).
        task_kwargs: The task factory's arguments (``segments``, ``time_limit``,
            ``randomize``, ``chain``, ...).
        design: The design model every controller is designed on (None: the task's).
        workers: Local processes.
        scheduler: A Dask scheduler's address, or None.
        batch: Episodes stepped together through ``mujoco.batch`` (the same results).
    """

    task: str
    controllers: tuple[str, ...]
    episodes: int = 100
    seed: int = 0
    task_kwargs: dict[str, Any] = field(default_factory=dict)
    design: DesignModel | None = None
    workers: int = 1
    scheduler: str | None = None
    batch: bool = True

    def check(self) -> None:
        """Refuse, in one line and before any write, what the run would fail on."""
        from vaisdc_mj.controllers import CONTROLLERS
        from vaisdc_mj.sim import suite
        from vaisdc_mj.sim.scenarios import control_periods

        domain, task = split_task(self.task)
        for n in self.controllers:
            check_choice("controller", n, ("random", *CONTROLLERS))
        env = suite.load(domain, task, task_kwargs={**self.task_kwargs, "random": self.seed})
        limit = self.task_kwargs.get("time_limit")
        if limit is not None:  # (the scenario's own check, before any write)
            control_periods(limit, env.control_timestep(), "--time-limit", "the control period")
        if self.scheduler is not None:
            from vaisdc_mj.studies.runs.fanout import check_scheduler

            check_scheduler(self.scheduler)
        check_controllers(
            domain,
            task,
            self.controllers,
            task_kwargs=self.task_kwargs,
            seed=self.seed,
            design=self.design,
        )

    def chain(self) -> Any:
        """The `ChainSettings` the task builds (for provenance's chain record)."""
        from vaisdc_mj.sim.plants import ChainSettings

        kw = self.task_kwargs
        own = {k: kw[k] for k in ("segments", "tissue", "base", "model") if k in kw}
        return ChainSettings(**own, **kw.get("chain", {}))

    def config(self) -> dict[str, Any]:
        """What provenance records of the request."""
        return {
            "task": self.task,
            "controllers": list(self.controllers),
            "episodes": self.episodes,
            "task_kwargs": self.task_kwargs,
        }


#: What `run_evaluation` writes (an earlier run's are removed first).
EVALUATION_FILES = (
    "evaluation.json",
    "timings.json",
    "performance_profile.png",
    "episodes.csv",
    "episodes.parquet",
)


def run_evaluation(
    req: EvaluationRequest,
    out: Path,
    progress: Callable[[str, int, float], None] | None = None,
) -> dict[str, Any]:
    """Run ``req`` and write its record, timings, per-episode table and profile into ``out``.

    Returns the record (`evaluate_many`'s, with the environment).
    """
    from vaisdc_mj.model.provenance import environment, write_json, write_table

    domain, task = split_task(req.task)
    res, times = evaluate_many(
        domain,
        task,
        req.controllers,
        episodes=req.episodes,
        seed=req.seed,
        task_kwargs=req.task_kwargs,
        progress=progress,
        design=req.design,
        workers=req.workers,
        scheduler=req.scheduler,
        batch=req.batch,
    )
    res.update(environment())
    write_json(out / "evaluation.json", res)
    write_json(out / "timings.json", times)
    write_table(out / "episodes", episode_rows(res))
    performance_profile_figure(res, out / "performance_profile.png")
    return res


def evaluation_summary(res: Mapping[str, Any]) -> str:
    """The lines ``evaluate`` prints: each controller's returns and IAE, the P(a > b)."""
    from vaisdc_mj.sim.stats import iqm_text

    lines = []
    for name, r in res["controllers"].items():
        st = r["return"]
        ret = f"return IQM {iqm_text(st, '.2f')}, mean {st['mean']:.2f}, median "
        ret += f"{st['median']:.2f}, min {st['min']:.2f}"
        ended = f"{r['ended_early']} of {st['n']} episodes ended early"
        lines.append(f"{res['task']} {name}: {ret}; IAE IQM {iqm_text(r['iae'])}; {ended}")
    for pair, v in res["probability_of_improvement"].items():
        ci = v["ci95"]
        tail = "" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]"
        lines.append(f"P({pair}) = {v['value']:.3f}{tail}")
    return "\n".join(lines)
