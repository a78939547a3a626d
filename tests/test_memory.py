"""foamfe.memory: freed large arrays are reused from the heap, without new page faults."""

import ast
import os
import subprocess
import sys

import pytest

from foamfe.memory import recycle_freed_memory

# in a fresh interpreter: the minor page faults of writing a new 48 MB array (above
# glibc's largest dynamic mmap threshold, 32 MB) four times, before and after the call
_SCRIPT = """
import resource, numpy as np
from foamfe.memory import recycle_freed_memory

def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.empty(6 << 20)
    a[::512] = 1.0          # one write per 4 kB page
    del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

print(([faults() for _ in range(4)], recycle_freed_memory(), [faults() for _ in range(4)]))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_arrays_are_reused_without_page_faults():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                         text=True, check=True).stdout
    default, ok, recycled = ast.literal_eval(out)
    assert ok
    assert min(default) > 0          # glibc: every new array on fresh pages
    assert recycled[0] > 0           # the heap grows once ...
    assert max(recycled[1:]) <= recycled[0] / 10, out   # ... then reuses its pages


def test_users_malloc_settings_win(monkeypatch):
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "131072")
    recycle_freed_memory.cache_clear()
    try:
        assert recycle_freed_memory() is False
    finally:
        recycle_freed_memory.cache_clear()
