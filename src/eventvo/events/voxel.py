"""Voxel grids exactly as the paper's code bins events, and their normalisations.

DEVO's ``to_voxel_grid`` normalises time over the window's first to last event,
``t* = (t - t[0]) * (bins - 1) / (t[-1] - t[0])`` (float64), and spreads each event's polarity
(0 -> -1) over the 8 corners ``(floor + {0, 1})`` in x, y and t* with weights ``1 - |d|``
(computed in float64, cast to float32, summed in float32); corners outside the image or outside
[0, bins - 1] are dropped. This module computes the same thing with single-pass numba kernels
instead of the reference's eight masked ``index_add_`` passes (speeds: docs/benchmarks.md).

* Integer coordinates (raw events): only the two time corners carry weight. The kernel adds them
  in the reference's order (see :func:`eventvo.kernels.voxel.accumulate_int`), so the grid is bit-identical to it.
* Float coordinates (undistorted events): every event's eight weights are bit-identical to the
  reference's, but they are summed in event order in one pass instead of corner by corner, so a
  voxel can differ from the reference by float32 rounding (a few ulp).
* One event, or a window whose events share one timestamp: the reference divides 0 by 0, gets
  NaN times and drops every event (an empty grid). Here all events go to bin 0 instead, which
  keeps their polarity sum.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ..kernels.voxel import accumulate_float, accumulate_int, is_sorted
from .container import EventArray


def voxel_grid(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    height: int,
    width: int,
    bins: int = 5,
    normalize: str = "none",
) -> torch.Tensor:
    """DEVO's voxel grid of one window of events.

    Args:
        x, y: (N,) column and row, px. Integer dtypes take the exact integer path; floats
            (undistorted events) are cast to float32 first, as the reference does.
        t: (N,) integer timestamps, µs, non-decreasing (as in an :class:`EventArray`).
        p: (N,) polarity, {0, 1}, {-1, +1} or bool; anything <= 0 counts as -1.
        height, width: grid size, px.
        bins: number of time bins.
        normalize: ``"none"``, ``"std"`` or ``"rescale"`` (see :data:`NORMALIZATIONS`).

    Returns:
        (bins, H, W) float32 CPU tensor. Empty input gives zeros.
    """
    if bins < 1 or height < 1 or width < 1:
        raise ValueError(f"bins, height and width must be positive, got {bins}, {height}, {width}")
    norm = _normalization(normalize)
    x, y, t, p = np.asarray(x), np.asarray(y), np.asarray(t), np.asarray(p)
    n = len(t)
    if not (len(x) == len(y) == len(p) == n):
        raise ValueError(f"x, y, t, p must have the same length, got {len(x)}, {len(y)}, {n}, {len(p)}")
    if n and not np.issubdtype(t.dtype, np.integer):
        raise TypeError(f"t must hold integer microseconds, got {t.dtype}")
    out = np.zeros(bins * height * width, np.float32)
    if n:
        t = t.astype(np.int64, copy=False)
        if not is_sorted(t):
            raise ValueError("events must be sorted by time")
        if p.dtype != np.int8:
            p = (p > 0).astype(np.int8)
        duration = int(t[-1] - t[0])
        # Zero duration: every event in bin 0 (the reference's 0/0 would drop them all).
        scale, duration = (float(bins - 1), float(duration)) if duration > 0 else (0.0, 1.0)
        integer = np.issubdtype(x.dtype, np.integer) and np.issubdtype(y.dtype, np.integer)
        if integer:
            if x.dtype != np.uint16 or y.dtype != np.uint16:
                x, y = x.astype(np.int64, copy=False), y.astype(np.int64, copy=False)
            accumulate_int(x, y, t, p, t[0], scale, duration, bins, height, width, out)
        else:
            x, y = x.astype(np.float32, copy=False), y.astype(np.float32, copy=False)
            accumulate_float(x, y, t, p, t[0], scale, duration, bins, height, width, out)
    return norm(torch.from_numpy(out).view(bins, height, width))


def voxel_grid_events(events: EventArray, bins: int = 5, normalize: str = "none") -> torch.Tensor:
    """:func:`voxel_grid` of an :class:`EventArray` (one window), (bins, H, W) float32."""
    return voxel_grid(events.x, events.y, events.t, events.p, events.height, events.width, bins, normalize)


def _flat(voxels: torch.Tensor, dims: int) -> torch.Tensor:
    if not 1 <= dims <= voxels.dim():
        raise ValueError(f"dims must be in 1..{voxels.dim()} for a tensor of shape {tuple(voxels.shape)}")
    return voxels.flatten(voxels.dim() - dims)


def nonzero_counts(voxels: torch.Tensor, dims: int = 3) -> torch.Tensor:
    """Non-zero voxels (...,) int64 per group of the ``dims`` trailing dimensions of (..., bins, H, W)."""
    return (_flat(voxels, dims) != 0.0).sum(dim=-1)


def normalize_std(voxels: torch.Tensor, dims: int = 3) -> torch.Tensor:
    """Standardise over the non-zero voxels only; zeros stay zero (DEVO's ``std``, its inference default).

    Args:
        voxels: (..., bins, H, W) on any device.
        dims: trailing dimensions that share one mean and standard deviation: 3 per grid (as
            DEVO's tracker does), 4 per clip of grids (its training statistic ``std2``).

    Returns:
        Same shape, float32 for float32/float16 input: ``(v - mean) / std`` where v != 0, with mean
        and (population) std of the non-zero voxels, summed in float32 as DEVO does. A group
        with no non-zero voxel, or whose non-zero voxels are all equal, comes out all zero (DEVO
        would give NaN for the latter).
    """
    flat = _flat(voxels, dims)
    count = nonzero_counts(voxels, dims).clamp(min=1)
    mean = torch.sum(flat, dim=-1, dtype=torch.float32) / count
    var = torch.sum(flat**2, dim=-1, dtype=torch.float32) / count - mean**2
    # inf, not 1, for degenerate groups: (v - mean) / inf is exactly 0 and never NaN.
    std = torch.where(var > 0, torch.sqrt(var.clamp(min=0)), torch.full_like(var, float("inf")))
    mask = (flat != 0.0).type_as(flat)
    out = mask * (flat - mean[..., None]) / std[..., None]
    return out.view(voxels.shape)


def normalize_rescale(voxels: torch.Tensor, dims: int = 3) -> torch.Tensor:
    """Positive voxels divided by the largest, negative ones by the magnitude of the smallest (DEVO's ``rescale``).

    Args:
        voxels: (..., bins, H, W) on any device.
        dims: trailing dimensions that share the extremes (3: per grid).

    Returns:
        Same shape and dtype, positives in (0, 1], negatives in [-1, 0), zeros unchanged.
    """
    flat = _flat(voxels, dims)
    one = torch.ones((), dtype=flat.dtype, device=flat.device)
    vmax = torch.where(flat > 0, flat, torch.zeros_like(flat)).amax(dim=-1, keepdim=True)
    vmin = torch.where(flat < 0, flat, torch.zeros_like(flat)).amin(dim=-1, keepdim=True)
    pos = flat / torch.where(vmax > 0, vmax, one)
    neg = flat / -torch.where(vmin < 0, vmin, -one)
    out = torch.where(flat > 0, pos, torch.where(flat < 0, neg, flat))
    return out.view(voxels.shape)


def _identity(voxels: torch.Tensor, dims: int = 3) -> torch.Tensor:
    return voxels


#: Voxel normalisations by name, each ``f(voxels (..., bins, H, W), dims=3) -> same shape``.
NORMALIZATIONS: dict[str, Callable[..., torch.Tensor]] = {
    "none": _identity,
    "std": normalize_std,
    "rescale": normalize_rescale,
}


def _normalization(name: str) -> Callable[..., torch.Tensor]:
    try:
        return NORMALIZATIONS[name]
    except KeyError:
        raise ValueError(f"unknown voxel normalisation {name!r}; use one of {', '.join(NORMALIZATIONS)}") from None


def normalize_voxels(voxels: torch.Tensor, method: str, dims: int = 3) -> torch.Tensor:
    """Apply the normalisation named ``method`` (``none``, ``std``, ``rescale``) to (..., bins, H, W)."""
    return _normalization(method)(voxels, dims=dims)
