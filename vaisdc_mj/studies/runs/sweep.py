"""Sweeps: a grid or seeded random sample over any config field, resumable, local or on Dask.

A sweep file (TOML) has ``[sweep]`` (``mode = "grid"`` or ``"random"``, ``samples``,
``seed``), ``[base]`` (a run's config: ``controller``, ``seed``, ``gap`` and the
``model``/``scenario``/``plant``/``controllers`` tables of ``compare``) and
``[grid]`` (field path -> list of values) or ``[random]`` (field path ->
``[lo, hi]`` for a uniform draw or a list to choose from). Field paths are
dotted: ``plant.segments``, ``scenario.force.a``, ``controllers.mpc.horizon``.

Every run is one controller on one plant variant and scenario; with ``gap``
(the default for MuJoCo runs) it also runs the paper plant with the same
scenario and seed and records the gap. Each run's config, metrics and status
go into SQLite keyed by the hash of its config, written as each run finishes,
so an interrupted sweep resumes without repeating or losing runs; a failed run
is recorded with its error. The same code path runs on a local process pool or
on a Dask cluster (``--scheduler ADDRESS``).
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import sqlite3
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.provenance import check_environment, config_hash, environment
from vaisdc_mj.studies.runs.fanout import check_scheduler, fan_out

__all__ = [
    "load_sweep",
    "expand",
    "run_one",
    "run_batch",
    "batch_key",
    "check_scheduler",
    "run_sweep",
    "config_hash",
    "build_run",
    "open_db",
    "read_results",
    "iae_over_runs",
    "db_environments",
]

_RUN_KEYS = {
    "controller",
    "seed",
    "gap",
    "model",
    "scenario",
    "plant",
    "controllers",
    "metrics",
    "design",
    "stability",
}


def _set(cfg: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    if keys[0] not in _RUN_KEYS:
        raise ConfigError(
            f"unknown sweep field {path!r}; fields start with one of: {', '.join(sorted(_RUN_KEYS))}"
        )
    node = cfg
    for k in keys[:-1]:
        nxt = node.setdefault(k, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"sweep field {path!r} goes through {k!r}, which is not a table")
        node = nxt
    node[keys[-1]] = value


#: The most runs a random sweep draws.
MAX_SAMPLES = 10**6


def load_sweep(path: Path) -> dict[str, Any]:
    """Read and check the sweep file's structure (the runs are checked by `expand`)."""
    from vaisdc_mj.model.configtools import load_toml

    doc = load_toml(path)
    unknown = sorted(set(doc) - {"sweep", "base", "grid", "random"})
    if unknown:
        raise ConfigError(f"unknown sweep table {unknown[0]!r}; allowed: base, grid, random, sweep")
    for table in ("sweep", "base"):  # tables, not values (a TOML `sweep = 5`)
        if table in doc and not isinstance(doc[table], dict):
            raise ConfigError(f"{table} = {doc[table]!r}: expected a table [{table}]")
    sweep = dict(doc.get("sweep", {}))
    mode = sweep.pop("mode", "grid")
    if mode not in ("grid", "random"):
        raise ConfigError(f"sweep.mode={mode!r}; expected grid or random")
    samples = sweep.pop("samples", 0)
    seed = sweep.pop("seed", 0)
    name = sweep.pop("name", Path(path).stem)
    if sweep:
        raise ConfigError(
            f"unknown setting sweep.{sorted(sweep)[0]}; allowed: mode, name, samples, seed"
        )
    for key, v, top in (("samples", samples, MAX_SAMPLES), ("seed", seed, 2**32 - 1)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= top:
            raise ConfigError(f"sweep.{key}={v!r}; expected an integer from 0 to {top}")
    space = doc.get("grid" if mode == "grid" else "random", {})
    if not isinstance(space, dict):
        table = "grid" if mode == "grid" else "random"
        raise ConfigError(f"{table} = {space!r}: expected a table [{table}] of fields")
    if not space and mode == "grid" and "random" in doc:
        raise ConfigError("sweep.mode is 'grid' but the file has [random]; set mode = \"random\"")
    return {
        "name": name,
        "mode": mode,
        "samples": samples,
        "seed": seed,
        "base": doc.get("base", {}),
        "space": space,
    }


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables to one level of dotted keys (``plant.segments``)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def expand(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """Every run config of the sweep, each checked by building it (no run starts before)."""
    space = flatten(spec["space"])
    if not space:
        raise ConfigError("the sweep has an empty grid: give [grid] or [random] at least one field")
    base = spec["base"]
    runs = []
    if spec["mode"] == "grid":
        for path, values in space.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"grid field {path!r} must be a non-empty list")
        for combo in itertools.product(*space.values()):
            cfg = copy.deepcopy(base)
            for path, value in zip(space, combo, strict=True):
                _set(cfg, path, value)
            runs.append(cfg)
    else:
        if spec["samples"] < 1:
            raise ConfigError("sweep.samples must be >= 1 for a random sweep")
        rng = np.random.default_rng(spec["seed"])
        for _ in range(spec["samples"]):
            cfg = copy.deepcopy(base)
            for path, dom in space.items():
                if (
                    isinstance(dom, list)
                    and len(dom) == 2
                    and all(isinstance(x, float) for x in dom)
                ):
                    lo, hi = dom
                    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                        raise ConfigError(
                            f"random field {path!r} = {dom!r}: expected finite [lo, hi], lo < hi"
                        )
                    _set(cfg, path, float(rng.uniform(lo, hi)))
                elif isinstance(dom, list) and dom:
                    _set(cfg, path, dom[int(rng.integers(len(dom)))])
                else:
                    raise ConfigError(
                        f"random field {path!r}: give [lo, hi] floats or a list of choices"
                    )
            runs.append(cfg)
    for cfg in runs:
        build_run(cfg)
    return runs


def build_run(cfg: Mapping[str, Any]):
    """Check one run config and return its `CompareConfig` (raises `ConfigError`)."""
    from vaisdc_mj.controllers import CONTROLLERS
    from vaisdc_mj.model.errors import check_choice
    from vaisdc_mj.studies.runs.experiment import config_from_mapping

    unknown = sorted(set(cfg) - _RUN_KEYS)
    if unknown:
        raise ConfigError(
            f"unknown run field {unknown[0]!r}; allowed: {', '.join(sorted(_RUN_KEYS))}"
        )
    name = cfg.get("controller")
    if not isinstance(name, str):
        raise ConfigError("every run needs a controller (base.controller or a grid over it)")
    check_choice("controller", name, CONTROLLERS)
    seed = cfg.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigError(f"seed={seed!r}; expected an integer >= 0")
    doc = {
        k: v
        for k, v in cfg.items()
        if k in ("model", "scenario", "plant", "controllers", "metrics", "design")
    }
    compare = config_from_mapping(doc, controllers=(name,), seed=seed)
    band = cfg.get("stability")
    if band is not None:
        ok = (
            isinstance(band, list | tuple)
            and len(band) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in band)
            and 0 < band[0] < band[1] < math.inf
        )
        if not ok:
            raise ConfigError(f"stability={band!r}; expected [lo, hi] forces in N, 0 < lo < hi")
        if compare.plant != "mujoco":
            raise ConfigError(
                f"stability={band!r} needs the mujoco plant (its linearisation), not "
                f"{compare.plant!r}"
            )
    return compare


