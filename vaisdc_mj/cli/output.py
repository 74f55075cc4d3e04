"""What a command prints and writes beside its results: progress, output folders, provenance."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from vaisdc_mj.model.errors import ConfigError


def say(msg: str) -> None:
    """One progress line on stderr (above any tqdm bar on a terminal)."""
    if sys.stderr.isatty():  # above any progress bar, which tqdm redraws below
        from tqdm import tqdm

        tqdm.write(f"[vaisdc-mj] {msg}", file=sys.stderr)
        return
    print(f"[vaisdc-mj] {msg}", file=sys.stderr, flush=True)


def prepare_out(path: Path) -> Path:
    """Create the output folder ``path`` (a one-line error where it cannot be)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"output directory {str(path)!r} is not writable: {e.strerror}") from None
    return path


def progress_bar(total: int, unit: str):
    """A progress callback: a tqdm bar (rate, time left) on a terminal, plain lines otherwise.

    Off a terminal (CI logs) it prints the first and last step and about every tenth
    in between, each with the rate and the time left.
    """
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True)

        def step(msg: str) -> None:
            bar.set_postfix_str(msg[-60:], refresh=False)
            bar.update(1)
            if bar.n >= total:
                bar.close()

        return step
    import time

    start, k = 0.0, 0
    every = max(1, total // 10)

    def line(msg: str) -> None:
        nonlocal start, k
        k += 1
        if k == 1:
            start = time.perf_counter()  # rates count from the first step
        if k in (1, total) or k % every == 0:
            el = time.perf_counter() - start
            tail = f": {msg}" if msg else ""
            if k == 1:  # no rate from one step
                say(f"{k}/{total} {unit}{tail}")
                return
            rate = (k - 1) / el if el > 0 else math.inf
            left = (total - k) / rate if rate > 0 else math.inf
            say(f"{k}/{total} {unit} ({rate:.3g}/s, {left:.0f} s left){tail}")

    return line


def stages(total: int):
    """Stage lines with the time so far; no time left (the stages differ tenfold in length)."""
    import time

    start, k = time.perf_counter(), 0

    def line(name: str) -> None:
        nonlocal k
        k += 1
        say(f"stage {k}/{total} at {time.perf_counter() - start:.0f} s: {name}")

    return line


def count_bar(unit: str):
    """A ``(k, n)`` callback (k of n done) that drives a `bar` of ``n`` ``unit``."""
    state: dict[str, Any] = {"bar": None, "k": 0}

    def step(k: int, n: int) -> None:
        if state["bar"] is None:
            state["bar"] = progress_bar(n, unit)
        while state["k"] < k:
            state["k"] += 1
            state["bar"]("")

    return step


def runs_progress():
    """A ``(k, n, status)`` callback for sweeps and gap studies: a bar per total ``n``."""
    bars: dict[int, Any] = {}

    def step(k: int, n: int, status: str) -> None:
        if n not in bars:
            bars[n] = progress_bar(n, "runs")
        bars[n](status)
        if k >= n:  # finished: a later sweep of the same size gets a bar of its own
            del bars[n]

    return step


def write_text(path: Path, text: str) -> Path:
    """`vaisdc_mj.model.provenance.write_text`, imported when first used (a light parser)."""
    from vaisdc_mj.model.provenance import write_text as atomic

    return atomic(path, text)


def provenance(
    path: Path,
    args: argparse.Namespace,
    config: dict,
    seed: int | None,
    extra: dict | None = None,
    chain: Any = None,
) -> None:
    """Write the provenance; with ``chain`` (a plant's settings) what its MJCF compiles to."""
    from vaisdc_mj.model.provenance import write_provenance

    extra = dict(extra or {})
    from vaisdc_mj.sim.plants import ChainSettings

    if isinstance(chain, ChainSettings):  # the compiled MJCF's hash and physical values
        from vaisdc_mj.sim.plants.mujoco_model import chain_record

        extra["chain"] = chain_record(chain)
    write_provenance(path, args.command, config, seed, extra)
