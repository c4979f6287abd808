"""The network's CPU kernels: the correlation of :mod:`eventvo.model.correlation` (forward and
backward), the soft aggregation of :mod:`eventvo.model.update` and the channels-last instance norm
of :mod:`eventvo.model.encoders`. Each is tested against the torch code it stands in for."""

from __future__ import annotations

import math

import numba
import numpy as np


#: Pixels with a coordinate at least this far from the origin (px at their level) read zeros.
FAR_PX = 1e6


@numba.njit(inline="always", cache=True)
def _window(x, y, radius):  # pragma: no cover - compiled
    """Bilinear fractions fx, fy and the top-left pixel cx, cy of the (2r+2)² window at (x, y)."""
    x0 = math.floor(x)
    y0 = math.floor(y)
    return np.float32(x - x0), np.float32(y - y0), int(x0) - radius, int(y0) - radius


# Serial: numba's parallel threads spin after each call and took the cores from torch's own ops
# (the whole tracker ran 4x slower). Fast-math without "no NaNs", which would fold the NaN test
# below away; "reassoc" lets the channel sums vectorise.
@numba.njit(fastmath={"nsz", "arcp", "contract", "afn", "reassoc"}, cache=True, nogil=True)
def correlation_kernel(g, index, fmap, xy, pool, frame, radius, out, level):  # pragma: no cover - compiled
    """out[e, o_x, o_y, p, level]: bilinear correlation of pixel p of edge e at offset (o_x, o_y) - r.

    g (K, P², C) patch features, index (E,) int64 each edge's patch, fmap (F, h, w, C) pooled
    ``pool`` x ``pool``, xy (E, P², 2) level-1 coordinates (divided by ``pool`` here), float32;
    frame (E,) int64; pixels outside the map count as zero, as in :func:`_interpolate`.
    """
    e_count, pp, c = xy.shape[0], g.shape[1], g.shape[2]
    h, w = fmap.shape[1], fmap.shape[2]
    d = 2 * radius + 2
    dots = np.empty((d, d), dtype=np.float32)
    for e in range(e_count):
        f = frame[e]
        q = index[e]
        for p in range(pp):
            x = xy[e, p, 0] / pool
            y = xy[e, p, 1] / pool
            if math.isnan(x) or math.isnan(y):  # propagated, as the torch path does
                out[e, :, :, p, level] = np.nan
                continue
            if not (abs(x) < FAR_PX and abs(y) < FAR_PX):  # far outside (and no integer overflow)
                out[e, :, :, p, level] = 0.0
                continue
            fx, fy, cx, cy = _window(x, y, radius)
            for a in range(d):
                yy = cy + a
                for b in range(d):
                    xx = cx + b
                    acc = np.float32(0.0)
                    if 0 <= yy < h and 0 <= xx < w:
                        for k in range(c):
                            acc += g[q, p, k] * fmap[f, yy, xx, k]
                    dots[a, b] = acc
            for ox in range(d - 1):
                for oy in range(d - 1):
                    top = (1 - fx) * dots[oy, ox] + fx * dots[oy, ox + 1]
                    bottom = (1 - fx) * dots[oy + 1, ox] + fx * dots[oy + 1, ox + 1]
                    out[e, ox, oy, p, level] = (1 - fy) * top + fy * bottom


