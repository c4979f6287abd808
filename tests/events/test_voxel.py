"""Voxel grids against a slow reference written as the paper's code computes them."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo.events.container import EventArray
from eventvo.events.voxel import (
    nonzero_counts,
    normalize_rescale,
    normalize_std,
    normalize_voxels,
    voxel_grid,
    voxel_grid_events,
)


def reference_voxel_grid(x, y, t, p, height, width, bins=5) -> torch.Tensor:
    """DEVO's binning, one ``index_add_`` per trilinear corner (x outermost, t innermost)."""
    grid = torch.zeros(bins * height * width, dtype=torch.float32)
    pol = torch.from_numpy(np.where(np.asarray(p) > 0, 1.0, -1.0).astype(np.float32))
    xs = torch.from_numpy(np.asarray(x).astype(np.float32)).double()
    ys = torch.from_numpy(np.asarray(y).astype(np.float32)).double()
    ts = torch.from_numpy(np.asarray(t, np.int64)).double()
    tn = (ts - float(t[0])) * (bins - 1) / float(t[-1] - t[0])
    for cx in (xs.floor(), xs.floor() + 1):
        for cy in (ys.floor(), ys.floor() + 1):
            for ct in (tn.floor(), tn.floor() + 1):
                mask = (cx >= 0) & (cy >= 0) & (ct >= 0) & (cx <= width - 1) & (cy <= height - 1) & (ct <= bins - 1)
                index = cx.long() + cy.long() * width + ct.long() * width * height
                weight = pol * (1 - (cx - xs).abs()) * (1 - (cy - ys).abs()) * (1 - (ct - tn).abs())
                grid.index_add_(0, index[mask], weight[mask].float())
    return grid.view(bins, height, width)


def _random_events(rng, n, height, width, floats=False, t_span=50_000):
    t = np.sort(rng.integers(0, t_span, n)).astype(np.int64)
    p = rng.integers(0, 2, n).astype(np.int8)
    if floats:
        # Include coordinates off the image on every side, whose in-image corners still count.
        x = (rng.random(n) * (width + 3) - 1.5).astype(np.float32)
        y = (rng.random(n) * (height + 3) - 1.5).astype(np.float32)
    else:
        x = rng.integers(0, width, n).astype(np.uint16)
        y = rng.integers(0, height, n).astype(np.uint16)
    return x, y, t, p


@pytest.mark.parametrize(
    ("n", "height", "width", "bins"), [(2, 4, 5, 5), (500, 18, 24, 5), (20_000, 60, 80, 5), (3000, 30, 40, 3)]
)
def test_integer_coordinates_are_bit_identical(n, height, width, bins):
    x, y, t, p = _random_events(np.random.default_rng(n), n, height, width)
    ours = voxel_grid(x, y, t, p, height, width, bins)
    assert ours.dtype == torch.float32 and ours.shape == (bins, height, width)
    assert torch.equal(ours, reference_voxel_grid(x, y, t, p, height, width, bins))


@pytest.mark.parametrize(("n", "height", "width"), [(3, 4, 5), (500, 18, 24), (20_000, 60, 80)])
def test_float_coordinates_match_reference(n, height, width):
    x, y, t, p = _random_events(np.random.default_rng(n), n, height, width, floats=True)
    ours = voxel_grid(x, y, t, p, height, width)
    ref = reference_voxel_grid(x, y, t, p, height, width)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-6)
    assert ref.abs().sum() > 0


def test_integer_valued_floats_equal_integer_path():
    x, y, t, p = _random_events(np.random.default_rng(7), 4000, 30, 40)
    a = voxel_grid(x, y, t, p, 30, 40)
    b = voxel_grid(x.astype(np.float32), y.astype(np.float32), t, p, 30, 40)
    c = voxel_grid(x.astype(np.int64), y.astype(np.int64), t, p.astype(bool), 30, 40)
    torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)
    assert torch.equal(a, c)


