"""``vaisdc-mj bench cli``: how fast the command line answers, against bare Python.

Each case runs in a fresh process, the cases interleaved round by round (the machine's
speed drifts: a ratio within one round is what counts), and a separate run of each
case lists the heavy packages it imported (numba, MuJoCo, dm_control, torch, scipy).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["CLI_TARGETS", "HEAVY", "bench_cli", "heavy_imports"]

#: ``--help`` within this factor of ``python -c pass`` (the median of the rounds' ratios).
CLI_TARGETS = {"help_over_bare_python_max": 3.0}
#: Packages an answer that needs no physics should not import.
HEAVY = ("numba", "mujoco", "dm_control", "torch", "scipy")

_PROBE = (
    "import sys\n"
    "from vaisdc_mj.cli import main\n"
    "rc = main(sys.argv[1:])\n"
    "heavy = sorted({m.split('.')[0] for m in sys.modules} & set(%r))\n"
    "print('HEAVY=' + ','.join(heavy), file=sys.stderr)\n"
)


def _cases(out: Path) -> dict[str, list[str]]:
    bad = str(out / "never-written")
    return {
        "help": ["--help"],
        "list": ["list"],
        "bad_value": ["compare", "--seed", "-1", "--out", bad],
        "bad_controller": ["compare", "--controllers", "lqr,nope", "--out", bad],
        "bad_domain": ["evaluate", "--task", "nope/x", "--controllers", "lqr", "--out", bad],
        "bad_task": ["evaluate", "--task", "soft_tool/nope", "--controllers", "lqr", "--out", bad],
    }


def _time(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, capture_output=True, check=False)
    return time.perf_counter() - t0


def heavy_imports(args: list[str]) -> tuple[list[str], int]:
    """The heavy packages (`HEAVY`) that `vaisdc-mj ARGS` imports, and its exit status."""
    r = subprocess.run(
        [sys.executable, "-c", _PROBE % (HEAVY,), *args], capture_output=True, text=True
    )
    line = next((x for x in r.stderr.splitlines() if x.startswith("HEAVY=")), "HEAVY=")
    return [m for m in line[6:].split(",") if m], r.returncode


def bench_cli(*, repeats: int = 5, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Time ``--help``, ``list`` and refusals against ``python -c pass``; JSON-ready record."""
    say = progress or (lambda _msg: None)
    bare = [sys.executable, "-c", "pass"]
    with tempfile.TemporaryDirectory() as tmp:
        cases = _cases(Path(tmp))
        walls: dict[str, list[float]] = {"bare_python": [], **{k: [] for k in cases}}
        ratios: dict[str, list[float]] = {k: [] for k in cases}
        for r in range(max(1, repeats)):
            say(f"bench cli: round {r + 1}/{repeats}")
            b = _time(bare)
            walls["bare_python"].append(b)
            for name, args in cases.items():
                w = _time([sys.executable, "-m", "vaisdc_mj", *args])
                walls[name].append(w)
                ratios[name].append(w / b)
        imported = {}
        for name, args in cases.items():
            heavy, rc = heavy_imports(args)
            imported[name] = {"heavy_imports": heavy, "exit_status": rc}
        leftover = sorted(p.name for p in Path(tmp).iterdir())
    results: dict[str, dict[str, Any]] = {}
    for name, w in walls.items():
        row: dict[str, Any] = {"median_s": statistics.median(w), "min_s": min(w), "max_s": max(w)}
        if name in ratios:
            q = ratios[name]
            row.update(ratio_median=statistics.median(q), ratio_min=min(q), ratio_max=max(q))
            row.update(imported[name])
        results[name] = row
    help_ratio = results["help"]["ratio_median"]
    return {
        "benchmark": "cli",
        "rounds": repeats,
        "results": results,
        "ratios": {f"{k}_over_bare_python": results[k]["ratio_median"] for k in cases},
        "targets": CLI_TARGETS,
        "met": {
            "help_over_bare_python_max": help_ratio <= CLI_TARGETS["help_over_bare_python_max"],
            "refusals_wrote_nothing": not leftover,
        },
    }
