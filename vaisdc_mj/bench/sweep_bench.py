"""Benchmark ``vaisdc-mj bench sweep``.

Sweep throughput on 1 and 2 local workers and through a Dask LocalCluster.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from vaisdc_mj.model.provenance import environment

SWEEP_TARGETS = {"two_over_one_workers_min": 1.7, "dask_over_local_min": 0.85}


def bench_sweep(
    *, runs: int = 24, repeats: int = 1, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Sweep throughput (runs/s) on 1 and 2 local workers and through a Dask LocalCluster.

    The Dask target is checked on warm workers (``dask_2``); ``dask_2_cold`` is the
    first pass on a fresh cluster.

    Long: the three schedulers (1 and 2 local workers, Dask) run the same sweep back to
    back, one record.
    """
    import tempfile
    from pathlib import Path

    from distributed import LocalCluster

    from vaisdc_mj.studies.runs.sweep import run_sweep

    say = progress or (lambda _m: None)
    cfgs = [
        {
            "controller": "lqr",
            "seed": k,
            "plant": {"kind": "mujoco", "segments": 3, "tissue": "ideal"},
            "scenario": {"preset": "runout", "duration": 2.0},
        }
        for k in range(runs)
    ]
    out: dict[str, Any] = {"runs": runs}
    with tempfile.TemporaryDirectory() as tmp:
        for key, kw in (("local_1", {"workers": 1}), ("local_2", {"workers": 2})):
            say(key)
            t0 = time.perf_counter()
            run_sweep(cfgs, Path(tmp) / f"{key}.sqlite", **kw)
            out[key] = runs / (time.perf_counter() - t0)
        # The local pool forks from this warm process; Dask workers start cold (imports,
        # compiled kernels, model caches). The first pass on a fresh cluster measures that
        # cold start; the second, the same sweep on the now warm workers: a long-lived
        # cluster's throughput, the fair match for the forked pool. Both are reported.
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cl:
            for key in ("dask_2_cold", "dask_2"):
                say(f"dask LocalCluster, 2 workers ({'cold' if key.endswith('cold') else 'warm'})")
                t0 = time.perf_counter()
                run_sweep(cfgs, Path(tmp) / f"{key}.sqlite", scheduler=cl.scheduler_address)
                out[key] = runs / (time.perf_counter() - t0)
    ratios = {
        "two_over_one_workers": out["local_2"] / out["local_1"],
        "dask_over_local": out["dask_2"] / out["local_2"],
        "dask_cold_over_local": out["dask_2_cold"] / out["local_2"],
    }
    met = {
        "two_over_one_workers_min": ratios["two_over_one_workers"]
        >= SWEEP_TARGETS["two_over_one_workers_min"],
        "dask_over_local_min": ratios["dask_over_local"] >= SWEEP_TARGETS["dask_over_local_min"],
    }
    return {
        "benchmark": "sweep",
        "results": {"runs_per_s": out},
        "ratios": ratios,
        "targets": SWEEP_TARGETS,
        "met": met,
        **environment(),
    }