@numba.njit(fastmath={"nsz", "arcp", "contract", "afn", "reassoc"}, cache=True, nogil=True)
def correlation_backward_kernel(g, index, fmap, xy, pool, frame, radius, grad, level, grad_g,
                                 grad_fmap):  # pragma: no cover - compiled
    """Adds to grad_g (K, P², C) and grad_fmap (F, h, w, C) the gradients of :func:`correlation_kernel`
    at ``level`` for the output gradient grad (E, 2r+1, 2r+1, P², L). Pixels with NaN or far-away
    coordinates, whose outputs do not depend on the features, get none.
    """
    e_count, pp, c = xy.shape[0], g.shape[1], g.shape[2]
    h, w = fmap.shape[1], fmap.shape[2]
    d = 2 * radius + 2
    gd = np.empty((d, d), dtype=np.float32)
    for e in range(e_count):
        f = frame[e]
        q = index[e]
        for p in range(pp):
            x = xy[e, p, 0] / pool
            y = xy[e, p, 1] / pool
            if math.isnan(x) or math.isnan(y) or not (abs(x) < FAR_PX and abs(y) < FAR_PX):
                continue
            fx, fy, cx, cy = _window(x, y, radius)
            gd[:, :] = 0.0
            for ox in range(d - 1):
                for oy in range(d - 1):
                    v = grad[e, ox, oy, p, level]
                    gd[oy, ox] += (1 - fy) * (1 - fx) * v
                    gd[oy, ox + 1] += (1 - fy) * fx * v
                    gd[oy + 1, ox] += fy * (1 - fx) * v
                    gd[oy + 1, ox + 1] += fy * fx * v
            for a in range(d):
                yy = cy + a
                if not 0 <= yy < h:
                    continue
                for b in range(d):
                    xx = cx + b
                    if not 0 <= xx < w:
                        continue
                    s = gd[a, b]
                    for k in range(c):
                        grad_g[q, p, k] += s * fmap[f, yy, xx, k]
                        grad_fmap[f, yy, xx, k] += s * g[q, p, k]


# The torch ops take one pass each over (E, D) (max, gather, subtract, exp, two scatter-adds,
# a product); at 23k edges x 384 channels the two aggregations took a seventh of an update on a CPU.
@numba.njit(fastmath={"nsz", "arcp", "contract", "afn", "reassoc"}, cache=True, nogil=True)
def softmax_sum_kernel(logits, values, group, out):  # pragma: no cover - compiled
    """out[g, d] = sum over edges e of group g of values[e, d] * softmax_g(logits[:, d])[e].

    logits, values (E, D) float32, group (E,) int64 in [0, G), out (G, D) float32.
    """
    e_count, d_count = logits.shape
    peak = np.full(out.shape, -np.inf, dtype=np.float32)
    for e in range(e_count):
        g = group[e]
        for d in range(d_count):
            x = logits[e, d]
            if x > peak[g, d] or math.isnan(x):
                peak[g, d] = x
    den = np.zeros(out.shape, dtype=np.float32)
    num = np.zeros(out.shape, dtype=np.float32)
    for e in range(e_count):
        g = group[e]
        for d in range(d_count):
            w = math.exp(logits[e, d] - peak[g, d])
            den[g, d] += w
            num[g, d] += w * values[e, d]
    for g in range(out.shape[0]):
        for d in range(d_count):
            out[g, d] = num[g, d] / den[g, d]


# Each image row of a channels-last map is one contiguous run of w * c values, so the sums run over
# rows into a (w * c) accumulator (vectorised whatever c is) and are folded into channels once.
@numba.njit(nogil=True, cache=True, fastmath={"nsz", "arcp", "contract", "reassoc"})
def instance_norm_nhwc(x, eps, out):  # pragma: no cover - compiled
    """out[b, :, :, k] = (x - mean) / sqrt(var + eps) per image b and channel k, biased variance
    (two passes: mean, then squared deviations); x, out (B, H, W, C) float32 contiguous."""
    b, h, w, c = x.shape
    wc = w * c
    n = h * w
    acc = np.empty(wc, np.float32)
    mean_t = np.empty(wc, np.float32)
    inv_t = np.empty(wc, np.float32)
    total = np.empty(c, np.float64)
    for i in range(b):
        rows = x[i].reshape(h, wc)
        acc[:] = 0.0
        for y in range(h):
            r = rows[y]
            for j in range(wc):
                acc[j] += r[j]
        total[:] = 0.0
        for j in range(wc):
            total[j % c] += acc[j]
        for j in range(wc):
            mean_t[j] = total[j % c] / n
        acc[:] = 0.0
        for y in range(h):
            r = rows[y]
            for j in range(wc):
                d = r[j] - mean_t[j]
                acc[j] += d * d
        total[:] = 0.0
        for j in range(wc):
            total[j % c] += acc[j]
        for j in range(wc):
            inv_t[j] = 1.0 / np.sqrt(total[j % c] / n + eps)
        orows = out[i].reshape(h, wc)
        for y in range(h):
            r = rows[y]
            o = orows[y]
            for j in range(wc):
                o[j] = (r[j] - mean_t[j]) * inv_t[j]
