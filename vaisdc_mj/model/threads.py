"""How many threads the BLAS under numpy and scipy may use: one per process, by default.

The work here is small matrices (4 to 26 states, least squares of a few thousand rows)
spread over processes (a sweep's pool, the main job's VAE worker). OpenBLAS's threads
do not speed such products up, and its idle ones spin: on 2 cores they took 31 of the gap
stage's 120 s of CPU from the other process, for the same wall time. The thread count also
shapes numbers: threaded products round differently in their last bits (1e-16 to 1e-11 of
the gap oracles' discretised matrices), which the oracles' near-marginal LQR amplifies to
2e-4 of their IAE (CHANGELOG.md, 2026-12-18). So the command line sets one thread before
numpy loads, on every machine alike, and the count is part of the environment's
fingerprint (`vaisdc_mj.model.provenance.versions`). A user's own setting is kept.

Only the standard library is imported here: `vaisdc_mj.cli` calls `limit_blas_threads`
before its first import of numpy.
"""

from __future__ import annotations

import os

__all__ = ["BLAS_THREAD_VARS", "limit_blas_threads", "blas_threads"]

#: The variables OpenBLAS reads for its thread count, in its order of precedence.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def limit_blas_threads() -> str:
    """Set ``OPENBLAS_NUM_THREADS=1`` unless one of `BLAS_THREAD_VARS` is set; return it.

    Takes effect where numpy is not yet loaded: this process before its first import,
    and every process it starts (pool workers inherit the environment).

    Example:
        >>> limit_blas_threads() == blas_threads()
        True
    """
    if not any(os.environ.get(v) for v in BLAS_THREAD_VARS):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return blas_threads()


def blas_threads() -> str:
    """The BLAS thread count in effect, as provenance records it (a string).

    The value of the first of `BLAS_THREAD_VARS` that is set, else the CPUs this process
    may run on (OpenBLAS's default).
    """
    for v in BLAS_THREAD_VARS:
        if os.environ.get(v):
            return os.environ[v].strip()
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    return str(len(cpus) if cpus else os.cpu_count() or 1)