def test_polarity_conventions():
    x = np.array([1, 2, 3], np.uint16)
    y = np.zeros(3, np.uint16)
    t = np.array([0, 5, 10])
    zero_one = voxel_grid(x, y, t, np.array([0, 1, 0]), 2, 4, bins=3)
    plus_minus = voxel_grid(x, y, t, np.array([-1, 1, -1], np.int8), 2, 4, bins=3)
    assert torch.equal(zero_one, plus_minus)
    # Event 0 at t* = 0 -> bin 0, event 1 at t* = 1 -> bin 1, event 2 at t* = 2 (the last bin) -> bin 2.
    expected = torch.zeros(3, 2, 4)
    expected[0, 0, 1], expected[1, 0, 2], expected[2, 0, 3] = -1, 1, -1
    assert torch.equal(zero_one, expected)


def test_bilinear_weights_by_hand():
    # One event at (1.25, 0.5) mid-window between two others that fix the time span.
    x = np.array([0.0, 1.25, 0.0], np.float32)
    y = np.array([0.0, 0.5, 0.0], np.float32)
    t = np.array([0, 30, 100])  # t* = 30 * 4 / 100 = 1.2
    g = voxel_grid(x, y, t, np.array([0, 1, 0]), 3, 3)
    expected = torch.zeros(5, 3, 3)
    expected[0, 0, 0] = -1.0
    expected[4, 0, 0] = -1.0
    for bx, wx in ((1, 0.75), (2, 0.25)):
        for by, wy in ((0, 0.5), (1, 0.5)):
            for bt, wt in ((1, 0.8), (2, 0.2)):
                expected[bt, by, bx] = wx * wy * wt
    torch.testing.assert_close(g, expected, rtol=0, atol=1e-7)


def test_empty_one_event_and_zero_duration_windows_are_finite():
    empty = voxel_grid(np.zeros(0, np.uint16), np.zeros(0, np.uint16), np.zeros(0, np.int64), np.zeros(0), 4, 5)
    assert torch.equal(empty, torch.zeros(5, 4, 5))
    one = voxel_grid(np.array([2], np.uint16), np.array([3], np.uint16), np.array([77]), np.array([0]), 4, 5)
    assert torch.isfinite(one).all() and one.sum() == -1 and one[0, 3, 2] == -1
    # The reference divides 0 by 0 here and drops everything.
    assert reference_voxel_grid([2], [3], [77], [0], 4, 5).abs().sum() == 0
    xy = np.array([1.5, 2], np.float32), np.array([1, 2], np.float32)
    same_t = voxel_grid(*xy, np.array([9, 9]), np.array([1, 1]), 4, 5)
    assert torch.isfinite(same_t).all() and same_t[1:].abs().sum() == 0
    assert same_t[0].sum().item() == pytest.approx(2.0)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 300),
    bins=st.integers(1, 6),
    height=st.integers(1, 12),
    width=st.integers(1, 12),
    t_span=st.integers(0, 10_000),
    seed=st.integers(0, 2**32 - 1),
)
def test_mass_equals_polarity_sum_for_integer_coordinates(n, bins, height, width, t_span, seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, t_span + 1, n))
    # Force events exactly on the last bin and on repeated timestamps.
    t[-1] = t_span
    x = rng.integers(0, width, n).astype(np.uint16)
    y = rng.integers(0, height, n).astype(np.uint16)
    p = rng.integers(0, 2, n)
    grid = voxel_grid(x, y, t, p, height, width, bins)
    expected = float(np.where(p > 0, 1, -1).sum())
    assert math.isclose(grid.double().sum().item(), expected, rel_tol=1e-5, abs_tol=1e-4)
    # Per pixel as well: each event's mass stays at its own pixel.
    per_pixel = np.zeros((height, width))
    np.add.at(per_pixel, (y, x), np.where(p > 0, 1.0, -1.0))
    np.testing.assert_allclose(grid.double().sum(0).numpy(), per_pixel, atol=1e-4)


def test_events_wrapper_and_errors():
    x, y, t, p = _random_events(np.random.default_rng(1), 1000, 20, 30)
    events = EventArray.from_arrays(x, y, t, p, 20, 30)
    assert torch.equal(voxel_grid_events(events), voxel_grid(x, y, t, p, 20, 30))
    assert torch.equal(voxel_grid_events(events, normalize="std"), normalize_std(voxel_grid(x, y, t, p, 20, 30)))
    with pytest.raises(ValueError, match="sorted"):
        voxel_grid(x, y, t[::-1].copy(), p, 20, 30)
    with pytest.raises(TypeError, match="integer microseconds"):
        voxel_grid(x, y, t.astype(np.float64), p, 20, 30)
    with pytest.raises(ValueError, match="unknown voxel normalisation"):
        voxel_grid(x, y, t, p, 20, 30, normalize="minmax")
    with pytest.raises(ValueError, match="same length"):
        voxel_grid(x[:-1], y, t, p, 20, 30)


