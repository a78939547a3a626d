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
