"""The figures of a design drawn on other processes while the command writes the rest.

The design itself runs on one core (:func:`phasesync._threads.single_threaded`), and a
command then spent a quarter of its time on matplotlib: on the embedded example 1.4 s of
4.9 s, 0.45 s of it importing matplotlib and networkx. A :class:`FigureWorker` (opt-in, from Python:
``write_outputs(..., worker=FigureWorker())``; the command does not use it: it saved
0.1-0.2 s, and a tester found the command could hang on a double Ctrl-C, leave the worker
behind when killed alone, and run an unguarded script twice) starts a
process (:data:`WORKERS`) when the command starts (``spawn``: a fork of a process with
BLAS threads is unsafe): it imports matplotlib on the core the design leaves idle, then
draws the figures it is sent while the command writes ``design.json`` and ``report.md``.
Measured on the embedded example (AMD EPYC, 2 cores): 4.65-4.90 s wall, against
4.75-5.0 s drawing here and 3.4-3.5 s without figures.

A job is sent pickled, and small: the trajectories figures get the agents they show, not
the whole simulation. A job whose arguments do not pickle (a user's nonlinearity in a
network), or exceed :data:`MAX_PAYLOAD`, is drawn in this process, and so is every job
when no worker runs (one core, ``--no-figures``, workers that failed to start or ended).
What a figure function logs (``phasesync``) or warns in a worker is replayed here.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["FigureJob", "FigureWorker", "draw"]

log = logging.getLogger("phasesync")

#: Worker processes. Two, at niceness 10 (their imports on the idle core), drew the
#: embedded example's figures in 0.8-1.0 s instead of 1.3 s (4.34-4.57 s wall against
#: 4.65-4.90 s), but a niced process starves on a busy machine (22 s for the same figures
#: at a load of 4.6), and its niceness cannot be undone without privileges; two at the
#: command's priority slow the design as much as they save.
WORKERS = 1
#: Pickled arguments of a job, in bytes, above which it is drawn in this process.
MAX_PAYLOAD = 32 * 2**20


@dataclass(frozen=True)
class FigureJob:
    """``func(*args, path=path, **kwargs)``: one figure, saved to ``path``."""

    key: str
    path: Path
    func: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)


@contextlib.contextmanager
def _sigint_ignored():
    """``SIGINT`` ignored while the workers start (from the main thread; elsewhere as
    is): an ignored signal stays ignored through ``exec``, and Python then installs no
    handler of its own, so Ctrl-C reaches the command alone, which shuts the workers down;
    a worker prints no traceback of its own."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _warm() -> None:
    """Worker start: the imports of the figures."""
    import networkx  # noqa: F401

    from . import _plots

    _plots._plt()


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[tuple[int, str]] = []

    def emit(self, record):  # noqa: D102
        self.records.append((record.levelno, record.getMessage()))


def _run(payload: bytes):
    """Draw one pickled job; return what it logged and warned."""
    func, path, args, kwargs = pickle.loads(payload)
    logger = logging.getLogger("phasesync")
    handler, level, propagate = _Records(), logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    logger.propagate = False
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            func(*args, path=path, **kwargs)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        logger.propagate = propagate
        from . import _plots

        _plots._plt().close("all")
    return handler.records, [(str(w.message), w.category, w.filename, w.lineno)
                             for w in caught]


def _main_importable() -> bool:
    """A spawned process re-imports the main module (by name, or by path): a main read
    from stdin or a ``-c`` string has neither, and the child would fail with a traceback."""
    import sys

    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and getattr(spec, "name", None):
        return True
    path = getattr(main, "__file__", None)
    return path is None or os.path.isfile(path)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class FigureWorker:
    """Processes (one) that import matplotlib at once and then draw :class:`FigureJob` s.

    Use as a context manager around the command. Only with two cores or more; workers
    that cannot start are a debug line, and :func:`draw` then draws in this process.
    """

    def __init__(self) -> None:
        self.pool: cf.ProcessPoolExecutor | None = None
        if _cores() < 2 or not _main_importable():
            return
        with _sigint_ignored():  # inherited through exec: Ctrl-C is the command's
            try:
                self.pool = cf.ProcessPoolExecutor(
                    max_workers=WORKERS, mp_context=multiprocessing.get_context("spawn"),
                    initializer=_warm)
                for _ in range(WORKERS):  # starts the processes (a pool starts them on demand)
                    self.pool.submit(time.sleep, 0.2)
            except (OSError, RuntimeError) as exc:
                log.debug("figures: no worker process (%s); drawing them here", exc)
                self.close()

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers (jobs not started are cancelled)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def draw(jobs: Sequence[FigureJob], worker: FigureWorker | None = None,
         meanwhile: Callable[[], None] | None = None) -> None:
    """Draw every job: on ``worker`` where it can, here otherwise; ``meanwhile`` runs here
    while the workers draw (the command writes its other files)."""
    sent: list[tuple[FigureJob, cf.Future]] = []
    here: list[FigureJob] = []
    pool = None if worker is None else worker.pool
    for job in jobs:
        payload = None
        if pool is not None:
            try:
                payload = pickle.dumps((job.func, job.path, job.args, job.kwargs),
                                       protocol=pickle.HIGHEST_PROTOCOL)
            except (pickle.PicklingError, TypeError, AttributeError):
                payload = None
        if pool is None or payload is None or len(payload) > MAX_PAYLOAD:
            here.append(job)
            continue
        try:
            sent.append((job, pool.submit(_run, payload)))
        except (RuntimeError, cf.process.BrokenProcessPool):
            here.append(job)
    if meanwhile is not None:
        meanwhile()
    for job in here:
        job.func(*job.args, path=job.path, **job.kwargs)
    drew_here = bool(here)
    for job, future in sent:
        try:
            records, caught = future.result()
        except Exception as exc:  # noqa: BLE001 - a worker that ended, or a job that
            # failed there (its arguments did not unpickle): drawn here, where an error
            # of the figure itself is raised as it would be without workers
            log.debug("figures: %s on a worker (%s); drawing it here", job.path.name,
                      type(exc).__name__)
            job.func(*job.args, path=job.path, **job.kwargs)
            drew_here = True
            continue
        for level, message in records:
            log.log(level, "%s", message)
        for message, category, filename, lineno in caught:
            warnings.warn_explicit(message, category, filename, lineno)
    if drew_here:
        from . import _plots

        _plots._plt().close("all")
