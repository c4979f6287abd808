"""Correlation of patch features with the feature maps they are reprojected into.

For an edge e = (patch k, frame j), each of the P x P patch pixels is reprojected into frame j at
its own coordinate (x, y) (1/4 resolution). For offsets o_x, o_y in -r..r the correlation is the
dot product of the pixel's matching feature with frame j's feature map sampled bilinearly at
(x + o_x, y + o_y), pixels outside the map counting as zero. This is done at every pyramid level
(level l: the features average-pooled l x l, coordinates divided by l).

How it is computed (torch, with numba kernels on a CPU, last item):

- Instead of sampling (2r+1)² bilinear points per pixel, the dot products are taken with the
  integer D x D window (D = 2r+2) whose corner is (floor(x) - r, floor(y) - r); the (2r+1)²
  bilinear values are then interpolated from these dots, separably along x and y, with the
  weights of frac(x), frac(y) that all offsets of one pixel share. Window pixels outside the map
  are gathered from clamped positions and get weight zero.
- The P² pixels of a patch usually land close together, so their D x D windows overlap: for an
  edge whose window corners spread by at most ``spread`` pixels (default ``SPREAD``), one shared
  S x S window (S <= D + spread) is gathered once and multiplied with all P² pixel features in one matrix
  product; each pixel's D x D dots are then picked out of the S x S result. Edges whose pixels
  land further apart take the general path, one D x D window per pixel. Both give the same
  values; the shared window gathers about 4x fewer feature vectors, which is what costs on a CPU.
- Edges are processed in chunks so that the gathered windows stay below ``chunk_bytes``.
- On a CPU with float32 tensors, numba kernels compute the same values in one pass: per patch
  pixel the D x D dots straight from the feature map, then the interpolation, with no gathered
  windows at all; a second kernel is its backward (gradients of the patch features and the
  feature maps, not of the coordinates, which the tracker and the BA unroll of training pass in
  detached). The torch ops above spend most of their time moving those windows and in per-op
  overhead on graphs of a few thousand edges, not in arithmetic.

Layout of one edge's output (length levels x (2r+1)² x P²), outermost first:
o_x, o_y, patch row, patch column, level -- the layout the official update operator expects.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..kernels import index_array
from ..kernels.network import FAR_PX, correlation_backward_kernel, correlation_kernel

#: Default bound on the feature windows gathered at once (bytes).
CHUNK_BYTES = 32 * 2**20
#: Largest spread (pixels) of an edge's window corners that still uses one shared window.
SPREAD = 4


def pyramid(fmap: Tensor, levels: Sequence[int] = (1, 4)) -> list[Tensor]:
    """Correlation pyramid of feature maps, channels last.

    Args:
        fmap: (B, N, C, h, w) matching features of N frames.
        levels: pooling factors; level l is ``avg_pool2d(fmap, l, stride=l)``.

    Returns:
        One (B, N, h // l, w // l, C) tensor per level (channels last, so that the correlation
        gathers contiguous feature vectors).
    """
    b, n, c, h, w = fmap.shape
    flat = fmap.reshape(b * n, c, h, w)
    out = []
    for lvl in levels:
        pooled = flat if lvl == 1 else F.avg_pool2d(flat, lvl, stride=lvl)
        out.append(pooled.permute(0, 2, 3, 1).reshape(b, n, pooled.shape[-2], pooled.shape[-1], c).contiguous())
    return out


def correlation(
    gmap: Tensor,
    pyramid: Sequence[Tensor],
    coords: Tensor,
    kk: Tensor,
    jj: Tensor,
    *,
    radius: int = 3,
    levels: Sequence[int] = (1, 4),
    chunk_bytes: int = CHUNK_BYTES,
    spread: int = SPREAD,
    kernel: str = "auto",
) -> Tensor:
    """Correlation features of every edge.

    Args:
        gmap: (B, M, C, P, P) matching features of the patches.
        pyramid: per level, (B, N, h_l, w_l, C) frame features from :func:`pyramid`.
        coords: (B, E, 2, P, P) reprojected (x, y) of every patch pixel in its edge's frame,
            in pixels of the level-1 (1/4-resolution) map.
        kk: (E,) patch index of every edge (into M).
        jj: (E,) frame index of every edge (into N).
        radius: neighbourhood radius r.
        levels: pooling factor of every pyramid level.
        chunk_bytes: bound on the memory of the feature windows gathered at once (the edges'
            own patch features, E x P² x C, are gathered in full).
        spread: largest spread of an edge's window corners that uses one shared window
            (negative: every edge takes the per-pixel path; the values are the same).
        kernel: ``"torch"`` (any device), ``"numba"`` (float32 CPU tensors, coordinates without
            gradient) or ``"auto"``: numba where it applies, torch elsewhere. Same values and
            gradients.

    Returns:
        (B, E, L * (2r+1)² * P²), flattened as o_x, o_y, patch row, patch column, level.
        Differentiable w.r.t. ``gmap`` and ``pyramid``, and with the torch kernel ``coords``.
    """
    if len(pyramid) != len(levels):
        raise ValueError(f"{len(pyramid)} pyramid levels for {len(levels)} pooling factors")
    if kernel not in ("auto", "torch", "numba"):
        raise ValueError(f"unknown correlation kernel {kernel!r}; expected 'auto', 'torch' or 'numba'")
    tensors = (gmap, coords, *pyramid)
    numba_fits = all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors) and not (
        torch.is_grad_enabled() and coords.requires_grad
    )
    if kernel == "numba" and not numba_fits:
        raise ValueError("the numba correlation takes float32 CPU tensors and coordinates without gradient")
    b, e = coords.shape[:2]
    m, c, p = gmap.shape[1], gmap.shape[2], gmap.shape[-1]
    n = pyramid[0].shape[1]
    # Batch entries become edges of their own, in frame b * N + jj.
    frame = (torch.arange(b, device=coords.device)[:, None] * n + jj[None]).reshape(-1)
    xy = coords.flatten(3).transpose(2, 3).reshape(b * e, p * p, 2)
    maps = [fm.reshape(-1, fm.shape[-3], fm.shape[-2], c) for fm in pyramid]
    size = len(levels) * (2 * radius + 1) ** 2 * p * p
    if kernel == "numba" or (kernel == "auto" and numba_fits):
        # The kernels read each edge's patch through its index (the patches, fewer than the
        # edges, are laid out pixel-major once) and write the level-innermost layout directly
        # (a stack along the last axis cost a quarter of the correlation's time in the tracker).
        patches = gmap.flatten(3).transpose(2, 3).reshape(b * m, p * p, c)
        index = (torch.arange(b, device=coords.device)[:, None] * m + kk[None]).reshape(-1)
        return _NumbaCorrelation.apply(patches, index, xy.detach(), frame, radius, tuple(levels),
                                       *maps).reshape(b, e, size)
    feats = gmap[:, kk].flatten(3).transpose(2, 3).reshape(b * e, p * p, c)
    out = [_level(feats, fm, xy / lvl, frame, radius, chunk_bytes, spread) for fm, lvl in zip(maps, levels)]
    return torch.stack(out, dim=-1).reshape(b, e, size)


def _level(
    g: Tensor, fmap: Tensor, xy: Tensor, frame: Tensor, radius: int, chunk_bytes: int, spread: int
) -> Tensor:
    """Correlation at one level.

    Args:
        g: (E, P², C) patch pixel features.
        fmap: (F, h, w, C) frame features.
        xy: (E, P², 2) coordinates at this level.
        frame: (E,) frame of every edge (into F).

    Returns:
        (E, 2r+1 (o_x), 2r+1 (o_y), P²).
    """
    _, h, w, c = fmap.shape
    e, pp = g.shape[:2]
    d = 2 * radius + 2
    flat = fmap.reshape(-1, c)
    # NaN coordinates give NaN outputs, coordinates beyond FAR_PX (or infinite) zeros, as in the
    # numba kernel; both are first moved to one position far outside the map, where no window
    # index overflows (such an edge's pixels spread too far for the shared window).
    nan = torch.isnan(xy).any(dim=-1)  # (E, P²)
    far = ~(xy.abs() < FAR_PX).all(dim=-1)
    if bool(far.any()):
        xy = torch.where(far[..., None], torch.full_like(xy, -FAR_PX), xy)
    corner = xy.detach().floor()
    frac = (xy - corner).to(g.dtype)
    corner = corner.long() - radius  # (E, P², 2): top-left pixel of each D x D window
    low = corner.amin(dim=1)
    shared = ((corner.amax(dim=1) - low) <= spread).all(dim=1)
    size = g.element_size() * c
    step = max(1, chunk_bytes // (size * (d + max(spread, 0)) ** 2))
    pixel_step = max(1, chunk_bytes // (size * pp * d * d))

    chunks = []
    for s in range(0, e, step):
        sl = slice(s, s + step)
        fast = shared[sl]
        if bool(fast.all()):
            dots = _shared_window_dots(g[sl], flat, h, w, frame[sl], corner[sl], low[sl], d)
        else:
            dots = g.new_empty(fast.numel(), pp, d, d)
            idx = torch.nonzero(fast).squeeze(1) + s
            dots[idx - s] = _shared_window_dots(g[idx], flat, h, w, frame[idx], corner[idx], low[idx], d)
            slow = torch.nonzero(~fast).squeeze(1) + s
            for t in range(0, slow.numel(), pixel_step):
                idx = slow[t : t + pixel_step]
                dots[idx - s] = _pixel_window_dots(g[idx], flat, h, w, frame[idx], corner[idx], d)
        chunks.append(_interpolate(dots, corner[sl], frac[sl], h, w))
    if not chunks:
        return g.new_zeros(0, d - 1, d - 1, pp)
    out = torch.cat(chunks) if len(chunks) > 1 else chunks[0]
    return out.masked_fill(nan[:, None, None, :], float("nan")) if bool(nan.any()) else out


class _NumbaCorrelation(torch.autograd.Function):
    """All levels by :func:`correlation_kernel`, backward by :func:`correlation_backward_kernel`.

    Inputs: g (K, P², C) patch pixel features, index (E,) each edge's patch (into K), xy (E, P², 2)
    level-1 coordinates (no gradient), frame (E,), the radius, the pooling factor of every
    level, then one (F, h_l, w_l, C) map per level. Output: (E, 2r+1 (o_x), 2r+1 (o_y), P², L).
    """

    @staticmethod
    def forward(ctx, g: Tensor, index: Tensor, xy: Tensor, frame: Tensor, radius: int, levels: tuple[int, ...],
                *maps: Tensor) -> Tensor:
        ga, ka, xya, fr = _numba_arrays(g, index, xy, frame)
        e, pp = xy.shape[:2]
        out = np.empty((e, 2 * radius + 1, 2 * radius + 1, pp, len(levels)), dtype=np.float32)
        if e:
            for level, (fm, lvl) in enumerate(zip(maps, levels)):
                correlation_kernel(ga, ka, _numba_map(fm), xya, np.float32(lvl), fr, radius, out, level)
        ctx.save_for_backward(g, index, xy, frame, *maps)  # checked for in-place changes before backward
        ctx.radius, ctx.levels = radius, levels
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, ...]:
        g, index, xy, frame, *maps = ctx.saved_tensors
        ga, ka, xya, fr = _numba_arrays(g, index, xy, frame)
        grad_a = np.ascontiguousarray(grad.numpy())
        grad_g = np.zeros_like(ga)
        grad_maps = []
        for level, (fm, lvl) in enumerate(zip(maps, ctx.levels)):
            fa = _numba_map(fm)
            grad_fm = np.zeros_like(fa)
            if len(xya):
                correlation_backward_kernel(ga, ka, fa, xya, np.float32(lvl), fr, ctx.radius, grad_a, level,
                                             grad_g, grad_fm)
            grad_maps.append(torch.from_numpy(grad_fm) if ctx.needs_input_grad[6 + level] else None)
        return (torch.from_numpy(grad_g) if ctx.needs_input_grad[0] else None, None, None, None, None, None,
                *grad_maps)


def _numba_arrays(g: Tensor, index: Tensor, xy: Tensor, frame: Tensor) -> tuple[np.ndarray, ...]:
    """The kernels' contiguous numpy views (copies where needed) of the edges' inputs."""
    return (np.ascontiguousarray(g.detach().numpy()), index_array(index), np.ascontiguousarray(xy.detach().numpy()),
            index_array(frame))


def _numba_map(fmap: Tensor) -> np.ndarray:
    """The kernels' contiguous numpy view (a copy where needed) of one level's (F, h, w, C) map."""
    return np.ascontiguousarray(fmap.detach().numpy())


def _interpolate(dots: Tensor, corner: Tensor, frac: Tensor, h: int, w: int) -> Tensor:
    """Bilinear values (E, o_x, o_y, P²) from window dots (E, P², D, D) [y, x].

    Separable: first along x, then along y. Window pixels outside the map count as zero, folded
    into the interpolation weights (the dots there come from clamped positions).
    """
    d = dots.shape[-1]
    steps = torch.arange(d, device=dots.device)
    vx = ((corner[..., 0, None] + steps >= 0) & (corner[..., 0, None] + steps < w)).to(dots.dtype)
    vy = ((corner[..., 1, None] + steps >= 0) & (corner[..., 1, None] + steps < h)).to(dots.dtype)
    fx = frac[..., 0, None]
    fy = frac[..., 1, None]
    wx0, wx1 = ((1 - fx) * vx[..., :-1])[..., None, :], (fx * vx[..., 1:])[..., None, :]  # (E, P², 1, D-1)
    wy0, wy1 = ((1 - fy) * vy[..., :-1])[..., :, None], (fy * vy[..., 1:])[..., :, None]  # (E, P², D-1, 1)
    along_x = torch.addcmul(wx0 * dots[..., :-1], wx1, dots[..., 1:])  # (E, P², D, D-1)
    out = torch.addcmul(wy0 * along_x[..., :-1, :], wy1, along_x[..., 1:, :])  # (E, P², o_y, o_x)
    return out.permute(0, 3, 2, 1)


def _window_index(frame: Tensor, x0: Tensor, y0: Tensor, size: int, h: int, w: int) -> Tensor:
    """Flat feature indices (..., size, size) of the windows with corners x0, y0 (...), clamped
    into the map (the interpolation zeroes what lies outside)."""
    steps = torch.arange(size, device=frame.device)
    frame = frame.view(*frame.shape, *([1] * (x0.ndim - frame.ndim)))
    rows = ((frame * h)[..., None] + (y0[..., None] + steps).clamp(0, h - 1)) * w
    cols = (x0[..., None] + steps).clamp(0, w - 1)
    return rows[..., :, None] + cols[..., None, :]


def _shared_window_dots(
    g: Tensor, flat: Tensor, h: int, w: int, frame: Tensor, corner: Tensor, low: Tensor, d: int
) -> Tensor:
    """(E, P², D, D) dots via one S x S window per edge holding all its pixels' D x D windows."""
    e, pp, c = g.shape
    s = d + int((corner.amax(dim=1) - low).max()) if e else d
    index = _window_index(frame, low[:, 0], low[:, 1], s, h, w)  # (E, S, S)
    window = flat.index_select(0, index.reshape(-1)).view(e, s * s, c)
    all_dots = torch.bmm(g, window.transpose(1, 2))  # (E, P², S*S)
    steps = torch.arange(d, device=g.device)
    table = (steps[:, None] * s + steps[None, :]).view(-1)  # D x D block at the S x S origin
    rel = corner - low[:, None]
    pick = (rel[..., 1] * s + rel[..., 0])[..., None] + table
    return all_dots.gather(2, pick).view(e, pp, d, d)


def _pixel_window_dots(g: Tensor, flat: Tensor, h: int, w: int, frame: Tensor, corner: Tensor, d: int) -> Tensor:
    """(E, P², D, D) dots via one D x D window per patch pixel (any spread)."""
    e, pp, c = g.shape
    index = _window_index(frame, corner[..., 0], corner[..., 1], d, h, w)  # (E, P², D, D)
    window = flat.index_select(0, index.reshape(-1)).view(e * pp, d * d, c)
    return torch.bmm(window, g.reshape(e * pp, c, 1)).view(e, pp, d, d)


__all__ = ["CHUNK_BYTES", "SPREAD", "correlation", "pyramid"]
