"""Hot-voxel, hot-pixel and refractory filters against direct computations."""

import numpy as np
import pytest
import torch

from eventvo.events.container import EventArray
from eventvo.events.filters import (
    hot_pixel_mask,
    isolated_hot_pixel_mask,
    refractory_filter,
    remove_hot_pixels,
    remove_hot_voxels,
)


def _devo_remove_hot_voxels(voxel: torch.Tensor, num_stds: float) -> torch.Tensor:
    """The paper's RemoveHotPixelsVoxel on one (bins, H, W) grid, index by index."""
    voxel = voxel.clone()
    flat = voxel.flatten()
    threshold = torch.mean(voxel) + num_stds * torch.std(voxel)
    hot = np.argwhere((flat.abs() > threshold).numpy())[:, 0]
    for b, yy, xx in np.asarray(np.unravel_index(hot, voxel.shape)).T:
        voxel[b, yy, xx] = 0
    return voxel


def test_remove_hot_voxels_matches_reference():
    gen = torch.Generator().manual_seed(0)
    grids = torch.randn(3, 5, 20, 30, generator=gen) * (torch.rand(3, 5, 20, 30, generator=gen) < 0.3)
    grids[0, 2, 4, 7] = 40.0
    grids[1, 0, 0, 0] = -35.0
    grids[2, 4, 19, 29] = 50.0
    out = remove_hot_voxels(grids, num_stds=6)
    for k in range(3):
        assert torch.equal(out[k], _devo_remove_hot_voxels(grids[k], 6))
    assert out[0, 2, 4, 7] == 0 and out[1, 0, 0, 0] == 0 and out[2, 4, 19, 29] == 0
    assert (out != grids).sum() >= 3
    assert torch.equal(remove_hot_voxels(torch.zeros(5, 4, 4)), torch.zeros(5, 4, 4))


def _events_with_hot_pixels(rng, n=20_000, height=30, width=40, hot=((3, 4), (17, 25))):
    x = rng.integers(0, width, n)
    y = rng.integers(0, height, n)
    for k, (hy, hx) in enumerate(hot):
        sl = slice(k * 600, (k + 1) * 600)
        x[sl], y[sl] = hx, hy
    t = np.sort(rng.integers(0, 10**6, n))
    return EventArray.from_arrays(x, y, t, rng.integers(0, 2, n), height, width)


def test_hot_pixel_mask_and_removal():
    events = _events_with_hot_pixels(np.random.default_rng(0))
    mask = hot_pixel_mask(events, num_stds=5)
    counts = np.zeros((30, 40))
    np.add.at(counts, (events.y, events.x), 1)
    np.testing.assert_array_equal(mask, counts > counts.mean() + 5 * counts.std())
    assert set(zip(*np.nonzero(mask))) == {(3, 4), (17, 25)}
    out, removed = remove_hot_pixels(events, num_stds=5)
    is_hot = mask[events.y, events.x]
    assert removed == int(is_hot.sum()) >= 1200
    np.testing.assert_array_equal(out.t, events.t[~is_hot])
    np.testing.assert_array_equal(out.x, events.x[~is_hot])
    # A mask from the whole recording applies to any slice of it.
    part = events[:5000]
    out_part, removed_part = remove_hot_pixels(part, mask=mask)
    assert removed_part == int(mask[part.y, part.x].sum())
    same, none = remove_hot_pixels(part, mask=np.zeros((30, 40), bool))
    assert same is part and none == 0
    with pytest.raises(ValueError, match=r"mask must be \(30, 40\)"):
        remove_hot_pixels(part, mask=np.zeros((40, 30), bool))


def _brute_isolated_hot(counts: np.ndarray, ratio: float) -> np.ndarray:
    """Pixel by pixel: count above ratio * (1 + median of the 3x3 neighbourhood, borders replicated)."""
    h, w = counts.shape
    out = np.zeros((h, w), bool)
    for yy in range(h):
        for xx in range(w):
            block = [counts[min(max(yy + dy, 0), h - 1), min(max(xx + dx, 0), w - 1)]
                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
            out[yy, xx] = counts[yy, xx] > ratio * (1 + np.median(block))
    return out


@pytest.mark.parametrize("seed", range(3))
def test_isolated_hot_pixel_mask_matches_a_brute_force_computation(seed):
    rng = np.random.default_rng(seed)
    # a scene edge (a busy band of columns) and three hot pixels, one in a corner
    n = 20_000
    x = np.concatenate([rng.integers(0, 40, n), rng.integers(10, 14, n), np.full(900, 3), np.full(700, 0),
                        np.full(3000, 12)])
    y = np.concatenate([rng.integers(0, 30, n), rng.integers(0, 30, n), np.full(900, 7), np.full(700, 29),
                        np.full(3000, 20)])
    t = np.sort(rng.integers(0, 10**6, x.size))
    events = EventArray.from_arrays(x, y, t, rng.integers(0, 2, x.size), 30, 40)
    counts = np.zeros((30, 40))
    np.add.at(counts, (y, x), 1)
    for ratio in (3.0, 10.0):
        mask = isolated_hot_pixel_mask(events, ratio)
        np.testing.assert_array_equal(mask, _brute_isolated_hot(counts, ratio))
    # at 10x: the three hot pixels (the one on the busy band too), and not the band itself
    assert set(zip(*np.nonzero(isolated_hot_pixel_mask(events, 10.0)))) == {(7, 3), (29, 0), (20, 12)}
    with pytest.raises(ValueError, match="ratio"):
        isolated_hot_pixel_mask(events, 0.0)


def test_pixel_filters_need_raw_coordinates():
    ev = EventArray.from_arrays(np.array([1.5]), np.array([2.0]), np.array([0]), np.array([1]), 4, 4)
    with pytest.raises(ValueError, match="raw"):
        hot_pixel_mask(ev)
    with pytest.raises(ValueError, match="raw"):
        refractory_filter(ev, 10)


def _brute_refractory(events: EventArray, period: int) -> np.ndarray:
    last: dict[tuple[int, int], int] = {}
    keep = []
    for x, y, t in zip(events.x.tolist(), events.y.tolist(), events.t.tolist()):
        ok = (x, y) not in last or t - last[(x, y)] >= period
        keep.append(ok)
        if ok:
            last[(x, y)] = t
    return np.array(keep)


def test_refractory_by_hand_and_brute_force():
    ev = EventArray.from_arrays([0, 0, 1, 0, 0, 1], [0, 0, 0, 0, 0, 0], [0, 5, 6, 10, 19, 20], [1, 0, 1, 1, 0, 1], 2, 2)
    out, removed = refractory_filter(ev, 10)
    # Pixel (0,0): 0 kept, 5 dropped, 10 kept (10 after 0), 19 dropped; pixel (1,0): 6 kept, 20 kept.
    np.testing.assert_array_equal(out.t, [0, 6, 10, 20])
    assert removed == 2
    same, none = refractory_filter(ev, 0)
    assert same is ev and none == 0

    rng = np.random.default_rng(4)
    n = 5000
    ev = EventArray.from_arrays(
        rng.integers(0, 6, n), rng.integers(0, 5, n), np.sort(rng.integers(0, 200_000, n)), rng.integers(0, 2, n), 5, 6
    )
    out, removed = refractory_filter(ev, 1000)
    keep = _brute_refractory(ev, 1000)
    assert removed == int((~keep).sum()) > 0
    np.testing.assert_array_equal(out.t, ev.t[keep])
    np.testing.assert_array_equal(out.p, ev.p[keep])
    with pytest.raises(ValueError):
        refractory_filter(ev, -1)
