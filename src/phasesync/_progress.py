"""Progress: ``logging`` in the library (logger ``"phasesync"``, never prints) and progress
bars (tqdm, on stderr) for long loops, shown only when asked for.

The CLI turns both on; from Python, ``phasesync.design(..., progress=True)`` does, or
:func:`report_progress` as a context manager around any call.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Iterable, Iterator

__all__ = ["report_progress", "bar", "enabled"]

_STATE = {"bars": False}


def enabled() -> bool:
    """Progress bars are on."""
    return _STATE["bars"]


def bar(iterable: Iterable, desc: str, total: int | None = None) -> Iterable:
    """``iterable`` wrapped in a tqdm bar when progress is on (unchanged otherwise), on
    a terminal only: in a log file a bar is carriage returns on the line of whatever
    follows (a tester's ``grep -v it/s`` hid the error line)."""
    if not _STATE["bars"]:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, total=total, file=sys.stderr, leave=False,
                mininterval=0.5, dynamic_ncols=True, disable=None)


@contextlib.contextmanager
def report_progress(level: int = logging.INFO, bars: bool = True) -> Iterator[None]:
    """Log phasesync's stages to stderr with the elapsed time, and show progress bars.

    Examples
    --------
    >>> import phasesync as ps
    >>> with report_progress():      # doctest: +SKIP
    ...     d = ps.design(ps.paper_network())
    """
    t0 = time.perf_counter()

    class _Elapsed(logging.Formatter):
        def format(self, record):  # noqa: D102
            return f"[{time.perf_counter() - t0:6.1f}s] {record.getMessage()}"

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Elapsed())
    log = logging.getLogger("phasesync")
    old_level, old_bars = log.level, _STATE["bars"]
    log.addHandler(handler)
    log.setLevel(level)
    _STATE["bars"] = bars
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(old_level)
        _STATE["bars"] = old_bars
