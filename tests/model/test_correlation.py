import math

import pytest
import torch
import torch.nn.functional as F

from eventvo.model.correlation import SPREAD, correlation, pyramid


def bilinear(fmap: torch.Tensor, x: float, y: float) -> torch.Tensor:
    """fmap (C, h, w) sampled at (x, y); pixels outside the map are zero."""
    c, h, w = fmap.shape
    x0, y0 = math.floor(x), math.floor(y)
    out = torch.zeros(c, dtype=fmap.dtype)
    for yi, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
        for xi, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
            if 0 <= yi < h and 0 <= xi < w:
                out += wy * wx * fmap[:, yi, xi]
    return out


def brute_force(gmap, fmap, coords, kk, jj, radius, levels):
    """Loop reference, output in the documented order: o_x, o_y, row, col, level."""
    b, e = coords.shape[:2]
    p = gmap.shape[-1]
    r = range(-radius, radius + 1)
    out = torch.zeros(b, e, 2 * radius + 1, 2 * radius + 1, p, p, len(levels), dtype=gmap.dtype)
    for bi in range(b):
        for ei in range(e):
            for li, lvl in enumerate(levels):
                fm = fmap[bi, jj[ei]] if lvl == 1 else F.avg_pool2d(fmap[bi, jj[ei]][None], lvl, lvl)[0]
                for row in range(p):
                    for col in range(p):
                        x = coords[bi, ei, 0, row, col].item() / lvl
                        y = coords[bi, ei, 1, row, col].item() / lvl
                        g = gmap[bi, kk[ei], :, row, col]
                        for a, ox in enumerate(r):
                            for c, oy in enumerate(r):
                                out[bi, ei, a, c, row, col, li] = g @ bilinear(fm, x + ox, y + oy)
    return out.reshape(b, e, -1)


