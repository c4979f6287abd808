"""Keep freed memory on the process heap, so that large CPU tensors reuse it; keep a run's
records in few blocks (:class:`RowBuffer`).

glibc serves allocations above its mmap threshold (dynamic, at most 32 MB) with fresh pages
from ``mmap`` and returns them on free, so every large tensor made again on every update faults
its pages in again: at the paper's setting, where one update's activations are (E ~ 40k, 384)
float32 (~60 MB each), that was a third of the update operator's time on a CPU
(docs/benchmarks.md, "VO engine: the paper's setting"). With mmap off and trimming at 2 GB, freed blocks are reused
instead. The price: the resident memory stays at its high-water mark until the process exits.
"""

from __future__ import annotations

import ctypes
import sys

import numpy as np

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


class RowBuffer:
    """Append-only rows (n, width) in one array that doubles when full.

    For records kept for a whole run (a tracker's final poses and map points). Kept as one small
    array each, they sat between the large short-lived blocks of every update and fragmented the
    heap: the resident memory grew by 25-85 MB per 500 kept frames for under 300 kB of records
    (docs/benchmarks.md, "VO engine: memory over a long run"). One block per doubling does not.

    Args:
        width: values per row.
        dtype: their numpy dtype.
    """

    def __init__(self, width: int, dtype: np.dtype | type = np.float64):
        self._data = np.empty((256, width), dtype)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, rows: np.ndarray) -> int:
        """Append (k, width) rows, or one (width,) row, copied; returns the index of the first."""
        rows = np.asarray(rows, self._data.dtype).reshape(-1, self._data.shape[1])
        start, stop = self._n, self._n + len(rows)
        if stop > len(self._data):
            grown = np.empty((max(stop, 2 * len(self._data)), self._data.shape[1]), self._data.dtype)
            grown[:start] = self._data[:start]
            self._data = grown
        self._data[start:stop] = rows
        self._n = stop
        return start

    def array(self) -> np.ndarray:
        """The (n, width) rows (a view: valid until the next append)."""
        return self._data[: self._n]


__all__ = ["RowBuffer", "retain_heap"]
