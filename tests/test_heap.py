import ctypes
import subprocess
import sys

import pytest

# Touches 128 MB, frees it and prints how much of it the process still holds (MB).
PROBE = """
import sys
import numpy as np
from eventvo.heap import retain_heap

def rss():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024

if sys.argv[1] == "retain":
    assert retain_heap()
before = rss()
block = np.ones(2**24)
del block
print(rss() - before)
"""


def _held_mb(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return float(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux") or not hasattr(ctypes.CDLL(None), "mallopt"),
                    reason="needs glibc's mallopt")
def test_retain_heap_keeps_freed_blocks_for_reuse():
    assert _held_mb("retain") > 100  # kept on the heap for the next large tensor
    assert _held_mb("system") < 20  # glibc's default: unmapped on free