def _devo_std(voxels: torch.Tensor) -> torch.Tensor:
    """The paper's per-grid standardisation, literally (b, n, c, h, w)."""
    b, n, c, h, w = voxels.shape
    flat = voxels.view(b, n, -1)
    nonzero = flat != 0.0
    count = nonzero.sum(dim=-1)
    mean = torch.sum(flat, dim=-1, dtype=torch.float32) / count
    std = torch.sqrt(torch.sum(flat**2, dim=-1, dtype=torch.float32) / count - mean**2)
    return (nonzero.type_as(flat) * (flat - mean[..., None]) / std[..., None]).view(b, n, c, h, w)


def test_std_normalisation():
    rng = np.random.default_rng(5)
    grids = torch.stack([voxel_grid(*_random_events(rng, 3000, 30, 40, floats=True), 30, 40) for _ in range(3)])
    out = normalize_std(grids)
    assert out.shape == grids.shape
    assert torch.equal(out, _devo_std(grids[None])[0])
    for g, o in zip(grids, out):
        nz = g != 0
        assert (o[~nz] == 0).all()
        assert o[nz].mean().abs() < 1e-4
        assert o[nz].std(correction=0) == pytest.approx(1.0, abs=1e-4)
    # dims=4 shares one statistic across the clip.
    pooled = normalize_std(grids, dims=4)
    nz = grids != 0
    assert pooled[nz].std(correction=0) == pytest.approx(1.0, abs=1e-4)
    assert not torch.allclose(pooled, out)


def test_nonzero_counts_per_group_and_empty_groups():
    rng = np.random.default_rng(6)
    grids = torch.stack([voxel_grid(*_random_events(rng, 2000, 30, 40, floats=True), 30, 40) for _ in range(4)])
    grids[3] = 0.0
    counts = nonzero_counts(grids.view(2, 2, *grids.shape[1:]))
    assert counts.dtype == torch.int64 and counts.shape == (2, 2)
    assert counts.flatten().tolist() == [int(torch.count_nonzero(g)) for g in grids]
    assert counts[1, 1] == 0 and int(nonzero_counts(grids.half(), dims=4)) == int(torch.count_nonzero(grids))
    for shape in ((5, 0, 4), (2, 5, 0, 0), (0, 5, 3, 4)):  # empty groups or no groups
        assert normalize_std(torch.zeros(shape)).shape == shape
        assert nonzero_counts(torch.zeros(shape)).shape == shape[:-3]


def test_std_normalisation_degenerate_groups_stay_finite():
    grids = torch.zeros(3, 2, 4, 4)
    grids[1, 0, 1, 1] = 3.0  # one non-zero voxel: zero variance
    grids[2, 0, :2, :2] = -0.5  # all non-zero voxels equal
    grids[2, 1, 3, 3] = 0.0
    out = normalize_std(grids)
    assert torch.isfinite(out).all()
    assert torch.equal(out, torch.zeros_like(out))


def test_rescale_normalisation():
    rng = np.random.default_rng(9)
    g = voxel_grid(*_random_events(rng, 2000, 20, 30, floats=True), 20, 30)
    out = normalize_rescale(g)
    pos, neg = g > 0, g < 0
    assert out[pos].max() == 1.0 and out[neg].min() == -1.0
    assert torch.equal(out[pos], g[pos] / g[pos].max())
    assert torch.equal(out[neg], g[neg] / -g[neg].min())
    assert (out[g == 0] == 0).all()
    only_pos = torch.tensor([[[0.0, 2.0], [4.0, 0.0]]])
    assert torch.equal(normalize_rescale(only_pos), torch.tensor([[[0.0, 0.5], [1.0, 0.0]]]))
    assert torch.equal(normalize_voxels(g, "none"), g)
    assert torch.equal(normalize_voxels(g, "rescale"), out)


