"""The feature-track front-end (:mod:`eventvo.vo.klt`): its pieces against brute force, tracking
of known motion, bad input, and the real slider recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from eventvo.errors import ConfigError, TrackingError
from eventvo.eval import evaluate
from eventvo.events.calibration import Calibration
from eventvo.vo import KLTConfig, KLTSource, Tracker, VOConfig, track_file
from eventvo.vo.klt import event_image, spread_selection
from eventvo.vo.sources import Edges

from vo_fixtures import rendered_sequence

SLIDER = Path(__file__).resolve().parents[3] / "shared" / "data" / "ecd_slider_depth_first50k"


def brute_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur with OpenCV's kernel size for float images and reflect-101 borders."""
    k = int(round(sigma * 8 + 1)) | 1
    r = k // 2
    x = np.arange(-r, r + 1)
    g = np.exp(-(x**2) / (2 * sigma**2))
    g /= g.sum()
    padded = np.pad(img.astype(np.float64), r, mode="reflect")
    rows = sum(g[i] * padded[:, i : i + img.shape[1]] for i in range(k))
    return sum(g[i] * rows[i : i + img.shape[0]] for i in range(k))


def test_event_image_matches_a_brute_force_computation():
    rng = np.random.default_rng(0)
    grids = [rng.normal(size=(5, 30, 40)) * (rng.random((5, 30, 40)) < 0.2) for _ in range(2)]
    img = event_image(grids, 1.5).astype(np.float64)
    raw = brute_blur(np.sqrt(sum(np.abs(v).sum(axis=0) for v in grids)), 1.5)
    want = np.clip(raw * 255.0 / np.percentile(raw[raw > 0], 99), 0, 255)
    assert np.abs(img - np.floor(want)).max() <= 1.0
    assert not event_image([np.zeros((5, 30, 40))], 1.0).any()


def brute_spread(points, age, count, size, cells, tiebreak):
    """Queues per cell (oldest first, ties by key); round r takes the r-th of every queue, ordered by key."""
    rows, cols = cells
    cell = [min(int(p[1] * rows / size[0]), rows - 1) * cols + min(int(p[0] * cols / size[1]), cols - 1) for p in points]
    queues = {}
    for i in sorted(range(len(points)), key=lambda i: (cell[i], -age[i], tiebreak[i])):
        queues.setdefault(cell[i], []).append(i)
    taken = []
    depth = 0
    while len(taken) < min(count, len(points)):
        this_round = [q[depth] for q in queues.values() if len(q) > depth]
        taken += sorted(this_round, key=lambda i: tiebreak[i])
        depth += 1
    return taken[:count]


@pytest.mark.parametrize("count", [1, 7, 40, 500])
def test_spread_selection_matches_a_brute_force_round_robin(count):
    rng = np.random.default_rng(count)
    pts = rng.random((120, 2)) * [80, 60]
    age = rng.integers(0, 5, 120)
    tie = rng.random(120)
    got = spread_selection(pts, age, count, (60, 80), (3, 4), tie)
    assert got.tolist() == brute_spread(pts, age, count, (60, 80), (3, 4), tie)


