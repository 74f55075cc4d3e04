"""Transfer across plants: each plant's design tested on every plant, with intervals.

`gap --close --transfer` designs each redesigned controller on each plant's own model
(the paper plant's: the paper model; each MuJoCo variant's: its identified model, from
the closure) and runs it on every plant over seeded scenarios. Each cell of the
matrix is the IAE's interquartile mean with a 95% bootstrap interval over the seeds
(`vaisdc_mj.sim.stats`, evaluate's statistics) and the number of runs that were not
stable; the diagonal is each plant's own redesign.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.sweep import build_run, config_hash, iae_over_runs, read_results, run_sweep

__all__ = [
    "TRANSFER_SEEDS",
    "check_transfer",
    "transfer_runs",
    "transfer_study",
    "transfer_markdown",
]

#: Seeded scenarios per cell.
TRANSFER_SEEDS = 8
_PAPER = "paper plant"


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

    ``label(cfg)`` names a run's variant (`vaisdc_mj.studies.gap`'s labels).
    """
    n = len({label(c) for c in runs})
    if n < 2:
        raise ConfigError(
            f"--transfer needs at least two MuJoCo variants beside the paper plant (got {n}); "
            "give several, e.g. --base clamped,free or --tissue axial,fixed"
        )


def transfer_runs(
    closed: Sequence[dict[str, Any]], seeds: Sequence[int], label: Label
) -> list[dict[str, Any]]:
    """Every (controller, design, plant, seed) run of the matrix, each checked.

    ``closed``: the closure's redesigned runs (`vaisdc_mj.studies.gap.close_runs`);
    ``label(cfg)`` names a run's variant.
    """
    check_transfer(closed, label)
    plants = _plants(closed, label)
    controllers = sorted({c["controller"] for c in closed})
    scenario = closed[0]["scenario"]
    runs = []
    for name in controllers:
        for _, (_, design, kind) in plants.items():
            for _, (table, _, _) in plants.items():
                for s in seeds:
                    cfg: dict[str, Any] = {
                        "controller": name, "plant": table, "scenario": scenario,
                        "seed": int(s), "gap": False,
                    }  # fmt: skip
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
    """Run the matrix into ``out/gap.sqlite``; write ``transfer.json`` and ``transfer.md``."""
    from vaisdc_mj.model.provenance import write_json

    runs = transfer_runs(closed, seeds, label)
    db = out / "gap.sqlite"
    run_sweep(runs, db, name="gap-transfer", workers=workers, progress=step,
              allow_env_change=allow_env_change)  # fmt: skip
    by_hash = {r["hash"]: r for r in read_results(db)}
    plants = _plants(closed, label)
    labels = list(plants)
    cells = []
    for name in sorted({c["controller"] for c in closed}):
        for design in labels:
            for plant in labels:
                rows = [by_hash[config_hash(c)] for c in runs
                        if c["controller"] == name and c["plant"] == plants[plant][0]
                        and c.get("design", {}).get("file") == plants[design][1]]  # fmt: skip
                cells.append({"controller": name, "designed_on": design, "plant": plant,
                              **iae_over_runs(rows)})  # fmt: skip
    record = {"seeds": list(seeds), "scenario": closed[0]["scenario"], "plants": labels,
              "cells": cells}  # fmt: skip
    write_json(out / "transfer.json", record)
    path = out / "transfer.md"
    path.write_text(transfer_markdown(record))
    return path, record


def transfer_markdown(record: dict[str, Any]) -> str:
    """The matrix per controller: designed on (rows) against run on (columns)."""
    from vaisdc_mj.sim.stats import iqm_text

    labels = record["plants"]
    n = len(record["seeds"])
    lines = []
    for name in sorted({c["controller"] for c in record["cells"]}):
        lines += [f"### Transfer: {name}, {record['scenario'].get('preset', 'scenario')}, "
                  f"{n} seeds (IAE IQM [95% CI]; runs not stable)", "",
                  "| designed on \\ run on | " + " | ".join(labels) + " |",
                  "|---|" + "---|" * len(labels)]  # fmt: skip
        for design in labels:
            cells = []
            for plant in labels:
                c = next(x for x in record["cells"] if x["controller"] == name
                         and x["designed_on"] == design and x["plant"] == plant)  # fmt: skip
                if c["iae"] is None:
                    cells.append(f"failed ({c['failed']})")
                    continue
                bad = f"; {c['unstable']} of {c['runs']} unstable" if c["unstable"] else ""
                cells.append(f"{iqm_text(c['iae'])}{bad}")
            lines.append(f"| {design} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(
        "(The paper plant's own design is the paper model; each MuJoCo variant's is its "
        "identified model. The diagonal is each plant's own redesign.)"
    )
    return "\n".join(lines) + "\n"
