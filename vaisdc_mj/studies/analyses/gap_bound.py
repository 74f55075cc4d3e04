"""The gap study's clairvoyant bounds (``gap --close --bound``) and the three-part split.

Per variant and scenario: the least J found on the MuJoCo plant for the known force
(`vaisdc_mj.studies.designing.bound.clairvoyant`), started from the inputs of every row of
that variant (paper-designed and redesigned, each controller, and the oracle) and
zero; and the paper plant's own bound, started from the rows' paper-plant twins.
Each row's J then splits in three parts that sum to its J minus the paper plant's
bound: the design model's (row minus oracle), not knowing the future (oracle minus
the plant's bound), the plant's (the plant's bound minus the paper plant's). Bounds
are cached in the gap database by what they depend on (plant, scenario, weights,
settings and the starts' inputs).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.provenance import config_hash
from vaisdc_mj.studies.designing.bound import BoundSettings, clairvoyant

__all__ = ["group_key", "variant_bounds", "cost_split", "bound_markdown"]


def group_key(cfg: dict[str, Any]) -> str:
    """The variant and scenario a run belongs to (its plant, scenario and seed)."""
    return config_hash([cfg["plant"], cfg.get("scenario"), cfg.get("seed")])


def _trajectory(cfg: dict[str, Any], paper_twin: bool = False) -> tuple[Any, Any]:
    # The run's trajectory and its CompareConfig (its paper-plant twin's with paper_twin:
    # f held over the MuJoCo plant's physics steps, as the gap's twin runs).
    from vaisdc_mj.sim.plants import PaperPlantSettings
    from vaisdc_mj.studies.runs.experiment import make_plant, run_compare
    from vaisdc_mj.studies.runs.sweep import build_run

    compare = build_run(cfg)
    if paper_twin:
        n = round(compare.scenario.dt / make_plant(compare).timestep)
        compare = dataclasses.replace(
            compare,
            plant="paper",
            plant_settings=PaperPlantSettings(force_sampling="substep", substeps=n),
        )
    _, trajs = run_compare(compare, None, figures=False)
    return trajs[compare.controllers[0]], compare


def _label(cfg: dict[str, Any], design: str) -> str:
    return f"{cfg['controller']} {design}"


def _one_bound(
    db: Path,
    what: dict[str, Any],
    plant: Any,
    compare: Any,
    starts: dict[str, np.ndarray],
    settings: BoundSettings,
    progress: Callable[[str], None] | None,
) -> dict[str, Any]:
    # A bound from the cache (keyed by everything it depends on) or computed and stored.
    from vaisdc_mj.sim.metrics import cost_weights

    Q, R = cost_weights(compare.metrics)
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(u).tobytes() for u in starts.values()))
    key = config_hash(
        {
            **what,
            "starts": sorted(starts),
            "inputs": digest.hexdigest(),
            "settings": dataclasses.asdict(settings),
            "Q": Q.tolist(),
            "R": R,
        }
    )
    con = sqlite3.connect(db, timeout=30)
    try:
        con.execute("CREATE TABLE IF NOT EXISTS bounds (key TEXT PRIMARY KEY, doc TEXT NOT NULL)")
        row = con.execute("SELECT doc FROM bounds WHERE key = ?", (key,)).fetchone()
        if row is not None:
            return json.loads(row[0])
        b = clairvoyant(plant, compare.scenario, starts, Q, R, settings, progress)
        doc = b.summary()
        con.execute("INSERT OR REPLACE INTO bounds VALUES (?, ?)", (key, json.dumps(doc)))
        con.commit()
        return doc
    finally:
        con.close()


def variant_bounds(
    runs: list[dict[str, Any]],
    closed: list[dict[str, Any]],
    oracles: list[dict[str, Any]],
    db: Path,
    settings: BoundSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per variant and scenario (`group_key`): ``{"mujoco": bound, "paper_plant": bound}``.

    ``runs``, ``closed`` and ``oracles`` are the paper-designed, redesigned and oracle
    configs in the same order (`close_study`'s). Each bound is `Bound.summary`'s.
    """
    from vaisdc_mj.studies.runs.experiment import make_plant

    s = settings or BoundSettings()
    groups: dict[str, dict[str, Any]] = {}
    for pr, cr, orc in zip(runs, closed, oracles, strict=True):
        g = groups.setdefault(group_key(pr), {"mujoco": {}, "paper": {}, "oracle": orc})
        g["mujoco"][_label(pr, "paper")] = pr
        g["mujoco"][_label(cr, "identified")] = cr
        g["paper"][_label(pr, "paper")] = pr
    out: dict[str, dict[str, Any]] = {}
    for key, g in groups.items():
        cfgs = {**g["mujoco"], "oracle": g["oracle"]}
        starts, compare = {}, None
        for name, cfg in cfgs.items():
            tr, compare = _trajectory(cfg)
            starts[name] = tr.u
        starts["zero"] = np.zeros(compare.scenario.n_steps)
        first = next(iter(g["mujoco"].values()))
        what = {
            "plant": first["plant"],
            "scenario": first.get("scenario"),
            "seed": first.get("seed"),
        }
        if progress:
            progress(f"the clairvoyant bound on {first['plant']}")
        mj = _one_bound(
            db, {**what, "kind": "mujoco"}, make_plant(compare), compare, starts, s, progress
        )
        twins, pcompare = {}, None
        for name, cfg in g["paper"].items():
            tr, pcompare = _trajectory(cfg, paper_twin=True)
            twins[name] = tr.u
        pp = _one_bound(
            db, {**what, "kind": "paper-twin"}, make_plant(pcompare), pcompare, twins, s, progress
        )
        out[key] = {"mujoco": mj, "paper_plant": pp}
    return out


