"""Ray-casting renderer: log intensity and metric depth of a :class:`~eventvo.sim.scene.Scene`.

Camera rays are precomputed once per camera: each pixel's (distorted) position is undistorted to
normalised coordinates ``(x, y, 1)``, so the ray parameter of a hit is directly its z-depth and
the same kernels serve pinhole, radtan and equidistant cameras. Per frame the rectangles are
moved into the camera frame (back faces culled) and numba kernels find the nearest hit of every
ray (analytic ray-plane intersection plus a bounds test in the rectangle's own axes; rays are
grouped in 16 x 16 tiles and each tile tests only the rectangles whose projection, clipped at the
near plane, overlaps it) and shade it: trilinear mip-mapped texture lookup, the level chosen from ray differentials (the
footprint of one pixel on the surface, in texels), which keeps textures alias-free at any distance
and angle. Optional supersampling averages ``s x s`` sub-pixel rays in linear intensity.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from ..events.calibration import Calibration
from ..rigid import pose_to_matrix
from .scene import Scene

#: Hits closer than this to the camera are ignored, metres.
NEAR = 1e-3


def undistort_pixels(calibration: Calibration, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Normalised image coordinates (N, 2) of (distorted) pixel positions ``x``, ``y`` (N,), px.

    Iterative undistortion (OpenCV) with tight criteria; for ``none`` simply ``K^-1``.
    """
    pts = np.stack([np.asarray(x, np.float64), np.asarray(y, np.float64)], axis=-1).reshape(-1, 1, 2)
    c = calibration
    if not c.is_distorted:
        return np.concatenate([(pts[:, 0, :1] - c.cx) / c.fx, (pts[:, 0, 1:] - c.cy) / c.fy], axis=1)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    if c.distortion_model == "equidistant":
        out = cv2.fisheye.undistortPoints(pts, c.K, np.asarray(c.distortion), criteria=criteria)
    else:
        out = cv2.undistortPoints(pts, c.K, np.asarray(c.distortion), R=None, P=None, criteria=criteria)
    return out.reshape(-1, 2)


