"""The tracker's bookkeeping: oracle accuracy, poses for every grid, robustness, determinism, memory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from eventvo import InputError, TrackingError
from eventvo.eval import evaluate
from eventvo.events import EventArray, fixed_duration, voxel_grid
from eventvo.vo import NetworkSource, Tracker, TrackerStats, UpdateSource, VOConfig, rectified_camera, undistorter_for
from eventvo.vo import tracker as tracker_module

from vo_fixtures import rendered_sequence, tiny_model

#: Removed frames placed between both neighbours: the official rule (relative to the previous frame,
#: the paper presets' default) freezes the scale each had at its removal, which alone leaves an
#: oracle ATE of ~0.6 % of the path here against 0.005 %; these tests check the bookkeeping.
FAST = VOConfig(patches_per_frame=32, removed_pose="neighbours")
#: A random network predicts arbitrary flow: never drop a frame for lack of predicted motion.
RANDOM_NET = dataclasses.replace(VOConfig.preset("cpu-fast"), patches_per_frame=16, motion_probe_px=0.0)


@pytest.fixture(scope="module")
def forward():
    return rendered_sequence("forward", duration_s=2.0, width=160, height=120, seed=1)


@pytest.fixture(scope="module")
def small():
    return rendered_sequence("fast_handheld", duration_s=1.0, width=64, height=48, seed=0)


def run(tracker: Tracker, stamps, voxels):
    statuses = [tracker.track(int(t), v).status for t, v in zip(stamps, voxels)]
    return tracker.finish(), statuses


@pytest.fixture(scope="module")
def oracle_run(forward):
    tracker = Tracker(forward.oracle(), forward.calib, FAST, seed=0)
    traj, statuses = run(tracker, forward.stamps, forward.voxels)
    return tracker, traj, statuses


def test_oracle_flow_recovers_the_trajectory(forward, oracle_run):
    tracker, traj, _ = oracle_run
    m = evaluate(traj, forward.groundtruth).metrics
    assert m.n_matched == len(forward.stamps)
    assert m.ate_rmse_m < 0.005 * m.gt_path_length_m, (m.ate_rmse_m, m.gt_path_length_m)
    # the run exercised keyframe removal and the sliding window, not a trivial graph
    assert tracker.stats.keyframes_removed > 10
    assert tracker.stats.updates > len(forward.stamps)


@pytest.mark.parametrize("least", [0, 2, 6, 7])
def test_a_stream_that_ends_before_init_frames_is_tracked_from_the_frames_it_has(forward, least):
    # 6 frames of the 8 DEVO collects before its first optimisation: with init_min_frames <= 6 the
    # tracker optimises them when the stream ends (exact flow: the true poses); without it (0), or
    # when it asks for more, it never starts and every pose is the first
    config = dataclasses.replace(FAST, motion_probe_px=0.0, init_min_frames=least)
    tracker = Tracker(forward.oracle(), forward.calib, config, seed=0)
    traj, statuses = run(tracker, forward.stamps[:6], forward.voxels[:6])
    assert statuses == ["initializing"] * 6 and tracker.stats.frames == 6
    assert tracker.stats.initialized == (0 < least <= 6)
    if not tracker.stats.initialized:
        np.testing.assert_array_equal(traj.poses, np.tile(traj.poses[:1], (6, 1)))
        return
    m = evaluate(traj, forward.groundtruth).metrics
    assert m.n_matched == 6 and m.ate_rmse_m < 1e-3 * m.gt_path_length_m, (m.ate_rmse_m, m.gt_path_length_m)


MIRROR = dataclasses.replace(FAST, init_mirror=True)


def test_the_mirror_start_keeps_the_fit_of_exact_flow(forward):
    tracker = Tracker(forward.oracle(), forward.calib, MIRROR, seed=0)
    traj, _ = run(tracker, forward.stamps, forward.voxels)
    m = evaluate(traj, forward.groundtruth).metrics
    assert m.ate_rmse_m < 0.005 * m.gt_path_length_m, (m.ate_rmse_m, m.gt_path_length_m)


def record_init_ba(monkeypatch) -> list:
    """The (poses, patches) going into and coming out of every BA call (clones)."""
    real, calls = tracker_module.bundle_adjust, []

    def recording(poses, patches, *args, **kwargs):
        out = real(poses, patches, *args, **kwargs)
        calls.append((poses.clone(), patches.clone(), out[0].clone(), out[1].clone()))
        return out

    monkeypatch.setattr(tracker_module, "bundle_adjust", recording)
    return calls


def initialise(sequence, config) -> Tracker:
    tracker = Tracker(sequence.oracle(), sequence.calib, config, seed=0)
    for stamp, voxel in zip(sequence.stamps, sequence.voxels):
        tracker.track(int(stamp), voxel)
        if tracker.initialized:
            return tracker
    raise AssertionError("never initialised")


def test_the_mirror_start_runs_again_from_the_depths_in_reverse_order(forward, monkeypatch):
    calls = record_init_ba(monkeypatch)
    initialise(forward, MIRROR)
    k = MIRROR.init_updates
    assert len(calls) == 2 * k
    first_in, first_out, second_in = calls[0], calls[k - 1], calls[k]
    torch.testing.assert_close(second_in[0], first_in[0])  # the poses back at their start
    depth = first_out[3][..., 2, :, :]
    torch.testing.assert_close(second_in[1][..., 2, :, :], depth.min() + depth.max() - depth)
    torch.testing.assert_close(second_in[1][..., :2, :, :], first_out[3][..., :2, :, :])


@pytest.mark.parametrize("turns, costs, second", [
    ((0.2, 0.05), (1.0, 0.9), True),   # rotates much less and fits better: the second run
    ((0.2, 0.05), (1.0, 1.0), True),   # as good a fit
    ((0.2, 0.05), (1.0, 1.1), False),  # rotates much less but fits worse
    ((0.2, 0.15), (1.0, 0.5), False),  # fits better but rotates only a little less
    ((0.1, 0.2), (1.0, 0.5), False),   # fits better but rotates more
])
def test_the_mirror_start_keeps_the_run_that_rotates_much_less_and_fits_no_worse(forward, monkeypatch, turns,
                                                                                 costs, second):
    calls = record_init_ba(monkeypatch)
    turn, cost = iter(turns), iter(costs)
    monkeypatch.setattr(Tracker, "_rotation_sum", lambda self: next(turn))
    monkeypatch.setattr(Tracker, "_revision_cost", lambda self: next(cost))
    tracker = initialise(forward, MIRROR)
    k = MIRROR.init_updates
    kept = calls[2 * k - 1 if second else k - 1]
    n = tracker.graph.n
    torch.testing.assert_close(tracker.graph.poses[:n], kept[2][0])
    torch.testing.assert_close(tracker.graph.patches[: n * tracker.graph.M], kept[3][0])


def test_oracle_flow_with_windows_shorter_than_the_initialisation(forward):
    """Optimisation window 5 < 8 initial frames, removal window 6, lifetime 4, 16 patches."""
    cfg = dataclasses.replace(FAST, patches_per_frame=16, removal_window=6, optimization_window=5, patch_lifetime=4)
    assert cfg.optimization_window < cfg.init_frames
    tracker = Tracker(forward.oracle(), forward.calib, cfg, seed=0)
    traj, _ = run(tracker, forward.stamps, forward.voxels)
    m = evaluate(traj, forward.groundtruth).metrics
    assert m.ate_rmse_m < 0.005 * m.gt_path_length_m, (m.ate_rmse_m, m.gt_path_length_m)
    assert tracker.stats.keyframes_removed > 10


def test_keyframe_removal_keeps_a_pose_for_every_grid(forward, oracle_run):
    tracker, traj, statuses = oracle_run
    assert len(traj) == len(forward.stamps)
    np.testing.assert_array_equal(traj.t, forward.stamps)
    assert np.isfinite(traj.poses).all()
    np.testing.assert_allclose(np.linalg.norm(traj.poses[:, 3:], axis=1), 1.0, atol=1e-9)
    assert tracker.history.num_removed == tracker.stats.keyframes_removed > 0
    # removed frames are placed as accurately as the keyframes around them
    ev = evaluate(traj, forward.groundtruth)
    removed = np.array([g in tracker.history._removed for g in range(len(traj))])
    assert ev.position_errors_m[removed].max() < 0.01 * ev.metrics.gt_path_length_m


def test_devo_previous_frame_rule_is_available(forward):
    cfg = dataclasses.replace(FAST, removed_pose="previous")
    traj, _ = run(Tracker(forward.oracle(), forward.calib, cfg, seed=0), forward.stamps, forward.voxels)
    m = evaluate(traj, forward.groundtruth).metrics
    assert len(traj) == len(forward.stamps) and m.ate_rmse_m < 0.01 * m.gt_path_length_m


def test_empty_windows_are_skipped_and_interpolated(forward):
    voxels = list(forward.voxels)
    empty = torch.zeros_like(voxels[0])
    voxels[0] = voxels[1] = empty  # leading: skipped until events arrive
    for k in (15, 16, 17, 30):
        voxels[k] = empty
    tracker = Tracker(forward.oracle(), forward.calib, FAST, seed=0)
    traj, statuses = run(tracker, forward.stamps, voxels)
    assert [statuses[k] for k in (0, 1, 15, 16, 17, 30)] == ["skipped"] * 6
    assert tracker.stats.skipped == 6
    assert {r.kind for r in tracker.reports} == {"skipped"} and len(tracker.reports) == 4
    assert len(traj) == len(voxels) and np.isfinite(traj.poses).all()
    m = evaluate(traj, forward.groundtruth).metrics
    assert m.ate_rmse_m < 0.01 * m.gt_path_length_m


def test_sparse_leading_grids_are_skipped(small):
    cfg = RANDOM_NET
    tracker = Tracker(tiny_model(), small.calib, cfg, seed=0)
    sparse = torch.zeros_like(small.voxels[0])
    sparse[:, :2, :5] = 1.0  # 10 of 3072 pixels: below the 2 % rule, above the empty rule
    assert tracker.track(1, sparse).status == "skipped"
    assert tracker.track(2, small.voxels[0]).status == "initializing"
    assert tracker.track(3, sparse).status == "initializing"  # once started only empty grids are skipped


def test_non_finite_voxels_are_rejected(small):
    tracker = Tracker(tiny_model(), small.calib, RANDOM_NET, seed=0)
    statuses = []
    for k, (t, v) in enumerate(zip(small.stamps, small.voxels)):
        if k in (3, 12):
            v = v.clone()
            v[0, 5, 5] = float("nan") if k == 3 else float("inf")
        statuses.append(tracker.track(int(t), v).status)
    assert statuses[3] == statuses[12] == "invalid"
    assert tracker.stats.invalid == 2
    traj = tracker.finish()
    assert len(traj) == len(small.stamps) and np.isfinite(traj.poses).all()


class NanSource(UpdateSource):
    """Wraps a source; every ``every``-th update call returns NaN revisions for half the edges
    and NaN hidden states for a quarter."""

    def __init__(self, inner: UpdateSource, every: int = 3):
        self.inner, self.every, self.calls = inner, every, 0
        self.hidden_dim, self.patch_size, self.bins = inner.hidden_dim, inner.patch_size, inner.bins

    def reset(self, *args):
        self.inner.reset(*args)

    def extract(self, *args):
        return self.inner.extract(*args)

    def update(self, hidden, coords, edges):
        hidden, delta, weight = self.inner.update(hidden, coords, edges)
        self.calls += 1
        if self.calls % self.every == 0:
            delta, hidden = delta.clone(), hidden.clone()
            delta[::2] = float("nan")
            hidden[1::4] = float("nan")
        return hidden, delta, weight


def test_nan_flow_revisions_are_ignored(small):
    source = NanSource(NetworkSource(tiny_model()))
    tracker = Tracker(source, small.calib, RANDOM_NET, seed=0)
    traj, _ = run(tracker, small.stamps, small.voxels)
    assert tracker.stats.sanitized_edges > 0
    assert any(r.kind == "nan" for r in tracker.reports)
    assert torch.isfinite(tracker.graph.hidden).all()
    assert len(traj) == len(small.stamps) and np.isfinite(traj.poses).all()


def test_failed_ba_is_discarded_and_tracking_reinitialises(forward, monkeypatch):
    real = tracker_module.bundle_adjust
    calls = {"n": 0}

    def flaky(poses, patches, *args, **kwargs):
        calls["n"] += 1
        new_poses, new_patches = real(poses, patches, *args, **kwargs)
        if 20 <= calls["n"] < 24:  # four consecutive NaN results in mid-sequence
            new_poses = torch.full_like(new_poses, float("nan"))
        return new_poses, new_patches

    monkeypatch.setattr(tracker_module, "bundle_adjust", flaky)
    tracker = Tracker(forward.oracle(), forward.calib, FAST, seed=0)
    traj, _ = run(tracker, forward.stamps, forward.voxels)
    assert tracker.stats.failed_updates == 4
    assert tracker.stats.reinitializations == 1  # after max_failures = 3 in a row
    kinds = [r.kind for r in tracker.reports]
    assert kinds.count("ba_failed") == 4 and kinds.count("reinitialized") == 1
    assert len(traj) == len(forward.stamps) and np.isfinite(traj.poses).all()
    assert tracker.initialized  # tracking came back


def test_diverging_ba_is_discarded(forward, monkeypatch):
    real = tracker_module.bundle_adjust

    def far(poses, patches, *args, **kwargs):
        new_poses, new_patches = real(poses, patches, *args, **kwargs)
        new_poses = new_poses.clone()
        new_poses[0, -1, :3] += 1e4  # the newest camera thrown far away
        return new_poses, new_patches

    monkeypatch.setattr(tracker_module, "bundle_adjust", far)
    tracker = Tracker(forward.oracle(), forward.calib, FAST, seed=0)
    tracker_stamps = forward.stamps[:14]
    traj, _ = run(tracker, tracker_stamps, forward.voxels[:14])
    assert tracker.stats.failed_updates >= 3
    assert any("median scene depth" in r.message for r in tracker.reports)
    assert np.abs(traj.positions).max() < 100


def test_same_seed_same_trajectory(small):
    def once(seed):
        return run(Tracker(tiny_model(), small.calib, RANDOM_NET, seed=seed), small.stamps, small.voxels)[0]

    a, b, c = once(7), once(7), once(8)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.array_equal(a.poses, c.poses)


def test_memory_is_bounded_by_the_windows(small):
    cfg = dataclasses.replace(RANDOM_NET, keyframe_threshold=0.0)  # keep every frame: the worst case
    source = NetworkSource(tiny_model())
    tracker = Tracker(source, small.calib, cfg, seed=0)
    voxels = small.voxels * 4  # 80 grids
    sizes = []
    for k, v in enumerate(voxels):
        tracker.track(1000 * (k + 1), v)
        g = tracker.graph
        tensors = [g.poses, g.patches, g.intrinsics, source._gmap, source._imap, *source._levels]
        sizes.append((tuple(t.numel() for t in tensors), g.n, g.num_edges))
    steady = sizes[cfg.capacity + 5 :]
    assert len({s[0] for s in sizes}) == 1  # no buffer is ever re-allocated
    assert max(s[1] for s in sizes) <= cfg.capacity
    assert len({s[2] for s in steady}) == 1  # the edge count settles
    per_patch = 2 * cfg.patch_lifetime - 1
    sources = max(cfg.removal_window, cfg.init_frames)  # nothing is dropped before initialisation
    assert max(s[2] for s in sizes) <= sources * cfg.patches_per_frame * per_patch
    assert len(tracker.finish()) == len(voxels)


def _random_events(calib, n: int, seed: int) -> EventArray:
    """``n`` uniformly random events over 0.4 s on ``calib``'s sensor."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 400_000, n)).astype(np.int64)
    x = rng.integers(0, calib.width, n)
    y = rng.integers(0, calib.height, n)
    return EventArray.from_arrays(x, y, t, rng.integers(0, 2, n), calib.height, calib.width)