def cost_split(row: dict[str, Any], bound: dict[str, Any]) -> dict[str, Any] | None:
    """A row's J in three parts that sum to its J minus the paper plant's bound.

    ``design_model``: the row's J minus the oracle's; ``future``: the oracle's minus
    the plant's bound (what knowing the force ahead is worth); ``plant``: the plant's
    bound minus the paper plant's. None when a cost is missing or a bound or the oracle
    lost contact (a run off the tissue bounds nothing on it).
    """
    o = row.get("oracle") or {}
    mj, pp = bound["mujoco"], bound["paper_plant"]
    costs = (row.get("cost_mujoco"), o.get("cost"), mj.get("cost"), pp.get("cost"))
    lost = o.get("contact_kept") is False or (mj.get("contact_fraction") not in (None, 1.0))
    if None in costs or lost:
        return None
    j, jo, jb, jp = costs
    return {"design_model": j - jo, "future": jo - jb, "plant": jb - jp, "total": j - jp}


def bound_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The bounds per variant and the three-part split per row, as Markdown lines.

    Long: the bounds' table and the three-part split per row, as Markdown lines from the
    same rows.
    """

    def num(v: Any, fmt: str = ".4g") -> str:
        return "n/a" if v is None else format(v, fmt)

    seen: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r.get("bound") is not None:
            v = r["variant"]
            seen.setdefault(f"N = {v['segments']} {v['base']} {v['tissue']}", r["bound"])
    if not seen:
        return []
    lines = [
        "",
        "The clairvoyant bound: the least J found by iLQR on the plant itself for the "
        "known force and initial state (|u| <= its limit), started from every row's inputs "
        "and zero; an input sequence the plant runs, below every row by construction, "
        "reached by no controller that does not know the future. Its optimality: the largest "
        "entry of J's gradient in the inputs (projected on the box), at its start and at the "
        "end, and the last iteration's relative change of J.",
        "",
        "| variant | J bound MuJoCo | contact | from | gradient start -> end | last change | "
        "peak \\|u\\| (N) | J bound paper plant | paper plant's gradient -> end | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, b in seen.items():
        mj, pp = b["mujoco"], b["paper_plant"]
        cf = mj.get("contact_fraction")
        lines.append(
            f"| {name} | {num(mj['cost'])} | {'n/a' if cf is None else format(cf, '.0%')} | "
            f"{mj['start']} | {num(mj['gradient']['start_gradient_max'], '.2g')} -> "
            f"{num(mj['gradient']['gradient_max'], '.2g')} | "
            f"{num((mj['last_changes'] or [None])[-1], '.1e')} | {num(mj['peak_u'], '.3g')} | "
            f"{num(pp['cost'])} | {num(pp['gradient']['start_gradient_max'], '.2g')} -> "
            f"{num(pp['gradient']['gradient_max'], '.2g')} | {mj['wall_s'] + pp['wall_s']:.0f} |"
        )
    lines += [
        "",
        "Each row's J against the paper plant's bound, in three parts that sum: the design "
        "model's (row minus oracle), not knowing the future (oracle minus the plant's bound: "
        "what the force ahead and the run's end are worth to the best linear design, its "
        "linearisation's error included), the plant's (the plant's bound minus the paper "
        "plant's; negative where the chain is the easier plant to hold straight):",
        "",
        "| controller | variant | design | J MuJoCo | design model's | not knowing the future "
        "| the plant's | sum |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r or r.get("bound") is None:
            continue
        v, sp = r["variant"], r.get("cost_split")
        name = f"N = {v['segments']} {v['base']} {v['tissue']}"
        if sp is None:
            lines.append(
                f"| {r['controller']} | {name} | {r['design']} | {num(r['cost_mujoco'])} | "
                "no split: a cost is missing or the oracle or the bound lost contact | | | |"
            )
            continue
        lines.append(
            f"| {r['controller']} | {name} | {r['design']} | {num(r['cost_mujoco'])} | "
            f"{sp['design_model']:+.4g} | {sp['future']:+.4g} | {sp['plant']:+.4g} | "
            f"{sp['total']:.4g} |"
        )
    return lines