def _rays_at(calibration: Calibration, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    xy = undistort_pixels(calibration, x.ravel(), y.ravel())
    return np.ascontiguousarray(np.concatenate([xy, np.ones((len(xy), 1))], axis=1))


#: Side of the square tiles of rays that share one list of candidate rectangles, rays.
TILE = 16


@dataclass(frozen=True, eq=False)
class RayTiles:
    """Rays of a (rows, cols) grid grouped into ``TILE`` x ``TILE`` tiles, for per-tile culling.

    Attributes:
        order: (N,) ray indices, tile after tile.
        start: (T + 1,) where each tile's rays start in ``order``.
        bounds: (T, 4) ``x_min, x_max, y_min, y_max`` of each tile's rays (normalised coordinates).
    """

    order: np.ndarray
    start: np.ndarray
    bounds: np.ndarray

    @classmethod
    def from_grid(cls, rays: np.ndarray, rows: int, cols: int) -> "RayTiles":
        r, c = np.divmod(np.arange(rows * cols), cols)
        tile = (r // TILE) * (-(-cols // TILE)) + c // TILE
        order = np.argsort(tile, kind="stable")
        counts = np.bincount(tile, minlength=int(tile.max()) + 1)
        start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        x, y = rays[order, 0], rays[order, 1]
        bounds = np.array([[x[a:b].min(), x[a:b].max(), y[a:b].min(), y[a:b].max()]
                           for a, b in zip(start[:-1], start[1:])])
        return cls(order.astype(np.int64), start, bounds)


@dataclass(frozen=True, eq=False)
class RayBundle:
    """Rays of one camera, in the camera frame (x right, y down, z forward), z = 1.

    Attributes:
        center: (H * W, 3) rays through pixel centres (depth is measured along these).
        sub: (H * s * W * s, 3) sub-pixel rays, row-major over the (H * s, W * s) grid; equal to
            ``center`` when ``supersample`` is 1.
        dx, dy: (H * s * W * s, 3) ray differentials: ray one sub-pixel right / down minus ``sub``.
        center_tiles, sub_tiles: the tiles of ``center`` and ``sub``.
        height, width, supersample: image size, px, and sub-samples per pixel side.
    """

    center: np.ndarray
    sub: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    center_tiles: RayTiles
    sub_tiles: RayTiles
    height: int
    width: int
    supersample: int

    @classmethod
    def from_calibration(cls, calibration: Calibration, supersample: int = 1) -> "RayBundle":
        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        h, w, s = calibration.height, calibration.width, supersample
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        center = _rays_at(calibration, xx, yy)
        ys, xs = np.mgrid[0 : h * s, 0 : w * s].astype(np.float64)
        xs = (xs + 0.5) / s - 0.5
        ys = (ys + 0.5) / s - 0.5
        sub = center if s == 1 else _rays_at(calibration, xs, ys)
        dx = _rays_at(calibration, xs + 1.0 / s, ys) - sub
        dy = _rays_at(calibration, xs, ys + 1.0 / s) - sub
        center_tiles = RayTiles.from_grid(center, h, w)
        sub_tiles = center_tiles if s == 1 else RayTiles.from_grid(sub, h * s, w * s)
        return cls(center, sub, np.ascontiguousarray(dx), np.ascontiguousarray(dy), center_tiles, sub_tiles,
                   h, w, s)


@numba.njit(cache=True, nogil=True)
def _rect_bounds(origin, axis_u, axis_v, size):  # pragma: no cover - compiled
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
def _cast(rays, order, start, tile_bounds, num, normal, origin, axis_u, axis_v, size):  # pragma: no cover
    """Nearest hit of each ray: (hit index or -1, z-depth, a, b in the rectangle's axes).

    Per tile, only the rectangles whose projected bounds overlap the tile's rays are tested.
    """
    n_rays = rays.shape[0]
    n_rect = num.shape[0]
    hit = np.full(n_rays, -1, np.int32)
    depth = np.full(n_rays, np.inf)
    coord_a = np.zeros(n_rays)
    coord_b = np.zeros(n_rays)
    rb = _rect_bounds(origin, axis_u, axis_v, size)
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
def _shade(rays, drx, dry, hit, depth, coord_a, coord_b, normal, axis_u, axis_v, texture, texel_m, tex_rot,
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
def _pool(albedo, surface, h, w, s):  # pragma: no cover - compiled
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


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """One rendered view.

    Attributes:
        log_intensity: (H, W) float32 ``log(gain * albedo + eps)``.
        depth: (H, W) float32 z-depth along the optical axis, metres; ``inf`` where a ray hits nothing.
        surface: (H, W) int32 index of the rectangle each pixel sees, -1 for sky, -2 for a pixel
            whose sub-samples see different surfaces (an edge). Where it changes between two
            frames the intensity is discontinuous in time (an occlusion boundary passed the pixel).
    """

    log_intensity: np.ndarray
    depth: np.ndarray
    surface: np.ndarray


class Renderer:
    """Renders a scene for one camera.

    Args:
        scene: what to render.
        calibration: intrinsics and distortion; the output has its size.
        supersample: sub-pixel rays per pixel side (1 = mip-mapping only).
        log_eps: the ``eps`` of ``log(I + eps)`` (intensities are in [0, 1]).
    """

    def __init__(self, scene: Scene, calibration: Calibration, supersample: int = 1, log_eps: float = 1e-3):
        self.scene = scene
        self.calibration = calibration
        self.rays = RayBundle.from_calibration(calibration, supersample)
        self.log_eps = float(log_eps)

    def _in_camera(self, pose: np.ndarray):
        """Rectangles in the camera frame, back faces dropped. ``pose``: (7,) or (4, 4) camera-to-world."""
        m = np.asarray(pose, np.float64)
        m = pose_to_matrix(m) if m.shape == (7,) else m
        rot, trans = m[:3, :3], m[:3, 3]
        sc = self.scene
        origin = (sc.origin - trans) @ rot
        normal = sc.normal @ rot
        num = np.einsum("ij,ij->i", normal, origin)
        keep = ~sc.cullable | (num < 0)
        idx = np.flatnonzero(keep)
        c = np.ascontiguousarray
        geometry = (c(num[idx]), c(normal[idx]), c(origin[idx]), c(sc.axis_u[idx] @ rot), c(sc.axis_v[idx] @ rot),
                    c(sc.size[idx]))
        return idx, geometry

    def render_depth(self, pose: np.ndarray) -> np.ndarray:
        """(H, W) float32 z-depth, metres (``inf`` for no hit)."""
        _, geometry = self._in_camera(pose)
        tiles = self.rays.center_tiles
        _, depth, _, _ = _cast(self.rays.center, tiles.order, tiles.start, tiles.bounds, *geometry)
        return depth.reshape(self.rays.height, self.rays.width).astype(np.float32)

    def render(self, pose: np.ndarray, t_us: float = 0.0) -> RenderedFrame:
        """Log intensity and depth seen from ``pose`` (camera-to-world, (7,) or (4, 4)) at ``t_us``."""
        sc, rays = self.scene, self.rays
        idx, geometry = self._in_camera(pose)
        tiles = rays.sub_tiles
        hit, depth, ca, cb = _cast(rays.sub, tiles.order, tiles.start, tiles.bounds, *geometry)
        _, normal, _, au, av, _ = geometry
        albedo, surface = _shade(
            rays.sub, rays.dx, rays.dy, hit, depth, ca, cb, normal, au, av,
            np.ascontiguousarray(sc.texture[idx]), np.ascontiguousarray(sc.texel_m[idx]),
            np.ascontiguousarray(sc.tex_rot[idx]), np.ascontiguousarray(sc.tex_offset[idx]),
            np.ascontiguousarray(sc.brightness[idx]), np.ascontiguousarray(sc.contrast[idx]),
            sc.atlas.data, sc.atlas.level_offsets, sc.atlas.size, np.float32(sc.sky), idx.astype(np.int32),
        )
        h, w, s = rays.height, rays.width, rays.supersample
        if s > 1:
            albedo, surface = _pool(albedo, surface, h, w, s)
            tiles = rays.center_tiles
            _, depth, _, _ = _cast(rays.center, tiles.order, tiles.start, tiles.bounds, *geometry)
        gain = np.float32(sc.illumination.gain(t_us))
        log_i = np.log(gain * albedo.reshape(h, w) + np.float32(self.log_eps))
        return RenderedFrame(log_i, depth.reshape(h, w).astype(np.float32), surface.reshape(h, w))
