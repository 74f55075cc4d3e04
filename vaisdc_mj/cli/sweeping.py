"""Sweeps: run a sweep file into SQLite, and export it."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.cli.options import check_env, env_option, path_arg, pool_options
from vaisdc_mj.cli.output import prepare_out, provenance, runs_progress, say


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name."""
    sw = sub.add_parser("sweep", help="run a sweep file; results into SQLite (resumable)")
    sw.add_argument("config", type=path_arg, help="sweep file (TOML: [sweep], [base], [grid])")
    sw.add_argument(
        "--db", required=True, type=path_arg, help="SQLite database (resumed if it exists)"
    )
    pool_options(sw, "every run alone (default: runs sharing a MuJoCo chain batched, same results)")
    env_option(sw)

    sr = sub.add_parser("sweep-report", help="export a sweep database: CSV, Parquet, figures")
    sr.add_argument("--db", required=True, type=path_arg, help="a sweep's SQLite database")
    sr.add_argument("--out", required=True, type=path_arg, help="output folder")
    return {"sweep": _cmd_sweep, "sweep-report": _cmd_sweep_report}


def _cmd_sweep(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.studies.runs.sweep import expand, load_sweep, run_sweep

    spec = load_sweep(args.config)
    runs = expand(spec)
    check_env(args.db, args)
    if args.scheduler is not None:  # an unreachable scheduler is refused before any write
        from vaisdc_mj.studies.runs.fanout import check_scheduler

        check_scheduler(args.scheduler)
    prepare_out(args.db.parent if str(args.db.parent) else Path("."))
    workers = args.workers or os.cpu_count() or 1
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local workers"
    say(f"{len(runs)} runs on {where}")
    provenance(args.db.with_name(args.db.name + ".json"), args, spec, spec.get("seed"))
    counts = run_sweep(
        runs,
        args.db,
        name=spec["name"],
        workers=workers,
        scheduler=args.scheduler,
        progress=runs_progress(),
        batch=not args.no_batch,
        allow_env_change=args.allow_env_change,
    )
    print(
        f"{args.db}: {counts['done']} done, {counts['failed']} failed, {counts['skipped']} already there"
    )
    return 0


def _cmd_sweep_report(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.runs.sweep import db_environments, read_results
    from vaisdc_mj.studies.runs.sweepreport import export

    # A file that is not a sweep database fails here, before any output.
    rows = read_results(args.db)
    out = prepare_out(args.out)
    paths = export(args.db, out)
    for fp, vers in db_environments(args.db).items():
        n = sum(r["env"] == fp for r in rows)
        what = ", ".join(f"{k} {v}" for k, v in sorted(vers.items())) or "versions not recorded"
        print(f"environment {fp}: {n} runs ({what})")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