def blob_voxel(centres: np.ndarray, height: int, width: int) -> torch.Tensor:
    """(5, H, W) grid of Gaussian blobs (sigma 1.5 px) at ``centres`` (N, 2) x, y: a smooth image
    whose features sit at known sub-pixel positions."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    img = np.zeros((height, width))
    for x, y in centres:
        img += np.exp(-((xs - x) ** 2 + (ys - y) ** 2) / (2 * 1.5**2))
    return torch.from_numpy(np.repeat(img[None], 5, axis=0).astype(np.float32))


def test_tracks_follow_a_known_sub_pixel_translation():
    h, w = 72, 96
    rng = np.random.default_rng(3)
    base = rng.random((60, 2)) * [w - 30, h - 30] + 15
    shift = np.array([0.8, -0.45])  # px per grid, full resolution
    src = KLTSource(config=KLTConfig(accumulate=1))
    src.reset(8, 16, torch.ones(4), (h, w))
    gen = torch.Generator().manual_seed(0)
    patches = [src.extract(blob_voxel(base + k * shift, h, w), k, k, gen) for k in range(4)]
    # edges from frame 0's patches into frame 3 and from frame 3's back into frame 0
    m = 16
    p = torch.arange(m)
    for a, b in ((0, 3), (3, 0)):
        centres = patches[a][:, :2, 1, 1]
        coords = centres[:, None, None, :].expand(m, 3, 3, 2).contiguous()
        edges = Edges(torch.full((m,), a), torch.full((m,), b), a * m + p, torch.full((m,), a), torch.full((m,), b), p)
        _, delta, weight = src.update(torch.zeros(m, 0), coords, edges)
        ok = weight[:, 0] > 0
        assert ok.float().mean() >= 0.75
        want = torch.tensor((b - a) * shift / 4.0, dtype=torch.float32)
        assert (delta[ok] - want).abs().max() < 0.03  # px at 1/4 resolution (0.12 px at full resolution)


def test_the_anchor_alignment_undoes_a_drift_of_the_chain():
    # a chain of grid-to-grid steps keeps any error it picked up; aligning the anchor image
    # straight into the new grid does not: move every live track's last position by 0.3 px each
    # way (a drifted chain) and track one more grid of blobs whose motion is known
    h, w = 72, 96
    rng = np.random.default_rng(5)
    base = rng.random((40, 2)) * [w - 40, h - 30] + 15
    shift = np.array([0.6, -0.3])  # px per grid, full resolution
    errors = {}
    for span in (1, 16):
        src = KLTSource(config=KLTConfig(accumulate=1, anchor_span=span))
        src.reset(8, 16, torch.ones(4), (h, w))
        gen = torch.Generator().manual_seed(0)
        for k in range(3):
            src.extract(blob_voxel(base + k * shift, h, w), k, k, gen)
        src._pos[src._live % src._rows, 2] += 0.3
        src.extract(blob_voxel(base + 3 * shift, h, w), 3, 3, gen)
        rows = src._live % src._rows
        rows = rows[src._born[rows] == 0]
        assert len(rows) >= 20
        moved = src._pos[rows, 3] - src._pos[rows, 0]
        errors[span] = float(np.median(np.linalg.norm(moved - 3 * shift, axis=1)))
    assert errors[16] < 0.05  # px: the anchor's own alignment
    assert errors[1] > 0.3  # the chain alone keeps the 0.42 px drift


@pytest.mark.parametrize(("speed", "smear", "span"), [(0.3, 1 / 32, 3), (4.0, 1 / 32, 1), (4.0, 0.0, 3)])
def test_the_event_image_spans_fewer_grids_while_the_tracks_move_fast(speed, smear, span):
    # blobs moving `speed` px per grid: three grids of 4 px steps smear an edge over 12 px, so the
    # image drops to one grid (at most 3 px of motion, 1/32 of the 96 px width); at 0.3 px it
    # keeps all three, as it does whatever the motion with the bound off
    h, w = 72, 96
    rng = np.random.default_rng(7)
    base = rng.random((40, 2)) * [w - 60, h - 30] + 15
    src = KLTSource(config=KLTConfig(accumulate=3, smear=smear))
    src.reset(8, 16, torch.ones(4), (h, w))
    gen = torch.Generator().manual_seed(0)
    for k in range(8):
        src.extract(blob_voxel(base + k * np.array([speed, 0.0]), h, w), k, k, gen)
    assert src._span == span
    assert abs(src._motion - speed) < 0.5


def test_a_frame_stands_for_the_mean_time_of_the_grids_its_image_sums():
    # blobs moving 0.5 px per grid, three grids per image: a track's position in grid k is where
    # the blobs were at about grid k - 1 (the middle of the summed grids), which frame_time gives
    h, w = 72, 96
    rng = np.random.default_rng(11)
    base = rng.random((40, 2)) * [w - 40, h - 30] + 15
    speed = np.array([0.5, 0.0])  # px per grid
    stamps = 1000 + 40_000 * np.arange(8)  # µs
    src = KLTSource(config=KLTConfig(accumulate=3, smear=0.0))
    src.reset(8, 16, torch.ones(4), (h, w))
    gen = torch.Generator().manual_seed(0)
    times = []
    for k, t in enumerate(stamps):
        src.extract(blob_voxel(base + k * speed, h, w), int(t), k, gen)
        times.append(src.frame_time(int(t)))
    assert times[0] == stamps[0] and times[1] == (stamps[0] + stamps[1]) // 2
    assert times[2:] == [int(t) for t in stamps[1:-1]]  # equal masses: the middle grid's stamp
    rows = src._live % src._rows
    rows = rows[src._born[rows] == 0]
    assert len(rows) >= 20
    moved = src._pos[rows, 7, 0] - src._pos[rows, 0, 0]
    # from grid 0 (an image of one grid) to grid 7 (grids 5-7): 6 grids of motion, not 7
    shown = (times[7] - times[0]) / 40_000 * speed[0]
    assert abs(float(np.median(moved)) - shown) < 0.1
    assert abs(float(np.median(moved)) - 7 * speed[0]) > 0.4


def test_the_tracker_gives_each_pose_its_frame_time():
    class Earlier(KLTSource):
        def frame_time(self, t_us: int) -> int:
            # every other grid 30 ms back: before the previous grid's stamp, 20 ms earlier
            return t_us - 30_000 if (t_us // 20_000) % 2 else t_us

    h, w = 72, 96
    rng = np.random.default_rng(2)
    base = rng.random((60, 2)) * [w - 40, h - 30] + 15
    calib = Calibration(w, h, 60.0, 60.0, w / 2, h / 2)
    tracker = Tracker(Earlier(), calib, VOConfig(patches_per_frame=16, init_frames=8, motion_probe_px=0.0))
    stamps = [100_000 + 20_000 * k for k in range(6)]
    got = [tracker.track(t, blob_voxel(base + k * np.array([0.5, 0.0]), h, w)).t_us for k, t in enumerate(stamps)]
    # pulled back, but never to or before the previous grid's time
    assert got == [70_000, 120_000, 120_001, 160_000, 160_001, 200_000]
    assert list(tracker.history.t) == got


@pytest.mark.parametrize("smear", [-0.1, 1.0])
def test_a_smear_bound_out_of_range_is_a_clear_error(smear):
    with pytest.raises(ConfigError, match="smear"):
        KLTConfig(smear=smear)


@pytest.mark.parametrize("options", [{"anchor_span": 0}, {"anchor_span": 97, "memory": 96}])
def test_anchor_settings_out_of_range_are_a_clear_error(options):
    with pytest.raises(ConfigError, match="anchor_span"):
        KLTConfig(**options)


def test_tracks_a_short_rendered_sequence_better_than_standing_still():
    # 2 s of slow hand-held motion at 120x90, a grid per 20 ms. The result depends on the patch
    # draws: measured ATE 0.84, 0.96, 0.42, 0.53 and 0.66x the identity baseline's for seeds 0-4
    # (0.98 for seed 5, whose images span one or two grids in 18 of the 100). The bound: their
    # median well below standing still, and no seed far above.
    seq = rendered_sequence("slow_handheld", 2.0, 120, 90, seed=1, interval_us=20_000)
    ratios = []
    for seed in range(5):
        tracker = Tracker(KLTSource(), seq.calib, VOConfig.preset("classical"), seed=seed)
        for stamp, voxel in zip(seq.stamps, seq.voxels):
            tracker.track(int(stamp), voxel)
        traj = tracker.finish()
        assert tracker.stats.initialized and not tracker.stats.lost and np.isfinite(traj.poses).all()
        m = evaluate(traj, seq.groundtruth).metrics
        ratios.append(m.ate_rmse_m / m.identity_ate_m)
    assert float(np.median(ratios)) < 0.8 and max(ratios) < 1.1, ratios


def test_a_sensor_smaller_than_the_tracking_window_is_a_clear_error():
    calib = Calibration(12, 10, 10.0, 10.0, 5.5, 4.5)
    with pytest.raises(TrackingError, match="smaller than the feature tracker"):
        Tracker(KLTSource(), calib, VOConfig.preset("classical"))


def test_empty_windows_give_a_clear_error():
    calib = Calibration(96, 72, 77.0, 77.0, 47.5, 35.5)
    tracker = Tracker(KLTSource(), calib, VOConfig.preset("classical"))
    for k in range(5):
        tracker.track(1000 * (k + 1), torch.zeros(5, 72, 96))
    with pytest.raises(TrackingError, match="no usable voxel grid"):
        tracker.finish()


@pytest.mark.skipif(not SLIDER.is_dir(), reason="the ECD slider_depth clip is not present")
def test_the_real_slider_clip_without_its_distortion_initialises():
    # Pinhole intrinsics only: its 30 windows of 1,666 events fill 1.5 % of the voxels (about 5 %
    # with the undistortion's bilinear splats), under DEVO's 2 % rule for leading grids, which
    # windows of an event count do not follow (the rule would keep all of them or none).
    fx, fy, cx, cy = (SLIDER / "calib.txt").read_text().split()[:4]
    result = track_file(SLIDER, KLTSource(), VOConfig.preset("classical"), intrinsics=f"{fx},{fy},{cx},{cy}")
    assert result.stats.initialized and result.stats.skipped <= 1
    assert np.isfinite(result.trajectory.poses).all()


@pytest.mark.skipif(not SLIDER.is_dir(), reason="the ECD slider_depth clip is not present")
def test_the_real_slider_clip_initialises():
    result = track_file(SLIDER, KLTSource(), VOConfig.preset("classical"))
    assert result.stats.grids >= VOConfig.preset("classical").min_windows
    assert result.stats.initialized, "the plain run must initialise on the 0.17 s clip"
    assert np.isfinite(result.trajectory.poses).all()


@pytest.mark.slow
@pytest.mark.skipif(not SLIDER.is_dir(), reason="the ECD slider_depth clip is not present")
def test_the_real_slider_clip_moves_along_plus_x_for_nearly_every_seed():
    # The start's rotation-translation ambiguity: without the mirror start only seeds 0 and 1 of
    # 0-7 moved along +x, the others explained the clip's flow by a yaw and moved along -x. With it
    # all but seed 5 move along +x (measured: x-components 0.97-0.98 against -0.87 for seed 5).
    along = []
    for seed in range(8):
        poses = track_file(SLIDER, KLTSource(), VOConfig.preset("classical"), seed=seed).trajectory.poses
        step = poses[-1, :3] - poses[0, :3]  # the first pose is the identity: camera axes = world axes
        along.append(bool(step[0] > 0.5 * np.linalg.norm(step)))
    assert sum(along) >= 7, along
