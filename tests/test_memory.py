import ctypes
import subprocess
import sys

import numpy as np
import pytest

from eventvo.memory import RowBuffer

# Touches 128 MB, frees it and prints how much of it the process still holds (MB).
PROBE = """
import sys
import numpy as np
from eventvo.memory import retain_heap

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


def test_row_buffer_grows_and_keeps_its_rows():
    buf = RowBuffer(3, np.float32)
    assert len(buf) == 0 and buf.array().shape == (0, 3) and buf.array().dtype == np.float32
    rng = np.random.default_rng(0)
    rows = [rng.standard_normal((k, 3)) for k in (1, 255, 7, 600)]  # past two doublings
    starts = [buf.append(r) for r in rows]
    assert starts == [0, 1, 256, 263] and len(buf) == 863
    np.testing.assert_array_equal(buf.array(), np.concatenate(rows).astype(np.float32))
    assert buf.append(np.arange(3.0)) == 863  # one (width,) row
    np.testing.assert_array_equal(buf.array()[-1], [0, 1, 2])
