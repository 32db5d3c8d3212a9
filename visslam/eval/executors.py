"""Where Monte Carlo runs execute: local processes or a Dask cluster, behind one interface.

Both take a picklable ``fn`` and its tasks and yield results as runs finish; workers use
single-threaded BLAS (one run per core beats threads fighting over two cores).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

from visslam.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")
_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _ignore_interrupts() -> None:
    """Worker initializer: Ctrl-C (and a terminal's SIGTERM/SIGHUP) is the parent's to handle;
    a worker killed mid-import would print its own traceback."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)


def _submit_uninterrupted(pool: ProcessPoolExecutor, fn: Callable[[T], R], tasks: list[T]) -> list:
    """Submit every task with interrupts held back: the submits start the workers, and an
    interrupt while a worker is still being started frees the queues it is about to open (it
    then dies with a traceback on the user's terminal). A held interrupt is raised right after,
    when shutting the pool down waits for every started worker. (A signal mask would not do:
    a process-directed signal goes to any thread that does not block it.)"""
    import signal

    held: list[int] = []
    try:
        previous = {s: signal.signal(s, lambda signum, frame: held.append(signum))
                    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    except ValueError:  # not the main thread: signals are not ours to handle
        return [pool.submit(fn, t) for t in tasks]
    try:
        return [pool.submit(fn, t) for t in tasks]
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if held:
            raise KeyboardInterrupt


def map_local(fn: Callable[[T], R], tasks: list[T], workers: int,
              on_abort: Callable[[], object] | None = None) -> Iterator[R]:
    """``fn(task)`` for every task in ``workers`` local processes, yielded as they finish.

    ``workers == 1`` runs in this process (no pickling; monkeypatches apply). On the first
    failure (or Ctrl-C) ``on_abort`` is called (e.g. to stop the programs the running tasks
    wait for), the remaining tasks are cancelled and the error propagates.
    """
    if workers == 1:  # in-process: no pickling, and test monkeypatches apply
        for t in tasks:
            yield fn(t)
        return
    import multiprocessing

    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    os.environ.update({k: "1" for k in _THREAD_ENV})  # inherited by the fresh interpreters
    try:
        # forkserver: workers start from a clean interpreter (single-threaded BLAS), not a
        # copy of a parent that may hold threads or large arrays
        ctx = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_interrupts) as pool:
            try:
                futures = _submit_uninterrupted(pool, fn, tasks)
                for fut in as_completed(futures):
                    yield fut.result()
            except BaseException:  # first failure (or Ctrl-C): do not start the remaining runs
                if on_abort is not None:
                    on_abort()
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def map_dask(fn: Callable[[T], R], tasks: list[T], address: str, workers: int,
             on_abort: Callable[[], object] | None = None) -> Iterator[R]:
    """``fn(task)`` for every task on a Dask cluster, yielded as they finish.

    ``address`` is a scheduler address, or "local" for a LocalCluster of ``workers``
    single-threaded processes. dask is an optional extra: imported here, with a one-line
    :class:`ConfigError` when missing or unreachable.
    """
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError("--dask needs dask.distributed, an optional extra: pip install 'visslam[dask]'") from None
    cluster = None
    try:
        if address == "local":
            # silence_logs: a failed run is reported once, as one line, not also as the
            # worker's logged traceback
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, env={k: "1" for k in _THREAD_ENV},
                                   silence_logs=logging.CRITICAL)
            client = Client(cluster)
        else:
            client = Client(address, timeout="20s")
    except OSError as exc:
        raise ConfigError(f"--dask {address}: cannot connect ({exc})") from None
    try:
        futures = client.map(fn, tasks, pure=False)
        try:
            for fut in dask_completed(futures):
                yield fut.result()
        except BaseException:
            if on_abort is not None:
                on_abort()
            client.cancel(futures)
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
