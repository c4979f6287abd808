"""Tracking a whole recording: calibration, undistortion, windows, voxel grids, tracker.

:func:`track_file` is what ``eventvo run`` does before writing its outputs. Windows are, in this
order of precedence: ``window_events`` events each, ``window_ms`` back-to-back, the config's
``window_events_per_px`` events per sensor pixel when it is set (but at least the config's
``window_ms`` at the mean event rate, and at most a ``min_windows``-th of the recording's events:
the feature-track front-end's windows, which follow the motion rather than the camera's frame
rate), the input's image timestamps (``[t_img, t_img + scale * mean interval)``, as the paper's
loaders), else the config's ``window_ms``. Windows of an event count hold the same number of
events each, so the tracker's rule for leading grids (``min_nonzero``, DEVO's 2 %, meant for a quiet
start of fixed-length windows) gives way to its rule for later grids (``empty_nonzero``). Voxel
grids are made one window at a time, so memory does not grow with the number of windows.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..events.calibration import (
    Calibration,
    check_calibration,
    intrinsics_values,
    load_calibration,
    parse_intrinsics,
)
from ..events.filters import isolated_hot_pixel_mask, remove_hot_pixels, remove_hot_voxels
from ..events.formats import open_recording
from ..events.recording import Recording
from ..events.undistort import Undistorter, pinhole_voxel_grid
from ..events.windows import Windows, fixed_count, fixed_duration, from_timestamps
from ..model.network import DEVONet
from ..trajectory import Trajectory
from .config import VOConfig
from .sources import UpdateSource
from .tracker import PoseEstimate, Tracker, TrackerStats, undistorter_for


@dataclass(frozen=True)
class RunResult:
    """Outcome of tracking one recording.

    Attributes:
        trajectory: camera-to-world pose of every window's voxel grid.
        stats: the tracker's counters.
        recording: the input (its ground truth, if any, for evaluation).
        calibration: the pinhole camera the grids were made in.
        windows: how the stream was cut, in words.
        wall_s: wall time of the tracking loop (voxelisation included), s.
        points: (K, 3) map points (keyframe patch centres, world frame).
        reports: problems the tracker detected, one line each.
    """

    trajectory: Trajectory
    stats: TrackerStats
    recording: Recording
    calibration: Calibration
    windows: str
    wall_s: float
    points: np.ndarray
    reports: tuple[str, ...]

    @property
    def grids_per_s(self) -> float:
        return self.stats.grids / self.wall_s if self.wall_s > 0 else float("inf")


def _camera_sources(calib, intrinsics, camera) -> None:
    if calib is not None and intrinsics is not None:
        raise ConfigError("give either --calib or --intrinsics, not both")
    if camera is not None and calib is None:
        raise ConfigError("--camera picks a camera of a --calib file; give --calib as well")


def check_camera_options(calib: str | Path | None = None, intrinsics: str | None = None,
                         camera: int | None = None) -> None:
    """Raise the error :func:`camera_of` would for these options, without the events (a command
    checks its options before it loads anything)."""
    _camera_sources(calib, intrinsics, camera)
    if intrinsics is not None:
        intrinsics_values(intrinsics)
    if calib is not None:
        check_calibration(calib, camera)


def check_window_options(window_ms: float | None = None, window_events: int | None = None) -> None:
    """Raise the error :func:`make_windows` would for these options, without the events."""
    if window_ms is not None and window_events is not None:
        raise ConfigError("give either --window-ms or --window-events, not both")
    if window_ms is not None and not float(window_ms) > 0:
        raise ConfigError(f"--window-ms must be positive, got {window_ms:g}")
    if window_events is not None and int(window_events) < 1:
        raise ConfigError(f"--window-events must be >= 1, got {window_events}")


def camera_of(recording: Recording, calib: str | Path | None = None, intrinsics: str | None = None,
              camera: int | None = None) -> Calibration:
    """The calibration to use: ``calib`` file (its camera ``camera`` when it holds several), else
    ``intrinsics`` (``"fx,fy,cx,cy"``), else the input's."""
    ev = recording.events
    _camera_sources(calib, intrinsics, camera)
    if calib is not None:
        cam = load_calibration(calib, camera, resolution=(ev.width, ev.height))
        if (cam.width, cam.height) != (ev.width, ev.height):
            raise InputError(calib, f"calibration is for a {cam.width}x{cam.height} sensor but the events are "
                                    f"{ev.width}x{ev.height}")
        return cam
    if intrinsics is not None:
        return parse_intrinsics(intrinsics, ev.width, ev.height)
    if recording.calibration is None:
        raise InputError(recording.source, "has no calibration: pass --calib FILE or --intrinsics fx,fy,cx,cy")
    return recording.calibration


