"""The benchmarks by name: ``vaisdc-mj bench WHAT`` runs ``BENCHES[WHAT]``.

Each entry names its function (imported when run: `bench cli` must import nothing
heavy itself, since it times the command line) and whether it takes ``episodes``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.model.plugins import resolve

__all__ = ["BENCHES", "check_bench", "run_bench"]

#: name -> "module:function" of the benchmark.
BENCHES: dict[str, str] = {
    "mpc": "vaisdc_mj.bench.mpc_bench:bench_mpc",
    "sim": "vaisdc_mj.bench.sim_bench:bench_sim",
    "render": "vaisdc_mj.bench.render_bench:bench_render",
    "vae": "vaisdc_mj.bench.vae_bench:bench_vae",
    "sweep": "vaisdc_mj.bench.sweep_bench:bench_sweep",
    "eval": "vaisdc_mj.bench.eval_bench:bench_eval",
    "flex": "vaisdc_mj.bench.flex_bench:bench_flex",
    "cli": "vaisdc_mj.bench.startup:bench_cli",
}


def check_bench(what: str, vae: str | None = None) -> str | None:
    """Refuse a bad request before any bench runs; the VAE bench's checkpoint (or None)."""
    check_choice("benchmark", what, BENCHES)
    if vae is not None and what != "vae":
        raise ConfigError(f"--vae applies to `bench vae`, not `bench {what}`")
    if what != "vae":
        return None
    from vaisdc_mj.controllers.decoder import load_decoder
    from vaisdc_mj.controllers.vae_mpc import DEFAULT_CHECKPOINT

    checkpoint = str(vae or DEFAULT_CHECKPOINT)
    load_decoder(checkpoint)  # a missing or broken checkpoint fails before the bench
    return checkpoint


def run_bench(
    what: str,
    *,
    repeats: int = 3,
    episodes: int = 1000,
    checkpoint: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run benchmark ``what``; its JSON-ready record."""
    run = resolve(BENCHES[what])
    if what == "vae":
        return run(checkpoint, progress=progress)
    kw = {"episodes": episodes} if what == "eval" else {}
    return run(repeats=repeats, progress=progress, **kw)
