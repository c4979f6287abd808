"""The voxel-grid kernels of :mod:`eventvo.events.voxel` (its docstring and docs/design.md, "Voxel grids",
say what they compute and in which order); the reference is DEVO's ``to_voxel_grid``."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def is_sorted(t):
    # A block at a time: a loop without an early exit vectorises (about 5x faster on 5 M events).
    n = len(t)
    for start in range(1, n, 4096):
        decreasing = False
        for i in range(start, min(start + 4096, n)):
            decreasing |= t[i] < t[i - 1]
        if decreasing:
            return False
    return True


@numba.njit(nogil=True, cache=True)
def _time(ti, t0, scale, duration):
    """Normalised time of one event, the reference's float64 expression ``(t - t0) * (bins - 1) / duration``."""
    return (np.float64(ti - t0) * scale) / duration


@numba.njit(nogil=True, cache=True)
def _bin_starts(t, t0, scale, duration, bins):
    """(bins + 1,) first index whose time bin floor(t*) is >= b, for b = 0..bins (t* is monotone in t)."""
    n = len(t)
    out = np.empty(bins + 1, np.int64)
    out[0] = 0
    for b in range(1, bins + 1):
        lo, hi = out[b - 1], n
        while lo < hi:
            mid = (lo + hi) // 2
            if np.floor(_time(t[mid], t0, scale, duration)) >= b:
                hi = mid
            else:
                lo = mid + 1
        out[b] = lo
    return out


@numba.njit(nogil=True, cache=True)
def accumulate_int(x, y, t, p, t0, scale, duration, bins, height, width, out):
    """Integer coordinates: one pass, with the reference's order of additions into every voxel.

    For integer coordinates only the two time corners carry weight (the reference's x/y corners
    at +1 weigh exactly zero). It adds, into the voxels of bin b, first the lower-corner weights of
    the events whose floor(t*) is b, then the upper-corner weights of those whose floor(t*) is
    b - 1, each in event order. Visiting the bins' events from the last bin to the first keeps
    exactly that order, hence a bit-identical float32 sum, with one visit per event.
    """
    hw = height * width
    u_hw = np.uint64(hw)
    starts = _bin_starts(t, t0, scale, duration, bins)
    for b in range(bins - 1, -1, -1):
        for i in range(starts[b], starts[b + 1]):
            xi = np.int64(x[i])
            yi = np.int64(y[i])
            if xi < 0 or xi >= width or yi < 0 or yi >= height:
                continue
            tn = _time(t[i], t0, scale, duration)
            ft = np.floor(tn)
            pol = 1.0 if p[i] > 0 else -1.0
            j = np.uint64(b * hw + yi * width + xi)
            out[j] += np.float32(pol * (1.0 - abs(ft - tn)))
            if b + 1 < bins:
                out[j + u_hw] += np.float32(pol * (1.0 - abs((ft + 1.0) - tn)))


#: Events per block of the float kernel: the block's weights (8 x 1024 float32) and indices stay in cache.
_BLOCK = 1024


@numba.njit(nogil=True, cache=True)
def _block_weights(x, y, t, p, start, m, t0, scale, duration, b, interior_bin, width, height, weights, index, interior):
    """Trilinear weights of events ``start .. start + m - 1``, all in time bin ``b``, as the reference computes them.

    Writes ``weights[c, e]`` (float32, corner ``c = 4 * dy + 2 * dx + dt`` of event ``start + e``),
    ``index[e]`` (flat voxel of its corner (floor x, floor y, b)) and ``interior[e]`` (all 8 corners
    in the grid; needs ``interior_bin``, i.e. b + 1 < bins). Branch-free, so that LLVM vectorises it;
    the weights of non-interior events are not used.
    """
    x_in = np.float64(width - 2)
    y_in = np.float64(height - 2)
    w = np.float64(width)
    base = np.float64(b) * np.float64(height * width)
    ft = np.float64(b)
    for e in range(m):
        i = start + e
        xf = np.float64(x[i])
        yf = np.float64(y[i])
        fx = np.floor(xf)
        fy = np.floor(yf)
        tn = _time(t[i], t0, scale, duration)
        pol = 1.0 if p[i] > 0 else -1.0
        # Same operations in the same order as the reference: ((pol * wx) * wy) * wt.
        px0 = pol * (1.0 - abs(fx - xf))
        px1 = pol * (1.0 - abs((fx + 1.0) - xf))
        wy0 = 1.0 - abs(fy - yf)
        wy1 = 1.0 - abs((fy + 1.0) - yf)
        wt0 = 1.0 - abs(ft - tn)
        wt1 = 1.0 - abs((ft + 1.0) - tn)
        w00 = px0 * wy0
        w10 = px1 * wy0
        w01 = px0 * wy1
        w11 = px1 * wy1
        weights[0, e] = np.float32(w00 * wt0)
        weights[1, e] = np.float32(w00 * wt1)
        weights[2, e] = np.float32(w10 * wt0)
        weights[3, e] = np.float32(w10 * wt1)
        weights[4, e] = np.float32(w01 * wt0)
        weights[5, e] = np.float32(w01 * wt1)
        weights[6, e] = np.float32(w11 * wt0)
        weights[7, e] = np.float32(w11 * wt1)
        # Also false for NaN coordinates.
        inside = interior_bin & (fx >= 0.0) & (fx <= x_in) & (fy >= 0.0) & (fy <= y_in)
        interior[e] = inside
        # Exact in float64; a non-interior event's index is not used.
        index[e] = np.uint64(base + (fy * w + fx if inside else 0.0))


