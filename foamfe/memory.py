"""Large arrays recycled in the heap instead of fresh pages from the OS (glibc only).

Every Newton iteration allocates arrays of megabytes: the material tangent alone is
200 bytes per point (35 MB at 101k FEM DOFs), EFG's tangent ten times FEM's. glibc serves
a request above its mmap threshold (128 kB, raised only to the size of the largest block
freed so far, at most 32 MB) with new pages and returns them to the OS on ``free``, so
the next iteration's array of the same size pays one page fault per 4 kB page on first
touch, from both kernel threads at once. :func:`recycle_freed_memory` raises the
threshold and the trim limit, so freed blocks stay in the heap and are reused.

Measured (one compiled material update with tangent, best of 7): 101k FEM DOFs,
175k plastic points 0.093 -> 0.044 s; 100k elastic points 2.5e6 -> 6.8e6 points/s.
The price: up to ``limit`` bytes of freed memory stay with the process until it exits.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import logging
import os

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3   # mallopt parameters (malloc.h)


@functools.cache
def recycle_freed_memory(limit: int = 1 << 30) -> bool:
    """Keep freed blocks up to ``limit`` bytes in the heap (``mallopt``); once per process.

    A no-op, returning False, where the C library is not glibc or the environment
    already sets ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` (the user's
    choice wins). ``limit`` is capped at 2**31 - 1 (mallopt takes an int).
    """
    if any(k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return False
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):   # not glibc (musl, macOS, Windows)
        return False
    value = ctypes.c_int(min(int(limit), 2**31 - 1))
    ok = bool(mallopt(_M_MMAP_THRESHOLD, value)) and bool(mallopt(_M_TRIM_THRESHOLD, value))
    log.debug("recycle_freed_memory: mallopt %s", "set" if ok else "refused")
    return ok
