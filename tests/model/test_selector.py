import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo import ConfigError
from eventvo.model.selector import (
    Scorer,
    event_gradient,
    gather_scores,
    pooled_multinomial,
    select_patches,
    top_p,
)

METHODS = ["random", "3p_random", "top_p", "multinomial", "pooled_multinomial"]


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", [(43, 58), (118, 158), (21, 37)])
def test_every_method_returns_count_in_range(method, shape):
    scores = torch.rand(2, *shape, generator=gen())
    x, y = select_patches(scores, 16, method, generator=gen(1))
    assert x.shape == y.shape == (2, 16)
    assert x.dtype == y.dtype == torch.int64
    assert (x >= 0).all() and (x < shape[1]).all() and (y >= 0).all() and (y < shape[0]).all()


@settings(max_examples=25, deadline=None)
@given(
    hs=st.integers(4, 40),
    ws=st.integers(4, 40),
    grid=st.integers(1, 3),
    per_cell=st.integers(1, 3),
    method=st.sampled_from(METHODS),
    quirk=st.booleans(),
    seed=st.integers(0, 2**31 - 1),
)
def test_property_in_range_and_distinct(hs, ws, grid, per_cell, method, quirk, seed):
    scores = torch.rand(1, hs, ws, generator=gen(seed))
    count = per_cell * grid * grid
    try:
        x, y = select_patches(scores, count, method, grid=grid, shift_quirk=quirk, generator=gen(seed))
    except ConfigError as exc:
        assert "distinct patches" in str(exc)
        return
    assert x.shape == (1, count)
    assert (x >= 0).all() and (x < ws).all() and (y >= 0).all() and (y < hs).all()
    if method in ("top_p", "multinomial", "pooled_multinomial"):
        # Distinct pixels (or 4x4 windows) of the padded map, so distinct positions before the
        # padding is removed; clamping can make two coincide only on the border.
        inner = (x > 0) & (x < ws - 1) & (y > 0) & (y < hs - 1)
        pos = (y * ws + x)[inner]
        assert pos.unique().numel() == pos.numel()


@pytest.mark.parametrize("method", METHODS)
def test_seeded_determinism(method):
    scores = torch.rand(3, 43, 58, generator=gen())
    a = select_patches(scores, 32, method, generator=gen(7))
    b = select_patches(scores, 32, method, generator=gen(7))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    if method != "top_p":
        c = select_patches(scores, 32, method, generator=gen(8))
        assert not (torch.equal(a[0], c[0]) and torch.equal(a[1], c[1]))


def hot_map(points, shape=(16, 16)):
    """Score map that is zero except 1 at the given (x, y) points."""
    m = torch.zeros(1, *shape)
    for x, y in points:
        m[0, y, x] = 1.0
    return m


def test_pooled_multinomial_draws_the_hot_pixel_of_each_cell_without_quirk():
    # 16x16 map, 2x2 grid of 8x8 cells, each cell 2x2 pooled windows of 4x4. One hot pixel per
    # grid cell; cells ordered TL, TR, BL, BR.
    points = [(2, 1), (13, 6), (5, 10), (8, 15)]
    m = hot_map(points)
    for seed in range(20):
        x, y = pooled_multinomial(m, 4, 2, shift_quirk=False, generator=gen(seed))
        assert list(zip(x[0].tolist(), y[0].tolist())) == points


def test_pooled_multinomial_quirk_shifts_by_one_pixel():
    # With the official quirk the in-window weights are read one pixel up-left of the pooled cell,
    # so a hot pixel at window offset (ox, oy) < 3 is drawn at (ox + 1, oy + 1) of the cell.
    points = [(2, 1), (13, 6), (5, 10), (8, 12)]
    m = hot_map(points)
    for seed in range(20):
        x, y = pooled_multinomial(m, 4, 2, shift_quirk=True, generator=gen(seed))
        assert list(zip(x[0].tolist(), y[0].tolist())) == [(px + 1, py + 1) for px, py in points]