def _awkward_float_events(rng, n, height, width, t_span):
    """Float events with every awkward case: off the image, NaN, inf, integer-valued and on the
    last row/column, repeated timestamps and several events at the window's last timestamp."""
    x = rng.uniform(-2.0, width + 1.0, n).astype(np.float32)
    y = rng.uniform(-2.0, height + 1.0, n).astype(np.float32)
    kind = rng.integers(0, 12, n)
    x[kind == 0] = np.nan
    y[kind == 1] = -np.inf
    x[kind == 2] = np.floor(x[kind == 2])
    y[kind == 3] = height - 1
    x[kind == 4] = width - 1
    t = np.sort(rng.integers(0, t_span + 1, n)).astype(np.int64)
    t[0], t[-max(1, n // 20) :] = 0, t_span
    return x, y, t, rng.integers(0, 2, n).astype(np.int8)


def _event_order_voxel_grid(x, y, t, p, height, width, bins):
    """Brute force: each event's in-grid corners added in event order, weights as the reference's."""
    out = np.zeros((bins, height, width), np.float32)
    duration = float(t[-1] - t[0])
    for xi, yi, ti, pi in zip(x.astype(np.float64), y.astype(np.float64), t, p):
        tn = (float(ti - t[0]) * (bins - 1)) / duration
        pol = 1.0 if pi > 0 else -1.0
        for cx in (np.floor(xi), np.floor(xi) + 1):
            for cy in (np.floor(yi), np.floor(yi) + 1):
                for ct in (np.floor(tn), np.floor(tn) + 1):
                    if 0 <= cx <= width - 1 and 0 <= cy <= height - 1 and 0 <= ct <= bins - 1:
                        w = pol * (1 - abs(cx - xi)) * (1 - abs(cy - yi)) * (1 - abs(ct - tn))
                        out[int(ct), int(cy), int(cx)] += np.float32(w)
    return torch.from_numpy(out)


@pytest.mark.parametrize(("n", "bins"), [(5000, 2), (3000, 5), (50, 1)])
def test_float_coordinates_equal_event_order_sum(n, bins):
    # bins=2 puts ~all events in one time bin: several of the kernel's blocks; awkward events (borders, NaN, inf, last bin) interleave with interior ones.
    x, y, t, p = _awkward_float_events(np.random.default_rng(n), n, 20, 30, 40_000)
    assert torch.equal(voxel_grid(x, y, t, p, 20, 30, bins), _event_order_voxel_grid(x, y, t, p, 20, 30, bins))


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 300),
    bins=st.integers(1, 6),
    height=st.integers(1, 12),
    width=st.integers(1, 12),
    t_span=st.integers(1, 10_000),
    seed=st.integers(0, 2**32 - 1),
)
def test_float_coordinates_match_reference_property(n, bins, height, width, t_span, seed):
    x, y, t, p = _awkward_float_events(np.random.default_rng(seed), n, height, width, t_span)
    ours = voxel_grid(x, y, t, p, height, width, bins)
    ref = reference_voxel_grid(x, y, t, p, height, width, bins)
    # Same float32 terms summed in another order: each sum is within (terms - 1) * 2^-24 * sum|terms|.
    abs_sum = reference_voxel_grid(x, y, t, np.ones(n), height, width, bins)
    assert torch.isfinite(ours).all()
    assert ((ours - ref).abs() <= 2 * n * 2.0**-24 * abs_sum + 1e-12).all()


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 300), bins=st.integers(1, 6), size=st.integers(1, 12), seed=st.integers(0, 2**32 - 1))
def test_mass_equals_polarity_sum_for_float_coordinates_inside(n, bins, size, seed):
    # Coordinates in [0, W - 1] x [0, H - 1]: every corner with weight is in the grid.
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, size - 1.0, n).astype(np.float32)
    y = rng.uniform(0.0, size + 2.0, n).astype(np.float32)
    t = np.sort(rng.integers(0, 5_000, n))
    p = rng.integers(0, 2, n)
    grid = voxel_grid(x, y, t, p, size + 3, size, bins)
    assert math.isclose(grid.double().sum().item(), float(np.where(p > 0, 1, -1).sum()), rel_tol=1e-5, abs_tol=1e-4)
