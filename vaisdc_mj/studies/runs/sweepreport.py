"""Export a sweep database: one flat table (CSV and Parquet) and summary figures."""

from __future__ import annotations

import csv
from pathlib import Path

from vaisdc_mj.studies.runs.sweep import flatten, read_results

__all__ = ["export", "flat_rows"]


def flat_rows(db: Path) -> list[dict]:
    """One flat dict per run: ``cfg.*`` fields, ``m.*`` metrics, status and error."""
    rows = []
    for r in read_results(db):
        row = {
            "hash": r["hash"],
            "sweep": r["sweep"],
            "env": r["env"],
            "status": r["status"],
            "error": r["error"] or "",
            "wall_s": r["wall_s"],
        }
        row.update({f"cfg.{k}": v for k, v in flatten(r["config"]).items()})
        if r["metrics"]:
            row.update({f"m.{k}": v for k, v in flatten(r["metrics"]).items()})
        rows.append(row)
    return rows


def export(db: Path, out: Path) -> list[Path]:
    """Write ``runs.csv``, ``runs.parquet`` and ``iae_by_field.png`` into ``out``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = flat_rows(db)
    cols = sorted({k for r in rows for k in r}, key=lambda k: (not k.startswith("cfg."), k))
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "runs.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})
    table = pa.table(
        {
            k: [
                None
                if r.get(k) is None
                else str(r.get(k))
                if isinstance(r.get(k), bool | list)
                else r.get(k)
                for r in rows
            ]
            for k in cols
        }
    )
    pq_path = out / "runs.parquet"
    pq.write_table(table, pq_path)
    fig_path = out / "iae_by_field.png"
    _figure(rows, fig_path)
    return [csv_path, pq_path, fig_path]


def _figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    swept = [
        k
        for k in sorted({k for r in rows for k in r if k.startswith("cfg.")})
        if len({str(r.get(k)) for r in rows}) > 1 and k != "cfg.controller"
    ]
    n = max(1, len(swept))
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.4), squeeze=False)
    ctrls = sorted({str(r.get("cfg.controller")) for r in rows})
    for ax, key in zip(axes[0], swept or ["cfg.controller"], strict=False):
        values = sorted({str(r.get(key)) for r in rows})
        for c in ctrls:
            ys = []
            for v in values:
                sel = [
                    r["m.plant.iae"]
                    for r in rows
                    if str(r.get(key)) == v
                    and str(r.get("cfg.controller")) == c
                    and r.get("m.plant.iae") is not None
                ]
                ys.append(sum(sel) / len(sel) if sel else float("nan"))
            ax.plot(values, ys, "o-", label=c)
        ax.set(xlabel=key[4:], ylabel="mean IAE (MuJoCo plant)", yscale="log")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)
