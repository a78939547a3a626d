"""The switch of the optional compiled (numba) kernels.

They run when numba is installed (``pip install foamfe[fast]``) unless the environment
sets ``FOAMFE_KERNELS=numpy``; the numpy implementations are the reference and the
fallback, and the tests compare the two. numba's threads follow ``NUMBA_NUM_THREADS``.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import logging
import os
from types import ModuleType

log = logging.getLogger(__name__)


def compiled_module(name: str) -> ModuleType | None:
    """The kernel module ``name`` (importing it imports numba), or None when the numpy
    implementation is to run (numba missing or unusable, or FOAMFE_KERNELS=numpy)."""
    if os.environ.get("FOAMFE_KERNELS", "").lower() == "numpy" \
            or importlib.util.find_spec("numba") is None:
        return None
    return _imported(name)


@functools.cache
def _imported(name: str) -> ModuleType | None:
    try:
        return importlib.import_module(name)
    except ImportError as err:  # e.g. a numba built for another numpy
        log.warning("compiled kernels unavailable, using numpy (%s: %s)", name, err)
        return None


def compiled_in_this_process() -> int:
    """How many kernel signatures this process has compiled instead of loading from
    numba's cache: the first run after an install (or a change of a kernel's source)
    pays seconds for each, which then sit in its timings."""
    import sys

    count = 0
    for name, module in list(sys.modules.items()):
        if not name.startswith(("foamfe.", "efg.")) or not name.endswith("kernel"):
            continue
        for obj in vars(module).values():
            stats = getattr(obj, "stats", None)
            misses = getattr(stats, "cache_misses", None)
            if misses is not None:
                count += sum(misses.values())
    return count