def run_one(cfg: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep config; never raises (a failure is a result with its error)."""
    t0 = time.perf_counter()
    try:
        compare = build_run(cfg)
        from vaisdc_mj.studies.runs.experiment import run_compare

        name = compare.controllers[0]
        metrics, trajs = run_compare(compare, None, figures=False)
        out = _with_gap(cfg, compare, metrics["controllers"][name], metrics["plant"], trajs[name])
        return {"status": "done", "metrics": out, "error": None, "wall_s": time.perf_counter() - t0}
    except Exception as e:  # noqa: BLE001 - recorded, the sweep goes on
        return _failed(e, time.perf_counter() - t0)


def _failed(e: Exception, wall: float) -> dict[str, Any]:
    msg = f"{type(e).__name__}: {' '.join(str(e).split())}"
    return {
        "status": "failed",
        "metrics": None,
        "error": msg,
        "trace": traceback.format_exc(limit=3),
        "wall_s": wall,
    }


def _with_gap(cfg: Mapping[str, Any], compare: Any, plant_metrics: dict, plant: dict, tr: Any):
    """A run's metrics, with its paper-plant twin and the gap for a MuJoCo run with ``gap``.

    With ``stability = [lo, hi]``, also its closed loop's stability over those forces
    (`vaisdc_mj.studies.designing.stability`: here, where its controller's tables are built).
    """
    out: dict[str, Any] = {"plant": plant_metrics}
    if cfg.get("stability") is not None:
        from vaisdc_mj.studies.designing.stability import closed_loop_stability

        lo, hi = cfg["stability"]
        out["stability"] = closed_loop_stability(compare, float(lo), float(hi))
    gap = cfg.get("gap", compare.plant == "mujoco")
    if gap and compare.plant == "mujoco":
        import dataclasses

        from vaisdc_mj.sim.plants import PaperPlantSettings
        from vaisdc_mj.studies.runs.experiment import run_compare

        # The paper twin holds f over the MuJoCo plant's own physics steps (its compiled
        # timestep, which a [plant] override may have changed).
        name = compare.controllers[0]
        n = round(compare.scenario.dt / plant["timestep"])
        paper_cfg = dataclasses.replace(
            compare,
            plant="paper",
            plant_settings=PaperPlantSettings(force_sampling="substep", substeps=n),
        )
        pm, ptr = run_compare(paper_cfg, None, figures=False)
        out["paper"] = pm["controllers"][name]
        out["gap"] = gap_stats(out["paper"], out["plant"], ptr[name], tr)
    return out


def batch_key(cfg: Mapping[str, Any]) -> str | None:
    """Runs with one key share a MuJoCo chain and control period: `run_batch` runs them together.

    None for a run that cannot join a batch (another plant, or a config that does not
    parse: `run_one` records its error).
    """
    from vaisdc_mj.model.configtools import to_plain

    try:
        compare = build_run(cfg)
    except Exception:  # noqa: BLE001 - run alone, where the error is recorded
        return None
    if compare.plant != "mujoco":
        return None
    return json.dumps([to_plain(compare.plant_settings), compare.scenario.dt], sort_keys=True)


def run_batch(cfgs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Run sweep configs of one `batch_key` together (`vaisdc_mj.sim.batch.simulate_batch`).

    Each result equals `run_one`'s (the batch gives the one-at-a-time trajectories bit
    for bit); ``wall_s`` is the batch's wall time shared out evenly. A run whose set-up
    fails is recorded as failed; if the batch itself fails, every run is run alone.
    """
    from vaisdc_mj.sim.batch import simulate_batch
    from vaisdc_mj.sim.metrics import compute_metrics
    from vaisdc_mj.studies.runs.experiment import config_controller, make_plant

    if len(cfgs) == 1:
        return [run_one(cfgs[0])]
    t0 = time.perf_counter()
    results: list[dict[str, Any] | None] = [None] * len(cfgs)
    ready = []  # (index, compare, controller)
    plant = None
    for i, cfg in enumerate(cfgs):
        try:
            compare = build_run(cfg)
            plant = plant or make_plant(compare)
            plant.check_scenario(compare.scenario)
            ready.append((i, compare, config_controller(compare, compare.controllers[0], plant)))
        except Exception as e:  # noqa: BLE001 - recorded, the sweep goes on
            results[i] = _failed(e, 0.0)
    if ready:
        compares = [c for _, c, _ in ready]
        try:
            trs = simulate_batch(
                compares[0].plant_settings,
                [c for _, _, c in ready],
                [c.scenario for c in compares],
                nthread=1,
            )
        except Exception:  # noqa: BLE001 - run each alone, where its error is recorded
            return [run_one(cfg) for cfg in cfgs]
        describe = plant.describe()
        for (i, compare, ctrl), tr in zip(ready, trs, strict=True):
            try:
                pm = compute_metrics(tr, compare.metrics)
                if hasattr(ctrl, "run_statistics"):  # an observer's, as run_one records it
                    pm["estimation"] = ctrl.run_statistics(tr.z)
                out = _with_gap(cfgs[i], compare, pm, describe, tr)
                results[i] = {"status": "done", "metrics": out, "error": None, "wall_s": 0.0}
            except Exception as e:  # noqa: BLE001 - recorded, the sweep goes on
                results[i] = _failed(e, 0.0)
    wall = (time.perf_counter() - t0) / len(cfgs)
    for r in results:
        r["wall_s"] = wall
    return results


GAP_METRICS = ("iae", "energy", "settling_time", "max_abs_theta", "input_tv")


def gap_stats(paper: dict, plant: dict, tr_paper, tr_plant) -> dict[str, Any]:
    """Metric differences (plant - paper) and the RMS / max difference of the theta trajectories."""
    out: dict[str, Any] = {}
    for k in GAP_METRICS:
        a, b = paper.get(k), plant.get(k)
        out[f"d_{k}"] = None if a is None or b is None else b - a
    n = min(len(tr_paper.t), len(tr_plant.t))
    d = tr_plant.z[:n, 1] - tr_paper.z[:n, 1]
    out["theta_rms"] = float(np.sqrt(np.mean(d**2)))
    out["theta_max"] = float(np.max(np.abs(d)))
    out["stable_paper"] = bool(paper["stable"])
    out["stable_plant"] = bool(plant["stable"])
    return out


def open_db(path: Path) -> sqlite3.Connection:
    """Open (create) the results database.

    ``runs`` holds one row per config (its hash, config, status, metrics and the
    fingerprint of the environment that made it); ``environments`` the versions
    behind each fingerprint. A database from before fingerprints gains the column,
    its old rows marked "unknown".
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(path, timeout=30)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute(
        "CREATE TABLE IF NOT EXISTS runs (hash TEXT PRIMARY KEY, sweep TEXT, config TEXT NOT NULL, "
        "status TEXT NOT NULL, metrics TEXT, error TEXT, wall_s REAL, env TEXT)"
    )
    cols = {row[1] for row in con.execute("PRAGMA table_info(runs)")}
    if "env" not in cols:
        con.execute("ALTER TABLE runs ADD COLUMN env TEXT DEFAULT 'unknown'")
    con.execute(
        "CREATE TABLE IF NOT EXISTS environments (fingerprint TEXT PRIMARY KEY, "
        "versions TEXT NOT NULL, code TEXT)"
    )
    con.commit()
    return con


def db_environments(db: Path) -> dict[str, dict[str, str]]:
    """Fingerprint -> versions of the environments whose results ``db`` holds ({} if none).

    Raises:
        ConfigError: ``db`` is not a file or not a sweep database.
    """
    db = Path(db)
    if not db.exists():
        return {}
    if not db.is_file():
        raise ConfigError(f"database {str(db)!r} is not a file")
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            tables = {
                r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")
            }
            if "runs" not in tables:
                if tables:
                    raise ConfigError(f"{str(db)!r} is not a sweep database (no runs table)")
                return {}
            cols = {row[1] for row in con.execute("PRAGMA table_info(runs)")}
            env = "env" if "env" in cols else "NULL"  # a database from before fingerprints
            used = {r[0] or "unknown" for r in con.execute(f"SELECT DISTINCT {env} FROM runs")}
            known = {}
            if "environments" in tables:
                known = {
                    fp: json.loads(v)
                    for fp, v in con.execute("SELECT fingerprint, versions FROM environments")
                }
        finally:
            con.close()
    except (sqlite3.DatabaseError, ValueError) as e:
        raise ConfigError(f"{str(db)!r} is not a sweep database ({e})") from None
    return {fp: known.get(fp, {}) for fp in sorted(used)}


def _record(con: sqlite3.Connection, sweep: str, cfg: dict, h: str, res: dict, env: str) -> None:
    con.execute(
        "INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (
            h,
            sweep,
            json.dumps(cfg, sort_keys=True),
            res["status"],
            None if res["metrics"] is None else json.dumps(res["metrics"], sort_keys=True),
            res["error"],
            res["wall_s"],
            env,
        ),
    )
    con.commit()


def run_sweep(
    runs: Iterable[dict[str, Any]],
    db: Path,
    *,
    name: str = "sweep",
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    batch: bool = True,
    allow_env_change: bool = False,
) -> dict[str, int]:
    """Run every config not yet in ``db``; record each as it finishes. Returns counts.

    With ``batch``, MuJoCo runs that share a chain and control period run together
    (`run_batch`, the same results as one at a time); each job's runs are recorded
    when the job finishes. Each row records the environment's fingerprint.

    Long: the store's resume, the fan-out and the records as runs finish share the database
    connection.

    Raises:
        EnvironmentChanged: ``db`` holds results of another environment (another
            MuJoCo, solver or Python) and ``allow_env_change`` is false.
    """
    runs = list(runs)
    if scheduler is not None:
        check_scheduler(scheduler)
    check_environment(f"database {str(db)!r}", db_environments(db), allow=allow_env_change)
    con = open_db(db)
    env = environment()
    con.execute(
        "INSERT OR IGNORE INTO environments VALUES (?, ?, ?)",
        (
            env["fingerprint"],
            json.dumps(env["versions"], sort_keys=True),
            json.dumps(env["code"], sort_keys=True),
        ),
    )
    con.commit()
    done = {row[0] for row in con.execute("SELECT hash FROM runs")}
    todo = []
    for cfg in runs:
        h = config_hash(cfg)
        if h not in done:
            todo.append((h, cfg))
            done.add(h)  # duplicates in the sweep run once
    total = len(todo)
    counts = {"total": len(runs), "skipped": len(runs) - total, "done": 0, "failed": 0}
    if not todo:
        return counts

    def finished(pairs) -> None:
        # Each (run, result) is stored the moment it arrives: a kill loses nothing.
        k = 0
        for jobs, results in pairs:
            for (h, cfg), res in zip(jobs, results, strict=True):
                k += 1
                _record(con, name, cfg, h, res, env["fingerprint"])
                counts[res["status"]] += 1
                if progress:
                    progress(k, total, res["status"])

    chunks = _chunks(todo, workers if scheduler is None else 8, batch)
    try:
        finished(fan_out(_run_part, chunks, workers=workers, scheduler=scheduler))
    finally:
        con.close()
    return counts


def _run_part(part: list[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One job of `run_sweep`: its ``(hash, config)`` pairs run by `run_batch`."""
    return run_batch([cfg for _, cfg in part])


def _chunks(
    todo: list[tuple[str, dict]], workers: int, batch: bool
) -> list[list[tuple[str, dict]]]:
    """Jobs: runs of one `batch_key` together (at most a worker's share of them), else alone."""
    if not batch:
        return [[item] for item in todo]
    groups: dict[str | None, list[tuple[str, dict]]] = {}
    alone = []
    for item in todo:
        key = batch_key(item[1])
        if key is None:
            alone.append([item])
        else:
            groups.setdefault(key, []).append(item)
    out = []
    for items in groups.values():
        size = max(1, min(16, -(-len(items) // max(workers, 1))))
        out.extend(items[i : i + size] for i in range(0, len(items), size))
    return out + alone


def iae_over_runs(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The plant IAE over sweep results ``rows`` (a matrix cell, a table row).

    Returns the counts of runs, failed and unstable ones, the IAE and the cost J of each
    finished run and their `vaisdc_mj.sim.stats.summary` (None when none finished).
    """
    from vaisdc_mj.sim.stats import summary

    done = [r for r in rows if r["status"] == "done"]
    iae = [r["metrics"]["plant"]["iae"] for r in done]
    # J, the designs' own cost (the paper's weights), beside the IAE; None in results
    # stored before the metric existed.
    cost = [r["metrics"]["plant"].get("cost") for r in done]
    cost = [c for c in cost if c is not None]
    return {
        "runs": len(rows),
        "failed": len(rows) - len(done),
        "unstable": sum(not r["metrics"]["plant"]["stable"] for r in done),
        "iae": summary(iae, seed=0) if iae else None,
        "iae_per_seed": iae,
        "cost": summary(cost, seed=0) if cost and len(cost) == len(done) else None,
        "cost_per_seed": cost,
    }


def read_results(db: Path) -> list[dict[str, Any]]:
    """All rows of ``db`` as dicts (config and metrics parsed)."""
    if not Path(db).exists():
        raise ConfigError(f"database {str(db)!r} does not exist")
    if not Path(db).is_file():
        raise ConfigError(f"database {str(db)!r} is not a file")
    con = sqlite3.connect(db)
    rows = []
    try:
        cols = {row[1] for row in con.execute("PRAGMA table_info(runs)")}
        env_col = "env" if "env" in cols else "'unknown'"
        for h, sweep, cfg, status, metrics, error, wall, env in con.execute(
            f"SELECT hash, sweep, config, status, metrics, error, wall_s, {env_col} FROM runs "
            "ORDER BY hash"
        ):
            rows.append(
                {
                    "hash": h,
                    "sweep": sweep,
                    "config": json.loads(cfg),
                    "status": status,
                    "metrics": json.loads(metrics) if metrics else None,
                    "error": error,
                    "wall_s": wall,
                    "env": env or "unknown",
                }
            )
    except (sqlite3.DatabaseError, ValueError) as e:
        raise ConfigError(f"{str(db)!r} is not a sweep database ({e})") from None
    finally:
        con.close()
    return rows
