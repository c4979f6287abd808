"""The bundle adjustment's CPU kernels (:mod:`eventvo.ba`): the normal equations edge by edge, the
pose blocks of the frame pairs, and the Schur-complement solve with the torch path's failure rule.
The torch code of :mod:`eventvo.ba` is the reference they are tested against."""

from __future__ import annotations

import math

import numba
import numpy as np

from .geometry import move_point, pixel


@numba.njit(cache=True, nogil=True)
def solve_kernel(bmat, emat, v, c_blk, u, lmbda, pose_damping, pose_lm, n, dx, dz):  # pragma: no cover - compiled
    """:func:`_solve` for one batch element: writes dx (n, 6) and dz (m,), returns ok.

    bmat (6n, 6n), emat (n + 1, m, 6), v (n + 1, 6), c_blk, u, lmbda (m,). Not ok (the Schur
    complement not positive definite, or anything not finite): dx and dz are left as they are
    (zero), as the torch path makes no update then.
    """
    m = c_blk.shape[0]
    q = np.zeros(m, dtype=c_blk.dtype)
    for k in range(m):
        den = c_blk[k] + lmbda[k]
        if den > 0:
            q[k] = 1.0 / den
    if n == 0:
        for k in range(m):
            z = q[k] * u[k]
            if not math.isfinite(z):
                dz[:] = 0.0
                return False
            dz[k] = z
        return True
    size = 6 * n
    s = bmat.copy()
    y = np.empty(size, dtype=bmat.dtype)
    for f in range(n):
        for a in range(6):
            y[6 * f + a] = v[f, a]
    # S = B - E diag(q) E^T and y = v - E diag(q) u; a patch's column of E is zero outside the
    # few frames its edges reach, so only those frames' pairs are visited.
    active = np.empty(n, dtype=np.int64)
    for k in range(m):
        count = 0
        for f in range(n):
            for a in range(6):
                if emat[f, k, a] != 0.0:
                    active[count] = f
                    count += 1
                    break
        for x in range(count):
            f = active[x]
            for a in range(6):
                ea = emat[f, k, a] * q[k]
                y[6 * f + a] -= ea * u[k]
                for z in range(count):
                    g = active[z]
                    for b in range(6):
                        s[6 * f + a, 6 * g + b] -= ea * emat[g, k, b]
    for i in range(size):
        s[i, i] += pose_damping + pose_lm * s[i, i]
    for i in range(size):
        if not math.isfinite(y[i]):
            return False
        for j in range(size):
            if not math.isfinite(s[i, j]):
                return False
    # Cholesky S = L L^T in place (lower triangle), then two triangular solves.
    for j in range(size):
        d = s[j, j]
        for k in range(j):
            d -= s[j, k] * s[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        s[j, j] = d
        for i in range(j + 1, size):
            acc = s[i, j]
            for k in range(j):
                acc -= s[i, k] * s[j, k]
            s[i, j] = acc / d
    for i in range(size):
        acc = y[i]
        for k in range(i):
            acc -= s[i, k] * y[k]
        y[i] = acc / s[i, i]
    for i in range(size - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, size):
            acc -= s[k, i] * y[k]
        y[i] = acc / s[i, i]
    for k in range(m):
        acc = u[k]
        for f in range(n):
            for a in range(6):
                acc -= emat[f, k, a] * y[6 * f + a]
        z = q[k] * acc
        if not math.isfinite(z):
            dz[:] = 0.0
            return False
        dz[k] = z
    for f in range(n):
        for a in range(6):
            dx[f, a] = y[6 * f + a]
    return True


@numba.njit(cache=True, nogil=True)
def pose_block_kernel(hjj, rot, trans, pil, pjl, n, out):  # pragma: no cover - compiled
    """Adds into out (6n, 6n) the pose block of :func:`_pose_block` from the pairs' summed
    ``H_jj`` (P, 6, 6), with ``H_ij = -Ad^T H_jj`` and ``H_ii = Ad^T H_jj Ad`` (:func:`_pair_blocks`);
    pil, pjl (P,) are the pairs' window indices (n: fixed)."""
    ad = np.zeros((6, 6), dtype=out.dtype)
    hij = np.empty((6, 6), dtype=out.dtype)
    for p in range(pil.shape[0]):
        i, j = pil[p], pjl[p]
        if i >= n and j >= n:
            continue
        r, t = rot[p], trans[p]
        # Ad = [[R, hat(t) R], [0, R]]
        for a in range(3):
            for b in range(3):
                ad[a, b] = r[a, b]
                ad[3 + a, 3 + b] = r[a, b]
        for b in range(3):
            ad[0, 3 + b] = -t[2] * r[1, b] + t[1] * r[2, b]
            ad[1, 3 + b] = t[2] * r[0, b] - t[0] * r[2, b]
            ad[2, 3 + b] = -t[1] * r[0, b] + t[0] * r[1, b]
        h = hjj[p]
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for k in range(6):
                    acc += ad[k, a] * h[k, b]
                hij[a, b] = -acc
        if j < n:
            for a in range(6):
                for b in range(6):
                    out[6 * j + a, 6 * j + b] += h[a, b]
        if i < n:
            for a in range(6):
                for b in range(6):
                    acc = 0.0
                    for k in range(6):
                        acc += hij[a, k] * ad[k, b]
                    out[6 * i + a, 6 * i + b] -= acc
        if i < n and j < n:
            for a in range(6):
                for b in range(6):
                    out[6 * i + a, 6 * j + b] += hij[a, b]
                    out[6 * j + b, 6 * i + a] += hij[a, b]


@numba.njit(cache=True, nogil=True)
def linearise_kernel(centres, intr, target, weight, ii, jj, kk, ku, pu, il, jl, rot, trans, n,
                     height, width, margin, max_residual, min_depth, proj_min_depth, hjj, emat, v, c_blk,
                     u):  # pragma: no cover - compiled
    """Accumulates the normal equations of :func:`_linearise` edge by edge.

    centres (M, 3) patch centres (x, y, inverse depth); intr (N, 4); target, weight (E, 2);
    ii, jj, kk, ku (patch in the touched set), pu (frame pair), il, jl (window index, n = fixed)
    (E,); rot (P, 3, 3), trans (P, 3) the pairs' motions G_ij. Adds into hjj (P, 6, 6) the
    pairs' ``sum Jj^T W Jj``, emat (n + 1, m, 6) ``J_pose^T W J_depth``, v (n + 1, 6)
    ``J_pose^T W r``, c_blk and u (m,) the depth terms; row n of emat and v collects the fixed frames.
    ``min_depth`` and ``proj_min_depth`` are :mod:`eventvo.geometry.projective`'s thresholds.
    """
    jrow = np.zeros((2, 6), dtype=hjj.dtype)
    irow = np.zeros((2, 6), dtype=hjj.dtype)
    for e in range(ii.shape[0]):
        p, k, i, j = pu[e], kk[e], ii[e], jj[e]
        r, t = rot[p], trans[p]
        xn = (centres[k, 0] - intr[i, 2]) / intr[i, 0]
        yn = (centres[k, 1] - intr[i, 3]) / intr[i, 1]
        w4 = centres[k, 2]
        x, y, z = move_point(r, t, xn, yn, w4)
        fx, fy = intr[j, 0], intr[j, 1]
        px, py = pixel(x, y, z, fx, fy, intr[j, 2], intr[j, 3], proj_min_depth)
        r0, r1 = target[e, 0] - px, target[e, 1] - py
        inside = px > -margin and py > -margin and px < width + margin and py < height + margin
        if not (z > min_depth and inside and math.sqrt(r0 * r0 + r1 * r1) < max_residual):
            continue
        w0, w1 = weight[e, 0], weight[e, 1]
        d = 1.0 / z
        d2 = d * d
        jrow[0, 0] = fx * w4 * d
        jrow[0, 1] = 0.0
        jrow[0, 2] = -fx * x * w4 * d2
        jrow[0, 3] = -fx * x * y * d2
        jrow[0, 4] = fx * (d * z + x * x * d2)
        jrow[0, 5] = -fx * y * d
        jrow[1, 0] = 0.0
        jrow[1, 1] = fy * w4 * d
        jrow[1, 2] = -fy * y * w4 * d2
        jrow[1, 3] = -fy * (d * z + y * y * d2)
        jrow[1, 4] = fy * x * y * d2
        jrow[1, 5] = fy * x * d
        jz0 = fx * (t[0] * d - t[2] * x * d2)
        jz1 = fy * (t[1] * d - t[2] * y * d2)
        q = ku[e]
        c_blk[q] += w0 * jz0 * jz0 + w1 * jz1 * jz1
        u[q] += w0 * jz0 * r0 + w1 * jz1 * r1
        for a in range(6):
            for b in range(6):
                hjj[p, a, b] += w0 * jrow[0, a] * jrow[0, b] + w1 * jrow[1, a] * jrow[1, b]
        if n == 0:
            continue
        # Ji = -Jj Ad(G_ij): per row (a, b) -> (a R, (b + a x t) R), negated
        for c in range(2):
            a0, a1, a2 = jrow[c, 0], jrow[c, 1], jrow[c, 2]
            b0 = jrow[c, 3] + a1 * t[2] - a2 * t[1]
            b1 = jrow[c, 4] + a2 * t[0] - a0 * t[2]
            b2 = jrow[c, 5] + a0 * t[1] - a1 * t[0]
            for col in range(3):
                irow[c, col] = -(a0 * r[0, col] + a1 * r[1, col] + a2 * r[2, col])
                irow[c, 3 + col] = -(b0 * r[0, col] + b1 * r[1, col] + b2 * r[2, col])
        fi, fj = il[e], jl[e]
        for a in range(6):
            emat[fi, q, a] += w0 * irow[0, a] * jz0 + w1 * irow[1, a] * jz1
            emat[fj, q, a] += w0 * jrow[0, a] * jz0 + w1 * jrow[1, a] * jz1
            v[fi, a] += w0 * irow[0, a] * r0 + w1 * irow[1, a] * r1
            v[fj, a] += w0 * jrow[0, a] * r0 + w1 * jrow[1, a] * r1
