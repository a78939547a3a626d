"""The switch of the optional compiled (numba) kernels.

They run when numba is installed (``pip install foamfe[fast]``) unless the environment
sets ``FOAMFE_KERNELS=numpy``; the numpy implementations are the reference and the
fallback, and the tests compare the two.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from types import ModuleType


def compiled_module(name: str) -> ModuleType | None:
    """The kernel module ``name`` (importing it imports numba), or None when the numpy
    implementation is to run."""
    if os.environ.get("FOAMFE_KERNELS", "").lower() == "numpy" \
            or importlib.util.find_spec("numba") is None:
        return None
    return importlib.import_module(name)
