"""BLAS threading for the filter's per-frame matrices (a few hundred rows).

At these sizes BLAS threads cost more than they gain, and on a shared machine a spinning
OpenBLAS thread pool can be ten times slower than one thread; the filter runs single-threaded
when threadpoolctl is installed.
"""

from __future__ import annotations

import contextlib

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover
    threadpool_limits = None


def single_threaded_blas() -> contextlib.AbstractContextManager:
    """Context manager limiting BLAS to one thread (a no-op without threadpoolctl)."""
    return threadpool_limits(1) if threadpool_limits is not None else contextlib.nullcontext()
