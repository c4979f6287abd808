"""Noise filters: hot voxels (as the paper's code removes them), hot pixels and a refractory period."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from ..kernels.events import refractory
from .container import EventArray


def remove_hot_voxels(voxels: torch.Tensor, num_stds: float = 10.0) -> torch.Tensor:
    """Zero every voxel with ``|v| > mean + num_stds * std`` of its grid (DEVO's ``RemoveHotPixelsVoxel``).

    Mean and (unbiased, as ``torch.std``) standard deviation run over all voxels of each grid,
    zeros included; the paper applies this to raw grids before normalisation, with
    ``num_stds = 6`` on TUM-VIE and 10 on EDS. Individual voxels are zeroed, not whole pixels.

    Args:
        voxels: (..., bins, H, W) on any device.

    Returns:
        A new tensor of the same shape.
    """
    if voxels.dim() < 3:
        raise ValueError(f"expected (..., bins, H, W), got shape {tuple(voxels.shape)}")
    dims = (-3, -2, -1)
    threshold = voxels.mean(dim=dims, keepdim=True) + num_stds * voxels.std(dim=dims, keepdim=True)
    return torch.where(voxels.abs() > threshold, torch.zeros_like(voxels), voxels)


def _pixel_index(events: EventArray) -> np.ndarray:
    if events.is_undistorted:
        raise ValueError("pixel filters work on raw (uint16) event coordinates; filter before undistorting")
    if len(events) and (events.x.max() >= events.width or events.y.max() >= events.height):
        raise ValueError(f"event coordinates exceed the {events.width}x{events.height} sensor")
    return events.y.astype(np.int64) * events.width + events.x


def _pixel_counts(events: EventArray) -> np.ndarray:
    """(H * W,) int64 events per pixel, row-major."""
    return np.bincount(_pixel_index(events), minlength=events.height * events.width)


def _keep(events: EventArray, keep: np.ndarray) -> tuple[EventArray, int]:
    removed = int(len(events) - np.count_nonzero(keep))
    if removed == 0:
        return events, 0
    return (
        EventArray(events.x[keep], events.y[keep], events.t[keep], events.p[keep], events.height, events.width),
        removed,
    )


def hot_pixel_mask(events: EventArray, num_stds: float = 10.0) -> np.ndarray:
    """(H, W) bool, True for pixels whose event count exceeds ``mean + num_stds * std`` over all pixels.

    Mean and (population) standard deviation of the per-pixel counts run over every pixel of the
    sensor. Compute it once on a whole recording, then apply it to any part of it with
    :func:`remove_hot_pixels`.
    """
    counts = _pixel_counts(events).astype(np.float64)
    return (counts > counts.mean() + num_stds * counts.std()).reshape(events.height, events.width)


def isolated_hot_pixel_mask(events: EventArray, ratio: float = 10.0) -> np.ndarray:
    """(H, W) bool, True for pixels with more than ``ratio * (1 + m)`` events, where ``m`` is the
    median event count of the 3x3 neighbourhood around the pixel (itself included).

    A hot pixel fires whatever the scene does, so over a recording it stands far above its
    neighbours, while a scene edge sweeps over neighbouring pixels alike. Unlike
    :func:`hot_pixel_mask`, the threshold is local, so many hot pixels do not raise it for each
    other, and a busy scene does not hide them. Compute it once on a whole recording.
    """
    if not ratio > 0:
        raise ValueError(f"ratio must be positive, got {ratio}")
    counts = _pixel_counts(events).astype(np.float32).reshape(events.height, events.width)
    # OpenCV's 3x3 median on float32, replicating the border pixels
    neighbours = cv2.medianBlur(counts, 3)
    return counts > ratio * (1.0 + neighbours)


def remove_hot_pixels(
    events: EventArray, num_stds: float = 10.0, mask: np.ndarray | None = None
) -> tuple[EventArray, int]:
    """Drop the events of hot pixels.

    Args:
        events: raw events (uint16 coordinates).
        num_stds: threshold of :func:`hot_pixel_mask` when ``mask`` is not given.
        mask: (H, W) bool hot pixels, e.g. from :func:`hot_pixel_mask` of the whole recording.

    Returns:
        ``(events, n_removed)``; the input itself when nothing is removed.
    """
    if mask is None:
        mask = hot_pixel_mask(events, num_stds)
    mask = np.asarray(mask, bool)
    if mask.shape != (events.height, events.width):
        raise ValueError(f"mask must be ({events.height}, {events.width}), got {mask.shape}")
    return _keep(events, ~mask.reshape(-1)[_pixel_index(events)])


def refractory_filter(events: EventArray, period_us: int) -> tuple[EventArray, int]:
    """Drop events that follow the last kept event of the same pixel by less than ``period_us`` (either polarity).

    Returns:
        ``(events, n_removed)``; the input itself when nothing is removed.
    """
    if period_us < 0:
        raise ValueError(f"refractory period must be >= 0 µs, got {period_us}")
    keep = np.empty(len(events), np.bool_)
    refractory(_pixel_index(events), events.t, np.int64(period_us), events.height * events.width, keep)
    return _keep(events, keep)
