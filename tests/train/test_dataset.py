"""Frame graphs, clip sampling and training clips."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo import InputError
from eventvo.events.voxel import voxel_grid_events
from eventvo.events.windows import from_timestamps
from eventvo.sim import SimConfig, read_sequence, simulate_sequence
from eventvo.train import AugmentConfig, ClipDataset, DataConfig, StepSampler, find_sequences, flow_matrix
from eventvo.train.dataset import index_sequence, sample_clip_frames
from eventvo.rigid import quat_to_matrix


def _brute_force_flow(poses, disps, xs, ys, k, width, min_valid):
    """Per pair and pixel with 4x4 matrices: back-project, move, project; valid when the point's
    depth in the target frame is above 0.2 times its depth in the source frame."""
    fx, fy, cx, cy = k
    n_frames = len(poses)
    mats = []
    for p in poses:
        m = np.eye(4)
        m[:3, :3] = quat_to_matrix(p[3:])
        m[:3, 3] = p[:3]
        mats.append(m)
    out = np.zeros((n_frames, n_frames))
    for i in range(n_frames):
        for j in range(n_frames):
            if i == j:
                continue
            total, count = 0.0, 0
            for a, b in ((i, j), (j, i)):
                rel = np.linalg.inv(mats[b]) @ mats[a]
                for x, y, d in zip(xs, ys, disps[a]):
                    ray = np.array([(x - cx) / fx, (y - cy) / fy, 1.0])
                    moved = rel[:3, :3] @ ray + rel[:3, 3] * d  # target point divided by source depth
                    if moved[2] <= 0.2:
                        continue
                    z = max(moved[2], 0.1)
                    u, v = fx * moved[0] / z + cx, fy * moved[1] / z + cy
                    total += min(np.hypot(u - x, v - y), 2.5 * width)
                    count += 1
            out[i, j] = total / count if count >= min_valid * 2 * len(xs) else np.inf
    return out


def test_flow_matrix_matches_brute_force():
    rng = np.random.default_rng(0)
    n_frames, n = 4, 12
    poses = np.zeros((n_frames, 7))
    poses[:, :3] = rng.normal(0, 0.3, (n_frames, 3))
    q = rng.normal(0, 0.1, (n_frames, 4))
    q[:, 3] = 1.0
    poses[:, 3:] = q / np.linalg.norm(q, axis=1, keepdims=True)
    disps = rng.uniform(0.0, 1.0, (n_frames, n))
    disps[0, :3] = 0.0  # points at infinity
    xs, ys = rng.uniform(0, 64, n), rng.uniform(0, 48, n)
    k = (50.0, 50.0, 31.5, 23.5)
    got = flow_matrix(torch.from_numpy(poses), torch.from_numpy(disps), torch.from_numpy(xs), torch.from_numpy(ys),
                      torch.tensor(k), 64, 0.7).numpy()
    ref = _brute_force_flow(poses, disps, xs, ys, k, 64, 0.7)
    finite = np.isfinite(ref)
    assert np.array_equal(finite, np.isfinite(got))
    np.testing.assert_allclose(got[finite], ref[finite], rtol=1e-4, atol=1e-4)
    assert np.allclose(got, got.T, equal_nan=True) and (np.diag(got) == 0).all()


def test_flow_matrix_marks_pairs_behind_the_camera():
    poses = np.array([[0, 0, 0, 0, 0, 0, 1.0], [0, 0, 0, 0, 1.0, 0, 0]])  # second camera turned around
    disps = np.full((2, 4), 0.5)
    xs, ys = np.array([10.0, 20, 30, 40]), np.array([10.0, 20, 30, 30])
    got = flow_matrix(torch.from_numpy(poses), torch.from_numpy(disps), torch.from_numpy(xs), torch.from_numpy(ys),
                      torch.tensor([50.0, 50, 32, 24]), 64)
    assert torch.isinf(got[0, 1]) and torch.isinf(got[1, 0])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), length=st.integers(2, 12), start=st.integers(0, 19))
def test_clip_walk_follows_the_graph(seed, length, start):
    rng = np.random.default_rng(seed)
    flow = np.abs(np.subtract.outer(np.arange(20), np.arange(20))) * rng.uniform(0.5, 2.0)
    lo, hi = 1.5, 6.0
    frames = sample_clip_frames(flow, start, length, lo, hi, np.random.default_rng(seed))
    assert len(frames) == length and frames[0] == start
    for a, b in zip(frames[:-1], frames[1:]):
        in_range = np.flatnonzero((flow[a] > lo) & (flow[a] < hi))
        later = in_range[in_range > a]
        if len(later):
            assert b in later
        elif a + 1 < 20:
            assert b == a + 1
        else:
            assert b in in_range or (len(in_range) == 0 and b == a)
    assert frames == sample_clip_frames(flow, start, length, lo, hi, np.random.default_rng(seed))


def test_step_sampler_partitions_the_stream():
    def take(sampler, k):
        it = iter(sampler)
        return [next(it) for _ in range(k)]

    assert take(StepSampler(0, 0, 1, 1), 4) == [0, 1, 2, 3]
    rank0, rank1 = take(StepSampler(3, 0, 2, 2), 4), take(StepSampler(3, 1, 2, 2), 4)
    assert rank0 == [12, 13, 16, 17] and rank1 == [14, 15, 18, 19]


@pytest.fixture(scope="module")
def dataset(tiny_data):
    return ClipDataset([tiny_data], DataConfig(frames=6), AugmentConfig(), bins=5, seed=3)


def test_index_of_a_sequence(tiny_data):
    path = sorted(tiny_data.glob("*.h5"))[0]
    info = index_sequence(path, DataConfig(frames=6))
    seq = read_sequence(path)
    assert info.flow.shape == (len(seq) - 1, len(seq) - 1)
    assert info.starts.min() >= 1 and info.starts.max() < len(seq)
    assert info.size == (48, 64) and np.array_equal(info.depth_t, seq.depth_t)


def test_clips_are_deterministic_per_index(dataset):
    a, b, c = dataset[5], dataset[5], dataset[6]
    for key in a:
        assert torch.equal(a[key], b[key])
    assert not torch.equal(a["voxels"], c["voxels"])
    assert a["voxels"].shape == (6, 5, 48, 64) and a["disps"].shape == (6, 48, 64)
    assert a["poses"].shape == (6, 7) and a["intrinsics"].shape == (6, 4) and a["frames"].shape == (6,)


def test_clip_content_matches_the_sequence(tiny_data):
    """Without augmentation a clip holds the sequence's voxel grids (normalised over the clip),
    its depth divided by s and its translations times s."""
    cfg = DataConfig(frames=6)
    ds = ClipDataset([tiny_data], cfg, AugmentConfig(), bins=5, seed=0, augmentation=False)
    seq_index, frames = ds.frames_of(2)
    clip = ds.clip(seq_index, frames, None)
    seq = read_sequence(ds.sequences[seq_index].path)
    win = from_timestamps(seq.events, seq.depth_t, mode="between")
    raw = torch.stack([voxel_grid_events(win.events(seq.events, f - 1)) for f in frames])
    nz = raw != 0
    expected = (raw - raw[nz].mean()) / raw[nz].std(unbiased=False) * nz
    torch.testing.assert_close(clip["voxels"], expected, atol=1e-4, rtol=1e-4)
    inv = torch.from_numpy(seq.inv_depth(np.asarray(frames)))
    s = 0.7 * torch.quantile(inv.flatten(), 0.98)
    torch.testing.assert_close(clip["disps"], inv / s)
    torch.testing.assert_close(clip["poses"][:, :3], torch.from_numpy(seq.depth_poses[frames, :3]).float() * s)
    torch.testing.assert_close(clip["poses"][:, 3:], torch.from_numpy(seq.depth_poses[frames, 3:]).float())
    assert torch.quantile(clip["disps"].flatten(), 0.98) == pytest.approx(1 / 0.7, rel=1e-4)


def test_crop_and_workers_pickling(tiny_data):
    ds = ClipDataset([tiny_data], DataConfig(frames=6), AugmentConfig(crop=(40, 32)), bins=5, seed=0)
    clip = ds[0]
    assert clip["voxels"].shape == (6, 5, 32, 40)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, sampler=StepSampler(0, 0, 1, 2), num_workers=1)
    batch = next(iter(loader))
    assert batch["voxels"].shape == (2, 6, 5, 32, 40)
    torch.testing.assert_close(batch["voxels"][0], ds[0]["voxels"])


def test_input_errors(tmp_path, tiny_data):
    with pytest.raises(InputError, match="no such file or folder"):
        find_sequences([tmp_path / "missing"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no sequence files"):
        find_sequences([tmp_path / "empty"])
    with pytest.raises(InputError, match="depth maps"):
        ClipDataset([tiny_data], DataConfig(frames=40), AugmentConfig())
    with pytest.raises(InputError, match="smaller than the crop"):
        ClipDataset([tiny_data], DataConfig(frames=6), AugmentConfig(crop=(80, 32)))


def test_distorted_sequences_are_refused(tmp_path):
    path = simulate_sequence(SimConfig(resolution=(32, 24), duration_s=0.2, distortion_model="radtan",
                                       distortion=(0.05, 0.0, 0.0, 0.0)), tmp_path)
    with pytest.raises(InputError, match="distortion"):
        index_sequence(path, DataConfig(frames=2))


def test_simulate_training_set_fills_in_missing_sequences(tmp_path):
    from eventvo.train import simulate_training_set

    first = simulate_training_set(tmp_path, 2, duration_s=0.2, resolution=(32, 24))
    assert [p.name for p in first] == ["drone_000000.h5", "fast_handheld_000000.h5"]
    stamp = first[0].stat().st_mtime_ns
    done = []
    again = simulate_training_set(tmp_path, 3, duration_s=0.2, resolution=(32, 24), progress=done.append)
    assert again[:2] == first and again[2].name == "forward_000000.h5" and done == [0.2] * 3
    assert first[0].stat().st_mtime_ns == stamp  # not simulated again
    assert len(read_sequence(again[2])) == 5
