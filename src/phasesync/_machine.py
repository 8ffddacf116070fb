"""The machine's resources that bound what a computation may ask for."""

from __future__ import annotations

import os

__all__ = ["physical_memory", "available_memory"]


def physical_memory() -> float:
    """Bytes of physical memory (``inf`` where the system does not say)."""
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return float("inf")


def available_memory() -> float:
    """Bytes of memory available to new processes: ``MemAvailable`` of
    ``/proc/meminfo`` (free memory and reclaimable caches), else :func:`physical_memory`."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return physical_memory()
