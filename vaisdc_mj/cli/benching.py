"""Benchmarks, written as JSON; the docs regenerated from results' JSON."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.cli.options import path_arg, positive_int
from vaisdc_mj.cli.output import prepare_out, say
from vaisdc_mj.model.errors import ConfigError


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name."""
    b = sub.add_parser("bench", help="benchmarks, written as JSON")
    b.add_argument(
        "what",
        choices=["mpc", "sim", "render", "vae", "sweep", "eval", "flex", "cli"],  # BENCHES
        help="which benchmark",
    )
    b.add_argument("--episodes", type=positive_int, default=1000, help="bench eval: episodes")
    b.add_argument("--vae", type=path_arg, default=None, help="checkpoint for `bench vae`")
    b.add_argument(
        "--out", type=path_arg, default=None, help="JSON file (default results/bench/WHAT.json)"
    )
    b.add_argument(
        "--repeats",
        type=positive_int,
        default=3,
        help="timing repeats (bench eval: back-to-back rounds, the median ratio reported)",
    )
    d = sub.add_parser(
        "docs", help="regenerate the docs' marked figures from the results' JSON (docs/data)"
    )
    d.add_argument("--docs", type=path_arg, default=Path("docs"), help="the docs folder")
    d.add_argument(
        "--data", type=path_arg, default=None, help="the JSON folder (default DOCS/data)"
    )
    d.add_argument("--report", type=path_arg, default=None, help="a main job's output to take in")
    d.add_argument(
        "--bench",
        type=path_arg,
        action="append",
        default=[],
        help="a bench's JSON record to take in (mpc, sim, eval); repeat for several",
    )
    d.add_argument(
        "--study",
        type=path_arg,
        action="append",
        default=[],
        help="a study's output folder to take in (gap --close over N, one scenario; "
        "linearize); repeat for several",
    )
    d.add_argument("--check", action="store_true", help="write nothing; exit 1 if a block is stale")
    return {"bench": _cmd_bench, "docs": _cmd_docs}


def _cmd_docs(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.docgen import collect, regenerate, stale_blocks

    docs = Path(args.docs)
    if not docs.is_dir():
        raise ConfigError(f"--docs {str(docs)!r} is not a folder")
    data = Path(args.data) if args.data is not None else docs / "data"
    if args.check:
        if args.report is not None or args.bench or args.study:
            raise ConfigError("--check takes no --report, --bench or --study (it writes nothing)")
        stale = stale_blocks(docs, data)
        for name in stale:
            say(f"stale: {name}")
        return 1 if stale else 0
    studies = tuple(args.study)
    for path in collect(data, report=args.report, benches=tuple(args.bench), studies=studies):
        say(f"took in {path}")
    for name in regenerate(docs, data):
        say(f"regenerated {name}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from vaisdc_mj.bench.registry import check_bench, run_bench
    from vaisdc_mj.model.errors import check_can_create
    from vaisdc_mj.model.provenance import write_json

    out = args.out or Path("results/bench") / f"{args.what}.json"
    if out.suffix != ".json":
        raise ConfigError(f"--out {str(out)!r} must end in .json")
    check_can_create(out, "--out")
    checkpoint = check_bench(args.what, None if args.vae is None else str(args.vae))
    prepare_out(out.parent)
    rec = run_bench(
        args.what, repeats=args.repeats, episodes=args.episodes, checkpoint=checkpoint, progress=say
    )
    write_json(out, rec)
    keys = [k for k in ("results", "ratios", "met") if k in rec]
    print(json.dumps({k: rec[k] for k in keys}, indent=2))
    print(f"wrote {out}")
    return 0