@numba.njit(nogil=True, cache=True)
def _splat_clipped(x, y, t, p, i, t0, scale, duration, b, bins, height, width, out):
    """Event ``i`` of time bin ``b`` with corners outside the grid: add the corners inside it."""
    xf = np.float64(x[i])
    yf = np.float64(y[i])
    fx = np.floor(xf)
    fy = np.floor(yf)
    x_hi = np.float64(width - 1)
    y_hi = np.float64(height - 1)
    if not (fx >= -1.0 and fx <= x_hi and fy >= -1.0 and fy <= y_hi):
        return
    tn = _time(t[i], t0, scale, duration)
    ft = np.float64(b)
    pol = 1.0 if p[i] > 0 else -1.0
    wx = (pol * (1.0 - abs(fx - xf)), pol * (1.0 - abs((fx + 1.0) - xf)))
    wy = (1.0 - abs(fy - yf), 1.0 - abs((fy + 1.0) - yf))
    wt = (1.0 - abs(ft - tn), 1.0 - abs((ft + 1.0) - tn))
    for dx in range(2):
        cx = fx + dx
        if not (cx >= 0.0 and cx <= x_hi):
            continue
        for dy in range(2):
            cy = fy + dy
            if not (cy >= 0.0 and cy <= y_hi):
                continue
            wxy = wx[dx] * wy[dy]
            for dt in range(min(2, bins - b)):
                j = np.uint64((b + dt) * height * width) + np.uint64(cy) * np.uint64(width) + np.uint64(cx)
                out[j] += np.float32(wxy * wt[dt])


@numba.njit(nogil=True, cache=True)
def accumulate_float(x, y, t, p, t0, scale, duration, bins, height, width, out):
    """Float coordinates: the 8 trilinear corners of each event, weights as the reference computes them.

    Time bin by time bin (``_bin_starts``) and ``_BLOCK`` events at a time: the block's weights
    and voxel indices first (vectorised, :func:`_block_weights`), then the adds, in event order.
    The grid is the same, bit for bit, as adding each event's corners in event order.
    """
    # Unsigned indices: numba then skips its negative-index wrap-around on every store.
    u_hw = np.uint64(height * width)
    u_w = np.uint64(width)
    one = np.uint64(1)
    weights = np.empty((8, _BLOCK), np.float32)
    index = np.empty(_BLOCK, np.uint64)
    interior = np.empty(_BLOCK, np.bool_)
    starts = _bin_starts(t, t0, scale, duration, bins)
    for b in range(bins):
        for start in range(starts[b], starts[b + 1], _BLOCK):
            m = min(_BLOCK, starts[b + 1] - start)
            _block_weights(
                x, y, t, p, start, m, t0, scale, duration, b, b + 1 < bins, width, height, weights, index, interior
            )
            for e in range(m):
                if not interior[e]:
                    _splat_clipped(x, y, t, p, start + e, t0, scale, duration, b, bins, height, width, out)
                    continue
                j = index[e]
                out[j] += weights[0, e]
                out[j + u_hw] += weights[1, e]
                out[j + one] += weights[2, e]
                out[j + one + u_hw] += weights[3, e]
                out[j + u_w] += weights[4, e]
                out[j + u_w + u_hw] += weights[5, e]
                out[j + u_w + one] += weights[6, e]
                out[j + u_w + one + u_hw] += weights[7, e]
