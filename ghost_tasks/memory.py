"""Handing the heap a work unit freed back to the operating system."""

from __future__ import annotations

import ctypes
import logging

logger = logging.getLogger(__name__)


def release_freed_heap() -> bool:
    """Return freed heap pages to the OS (glibc's `malloc_trim(0)`, as Dask's workers do).

    glibc keeps what COLMAP's threads free in its arenas: labeling a 1200-frame clip's four
    units in one process, RSS after each unit was 575-718 MiB, and 368-459 MiB once trimmed
    (docs/labeling.md, "Speed and scale"). False where there is no glibc (nothing to do there)."""
    try:
        trim = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    released = bool(trim(0))
    logger.debug("malloc_trim: %s", "memory released" if released else "nothing to release")
    return released
