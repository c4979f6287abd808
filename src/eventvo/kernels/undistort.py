"""The per-event undistortion kernels of :class:`eventvo.events.undistort.Undistorter`: one gather per
event in the rectify map, and the compaction of the kept events."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def remap(x, y, flat_map, width, height, out_width, out_height, drop_outside, out_x, out_y, keep):
    """Gather ``map[y, x]`` per event into ``out_x, out_y`` (kept events only); return how many were kept.

    Dropped: events off the raw sensor, with a non-finite map entry, or (``drop_outside``) rectified
    outside the output image.
    """
    x_hi = np.float32(out_width - 1)
    y_hi = np.float32(out_height - 1)
    k = 0
    for i in range(len(x)):
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        ok = xi < width and yi < height
        if ok:
            j = 2 * (yi * width + xi)
            xr = flat_map[j]
            yr = flat_map[j + 1]
            if drop_outside:
                # Written so that NaN compares as outside.
                ok = xr >= 0 and xr <= x_hi and yr >= 0 and yr <= y_hi
            else:
                ok = np.isfinite(xr) and np.isfinite(yr)
            if ok:
                out_x[k] = xr
                out_y[k] = yr
                k += 1
        keep[i] = ok
    return k


@numba.njit(nogil=True, cache=True)
def compact(t, p, keep, k):
    """``t[keep], p[keep]`` in one pass (``k`` = number kept)."""
    t_out = np.empty(k, t.dtype)
    p_out = np.empty(k, p.dtype)
    j = 0
    for i in range(len(t)):
        if keep[i]:
            t_out[j] = t[i]
            p_out[j] = p[i]
            j += 1
    return t_out, p_out