def make_inputs(seed, b=2, n=3, m=4, e=5, c=6, h=9, w=13, p=3, margin=4.0):
    gen = torch.Generator().manual_seed(seed)
    gmap = torch.randn(b, m, c, p, p, generator=gen, dtype=torch.float64)
    fmap = torch.randn(b, n, c, h, w, generator=gen, dtype=torch.float64)
    # Odd edges: pixels scattered anywhere (general path); even edges: a slightly warped 3x3
    # grid, as reprojected patches are (shared-window path).
    coords = torch.empty(b, e, 2, p, p, dtype=torch.float64)
    coords[:, :, 0] = torch.rand(b, e, p, p, generator=gen, dtype=torch.float64) * (w + 2 * margin) - margin
    coords[:, :, 1] = torch.rand(b, e, p, p, generator=gen, dtype=torch.float64) * (h + 2 * margin) - margin
    offsets = torch.arange(p, dtype=torch.float64) - p // 2
    grid = torch.stack([offsets.view(1, p).expand(p, p), offsets.view(p, 1).expand(p, p)])
    scale = 0.6 + 0.9 * torch.rand(b, e, 1, 1, 1, generator=gen, dtype=torch.float64)
    noise = 0.3 * torch.rand(b, e, 2, p, p, generator=gen, dtype=torch.float64)
    warped = coords[:, :, :, p // 2 : p // 2 + 1, p // 2 : p // 2 + 1] + scale * grid + noise
    coords[:, ::2] = warped[:, ::2]
    kk = torch.randint(0, m, (e,), generator=gen)
    jj = torch.randint(0, n, (e,), generator=gen)
    return gmap, fmap, coords, kk, jj


@pytest.mark.parametrize("radius,levels", [(3, (1, 4)), (1, (1, 2)), (0, (1,))])
@pytest.mark.parametrize("chunk_bytes", [1, 2**30])
def test_matches_brute_force(radius, levels, chunk_bytes):
    gmap, fmap, coords, kk, jj = make_inputs(radius)
    got = correlation(gmap, pyramid(fmap, levels), coords, kk, jj, radius=radius, levels=levels, chunk_bytes=chunk_bytes)
    want = brute_force(gmap, fmap, coords, kk, jj, radius, levels)
    assert got.shape == (2, 5, len(levels) * (2 * radius + 1) ** 2 * 9)
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


def test_layout_of_a_single_peak():
    """One feature pixel correlates with one patch pixel: the response lands where the order says."""
    c, h, w = 2, 12, 12
    fmap = torch.zeros(1, 1, c, h, w, dtype=torch.float64)
    fmap[0, 0, 0, 7, 5] = 1.0  # y = 7, x = 5
    gmap = torch.zeros(1, 1, c, 3, 3, dtype=torch.float64)
    gmap[0, 0, 0, 2, 0] = 1.0  # patch row 2, column 0
    coords = torch.zeros(1, 1, 2, 3, 3, dtype=torch.float64)
    coords[0, 0, 0] = 4.0  # x: offset +1 reaches 5
    coords[0, 0, 1] = 9.0  # y: offset -2 reaches 7
    out = correlation(gmap, pyramid(fmap, (1, 4)), coords, torch.tensor([0]), torch.tensor([0]), radius=3, levels=(1, 4))
    out = out.view(7, 7, 3, 3, 2)
    assert out[1 + 3, -2 + 3, 2, 0, 0] == 1.0
    assert out[..., 0].sum() == 1.0


def test_far_outside_is_zero():
    gmap, fmap, coords, kk, jj = make_inputs(5)
    coords = coords + 1000.0
    out = correlation(gmap.float(), pyramid(fmap.float()), coords.float(), kk, jj)
    assert torch.count_nonzero(out) == 0


def test_gradients_match_finite_differences():
    gmap, fmap, coords, kk, jj = make_inputs(7, b=1, n=2, m=2, e=3, c=2, h=6, w=7)
    # Keep coordinates off integers, where the bilinear map has kinks.
    coords = coords.floor() + 0.25 + 0.5 * torch.rand(coords.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    gmap.requires_grad_(True)
    fmap.requires_grad_(True)
    coords.requires_grad_(True)

    def f(gm, fm, co):
        return correlation(gm, pyramid(fm, (1, 2)), co, kk, jj, radius=1, levels=(1, 2), chunk_bytes=1)

    assert torch.autograd.gradcheck(f, (gmap, fmap, coords), fast_mode=True)


def test_pyramid_levels():
    fmap = torch.randn(1, 2, 3, 8, 12)
    lv1, lv4 = pyramid(fmap, (1, 4))
    assert lv1.shape == (1, 2, 8, 12, 3) and lv4.shape == (1, 2, 2, 3, 3)
    torch.testing.assert_close(lv1, fmap.permute(0, 1, 3, 4, 2))
    torch.testing.assert_close(lv4[0, 1, 1, 2], fmap[0, 1, :, 4:8, 8:12].mean(dim=(1, 2)))


def test_no_edges():
    gmap, fmap, coords, kk, jj = make_inputs(0)
    out = correlation(gmap, pyramid(fmap), coords[:, :0], kk[:0], jj[:0])
    assert out.shape == (2, 0, 882)


@pytest.mark.parametrize("spread", [SPREAD, SPREAD + 1])
def test_shared_and_per_pixel_windows_agree(spread):
    """Patches right at the spread limit of the shared window, and just past it."""
    gmap, fmap, coords, kk, jj = make_inputs(11, h=16, w=16)
    coords[:, :, 0, :, 0] = coords[:, :, 0, :, 2] - spread
    levels = pyramid(fmap, (1,))
    got = correlation(gmap, levels, coords, kk, jj, levels=(1,))
    want = correlation(gmap, levels, coords, kk, jj, levels=(1,), spread=-1)  # all per-pixel
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("radius,levels", [(3, (1, 4)), (2, (1, 4)), (0, (1,))])
def test_numba_kernel_matches_brute_force(radius, levels):
    gmap, fmap, coords, kk, jj = make_inputs(radius + 20)
    got = correlation(gmap.float(), pyramid(fmap.float(), levels), coords.float(), kk, jj, radius=radius,
                      levels=levels, kernel="numba")
    want = brute_force(gmap, fmap, coords.float().double(), kk, jj, radius, levels)
    torch.testing.assert_close(got.double(), want, rtol=1e-4, atol=1e-4)


def test_numba_and_torch_kernels_agree_on_a_tracker_sized_graph():
    gmap, fmap, coords, kk, jj = make_inputs(3, b=1, n=8, m=200, e=1500, c=32, h=45, w=60)
    args = (gmap.float(), pyramid(fmap.float(), (1, 4)), coords.float(), kk, jj)
    coords_nan = args[2].clone()
    coords_nan[0, 7, 0, 1, 1] = float("nan")
    coords_nan[0, 9] = 1e30
    for co in (args[2], coords_nan):
        fast = correlation(args[0], args[1], co, kk, jj, radius=2, kernel="numba")
        ref = correlation(args[0], args[1], co, kk, jj, radius=2, kernel="torch")
        torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-4, equal_nan=True)
    assert torch.isnan(fast[0, 7]).any() and not torch.isnan(fast[0, 8]).any()
    assert torch.count_nonzero(fast[0, 9]) == 0


def test_auto_kernel_keeps_gradients():
    gmap, fmap, coords, kk, jj = make_inputs(4)
    gmap = gmap.float().requires_grad_(True)
    out = correlation(gmap, pyramid(fmap.float()), coords.float(), kk, jj, kernel="torch")
    out.sum().backward()
    assert gmap.grad is not None and gmap.grad.abs().sum() > 0
    moving = coords.float().requires_grad_(True)
    with pytest.raises(ValueError, match="coordinates without gradient"):
        correlation(gmap, pyramid(fmap.float()), moving, kk, jj, kernel="numba")
    moving_out = correlation(gmap, pyramid(fmap.float()), moving, kk, jj)  # auto: torch, for the coordinates
    moving_out.sum().backward()
    assert moving.grad is not None and moving.grad.abs().sum() > 0
    with torch.no_grad():  # a network's weights under no_grad: the numba path
        fast = correlation(gmap, pyramid(fmap.float()), coords.float(), kk, jj, kernel="numba")
    torch.testing.assert_close(fast, out.detach(), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("radius,levels", [(3, (1, 4)), (2, (1, 4)), (0, (1,))])
def test_numba_backward_matches_torch(radius, levels):
    """Gradients of the patch features and of the feature maps (through the pyramid) from the
    numba backward kernel against autograd through the torch path; NaN and far-away pixels, and
    windows partly outside the map, included."""
    gmap, fmap, coords, kk, jj = make_inputs(radius + 30, b=2, n=3, m=6, e=40, c=8, h=12, w=16)
    coords = coords.float()
    coords[0, 3, 0, 1, 1] = float("nan")
    coords[1, 5] = 1e30
    gen = torch.Generator().manual_seed(7)
    grads = {}
    for kernel in ("torch", "numba"):
        g = gmap.float().requires_grad_(True)
        f = fmap.float().requires_grad_(True)
        out = correlation(g, pyramid(f, levels), coords, kk, jj, radius=radius, levels=levels, kernel=kernel)
        weights = torch.randn(out.shape, generator=gen) if kernel == "torch" else weights
        keep = torch.isfinite(out)  # NaN pixels: no gradient to compare
        (torch.where(keep, out, 0) * weights).sum().backward()
        grads[kernel] = (g.grad, f.grad)
    for a, b in zip(grads["torch"], grads["numba"]):
        assert torch.isfinite(b).all() and b.abs().sum() > 0
        torch.testing.assert_close(b, torch.nan_to_num(a), rtol=1e-4, atol=1e-4)
