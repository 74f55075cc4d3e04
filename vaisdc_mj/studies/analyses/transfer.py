"""Transfer across plants: each plant's design tested on every plant, with intervals.

`gap --close --transfer` designs each redesigned controller on each plant's own model
(the paper plant's: the paper model; each MuJoCo variant's: its identified model, from
the closure) and runs it on every plant over seeded scenarios. Each cell of the
matrix is the IAE's interquartile mean with a 95% bootstrap interval over the seeds
(`vaisdc_mj.sim.stats`, evaluate's statistics) and the number of runs that were not
stable; the diagonal is each plant's own redesign.

A last row is the robust design: the LQR on the set of every plant's own model
(`vaisdc_mj.model.design.ModelSet`; `controllers.robust`: one gain per force, min-max
over the models, the base given up where no gain holds them all), run on every plant.
Each row's worst cell (its largest IQM) is tabled beside it, with how far the base
ended from centre (median and farthest over the row's runs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.provenance import write_text
from vaisdc_mj.studies.runs.sweep import (
    build_run,
    config_hash,
    iae_over_runs,
    read_results,
    run_sweep,
)

__all__ = [
    "TRANSFER_SEEDS",
    "ROBUST",
    "check_transfer",
    "robust_set",
    "transfer_runs",
    "transfer_study",
    "transfer_markdown",
]

#: Seeded scenarios per cell.
TRANSFER_SEEDS = 8
_PAPER = "paper plant"
#: The robust design's row.
ROBUST = "robust (every plant's model)"


Label = Callable[[dict[str, Any]], str]


def _plants(
    closed: Sequence[dict[str, Any]], label: Label
) -> dict[str, tuple[dict[str, Any], str | None, str]]:
    # Label -> (plant table, the file of its own design model (None: the paper model), and
    # that model's kind).
    plants: dict[str, tuple[dict[str, Any], str | None, str]] = {
        _PAPER: ({"kind": "paper"}, None, "paper")
    }
    for cfg in closed:
        d = cfg["design"]
        plants.setdefault(f"MuJoCo {label(cfg)}", (dict(cfg["plant"]), d["file"], d["kind"]))
    return plants


def check_transfer(runs: Sequence[dict[str, Any]], label: Label) -> None:
    """Refuse (one line) a transfer over fewer than two MuJoCo variants of ``runs``.

    ``label(cfg)`` names a run's variant (`vaisdc_mj.studies.analyses.gap`'s labels).
    """
    n = len({label(c) for c in runs})
    if n < 2:
        raise ConfigError(
            f"--transfer needs at least two MuJoCo variants beside the paper plant (got {n}); "
            "give several, e.g. --base clamped,free or --tissue axial,fixed"
        )


def robust_set(closed: Sequence[dict[str, Any]], label: Label, path: Path) -> Path:
    """Write the set of every plant's own model (the paper plant's first) to ``path``.

    The paper model is tabulated at the first identified model's forces and period (the
    set's members share them); each MuJoCo variant's member is its identified model.
    """
    from vaisdc_mj.model.design import TabulatedDesignModel, model_set
    from vaisdc_mj.model.design_files import load_design_model, save_design_model
    from vaisdc_mj.sim.plants import make_plant

    plants = _plants(closed, label)
    chains = [(name, load_design_model(f)) for name, (_, f, _) in plants.items() if f]
    first = chains[0][1]
    paper = make_plant("paper").design_model
    Ad, Bd = paper.discrete_batch(first.forces, first.dt)
    members = [
        TabulatedDesignModel(first.forces, Ad, Bd, first.dt, "linearized"),
        *(m for _, m in chains),
    ]
    labels = [_PAPER, *(n for n, _ in chains)]
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_design_model(model_set(members, labels), path)


def transfer_runs(
    closed: Sequence[dict[str, Any]],
    seeds: Sequence[int],
    label: Label,
    robust: str | None = None,
) -> list[dict[str, Any]]:
    """Every (controller, design, plant, seed) run of the matrix, each checked.

    ``closed``: the closure's redesigned runs (`vaisdc_mj.studies.analyses.gap.close_runs`);
    ``label(cfg)`` names a run's variant; ``robust``: the file of `robust_set` (its row
    for the LQR; none without it).
    """
    check_transfer(closed, label)
    plants = _plants(closed, label)
    controllers = sorted({c["controller"] for c in closed})
    scenario = closed[0]["scenario"]
    designs = {k: (d, kind) for k, (_, d, kind) in plants.items()}
    runs = []
    for name in controllers:
        rows = dict(designs)
        if robust is not None and name == "lqr":
            rows[ROBUST] = (robust, "model-set")
        for _, (design, kind) in rows.items():
            for _, (table, _, _) in plants.items():
                for s in seeds:
                    cfg: dict[str, Any] = {
                        "controller": name,
                        "plant": table,
                        "scenario": scenario,
                        "seed": int(s),
                        "gap": False,
                    }
                    if design is not None:
                        cfg["design"] = {"kind": kind, "file": design}
                    build_run(cfg)
                    runs.append(cfg)
    return runs


def transfer_study(
    closed: Sequence[dict[str, Any]],
    out: Path,
    label: Label,
    *,
    seeds: Sequence[int] = tuple(range(TRANSFER_SEEDS)),
    workers: int = 1,
    step: Callable[[int, int, str], None] | None = None,
    allow_env_change: bool = False,
) -> tuple[Path, dict[str, Any]]:
    """Run the matrix into ``out/gap.sqlite``; write ``transfer.json`` and ``transfer.md``.

    With an LQR among the closure's controllers, the robust row too: its set is written
    to ``out/models/robust_set.json`` and designed here, before the workers fork (they
    inherit the gain table).

    Long: the matrix's runs and its table share one store; the robust row is designed
    between them.
    """
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.model.design_files import load_design_model
    from vaisdc_mj.model.provenance import write_json

    robust = None
    if any(c["controller"] == "lqr" for c in closed):
        path = robust_set(closed, label, out / "models" / "robust_set.json")
        model = load_design_model(path)
        make_controller("lqr", model, model.dt)  # (the table, once, in this process)
        robust = str(path)
    runs = transfer_runs(closed, seeds, label, robust)
    db = out / "gap.sqlite"
    run_sweep(
        runs,
        db,
        name="gap-transfer",
        workers=workers,
        progress=step,
        allow_env_change=allow_env_change,
    )
    by_hash = {r["hash"]: r for r in read_results(db)}
    plants = _plants(closed, label)
    labels = list(plants)
    files = {k: f for k, (_, f, _) in plants.items()} | {ROBUST: robust}
    cells = []
    for name in sorted({c["controller"] for c in closed}):
        rows_of = [*labels, *([ROBUST] if robust and name == "lqr" else [])]
        for design in rows_of:
            for plant in labels:
                rows = [
                    by_hash[config_hash(c)]
                    for c in runs
                    if c["controller"] == name
                    and c["plant"] == plants[plant][0]
                    and c.get("design", {}).get("file") == files[design]
                ]
                xs = [r["metrics"]["plant"]["final_abs_x"] for r in rows if r["status"] == "done"]
                cells.append(
                    {
                        "controller": name,
                        "designed_on": design,
                        "plant": plant,
                        **iae_over_runs(rows),
                        "final_abs_x_per_seed": xs,
                    }
                )
    record = {
        "seeds": list(seeds),
        "scenario": closed[0]["scenario"],
        "plants": labels,
        "cells": cells,
    }
    if robust:
        from vaisdc_mj.studies.designing.robust_study import robust_report

        model = load_design_model(robust)
        rep = robust_report(model, model.dt)
        free = sum(n["base_free"] for n in rep["nodes"])
        record["robust"] = {
            "file": robust,
            "members": rep["members"],
            "band": rep["band"],
            "nodes": len(rep["nodes"]),
            "base_free_nodes": free,
        }
    write_json(out / "transfer.json", record)
    path = out / "transfer.md"
    write_text(path, transfer_markdown(record))
    return path, record


def transfer_markdown(record: dict[str, Any]) -> str:
    """The matrix per controller: designed on (rows) against run on (columns)."""
    from vaisdc_mj.sim.stats import iqm_text

    labels = record["plants"]
    n = len(record["seeds"])
    lines = []
    for name in sorted({c["controller"] for c in record["cells"]}):
        head = " | ".join(labels) + " | worst IQM | base at the end, median (farthest) |"
        rule = "|---|" + "---|" * (len(labels) + 2)
        lines += [
            f"### Transfer: {name}, {record['scenario'].get('preset', 'scenario')}, "
            f"{n} seeds (IAE IQM [95% CI]; J IQM, the cost the designs minimise; "
            "runs not stable)",
            "",
            "| designed on \\ run on | " + head,
            rule,
        ]
        mine = [x for x in record["cells"] if x["controller"] == name]
        for design in dict.fromkeys(x["designed_on"] for x in mine):
            cells, row = [], [x for x in mine if x["designed_on"] == design]
            for plant in labels:
                c = next(x for x in row if x["plant"] == plant)
                if c["iae"] is None:
                    cells.append(f"failed ({c['failed']})")
                    continue
                bad = f"; {c['unstable']} of {c['runs']} unstable" if c["unstable"] else ""
                cost = "" if c.get("cost") is None else f"; J {c['cost']['iqm']:.3g}"
                cells.append(f"{iqm_text(c['iae'])}{cost}{bad}")
            iqms = [c["iae"]["iqm"] for c in row if c["iae"] is not None]
            worst = f"{max(iqms):.3g}" if len(iqms) == len(row) else "failed"
            xs = [v for c in row for v in c.get("final_abs_x_per_seed", ())]
            far = f"{float(np.median(xs)):.3g} m ({max(xs):.3g} m)" if xs else "-"
            lines.append(f"| {design} | " + " | ".join(cells) + f" | {worst} | {far} |")
        lines.append("")
    lines.append(
        "(The paper plant's own design is the paper model; each MuJoCo variant's is its "
        "identified model. The diagonal is each plant's own redesign.)"
    )
    rob = record.get("robust")
    if rob:
        band = rob["band"]
        lines.append(
            f"\n(The robust row: one LQR gain per force over the {len(rob['members'])} "
            f"models ({', '.join(rob['members'])}); at {rob['base_free_nodes']} of its "
            f"{rob['nodes']} force nodes no gain holds them all"
            + (f" ({band[0]:.3g}-{band[1]:.3g} N)" if band else "")
            + ", and its gain there gives up the base (no position or rate feedback) to "
            "hold the bending on every model: the IAE of theta counts the bending only, "
            "the last column shows what the base gave up.)"
        )
    return "\n".join(lines) + "\n"
