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
import numpy as np

from ..events.calibration import Calibration
from ..kernels.sim import cast_rays, pool, shade
from ..rigid import pose_to_matrix
from .scene import Scene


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
        _, depth, _, _ = cast_rays(self.rays.center, tiles.order, tiles.start, tiles.bounds, *geometry)
        return depth.reshape(self.rays.height, self.rays.width).astype(np.float32)

    def render(self, pose: np.ndarray, t_us: float = 0.0) -> RenderedFrame:
        """Log intensity and depth seen from ``pose`` (camera-to-world, (7,) or (4, 4)) at ``t_us``."""
        sc, rays = self.scene, self.rays
        idx, geometry = self._in_camera(pose)
        tiles = rays.sub_tiles
        hit, depth, ca, cb = cast_rays(rays.sub, tiles.order, tiles.start, tiles.bounds, *geometry)
        _, normal, _, au, av, _ = geometry
        albedo, surface = shade(
            rays.sub, rays.dx, rays.dy, hit, depth, ca, cb, normal, au, av,
            np.ascontiguousarray(sc.texture[idx]), np.ascontiguousarray(sc.texel_m[idx]),
            np.ascontiguousarray(sc.tex_rot[idx]), np.ascontiguousarray(sc.tex_offset[idx]),
            np.ascontiguousarray(sc.brightness[idx]), np.ascontiguousarray(sc.contrast[idx]),
            sc.atlas.data, sc.atlas.level_offsets, sc.atlas.size, np.float32(sc.sky), idx.astype(np.int32),
        )
        h, w, s = rays.height, rays.width, rays.supersample
        if s > 1:
            albedo, surface = pool(albedo, surface, h, w, s)
            tiles = rays.center_tiles
            _, depth, _, _ = cast_rays(rays.center, tiles.order, tiles.start, tiles.bounds, *geometry)
        gain = np.float32(sc.illumination.gain(t_us))
        log_i = np.log(gain * albedo.reshape(h, w) + np.float32(self.log_eps))
        return RenderedFrame(log_i, depth.reshape(h, w).astype(np.float32), surface.reshape(h, w))
