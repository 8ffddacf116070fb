"""Threads: BLAS for dense work, a pool for large sparse products.

The numerical core runs long loops of small dense factorizations (``2 x 2`` to a few
hundred), where OpenBLAS's thread wake-ups cost more than the work: measured here, a
50 x 50 essential-phase descent took 2.1 s with the default two threads and 0.085 s with
one, and on that busy machine even at 1000 x 1000 one thread was faster.
:func:`single_threaded` limits BLAS to one thread around such work (``threadpoolctl``),
and is a no-op when the caller has already set a limit.

Large sparse products go the other way: :func:`parallel_products` cuts CSR matrices into
row blocks and multiplies them on a small thread pool (scipy's sparse kernels release the
GIL), one column at a time on long vectors (:func:`times_rows`). At ``10^6`` rows and
``6 10^6`` entries, the pair ``A X``, ``A^T X`` with four float32 columns took 112 ms as
row blocks on two threads with scipy's kernel for several columns, and 54-62 ms one
column at a time (2026-12-24; 107 ms serially in an earlier measurement). Dense
factorizations of order ``DENSE_PARALLEL`` and more get every core as BLAS threads
while the machine is otherwise idle (:func:`blas_threads_for`): faster on a quiet
machine, twice as slow beside another job.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from contextvars import ContextVar
from typing import ParamSpec, TypeVar

import numpy as np
import scipy.sparse as sp
from threadpoolctl import ThreadpoolController, threadpool_limits

__all__ = ["single_threaded", "blas_single_thread", "blas_threads_for", "threads_now",
           "blas_threads_for_product", "dense_threads",
           "pinned_dense_threads", "cores_idle", "usable_cores", "RowBlocks",
           "parallel_products", "parallel_matmul", "times_rows", "on_cuts",
           "reduction_cuts", "summed_on_pieces"]

P = ParamSpec("P")
R = TypeVar("R")

#: Rows from which a sparse product is split across threads (below, thread hand-offs
#: cost more than they save).
PARALLEL_ROWS = 100_000
#: At most this many threads, and no more than the cores this process may use.
MAX_WORKERS = 4

_POOL: dict[int, ThreadPoolExecutor] = {}  # by process id: a forked child makes its own


def _usable_cpus() -> set[int] | None:
    """The CPUs this process may use (its affinity), ``None`` off Linux."""
    try:
        return set(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return None


def usable_cores() -> int:
    """How many cores this process may use (the CPU count off Linux)."""
    cpus = _usable_cpus()
    return len(cpus) if cpus is not None else os.cpu_count() or 1


def workers() -> int:
    """Threads for large sparse products: the usable cores, at most ``MAX_WORKERS``."""
    return max(1, min(MAX_WORKERS, usable_cores()))


def _pool() -> ThreadPoolExecutor:
    """The process's pool (a forked child does not reuse the parent's threads)."""
    pid = os.getpid()
    if pid not in _POOL:
        _POOL.clear()
        _POOL[pid] = ThreadPoolExecutor(workers(), thread_name_prefix="phasesync")
    return _POOL[pid]


class RowBlocks:
    """A CSR matrix held as row blocks, fixed pieces when it is large
    (``PARALLEL_ROWS``), for :func:`parallel_products`.

    Parameters
    ----------
    M : sparse matrix
        Converted to CSR (a CSC view such as ``A.T`` is transposed once here: a CSC
        product scatters into the whole output and cannot be split by rows).
    rows : list of (int, int), optional
        The row ranges (default :func:`reduction_cuts`): another matrix's, to work on both by
        the same pieces.
    """

    def __init__(self, M, rows: list[tuple[int, int]] | None = None):
        M = sp.csr_matrix(M)
        self.shape = M.shape
        self.dtype = M.dtype
        self.rows = reduction_cuts(M.shape[0]) if rows is None else rows
        # views of M's arrays (only the row pointers are copied)
        ip, m = M.indptr, M.shape[1]
        self.blocks = [sp.csr_matrix((M.data[ip[a]:ip[b]], M.indices[ip[a]:ip[b]],
                                      ip[a:b + 1] - ip[a]), shape=(b - a, m))
                       for a, b in self.rows] if len(self.rows) > 1 else [M]
        self._start = {a: k for k, (a, _) in enumerate(self.rows)}

    def __matmul__(self, X):
        return parallel_products([self], X)[0]

    def at(self, a: int):
        """The block whose rows start at ``a`` (work on the pieces of :func:`on_cuts`
        with ``cuts=self.rows`` finds its block so)."""
        return self.blocks[self._start[a]]

    def astype(self, dtype) -> RowBlocks:
        """The same blocks with their values cast (index arrays shared: no transpose or
        slicing again)."""
        return self._with_values(lambda x: x.astype(dtype), dtype)

    def absolute(self) -> RowBlocks:
        """The blocks of ``|M|`` (entry by entry; index arrays shared)."""
        return self._with_values(np.abs, self.dtype)

    def _with_values(self, fn, dtype) -> RowBlocks:
        out = object.__new__(RowBlocks)
        out.shape, out.dtype, out.rows = self.shape, np.dtype(dtype), self.rows
        out._start = self._start
        out.blocks = [sp.csr_matrix((fn(B.data), B.indices, B.indptr), shape=B.shape)
                      for B in self.blocks]
        return out


#: Pieces of a reduction over rows (sums of per-piece partial results) from
#: ``PARALLEL_ROWS`` rows on: fixed, whatever the cores, so that the rounding of such a
#: sum, and every result computed from it, is the same on every machine.
REDUCTION_PIECES = 4


def _ranges(n: int, parts: int) -> list[tuple[int, int]]:
    """``[a, b)`` ranges cutting ``n`` into ``parts`` (one below ``PARALLEL_ROWS``)."""
    c = np.linspace(0, n, (parts if n >= PARALLEL_ROWS else 1) + 1).astype(int)
    return [(int(a), int(b)) for a, b in zip(c[:-1], c[1:], strict=True)]


def reduction_cuts(n: int) -> list[tuple[int, int]]:
    """``[a, b)`` ranges for work on ``n`` rows, reductions and disjoint pieces alike:
    :data:`REDUCTION_PIECES` of them from ``PARALLEL_ROWS`` on, one below (independent
    of :func:`workers`). Not one per worker: the bits of a piece's product can depend on
    its shape (OpenBLAS picks kernels by size; on an AMD EPYC, pieces cut per worker
    gave four different brackets for 1 to 4 cores)."""
    return _ranges(n, REDUCTION_PIECES)


def summed_on_pieces(fn, n: int) -> tuple:
    """``fn(a, b)`` (a tuple of arrays, or of ``None``) on the fixed pieces of
    :func:`reduction_cuts` ``(n)``, on the pool, summed entry by entry in the pieces'
    order: the same bits whatever the cores."""
    found: dict = {}

    def work(a: int, b: int) -> None:
        found[a] = fn(a, b)

    on_cuts(work, n, cuts=reduction_cuts(n))
    parts = [found[a] for a in sorted(found)]
    return tuple(None if xs[0] is None else sum(xs[1:], xs[0])
                 for xs in zip(*parts, strict=True))


def on_cuts(fn, n: int, cuts: list[tuple[int, int]] | None = None) -> None:
    """``fn(a, b)`` for every range ``[a, b)`` of ``cuts`` (default :func:`reduction_cuts` ``(n)``;
    a :class:`RowBlocks`' ``rows`` for work on its blocks), on the pool (serially when
    there is one range); ``fn`` must write disjoint pieces."""
    cuts = reduction_cuts(n) if cuts is None else cuts
    if len(cuts) == 1:
        fn(0, n)
        return
    futures = [_pool().submit(fn, a, b) for a, b in cuts]
    for f in futures:
        f.result()


def parallel_matmul(T, V, out) -> None:
    """``out[...] = T @ V`` for a small ``T`` and a wide ``V`` (``(k, n)``), the columns
    cut across the pool (a BLAS thread limit stays in force for each piece)."""
    on_cuts(lambda a, b: np.matmul(T, V[:, a:b], out=out[:, a:b]), V.shape[1])


#: Vector length from which :func:`times_rows` multiplies one vector at a time. scipy's
#: kernel for several right-hand sides gathers whole rows of ``X``; once ``X`` leaves the
#: cache it is latency-bound: with six entries a row and four columns (AMD EPYC, 32 MiB
#: L3) it took 7.8 / 50 / 97 ms at 3 10^5 / 4 10^5 / 10^6 rows, one vector at a time
#: 17 / 30 / 63 ms (float64; float32 alike).
COLUMNWISE_ROWS = 350_000


def times_rows(B, Xt, out_t) -> None:
    """``out_t[...] = (B @ Xt^T)^T`` for vectors held as contiguous rows ``Xt`` (``(k,
    n)``; ``out_t``'s rows may be strided views): one vector at a time from
    :data:`COLUMNWISE_ROWS` columns of ``B`` on, else by one product with all of them
    (the same sums in the same order either way, bit for bit)."""
    if B.shape[1] < COLUMNWISE_ROWS:
        out_t[...] = (B @ np.ascontiguousarray(Xt.T)).T
        return
    for k in range(Xt.shape[0]):
        out_t[k] = B @ Xt[k]


def parallel_products(mats: list[RowBlocks], X) -> list:
    """``[M @ X for M in mats]``, every row block of every matrix a task on the pool
    (serial when each matrix is a single block; one column at a time on long vectors,
    :func:`times_rows`)."""
    if all(len(M.blocks) == 1 for M in mats):
        return [M.blocks[0] @ X for M in mats]
    X = np.asarray(X)
    outs = [np.empty((M.shape[0],) + X.shape[1:], dtype=np.result_type(M.dtype, X.dtype))
            for M in mats]
    if X.ndim == 2 and X.shape[0] >= COLUMNWISE_ROWS:
        Xt = np.ascontiguousarray(X.T)

        def work(B, out):
            times_rows(B, Xt, out.T)
    else:
        def work(B, out):
            out[...] = B @ X

    futures = [_pool().submit(work, B, out[a:b])
               for M, out in zip(mats, outs, strict=True)
               for B, (a, b) in zip(M.blocks, M.rows, strict=True)]
    for f in futures:
        f.result()
    return outs


#: Matrix order from which dense factorizations get every worker as BLAS threads when
#: the cores are idle: at 1000 x 1000 two threads took 12 / 50 / 46 ms for a Cholesky /
#: inverse / eigvalsh against 22 / 84 / 78 ms with one (quiet 2-core machine); below a
#: few hundred the wake-ups cost more than they save.
DENSE_PARALLEL = 500


#: Seconds over which :func:`cores_idle` samples the kernel's CPU counters while this
#: thread sleeps (the counters tick at 100 Hz: 10 ticks on two cores).
IDLE_SAMPLE = 0.05


def _cpu_ticks(cpus: set[int]) -> tuple[int, int] | None:
    """``(idle, total)`` clock ticks summed over ``cpus`` (``/proc/stat``; ``None``
    elsewhere)."""
    try:
        with open("/proc/stat") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    idle = total = 0
    for line in lines:
        name, _, rest = line.partition(" ")
        if not (name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus):
            continue
        ticks = [int(v) for v in rest.split()[:8]]  # user .. steal
        if len(ticks) < 5:
            return None
        idle += ticks[3] + ticks[4]  # idle, iowait
        total += sum(ticks)
    return (idle, total) if total else None


def _own_seconds() -> float:
    """CPU seconds this process (all its threads) has used."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _tick_rate() -> float:
    """Clock ticks per second of ``/proc/stat``."""
    try:
        return float(os.sysconf("SC_CLK_TCK"))
    except (AttributeError, ValueError, OSError):
        return 100.0


def _load_says_idle() -> bool:
    """The one-minute load average below ``cores - 0.5`` (this process counting about 1;
    a run that just ended counts too); ``False`` where it is unknown."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return False
    return load < usable_cores() - 0.5


def cores_idle() -> bool:
    """Whether the usable cores are idle but for this process: other processes took less
    than half a core over :data:`IDLE_SAMPLE` seconds during which this thread slept (the
    kernel's counters, less this process's own use: its BLAS threads spin for a while
    after a threaded call), or, without them, by the load average (which also counts this
    process's own recent threads: back-to-back runs read as busy). Threads on a core that
    another job holds wait for it: the exact follower phase of 1000 agents took 300 s on
    two BLAS threads beside another job and 137 s on one (110 s and 116-120 s quiet)."""
    import time

    cpus = _usable_cpus()
    if cpus is None:
        return _load_says_idle()
    first, own = _cpu_ticks(cpus), _own_seconds()
    if first is None:
        return _load_says_idle()
    time.sleep(IDLE_SAMPLE)
    second, own = _cpu_ticks(cpus), _own_seconds() - own
    if second is None or second[1] <= first[1]:
        return _load_says_idle()
    # ticks the other processes used: all busy ticks less this process's own (its BLAS
    # threads spin for a while after a threaded call: counted, they read as another job)
    per_cpu = (second[1] - first[1]) / len(cpus)
    others = (second[1] - first[1]) - (second[0] - first[0]) - own * _tick_rate()
    return others < 0.5 * per_cpu


#: The BLAS threads of large dense work fixed by :func:`pinned_dense_threads`: a one-item
#: list, empty until the first large work inside asks (``None`` outside any pin: decided
#: at each :func:`blas_threads_for`).
_PINNED: ContextVar[list | None] = ContextVar("phasesync_dense_threads", default=None)


#: Multiply-adds from which one matrix product gets every idle core
#: (:func:`blas_threads_for_product`): ``(400 x 200) @ (200 x 400)`` complex took 5.8 ms
#: on one thread and 3.4 ms on two, ``(400 x 20) @ (20 x 400)`` 0.8 and 1.0 ms (AMD
#: EPYC, 2 cores).
PRODUCT_PARALLEL = 10_000_000


def _idle_threads() -> int:
    """Every worker while the cores are idle (:func:`cores_idle`), or as pinned by an
    enclosing :func:`pinned_dense_threads`; else one."""
    if workers() == 1:
        return 1
    pinned = _PINNED.get()
    if pinned is None:
        return threads_now()
    if not pinned:
        pinned.append(threads_now())
    return pinned[0]


def threads_now() -> int:
    """Every usable core when they are idle (:func:`cores_idle`), else one."""
    return workers() if cores_idle() else 1


def dense_threads(n: int) -> int:
    """BLAS threads for dense work of order ``n``: :func:`_idle_threads` from
    ``DENSE_PARALLEL`` on, one below."""
    return 1 if n < DENSE_PARALLEL else _idle_threads()


_CONTROLLER: dict[int, ThreadpoolController] = {}  # by process id


def _controller() -> ThreadpoolController:
    """The process's threadpool controller, made on first use (a context of
    ``threadpool_limits`` scans the loaded libraries: 0.25 ms, against 9 us for a kept
    controller's ``limit``; libraries loaded later keep the enclosing limit)."""
    pid = os.getpid()
    ctl = _CONTROLLER.get(pid)
    if ctl is None:
        _CONTROLLER.clear()
        ctl = _CONTROLLER[pid] = ThreadpoolController()
    return ctl


@contextmanager
def pinned_dense_threads():
    """Context: the idle-cores decision of :func:`dense_threads` taken once, when the first
    large work inside asks (small problems never sample), for every
    :func:`blas_threads_for` inside. Decided at each factor by the load average, the count
    flipped within one diversity (its own threads raised the load), and with it the
    rounding and the path (4 or 5 solves of an m = 50 set, 53 or 73 s). An enclosing pin
    is kept."""
    if _PINNED.get() is not None:
        yield
        return
    token = _PINNED.set([])
    try:
        yield
    finally:
        _PINNED.reset(token)


@contextmanager
def blas_threads_for(n: int):
    """Context: BLAS on :func:`dense_threads` ``(n)`` threads."""
    with _controller().limit(limits=dense_threads(n)):
        yield


@contextmanager
def blas_threads_for_product(m: int, k: int, n: int):
    """Context for one ``(m x k) @ (k x n)`` product: :func:`_idle_threads` BLAS threads
    from ``PRODUCT_PARALLEL`` multiply-adds on, one below (the small products around
    it stay on one thread: at d = 800 the barrier's assembly took twice as long with
    all of them on two)."""
    with _controller().limit(limits=_idle_threads() if m * k * n >= PRODUCT_PARALLEL
                             else 1):
        yield


@contextmanager
def blas_single_thread():
    """Context: BLAS (and OpenMP) libraries run on one thread inside."""
    with threadpool_limits(limits=1):
        yield


def single_threaded(func: Callable[P, R]) -> Callable[P, R]:
    """Decorator: run ``func`` with one BLAS thread (see the module notes), its large
    dense work (:func:`blas_threads_for`) on threads decided once, on entry
    (:func:`pinned_dense_threads`). The wrapper keeps ``func``'s signature for type
    checkers."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with pinned_dense_threads(), threadpool_limits(limits=1):
            return func(*args, **kwargs)

    return wrapper
