"""The file pipeline's choices: calibration, windows, undistortion."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from eventvo import ConfigError, InputError, TrackingError
from eventvo.events import Calibration, EventArray, Recording, save_calibration
from eventvo.vo import KLTSource, VOConfig, camera_of, make_windows, track_file, undistorter_for, voxel_stream
from eventvo.vo.pipeline import drop_hot_pixels

CALIB = Calibration(64, 48, 50.0, 50.0, 31.5, 23.5)


def recording(calib=CALIB, stamps=None, n=6000, span_us=300_000) -> Recording:
    rng = np.random.default_rng(0)
    t = np.sort(rng.integers(0, span_us, n)).astype(np.int64)
    ev = EventArray.from_arrays(rng.integers(0, 64, n), rng.integers(0, 48, n), t, rng.integers(0, 2, n), 48, 64)
    return Recording(ev, Path("rec.h5"), "h5", calib, None, stamps)


def test_calibration_precedence(tmp_path):
    rec = recording()
    assert camera_of(rec) == CALIB
    other = dataclasses.replace(CALIB, fx=60.0)
    save_calibration(other, tmp_path / "cam.yaml")
    assert camera_of(rec, calib=tmp_path / "cam.yaml") == other
    assert camera_of(rec, intrinsics="40,41,30,20") == Calibration(64, 48, 40.0, 41.0, 30.0, 20.0)
    with pytest.raises(ConfigError, match="either"):
        camera_of(rec, calib=tmp_path / "cam.yaml", intrinsics="1,1,1,1")
    save_calibration(dataclasses.replace(CALIB, width=640, height=480), tmp_path / "big.yaml")
    with pytest.raises(InputError, match="640x480"):
        camera_of(rec, calib=tmp_path / "big.yaml")
    with pytest.raises(InputError, match="rec.h5: has no calibration"):
        camera_of(recording(calib=None))


def test_calibration_camera_and_ecd_calib_txt(tmp_path):
    rec = recording()
    cams = {f"cam{i}": {"camera_model": "pinhole", "intrinsics": [40.0 + i, 40.0, 31.5, 23.5],
                        "distortion_model": "radtan", "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
                        "resolution": [64, 48]} for i in range(2)}
    (tmp_path / "camchain.yaml").write_text(yaml.safe_dump(cams))
    assert camera_of(rec, calib=tmp_path / "camchain.yaml").fx == 40.0
    assert camera_of(rec, calib=tmp_path / "camchain.yaml", camera=1).fx == 41.0
    with pytest.raises(ConfigError, match="--camera"):
        camera_of(rec, camera=1)
    (tmp_path / "calib.txt").write_text("50 51 31.5 23.5 0 0 0 0 0\n")
    # calib.txt has no resolution: the events' sensor size is used
    assert camera_of(rec, calib=tmp_path / "calib.txt") == Calibration(64, 48, 50.0, 51.0, 31.5, 23.5)


def test_windows_of_an_event_count_keep_sparse_leading_grids():
    # 4,000 events over 300 ms: 30 windows of 133 events fill under 2 % of the voxels, DEVO's rule
    # for leading grids; windows of an event count follow the rule for later grids instead, while
    # the same grids cut by time still follow DEVO's
    rec = recording(n=4000)
    cfg = VOConfig.preset("classical")
    result = track_file(rec, KLTSource(), cfg)
    assert result.stats.skipped == 0 and result.stats.grids == 31
    assert result.stats.grids == len(make_windows(rec, cfg)[0])
    with pytest.raises(TrackingError, match=r"no usable voxel grid.*< 2 % non-zero voxels"):
        track_file(rec, KLTSource(), cfg, window_ms=10.0)


def test_window_precedence():
    cfg = VOConfig()
    rec = recording()
    w, text = make_windows(rec, cfg)
    assert len(w) == 6 and "50 ms" in text  # the config's default
    w, _ = make_windows(rec, cfg, window_ms=20)
    assert len(w) == 15 and np.all(np.diff(w.stamp) == 20_000)
    w, _ = make_windows(rec, cfg, window_events=1000)
    assert len(w) == 6 and np.all(w.counts == 1000)
    stamps = np.arange(0, 300_000, 40_000, dtype=np.int64)
    w, text = make_windows(recording(stamps=stamps), cfg)
    np.testing.assert_array_equal(w.t_start, stamps)
    assert np.all(w.t_end - w.t_start == 40_000) and "image timestamps" in text
    w, _ = make_windows(recording(stamps=stamps), VOConfig.preset("eds"))
    assert np.all(w.t_end - w.t_start == 20_000)  # half windows
    w, _ = make_windows(recording(stamps=stamps), cfg, window_ms=10)
    assert len(w) == 30  # an explicit option wins over the image stamps
    classical = VOConfig.preset("classical")
    w, text = make_windows(recording(stamps=stamps), classical)  # event-count windows win over the stamps
    assert "events each" in text and len(w) >= classical.min_windows and len(set(w.counts[:-1])) == 1
    with pytest.raises(ConfigError):
        make_windows(rec, cfg, window_ms=0)


def test_hot_pixels_are_left_out_before_the_windows_are_cut():
    rec = recording()
    ev = rec.events
    # two pixels firing every 100 us, far above the ~2 events of every other pixel
    hot_t = np.arange(0, 300_000, 100, dtype=np.int64)
    x = np.concatenate([ev.x, np.full(hot_t.size, 5, ev.x.dtype), np.full(hot_t.size, 60, ev.x.dtype)])
    y = np.concatenate([ev.y, np.full(hot_t.size, 7, ev.y.dtype), np.full(hot_t.size, 40, ev.y.dtype)])
    t = np.concatenate([ev.t, hot_t, hot_t])
    order = np.argsort(t, kind="stable")
    p = np.concatenate([ev.p, np.ones(2 * hot_t.size, ev.p.dtype)])
    noisy = Recording(EventArray(x[order], y[order], t[order], p[order], 48, 64), Path("hot.h5"), "h5", CALIB)
    cleaned, hot = drop_hot_pixels(noisy, 10.0)
    assert hot == 2 and len(cleaned.events) == len(ev) - int(((ev.x == 5) & (ev.y == 7)).sum()
                                                              + ((ev.x == 60) & (ev.y == 40)).sum())
    assert drop_hot_pixels(rec, 10.0) == (rec, 0)  # no pixel stands out
    assert drop_hot_pixels(noisy, 0.0) == (noisy, 0)  # the filter is off
    with pytest.raises(ConfigError, match="hot_pixel_ratio"):
        VOConfig(hot_pixel_ratio=-1.0)


def test_windows_sharing_a_stamp_are_dropped():
    ev = recording().events
    t = ev.t.copy()
    t[:3000] = 5  # a burst of simultaneous events
    rec = Recording(EventArray(ev.x, ev.y, t, ev.p, 48, 64), Path("b.h5"), "h5", CALIB)
    w, text = make_windows(rec, VOConfig(), window_events=500)
    assert np.all(np.diff(w.stamp) > 0) and len(w) == 7 and "5 windows" in text


def test_undistortion_only_for_distorted_cameras():
    assert undistorter_for(CALIB) is None
    distorted = dataclasses.replace(CALIB, distortion_model="radtan", distortion=(-0.2, 0.05, 0.0, 0.0))
    und = undistorter_for(distorted)
    assert und is not None and not und.pinhole.is_distorted
    rec = recording(calib=distorted)
    grids = list(voxel_stream(rec, make_windows(rec, VOConfig())[0], und, bins=5))
    assert len(grids) == 6 and all(v.shape == (5, 48, 64) for _, v in grids)
    assert all(v.abs().sum() > 0 for _, v in grids)


def test_no_window_past_the_last_event_and_none_without_events():
    # image stamps that go on for 3 s after events that end at 0.3 s (an ECD slice with the
    # full images.txt), and an event gap of 100 ms in the middle
    rec = recording()
    t = rec.events.t.copy()
    keep = (t < 100_000) | (t >= 200_000)
    ev = rec.events
    gap = Recording(EventArray(ev.x[keep], ev.y[keep], t[keep], ev.p[keep], 48, 64), Path("g.h5"), "h5", CALIB,
                    None, np.arange(0, 3_300_000, 40_000, dtype=np.int64))
    w, text = make_windows(gap, VOConfig())
    assert len(w) and not w.empty.any()
    assert w.t_start.max() <= gap.events.t_end and "without events left out" in text
    assert not ((w.t_start >= 100_000) & (w.t_end <= 200_000)).any()
    w, _ = make_windows(gap, VOConfig(), window_ms=10)
    assert len(w) == 20 and not w.empty.any()  # 30 windows of 10 ms, 10 of them in the gap