def test_pooled_multinomial_interleaves_cells_and_draws_distinct_windows():
    # Two hot windows per grid cell and two draws per cell: both windows, once each.
    points = [(1, 1), (5, 5), (9, 1), (13, 5), (1, 9), (5, 13), (9, 9), (13, 13)]
    m = hot_map(points)
    x, y = pooled_multinomial(m, 8, 2, shift_quirk=False, generator=gen(3))
    cells = (y[0] // 8) * 2 + x[0] // 8
    assert cells.tolist()[:4] == [0, 1, 2, 3] and cells.tolist()[4:] == [0, 1, 2, 3]
    assert sorted(zip(x[0].tolist(), y[0].tolist())) == sorted(points)


def test_pooled_multinomial_follows_the_pooled_means():
    # One grid cell (grid 1), pooled map 1x2: window 0 mean 0.75, window 1 mean 0.25.
    m = torch.zeros(1, 4, 8)
    m[0, :, :4] = 0.75
    m[0, :, 4:] = 0.25
    x, _ = pooled_multinomial(m.expand(4000, 4, 8), 1, 1, shift_quirk=False, generator=gen(0))
    share = (x < 4).float().mean().item()
    assert abs(share - 0.75) < 0.05


def test_select_patches_removes_centred_padding():
    # 13x13 map: padded to 16x16 with 1 row/col top-left and 2 bottom-right.
    m = torch.zeros(1, 13, 13)
    m[0, 4, 6] = 1.0  # padded position (7, 5)
    x, y = select_patches(m, 1, "pooled_multinomial", grid=1, shift_quirk=False, generator=gen())
    assert (x.item(), y.item()) == (6, 4)


def test_top_p_takes_window_maxima_per_cell():
    rng = np.random.default_rng(0)
    m = torch.from_numpy(rng.random((1, 16, 16)).astype(np.float32))
    x, y = top_p(m, 8, 2)
    picked = m[0, y[0], x[0]]
    # Reference: per grid cell the two highest 4x4 window maxima, with their argmax positions.
    expected = []
    for rank in range(2):
        for cy in range(2):
            for cx in range(2):
                maxima = []
                for wy in range(2):
                    for wx in range(2):
                        y0, x0 = 8 * cy + 4 * wy, 8 * cx + 4 * wx
                        win = m[0, y0 : y0 + 4, x0 : x0 + 4]
                        maxima.append(win.max().item())
                expected.append(sorted(maxima, reverse=True)[rank])
    torch.testing.assert_close(picked, torch.tensor(expected))


def test_three_p_random_keeps_the_best_candidates():
    m = torch.rand(2, 20, 30, generator=gen(0))
    x, y = select_patches(m, 10, "3p_random", generator=gen(5))
    g = gen(5)
    cx = torch.randint(0, 30, (2, 30), generator=g)
    cy = torch.randint(0, 20, (2, 30), generator=g)
    cand = gather_scores(m, cx, cy)
    best = cand.sort(dim=1).values[:, -10:]
    torch.testing.assert_close(gather_scores(m, x, y), best)


def test_too_many_patches_is_a_config_error():
    with pytest.raises(ConfigError, match="distinct patches"):
        select_patches(torch.rand(1, 8, 8), 8, "pooled_multinomial", grid=2, generator=gen())
    # a 78x42 sensor (N-CARS) at 1/4 resolution: the message says which setting to use instead
    with pytest.raises(ConfigError, match=r"sensor is too small for 96 patches.*--set patches_per_frame=(\d+)") as exc:
        select_patches(torch.rand(1, 10, 19), 96, "pooled_multinomial", grid=4, generator=gen())
    most = int(str(exc.value).rsplit("=", 1)[1].split()[0])
    x, _ = select_patches(torch.rand(1, 10, 19), most, "pooled_multinomial", grid=4, generator=gen())
    assert x.shape == (1, most)
    with pytest.raises(ConfigError, match="divisible by 4"):
        select_patches(torch.rand(1, 40, 40), 10, "top_p", grid=2)


@pytest.mark.parametrize("size", [(180, 240), (181, 243), (48, 64)])
def test_scorer_and_gradient_are_aligned(size):
    voxel = torch.randn(2, 5, *size, generator=gen())
    h, w = -(-size[0] // 4), -(-size[1] // 4)
    s = Scorer(5).eval()(voxel)
    assert s.shape == (2, (size[0] - 8) // 4, (size[1] - 8) // 4)
    assert s.shape[1] <= h - 2 and s.shape[2] <= w - 2
    assert ((s > 0) & (s < 1)).all()
    g = event_gradient(voxel)
    assert g.shape[1] <= h - 2 and g.shape[2] <= w - 2 and g.shape[1] >= h - 3


def test_event_gradient_matches_numpy():
    voxel = torch.randn(1, 5, 24, 32, generator=gen(2), dtype=torch.float64)
    img = voxel[0].sum(0).numpy()
    dx = img[:-1, 1:] - img[:-1, :-1]
    dy = img[1:, :-1] - img[:-1, :-1]
    mag = np.sqrt(dx**2 + dy**2)  # (23, 31)
    pooled = mag[:20, :28].reshape(5, 4, 7, 4).mean(axis=(1, 3))
    # Feature map 6x8; the map covers feature pixels 1..4 x 1..6.
    np.testing.assert_allclose(event_gradient(voxel)[0].numpy(), pooled[1:5, 1:7])


def test_scorer_layers():
    s = Scorer(5)
    convs = [m for m in s.scorer if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [(5, 8), (8, 16), (16, 32), (32, 1)]
    assert all(c.padding == (0, 0) and c.kernel_size == (3, 3) for c in convs)
