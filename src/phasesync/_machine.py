"""The machine's resources that bound what a computation may ask for."""

from __future__ import annotations

import os

__all__ = ["physical_memory"]


def physical_memory() -> float:
    """Bytes of physical memory (``inf`` where the system does not say)."""
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return float("inf")
