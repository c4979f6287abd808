"""Undistortion of events through a per-pixel rectification map.

Raw events sit on integer sensor pixels, so undistortion is a table lookup: a rectification map
(H, W, 2) float32 holds, for every sensor pixel, where it lands in an ideal pinhole camera,
``rectify_map[y, x] -> (x_rect, y_rect)`` (the DSEC convention the paper's code uses). The map is
computed once with OpenCV; each event then costs one gather.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import h5py
import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..kernels.undistort import compact, remap
from .calibration import Calibration
from .container import EventArray
from .voxel import voxel_grid, voxel_grid_events

#: Termination of OpenCV's iterative undistortion: its default (5 fixed iterations) leaves
#: visible errors near the corners of strongly distorted lenses.
_RADTAN_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-6)  # eps in px
_FISHEYE_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)  # eps in rad


def _pixel_grid(width: int, height: int) -> np.ndarray:
    """(H * W, 1, 2) float64 pixel coordinates (x, y), row-major."""
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([xs, ys], axis=-1).reshape(-1, 1, 2)


def compute_rectify_map(calib: Calibration, pinhole: Calibration) -> np.ndarray:
    """Rectification map from the distorted camera ``calib`` into the pinhole camera ``pinhole``.

    Returns:
        (H, W, 2) float32 with ``map[y, x] = (x_rect, y_rect)`` in ``pinhole`` pixels, for the
        H x W sensor of ``calib``. Pixels whose undistortion does not converge come out far outside
        the image (OpenCV's convention) and are dropped by :meth:`Undistorter.undistort`.
    """
    if pinhole.is_distorted:
        raise ValueError("the target camera of a rectification map must be an undistorted pinhole")
    pts = _pixel_grid(calib.width, calib.height)
    dist = np.asarray(calib.distortion, np.float64)
    if calib.distortion_model == "equidistant":
        out = cv2.fisheye.undistortPoints(
            pts, calib.K, dist, R=np.eye(3), P=pinhole.K, criteria=_FISHEYE_CRITERIA
        )
    elif calib.distortion_model == "radtan":
        out = cv2.undistortPoints(pts, calib.K, dist, R=None, P=pinhole.K, criteria=_RADTAN_CRITERIA)
    else:
        # No distortion: only the change of intrinsics, an affine map.
        norm = (pts[..., 0] - calib.cx) / calib.fx, (pts[..., 1] - calib.cy) / calib.fy
        out = np.stack([norm[0] * pinhole.fx + pinhole.cx, norm[1] * pinhole.fy + pinhole.cy], axis=-1)
    return np.ascontiguousarray(out.reshape(calib.height, calib.width, 2), dtype=np.float32)


def new_pinhole(calib: Calibration, alpha: float = 0.0) -> Calibration:
    """Pinhole intrinsics for undistorting ``calib`` as the paper's preprocessing chose them.

    ``alpha`` in [0, 1]: for radtan OpenCV's ``getOptimalNewCameraMatrix`` alpha (0: only valid
    pixels, 1: every source pixel kept), for equidistant the ``balance`` of
    ``fisheye.estimateNewCameraMatrixForUndistortRectify``. The paper used 0, except 0.5 for the
    TUM-VIE event cameras. Without distortion the intrinsics are returned unchanged.
    """
    if not 0.0 <= alpha <= 1.0:
        raise ConfigError(f"alpha must lie in [0, 1], got {alpha}")
    size = (calib.width, calib.height)
    dist = np.asarray(calib.distortion, np.float64)
    if not calib.is_distorted:
        k = calib.K
    elif calib.distortion_model == "equidistant":
        k = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(calib.K, dist, size, np.eye(3), balance=alpha)
    else:
        k, _ = cv2.getOptimalNewCameraMatrix(calib.K, dist, size, alpha, size)
    return Calibration(calib.width, calib.height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))


def read_rectify_map(path: str | Path) -> np.ndarray:
    """A shipped rectification map: HDF5 dataset ``rectify_map`` of shape (H, W, 2) (DSEC, the paper's files)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if "rectify_map" not in f:
                raise InputError(path, f"no dataset 'rectify_map' (found: {', '.join(f.keys()) or 'nothing'})")
            data = np.asarray(f["rectify_map"])
    except OSError as exc:
        raise InputError(path, f"cannot read rectification map ({exc})") from None
    if data.ndim != 3 or data.shape[2] != 2 or not np.issubdtype(data.dtype, np.floating):
        raise InputError(path, f"rectify_map must be (H, W, 2) floats, got {data.shape} {data.dtype}")
    return np.ascontiguousarray(data, dtype=np.float32)


class Undistorter:
    """Maps raw events of a distorted camera into an ideal pinhole camera.

    Args:
        calib: the sensor's calibration (size and distortion).
        new_intrinsics: the target pinhole camera, as a :class:`Calibration` without distortion or
            as ``(fx, fy, cx, cy)`` px on the same sensor size; default: ``calib``'s own K (see
            :func:`new_pinhole` for the intrinsics the paper's preprocessing chose).

    Attributes:
        calib: the input camera.
        pinhole: the output camera (distortion ``none``): give this to the tracker.
        rectify_map: (H, W, 2) float32 ``map[y, x] -> (x_rect, y_rect)``, or None for the identity.
    """

    def __init__(self, calib: Calibration, new_intrinsics: Calibration | Sequence[float] | None = None):
        self.calib = calib
        self.pinhole = _target(calib, new_intrinsics)
        same_k = np.array_equal(self.pinhole.intrinsics, calib.intrinsics) and (
            (self.pinhole.width, self.pinhole.height) == (calib.width, calib.height)
        )
        self.rectify_map = None if (not calib.is_distorted and same_k) else compute_rectify_map(calib, self.pinhole)

    @classmethod
    def from_rectify_map(cls, rectify_map: np.ndarray, calib: Calibration) -> "Undistorter":
        """Use a shipped map (e.g. :func:`read_rectify_map`); ``calib`` is the rectified pinhole camera.

        Args:
            rectify_map: (H, W, 2) ``map[y, x] -> (x_rect, y_rect)``, H x W the raw sensor size.
            calib: intrinsics of the rectified camera (no distortion), its size that of the map.
        """
        rectify_map = np.asarray(rectify_map)
        if rectify_map.ndim != 3 or rectify_map.shape[2] != 2:
            raise ValueError(f"rectify_map must be (H, W, 2), got {rectify_map.shape}")
        if calib.is_distorted:
            raise ValueError("calib of from_rectify_map is the rectified camera and must have no distortion")
        if rectify_map.shape[:2] != (calib.height, calib.width):
            raise ConfigError(
                f"rectification map is {rectify_map.shape[1]}x{rectify_map.shape[0]} but the calibration "
                f"is {calib.width}x{calib.height}"
            )
        self = cls.__new__(cls)
        self.calib = calib
        self.pinhole = calib
        self.rectify_map = np.ascontiguousarray(rectify_map, dtype=np.float32)
        return self

    @property
    def is_identity(self) -> bool:
        return self.rectify_map is None

    def undistort(self, events: EventArray, drop_outside: bool = True) -> tuple[EventArray, int]:
        """Rectified events and the number dropped.

        Args:
            events: raw events (uint16 coordinates) of the sensor described by ``calib``.
            drop_outside: drop events whose rectified position falls outside
                [0, W-1] x [0, H-1] of the pinhole camera. With False only events off the raw
                sensor or with a non-finite map entry are dropped, and the rest keep rectified
                coordinates slightly outside the image, which is what the paper's pipeline feeds
                into its voxel grid (their in-image corners still receive weight).

        Returns:
            ``(events, n_dropped)``: float32 x, y (uint16 and unchanged for the identity),
            t and p of the kept events (views when nothing is dropped).
        """
        if (events.width, events.height) != (self.calib.width, self.calib.height):
            raise ConfigError(
                f"the calibration is for a {self.calib.width}x{self.calib.height} sensor but the events "
                f"come from a {events.width}x{events.height} one; pass this camera's calibration"
            )
        if events.is_undistorted:
            raise ValueError("events are already undistorted (float32 coordinates)")
        if self.rectify_map is None:
            return events, 0
        n = len(events)
        out_x = np.empty(n, np.float32)
        out_y = np.empty(n, np.float32)
        keep = np.empty(n, np.bool_)
        kept = remap(
            events.x, events.y, self.rectify_map.reshape(-1), self.calib.width, self.calib.height,
            self.pinhole.width, self.pinhole.height, drop_outside, out_x, out_y, keep,
        )
        t, p = events.t, events.p
        if kept < n:
            out_x, out_y = out_x[:kept].copy(), out_y[:kept].copy()
            t, p = compact(t, p, keep, kept)
        return EventArray(out_x, out_y, t, p, self.pinhole.height, self.pinhole.width), n - kept


def pinhole_voxel_grid(events: EventArray, bins: int, undistorter: Undistorter | None = None) -> torch.Tensor:
    """Raw (un-normalised) voxel grid (bins, H, W) of one window in the tracker's pinhole camera.

    With an ``undistorter``, raw events are rectified with ``drop_outside=False`` (the paper's
    pipeline) and binned on ``undistorter.pinhole``; events that are already rectified (float
    coordinates, e.g. a file written undistorted) are binned as they are, since rectifying twice
    would move them again. Without one, the events' own sensor is the camera.
    """
    if undistorter is None:
        return voxel_grid_events(events, bins)
    if len(events) and not events.is_undistorted:
        events = undistorter.undistort(events, drop_outside=False)[0]
    cam = undistorter.pinhole
    return voxel_grid(events.x, events.y, events.t, events.p, cam.height, cam.width, bins)


def _target(calib: Calibration, new: Calibration | Sequence[float] | None) -> Calibration:
    if new is None:
        return Calibration(calib.width, calib.height, calib.fx, calib.fy, calib.cx, calib.cy)
    if isinstance(new, Calibration):
        if new.is_distorted:
            raise ValueError("new_intrinsics must describe an undistorted pinhole camera")
        return Calibration(new.width, new.height, new.fx, new.fy, new.cx, new.cy)
    values = [float(v) for v in new]
    if len(values) != 4:
        raise ValueError(f"new_intrinsics must be (fx, fy, cx, cy), got {len(values)} values")
    return Calibration(calib.width, calib.height, *values)
