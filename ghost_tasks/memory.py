"""Handing the heap a work unit freed back to the operating system."""

from __future__ import annotations

import ctypes
import logging

logger = logging.getLogger(__name__)


def release_freed_heap() -> bool:
    """Return freed heap pages to the OS (glibc's `malloc_trim(0)`, as Dask's workers do).

    glibc keeps what COLMAP's threads free in its arenas, and the next unit does not reuse all
    of it: labeling a 1200-frame clip's four units in one process peaked at 1030 MiB and a
    2400-frame clip's eight at 1442 MiB (benchmarks/label_scaling.py); trimmed after each unit
    the four peaked at 752 MiB. False where there is no glibc (nothing to do there)."""
    try:
        trim = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    released = bool(trim(0))
    logger.debug("malloc_trim: %s", "memory released" if released else "nothing to release")
    return released