def test_track_events_windows_the_stream_itself(small):
    n = 20000
    events = _random_events(small.calib, n, 0)
    cfg = dataclasses.replace(RANDOM_NET, window_ms=40.0)
    streamed = Tracker(tiny_model(), small.calib, cfg, seed=3)
    for a in range(0, n, 3000):  # chunks that do not align with the windows
        streamed.track_events(events.slice_index(a, min(a + 3000, n)))
    traj = streamed.finish()
    windows = fixed_duration(events, 40_000)
    batch = Tracker(tiny_model(), small.calib, cfg, seed=3)
    for k in range(len(windows)):
        ev = windows.events(events, k)
        batch.track(int(windows.stamp[k]), voxel_grid(ev.x, ev.y, ev.t, ev.p, ev.height, ev.width))
    expected = batch.finish()
    np.testing.assert_array_equal(traj.t, expected.t)
    np.testing.assert_allclose(traj.poses, expected.poses, atol=1e-6)


def test_track_events_of_a_distorted_camera_works_in_the_file_pipelines_pinhole(small):
    """Streaming raw events of a distorted camera gives the trajectory of the file pipeline:
    the same alpha-0 pinhole, the same undistorted grids."""
    events = _random_events(small.calib, 20000, 1)
    distorted = dataclasses.replace(small.calib, distortion_model="radtan", distortion=(-0.2, 0.05, 0.0, 0.0))
    cfg = dataclasses.replace(RANDOM_NET, window_ms=40.0)
    streamed = Tracker(tiny_model(), distorted, cfg, seed=3)
    und = undistorter_for(distorted)
    assert streamed.camera == und.pinhole != distorted
    streamed.track_events(events)
    traj = streamed.finish()
    windows = fixed_duration(events, 40_000)
    batch = Tracker(tiny_model(), und.pinhole, cfg, seed=3)
    for k in range(len(windows)):
        ev = und.undistort(windows.events(events, k), drop_outside=False)[0]
        batch.track(int(windows.stamp[k]), voxel_grid(ev.x, ev.y, ev.t, ev.p, ev.height, ev.width))
    expected = batch.finish()
    np.testing.assert_array_equal(traj.t, expected.t)
    np.testing.assert_allclose(traj.poses, expected.poses, atol=1e-6)


