"""How many threads the BLAS under numpy and scipy may use: one per process, by default.

The work here is small matrices (4 to 26 states, least squares of a few thousand rows)
spread over processes (a sweep's pool, the main job's VAE worker). OpenBLAS's threads
do not speed such products up, and its idle ones spin: on 2 cores they took 31 of the gap
stage's 120 s of CPU from the other process, for the same wall time (CHANGELOG.md,
2026-12-18). The command line sets one thread before numpy loads; a user's own setting
is kept. Results are the same bits with one thread or several (checked on the main job).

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
    """The BLAS thread setting in effect, as provenance records it.

    ``"NAME=VALUE"`` of the first of `BLAS_THREAD_VARS` that is set, else ``"default"``
    (OpenBLAS then uses every CPU).
    """
    for v in BLAS_THREAD_VARS:
        if os.environ.get(v):
            return f"{v}={os.environ[v]}"
    return "default"