def by_event_count(config: VOConfig, window_ms: float | None = None, window_events: int | None = None) -> bool:
    """Whether :func:`make_windows` cuts the recording into windows of an event count."""
    return window_events is not None or (window_ms is None and config.window_events_per_px > 0)


def make_windows(recording: Recording, config: VOConfig, window_ms: float | None = None,
                 window_events: int | None = None) -> tuple[Windows, str]:
    """The windows over the recording's events and a description (see the module docstring).

    Windows without events (before the first or after the last event, or in a gap of the stream)
    are left out: no pose is estimated for them. Windows whose stamp is not after the previous
    window's (event-count windows inside a burst of simultaneous events) are dropped: a trajectory
    has one pose per time.
    """
    ev = recording.events
    check_window_options(window_ms, window_events)
    stamps = recording.image_timestamps
    if window_events is not None:
        windows, described = fixed_count(ev, int(window_events)), f"{window_events} events each"
    elif by_event_count(config, window_ms, window_events):
        n = int(round(config.window_events_per_px * ev.width * ev.height))
        # at the recording's mean event rate, no window shorter than window_ms
        span_us = max(int(ev.t[-1]) - int(ev.t[0]), 1)
        n = max(1, n, int(len(ev) * config.window_ms * 1000 / span_us))
        if config.min_windows:
            n = max(1, min(n, len(ev) // config.min_windows))
        windows, described = fixed_count(ev, n), f"{n} events each (from the sensor size and the event count)"
    elif window_ms is None and stamps is not None and len(stamps) >= 2:
        duration = config.window_scale * float(np.diff(np.asarray(stamps, np.int64)).mean())
        windows = from_timestamps(ev, stamps, duration, "after")
        described = f"{duration / 1e3:.3g} ms after each of {len(stamps)} image timestamps"
    else:
        ms = config.window_ms if window_ms is None else float(window_ms)
        if not ms > 0:
            raise ConfigError(f"--window-ms must be positive, got {ms}")
        windows, described = fixed_duration(ev, max(1, int(round(ms * 1000)))), f"back-to-back {ms:g} ms"
    # A window without events has nothing to track: no pose is written for it, so windows past the
    # last event (image stamps that go on after the events end) neither give poses nor count as coverage.
    if windows.n_empty:
        n_empty = windows.n_empty
        windows = windows.select(~windows.empty)
        described += f" ({n_empty} windows without events left out)"
    later = np.ones(len(windows), bool)
    if len(windows) > 1:
        later[1:] = windows.stamp[1:] > np.maximum.accumulate(windows.stamp)[:-1]
    if not later.all():
        windows = windows.select(later)
        described += f" ({int((~later).sum())} windows sharing an earlier window's timestamp dropped)"
    return windows, described


def voxel_stream(recording: Recording, windows: Windows, undistorter: Undistorter | None,
                 bins: int) -> Iterator[tuple[int, torch.Tensor]]:
    """(stamp µs, raw voxel grid (bins, H, W)) of every window, in order."""
    ev = recording.events
    for k in range(len(windows)):
        win = windows.events(ev, k)
        yield int(windows.stamp[k]), pinhole_voxel_grid(win, bins, undistorter)


def track_windows(tracker: Tracker, recording: Recording, windows: Windows, described: str,
                  undistorter: Undistorter | None = None, *, hot_voxel_sigma: float | None = None,
                  progress: Callable[[PoseEstimate], None] | None = None) -> RunResult:
    """Feed every window's voxel grid to ``tracker`` and report the run.

    Args:
        described: how the windows were cut, in words (:attr:`RunResult.windows`).
        undistorter: rectifies raw events into ``tracker.camera`` (None: already pinhole).
        hot_voxel_sigma: zero the voxels above mean + sigma * std of each raw grid first
            (:func:`~eventvo.events.filters.remove_hot_voxels`, as the paper does on TUM-VIE and EDS).
        progress: called with every grid's estimate.
    """
    start = time.perf_counter()
    for stamp, voxel in voxel_stream(recording, windows, undistorter, tracker.source.bins):
        if hot_voxel_sigma is not None:
            voxel = remove_hot_voxels(voxel, hot_voxel_sigma)
        estimate = tracker.track(stamp, voxel)
        if progress is not None:
            progress(estimate)
    trajectory = tracker.finish()
    wall = time.perf_counter() - start
    reports = tuple(f"{r.t_us / 1e6:.6f} s: {r.message}" for r in tracker.reports)
    return RunResult(trajectory, tracker.stats, recording, tracker.camera, described, wall, tracker.points(), reports)


def drop_hot_pixels(recording: Recording, ratio: float) -> tuple[Recording, int]:
    """The recording without the events of its isolated hot pixels
    (:func:`~eventvo.events.filters.isolated_hot_pixel_mask` over all its events; ``ratio`` 0: none
    removed), and how many pixels that was. Only raw (sensor-pixel) coordinates are filtered;
    events already undistorted pass as they are.

    Raises:
        InputError: every event belongs to a hot pixel.
    """
    events = recording.events
    if not ratio > 0 or events.is_undistorted or len(events) == 0:
        return recording, 0
    mask = isolated_hot_pixel_mask(events, ratio)
    hot = int(mask.sum())
    if hot == 0:
        return recording, 0
    kept, _ = remove_hot_pixels(events, mask=mask)
    if len(kept) == 0:
        raise InputError(recording.source, "holds only events of hot pixels")
    return dataclasses.replace(recording, events=kept), hot


def track_file(
    source: str | Path | Recording,
    model: DEVONet | UpdateSource,
    config: VOConfig | None = None,
    *,
    calib: str | Path | None = None,
    intrinsics: str | None = None,
    camera: int | None = None,
    window_ms: float | None = None,
    window_events: int | None = None,
    device: str | torch.device | None = None,
    seed: int = 0,
    progress: Callable[[PoseEstimate], None] | None = None,
    on_windows: Callable[[int], None] | None = None,
    **open_options,
) -> RunResult:
    """Track a recording (a path, opened with :func:`~eventvo.events.formats.open_recording`
    and ``open_options``, or a :class:`Recording`).

    Args:
        model: the network or an update source.
        config: tracker settings (default: the paper's).
        calib, intrinsics, camera: override the input's calibration (see :func:`camera_of`).
        window_ms, window_events: override the windows (see :func:`make_windows`).
        device, seed: see :class:`Tracker`.
        progress: called with every grid's estimate.
        on_windows: called once with the number of windows before tracking starts.
    """
    config = config if config is not None else VOConfig()
    recording = source if isinstance(source, Recording) else open_recording(source, **open_options)
    if len(recording.events) == 0:
        raise InputError(recording.source, "holds no events")
    cam = camera_of(recording, calib, intrinsics, camera)
    undistorter = undistorter_for(cam)
    pinhole = undistorter.pinhole if undistorter is not None else cam
    recording, hot = drop_hot_pixels(recording, config.hot_pixel_ratio)
    windows, described = make_windows(recording, config, window_ms, window_events)
    if by_event_count(config, window_ms, window_events):
        # Windows of an event count hold the same number of events each, so DEVO's rule for
        # leading grids (meant for a quiet start of fixed-length windows) would keep every grid
        # or none: a short clip cut into min_windows windows kept none. They are judged like
        # later grids instead.
        config = dataclasses.replace(config, min_nonzero=min(config.min_nonzero, config.empty_nonzero))
    if hot:
        described += f"; the events of {hot} hot pixel{'s' if hot > 1 else ''} left out"
    if len(windows) == 0:
        raise InputError(recording.source, "no window holds events")
    if on_windows is not None:
        on_windows(len(windows))
    tracker = Tracker(model, pinhole, config, device=device, seed=seed)
    return track_windows(tracker, recording, windows, described, undistorter, progress=progress)


__all__ = ["RunResult", "by_event_count", "camera_of", "check_camera_options", "check_window_options",
           "drop_hot_pixels", "make_windows", "track_file", "track_windows", "voxel_stream"]