def test_a_tracker_of_a_distorted_camera_builds_its_rectification_map_only_for_raw_events(small, monkeypatch):
    from eventvo.events import undistort

    built = []
    real = undistort.compute_rectify_map
    monkeypatch.setattr(undistort, "compute_rectify_map", lambda *a: built.append(1) or real(*a))
    distorted = dataclasses.replace(small.calib, distortion_model="radtan", distortion=(-0.2, 0.05, 0.0, 0.0))
    tracker = Tracker(tiny_model(), distorted, dataclasses.replace(RANDOM_NET, window_ms=40.0), seed=3)
    assert not built
    assert tracker.camera == rectified_camera(distorted) == undistorter_for(distorted).pinhole
    built.clear()
    tracker.track_events(_random_events(small.calib, 2000, 1))
    assert len(built) == 1


def test_misuse_is_reported(small):
    tracker = Tracker(tiny_model(), small.calib, RANDOM_NET, seed=0)
    with pytest.raises(InputError, match="shape"):
        tracker.track(1, torch.zeros(5, 10, 10))
    tracker.track(10, small.voxels[0])
    with pytest.raises(TrackingError, match="increase"):
        tracker.track(10, small.voxels[1])
    tracker.finish()
    with pytest.raises(TrackingError, match="finished"):
        tracker.track(20, small.voxels[1])


def test_no_usable_grid_is_an_error(small):
    tracker = Tracker(tiny_model(), small.calib, RANDOM_NET, seed=0)
    for k in range(3):
        tracker.track(k + 1, torch.zeros_like(small.voxels[0]))
    with pytest.raises(TrackingError, match="no usable voxel grid"):
        tracker.finish()


def test_crop_of_346_wide_sensors():
    from eventvo.events import Calibration

    calib = Calibration(346, 260, 200.0, 200.0, 172.0, 130.0)
    tracker = Tracker(tiny_model(), calib, RANDOM_NET)
    assert tracker.image_size == (260, 344)
    np.testing.assert_allclose(tracker.intrinsics.numpy(), np.array([200, 200, 171, 130]) / 4)
    off = Tracker(tiny_model(), calib, dataclasses.replace(RANDOM_NET, crop_346=False))
    assert off.image_size == (260, 346)


def test_a_run_counts_as_lost_if_it_never_started_or_was_reinitialised():
    assert TrackerStats().lost
    assert not TrackerStats(initialized=True).lost
    assert TrackerStats(initialized=True, reinitializations=1).lost
