"""The simulator's kernels: ESIM's threshold crossings (:mod:`eventvo.sim.esim`) and the renderer's
ray casting, texture shading and pooling (:mod:`eventvo.sim.render`)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _emit(i, polarity, level, d0, d1, t0, dt, last_t, refractory_us, pix, ts, pol, n):  # pragma: no cover
    """Write the event of pixel ``i`` crossing ``level`` unless refractory; return the new count."""
    frac = (level - d0) / (d1 - d0)
    # Rounding can put a level a hair before d0 after a leak step; the event then belongs at t0.
    if frac < 0.0:
        frac = 0.0
    t = t0 + np.int64(np.floor(frac * dt + 0.5))
    if t - last_t[i] < refractory_us:
        return n
    pix[n] = i
    ts[n] = t
    pol[n] = polarity
    last_t[i] = t
    return n + 1


@numba.njit(cache=True, nogil=True)
def crossing_events(l0, l1, t0, t1, ref, drift, cp, cn, last_t, refractory_us):  # pragma: no cover - compiled
    """Threshold crossings of every pixel between two log-intensity frames.

    Log intensity is linear from ``l0`` (at ``t0``) to ``l1`` (at ``t1``); the reference drifts down
    by ``drift`` over the step (leak), which is the same as adding a ramp of ``drift`` to the
    signal. Each crossing of ``ref + cp`` (ON) or ``ref - cn`` (OFF) moves ``ref`` by one threshold
    and emits an event at the interpolated time, rounded to the µs, unless the pixel's previous
    event is less than ``refractory_us`` older.

    Args:
        l0, l1: (P,) float log intensities.
        t0, t1: step bounds, µs (int).
        ref: (P,) float64 reference levels, updated in place (in the frame of ``l1`` on return).
        drift: (P,) float64 reference drift over the step (>= 0).
        cp, cn: (P,) float64 per-pixel ON / OFF thresholds (> 0).
        last_t: (P,) int64 time of each pixel's last emitted event, updated in place.
        refractory_us: int.

    Returns:
        pixel (N,) int64, t (N,) int64 µs, p (N,) int8, sorted by time (stable: pixel order within a µs).
    """
    n_pix = l0.shape[0]
    dt = float(t1 - t0)
    # Pass 1 counts the crossings (an upper bound of the events, refractory aside) with exactly
    # the arithmetic of pass 2, so that the output can be allocated once.
    count = 0
    for i in range(n_pix):
        d0 = np.float64(l0[i])
        d1 = np.float64(l1[i]) + drift[i]
        r = ref[i]
        if d1 > d0:
            while r + cp[i] <= d1:
                r += cp[i]
                count += 1
        elif d1 < d0:
            while r - cn[i] >= d1:
                r -= cn[i]
                count += 1
    pix = np.empty(count, np.int64)
    ts = np.empty(count, np.int64)
    pol = np.empty(count, np.int8)
    n = 0
    for i in range(n_pix):
        d0 = np.float64(l0[i])
        d1 = np.float64(l1[i]) + drift[i]
        r = ref[i]
        if d1 > d0:
            while r + cp[i] <= d1:
                r += cp[i]
                n = _emit(i, 1, r, d0, d1, t0, dt, last_t, refractory_us, pix, ts, pol, n)
        elif d1 < d0:
            while r - cn[i] >= d1:
                r -= cn[i]
                n = _emit(i, -1, r, d0, d1, t0, dt, last_t, refractory_us, pix, ts, pol, n)
        ref[i] = r - drift[i]
    order = np.argsort(ts[:n], kind="mergesort")
    return pix[:n][order], ts[:n][order], pol[:n][order]


@numba.njit(cache=True, nogil=True)
def max_change(l0, l1, cp, cn, s0, s1):  # pragma: no cover - compiled
    """Largest per-pixel change from ``l0`` to ``l1`` in units of that pixel's threshold.

    With surface ids ``s0``, ``s1`` (P,) (empty arrays for none), pixels whose surface changed or
    that straddle an edge (id -2) are left out: their intensity jumps whatever the step.
    """
    worst = 0.0
    check = s0.shape[0] > 0
    for i in range(l0.shape[0]):
        if check and (s0[i] != s1[i] or s0[i] == -2):
            continue
        d = np.float64(l1[i]) - np.float64(l0[i])
        c = d / cp[i] if d > 0 else -d / cn[i]
        if c > worst:
            worst = c
    return worst


#: Hits closer than this to the camera are ignored, metres.
NEAR = 1e-3


@numba.njit(cache=True, nogil=True)
def rect_bounds(origin, axis_u, axis_v, size):  # pragma: no cover - compiled
    """(R, 4) bounds in normalised coordinates of the part of each rectangle with z >= NEAR.

    The visible part is the rectangle clipped against the plane z = NEAR (Sutherland-Hodgman);
    its projection is the convex hull of the projected clipped corners. Rectangles entirely
    behind get an empty box (min > max).
    """
    n = origin.shape[0]
    out = np.empty((n, 4))
    corners = np.empty((4, 3))
    for r in range(n):
        for k in range(4):
            a = size[r, 0] if k == 1 or k == 2 else 0.0
            b = size[r, 1] if k >= 2 else 0.0
            for j in range(3):
                corners[k, j] = origin[r, j] + a * axis_u[r, j] + b * axis_v[r, j]
        x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
        for k in range(4):
            p = corners[k]
            q = corners[(k + 1) % 4]
            for m in range(2):
                # m = 0: the corner itself if visible; m = 1: the edge's crossing of z = NEAR.
                if m == 0:
                    if p[2] < NEAR:
                        continue
                    px, py, pz = p[0], p[1], p[2]
                else:
                    if (p[2] < NEAR) == (q[2] < NEAR):
                        continue
                    f = (NEAR - p[2]) / (q[2] - p[2])
                    px, py, pz = p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1]), NEAR
                x0 = min(x0, px / pz)
                x1 = max(x1, px / pz)
                y0 = min(y0, py / pz)
                y1 = max(y1, py / pz)
        out[r, 0], out[r, 1], out[r, 2], out[r, 3] = x0, x1, y0, y1
    return out


@numba.njit(cache=True, nogil=True)
def cast_rays(rays, order, start, tile_bounds, num, normal, origin, axis_u, axis_v, size):  # pragma: no cover
    """Nearest hit of each ray: (hit index or -1, z-depth, a, b in the rectangle's axes).

    Per tile, only the rectangles whose projected bounds overlap the tile's rays are tested.
    """
    n_rays = rays.shape[0]
    n_rect = num.shape[0]
    hit = np.full(n_rays, -1, np.int32)
    depth = np.full(n_rays, np.inf)
    coord_a = np.zeros(n_rays)
    coord_b = np.zeros(n_rays)
    rb = rect_bounds(origin, axis_u, axis_v, size)
    cand = np.empty(n_rect, np.int64)
    for tile in range(start.shape[0] - 1):
        tb = tile_bounds[tile]
        n_cand = 0
        for r in range(n_rect):
            if rb[r, 0] <= tb[1] and rb[r, 1] >= tb[0] and rb[r, 2] <= tb[3] and rb[r, 3] >= tb[2]:
                cand[n_cand] = r
                n_cand += 1
        for j in range(start[tile], start[tile + 1]):
            p = order[j]
            dx, dy, dz = rays[p, 0], rays[p, 1], rays[p, 2]
            best = np.inf
            for c in range(n_cand):
                r = cand[c]
                den = normal[r, 0] * dx + normal[r, 1] * dy + normal[r, 2] * dz
                if den == 0.0:
                    continue
                t = num[r] / den
                if t <= NEAR or t >= best:
                    continue
                px = t * dx - origin[r, 0]
                py = t * dy - origin[r, 1]
                pz = t * dz - origin[r, 2]
                a = px * axis_u[r, 0] + py * axis_u[r, 1] + pz * axis_u[r, 2]
                if a < 0.0 or a > size[r, 0]:
                    continue
                b = px * axis_v[r, 0] + py * axis_v[r, 1] + pz * axis_v[r, 2]
                if b < 0.0 or b > size[r, 1]:
                    continue
                best = t
                hit[p] = r
                coord_a[p] = a
                coord_b[p] = b
            depth[p] = best
    return hit, depth, coord_a, coord_b


@numba.njit(cache=True, inline="always")
def _mirror(i, s):  # pragma: no cover - compiled
    # Mirrored repeat with period 2 s; s is a power of two, so the modulo is a bit mask.
    m = i & (2 * s - 1)
    return 2 * s - 1 - m if m >= s else m


@numba.njit(cache=True, inline="always")
def _bilinear(data, base, s, x, y):  # pragma: no cover - compiled
    """Bilinear lookup in an (s, s) level at ``base``; texel centres at integer + 0.5, mirrored."""
    x -= 0.5
    y -= 0.5
    fx0 = np.floor(x)
    fy0 = np.floor(y)
    fx = x - fx0
    fy = y - fy0
    x0 = _mirror(np.int64(fx0), s)
    x1 = _mirror(np.int64(fx0) + 1, s)
    y0 = _mirror(np.int64(fy0), s)
    y1 = _mirror(np.int64(fy0) + 1, s)
    top = data[base + y0 * s + x0] * (1.0 - fx) + data[base + y0 * s + x1] * fx
    bot = data[base + y1 * s + x0] * (1.0 - fx) + data[base + y1 * s + x1] * fx
    return top * (1.0 - fy) + bot * fy


@numba.njit(cache=True, inline="always")
def _footprint2(t, dx, dy, dz, ex, ey, ez, nx, ny, nz, inv_nd, ux, uy, uz, vx, vy, vz):  # pragma: no cover
    """Squared length on the surface (in its u, v axes) of a ray differential e at hit depth t.

    The hit point of the neighbouring ray d + e on the same plane moves by
    t * (e - d * (n.e) / (n.d)).
    """
    ne = (nx * ex + ny * ey + nz * ez) * inv_nd
    qx = t * (ex - dx * ne)
    qy = t * (ey - dy * ne)
    qz = t * (ez - dz * ne)
    da = qx * ux + qy * uy + qz * uz
    db = qx * vx + qy * vy + qz * vz
    return da * da + db * db


@numba.njit(cache=True, nogil=True, fastmath=True)
def shade(rays, drx, dry, hit, depth, coord_a, coord_b, normal, axis_u, axis_v, texture, texel_m, tex_rot,
           tex_offset, brightness, contrast, data, level_offsets, tex_size, sky, ids):  # pragma: no cover
    """Albedo of each ray's hit (``sky`` where none) by trilinear mip-mapped texture lookup, and
    the scene index ``ids[hit]`` of the surface (-1 for none).

    The mip level is log2 of the pixel footprint in texels (the longer of the two ray
    differentials' footprints), blended linearly between the two nearest levels.
    """
    n_rays = rays.shape[0]
    n_levels = level_offsets.shape[0] - 1
    stride = level_offsets[n_levels]
    scales = np.empty(n_levels + 1)
    for lv in range(n_levels + 1):
        scales[lv] = 1.0 / (1 << lv)
    out = np.empty(n_rays, np.float32)
    surface = np.empty(n_rays, np.int32)
    for p in range(n_rays):
        r = hit[p]
        if r < 0:
            out[p] = sky
            surface[p] = -1
            continue
        surface[p] = ids[r]
        t = depth[p]
        dx, dy, dz = rays[p, 0], rays[p, 1], rays[p, 2]
        nx, ny, nz = normal[r, 0], normal[r, 1], normal[r, 2]
        ux, uy, uz = axis_u[r, 0], axis_u[r, 1], axis_u[r, 2]
        vx, vy, vz = axis_v[r, 0], axis_v[r, 1], axis_v[r, 2]
        inv_nd = 1.0 / (nx * dx + ny * dy + nz * dz)
        inv_texel = 1.0 / texel_m[r]
        fa = _footprint2(t, dx, dy, dz, drx[p, 0], drx[p, 1], drx[p, 2], nx, ny, nz, inv_nd, ux, uy, uz, vx, vy, vz)
        fb = _footprint2(t, dx, dy, dz, dry[p, 0], dry[p, 1], dry[p, 2], nx, ny, nz, inv_nd, ux, uy, uz, vx, vy, vz)
        foot2 = max(fa, fb) * inv_texel * inv_texel
        lod = 0.5 * np.log2(foot2) if foot2 > 1.0 else 0.0
        if lod > n_levels - 1:
            lod = n_levels - 1.0
        l0 = int(lod)
        frac = lod - l0
        c, s = tex_rot[r, 0], tex_rot[r, 1]
        u = (c * coord_a[p] - s * coord_b[p]) * inv_texel + tex_offset[r, 0]
        v = (s * coord_a[p] + c * coord_b[p]) * inv_texel + tex_offset[r, 1]
        base = texture[r] * stride
        scale = scales[l0]
        val = _bilinear(data, base + level_offsets[l0], tex_size >> l0, u * scale, v * scale)
        if frac > 0.0 and l0 + 1 < n_levels:
            hi = _bilinear(data, base + level_offsets[l0 + 1], tex_size >> (l0 + 1), u * scale * 0.5, v * scale * 0.5)
            val = val * (1.0 - frac) + hi * frac
        out[p] = brightness[r] * ((1.0 - contrast[r]) + contrast[r] * val)
    return out, surface


@numba.njit(cache=True, nogil=True)
def pool(albedo, surface, h, w, s):  # pragma: no cover - compiled
    """Per pixel: the mean of its s x s sub-samples, and their surface id if they agree, else -2."""
    out = np.zeros(h * w, np.float32)
    ids = np.empty(h * w, np.int32)
    inv = 1.0 / (s * s)
    for y in range(h):
        for x in range(w):
            acc = 0.0
            first = surface[(y * s) * (w * s) + x * s]
            same = True
            for j in range(s):
                row = (y * s + j) * (w * s) + x * s
                for i in range(s):
                    acc += albedo[row + i]
                    same = same and surface[row + i] == first
            out[y * w + x] = acc * inv
            ids[y * w + x] = first if same else -2
    return out, ids
