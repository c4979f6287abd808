"""Keep freed memory on the process heap, so that large CPU tensors reuse it.

glibc serves allocations above its mmap threshold (dynamic, at most 32 MB) with fresh pages
from ``mmap`` and returns them on free, so every large tensor made again on every update faults
its pages in again: at the paper's setting, where one update's activations are (E ~ 40k, 384)
float32 (~60 MB each), that was a third of the update operator's time on a CPU
(docs/benchmarks.md, "Session 9"). With mmap off and trimming at 2 GB, freed blocks are reused
instead. The price: the resident memory stays at its high-water mark until the process exits.
"""

from __future__ import annotations

import ctypes
import sys

# glibc's <malloc.h>
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_TRIM_BYTES = 2**31 - 1  # mallopt takes an int


def retain_heap() -> bool:
    """Set glibc's allocator to reuse freed memory (see the module docstring); call once, early.

    Returns:
        True if applied; False where the C library has no ``mallopt`` (not glibc), which changes
        nothing else.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_BYTES))


__all__ = ["retain_heap"]
