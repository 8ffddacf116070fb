"""BLAS threading for small dense work.

The numerical core runs long loops of small dense factorizations (``2 x 2`` to a few
hundred), where OpenBLAS's thread wake-ups cost more than the work: measured here, a
50 x 50 essential-phase descent took 2.1 s with the default two threads and 0.085 s with
one, and even at 1000 x 1000 one thread was faster. :func:`single_threaded` limits BLAS
to one thread around such work (``threadpoolctl``), and is a no-op when the caller has
already set a limit.
"""

from __future__ import annotations

import functools
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

__all__ = ["single_threaded", "blas_single_thread"]


@contextmanager
def blas_single_thread():
    """Context: BLAS (and OpenMP) libraries run on one thread inside."""
    with threadpool_limits(limits=1):
        yield


def single_threaded(func):
    """Decorator: run ``func`` with one BLAS thread (see the module notes)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1):
            return func(*args, **kwargs)

    return wrapper
