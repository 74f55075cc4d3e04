"""One way to fan jobs out: in this process, on a local process pool, or on a Dask scheduler.

`evaluate` and `sweep` (and so `gap`) both run their jobs through `fan_out`. The local
pool's workers die with the process that started them, so a killed command leaves no
orphans: each worker asks the kernel for SIGKILL when its parent dies
(``PR_SET_PDEATHSIG`` on Linux) and a watchdog thread checks the parent's pid, for
systems without it. A worker that dies (killed, out of memory) breaks the pool; the
jobs not yet finished run again in a fresh pool, up to ``retries`` times.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from vaisdc_mj.model.errors import ConfigError

__all__ = ["WorkerDied", "check_scheduler", "die_with_parent", "fan_out"]

J = TypeVar("J")
R = TypeVar("R")

#: How often a worker's watchdog looks for its parent (s).
_WATCH_PERIOD = 0.5


class WorkerDied(RuntimeError):
    """Pool workers kept dying: the jobs left were not run (their results are not stored)."""


def check_scheduler(address: str, timeout: float = 10.0) -> None:
    """A one-line `ConfigError` unless a Dask scheduler answers at ``address``.

    A port that accepts connections but does not speak Dask's protocol is refused
    within ``timeout`` seconds (a plain TCP check would let the client hang).
    """
    import socket
    from urllib.parse import urlparse

    u = urlparse(address if "://" in address else f"tcp://{address}")
    try:
        host, port = u.hostname, u.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise ConfigError(f"scheduler address {address!r} is not HOST:PORT or tcp://HOST:PORT")
    try:
        with socket.create_connection((host, port), timeout=5) as sock:
            # A Dask scheduler sends its handshake as soon as a connection opens; a port
            # that says nothing is something else (the client would wait on it for ever).
            sock.settimeout(timeout)
            try:
                first = sock.recv(8)
            except TimeoutError:
                first = b""
    except OSError as e:
        raise ConfigError(f"scheduler {address!r} is unreachable: {e.strerror or e}") from None
    if len(first) < 8:
        raise ConfigError(
            f"scheduler {address!r} did not answer as a Dask scheduler within {timeout:g} s"
        )


def die_with_parent(parent: int) -> None:
    """Pool initializer: end this worker when ``parent`` is gone."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the call above
        os._exit(1)

    def watch() -> None:
        ev = threading.Event()
        while not ev.wait(_WATCH_PERIOD):
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="vaisdc-parent-watch", daemon=True).start()


def fan_out(
    fn: Callable[[J], R],
    jobs: Iterable[J],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    retries: int = 2,
    before_fork: Callable[[], None] | None = None,
) -> Iterator[tuple[J, R]]:
    """Yield ``(job, fn(job))`` for every job, each as it finishes (any order).

    Args:
        fn: A picklable function of one job.
        jobs: The jobs.
        workers: Local processes (1: in this process).
        scheduler: A Dask scheduler address; then ``workers`` is ignored.
        retries: How many times a broken local pool is replaced before `WorkerDied`.
        before_fork: Called once before the pool forks (warm caches the workers inherit).

    Raises:
        WorkerDied: The local pool broke more than ``retries`` times.

    Example:
        >>> sorted(r for _, r in fan_out(abs, [-2, 1, -3]))
        [1, 2, 3]
    """
    jobs = list(jobs)
    if scheduler is not None:
        from distributed import Client, as_completed

        with Client(scheduler, timeout=10) as client:
            futures = {client.submit(fn, j, pure=False): j for j in jobs}
            for f in as_completed(futures):
                yield futures[f], f.result()
        return
    if workers <= 1 or len(jobs) <= 1:
        for j in jobs:
            yield j, fn(j)
        return
    yield from _pool(fn, jobs, workers, retries, before_fork)


def _pool(fn, jobs, workers, retries, before_fork):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # fork: workers start with the modules already imported (spawn costs ~2 s each).
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    if ctx is not None and before_fork is not None:
        before_fork()
    pending = list(enumerate(jobs))
    breaks = 0
    while pending:
        done: set[int] = set()
        try:
            with ProcessPoolExecutor(
                max_workers=min(workers, len(pending)),
                mp_context=ctx,
                initializer=die_with_parent,
                initargs=(os.getpid(),),
            ) as pool:
                futures = {pool.submit(fn, j): (i, j) for i, j in pending}
                try:
                    for f in as_completed(futures):
                        i, j = futures[f]
                        res = f.result()
                        done.add(i)
                        yield j, res
                except BrokenProcessPool:
                    # Keep what finished before the break; run the rest again.
                    for f, (i, j) in futures.items():
                        ok = f.done() and not f.cancelled() and f.exception() is None
                        if i not in done and ok:
                            done.add(i)
                            yield j, f.result()
                    raise
            pending = []
        except BrokenProcessPool:
            breaks += 1
            pending = [(i, j) for i, j in pending if i not in done]
            if breaks > retries:
                raise WorkerDied(
                    f"a pool worker died {breaks} times (killed or out of memory); "
                    f"{len(pending)} jobs were not run"
                ) from None
