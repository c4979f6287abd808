from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from eventvo import ConfigError, InputError
from eventvo.model import DEVONet, ModelConfig, SamplingConfig
from eventvo.model.encoders import Encoder, InstanceNorm, feature_size

#: The official DEVO checkpoint's parameter names and shapes, one "name (shape)" a line.
KEYS_FILE = Path(__file__).resolve().parents[1] / "data" / "devo_checkpoint_keys.txt"


def official_keys() -> dict[str, tuple[int, ...]]:
    keys = {}
    for line in KEYS_FILE.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, shape = line.split(" ", 1)
            keys[name] = tuple(int(v) for v in shape.strip("()").split(",") if v.strip())
    return keys


def small(**kw) -> ModelConfig:
    return ModelConfig(encoder_dim=8, matching_dim=16, context_dim=24, scorer_dims=(4, 4, 4), **kw)


def test_state_dict_equals_official_list():
    want = official_keys()
    got = {k: tuple(v.shape) for k, v in DEVONet(ModelConfig.preset("devo")).state_dict().items()}
    assert list(got) == list(want)
    assert got == want
    assert sum(torch.Size(s).numel() for s in got.values()) == 3_397_061


def reference_encoder(enc: Encoder, x: torch.Tensor, instance: bool) -> torch.Tensor:
    """The encoder as devo_details.md describes it, from the module's weights."""

    def norm(t):
        return F.instance_norm(t) if instance else t

    def conv(m, t):
        return F.conv2d(t, m.weight, m.bias, stride=m.stride, padding=m.padding)

    def block(b, t):
        y = F.relu(norm(conv(b.conv1, t)))
        y = F.relu(norm(conv(b.conv2, y)))
        short = t if b.downsample is None else norm(conv(b.downsample[0], t))
        return F.relu(short + y)

    t = F.relu(norm(conv(enc.conv1, x)))
    for b in (*enc.layer1, *enc.layer2):
        t = block(b, t)
    return conv(enc.conv2, t)


@pytest.mark.parametrize("norm", ["instance", "none"])
def test_encoder_matches_description(norm):
    enc = Encoder(5, 8, 12, norm=norm).double()
    assert enc.conv1.kernel_size == (7, 7) and enc.conv1.stride == (2, 2)
    assert enc.layer2[0].conv1.stride == (2, 2) and enc.layer2[0].downsample[0].kernel_size == (1, 1)
    x = torch.randn(2, 5, 37, 50, dtype=torch.float64)
    out = enc(x)
    assert out.shape == (2, 12, *feature_size(37, 50)) == (2, 12, 10, 13)
    torch.testing.assert_close(out, reference_encoder(enc, x, norm == "instance"))


def test_norms_have_no_parameters():
    net = DEVONet(small())
    norms = [m for m in net.patchify.fnet.modules() if isinstance(m, InstanceNorm)]
    assert len(norms) == 1 + 2 * 4 + 1  # stem, two per block, the stride-2 shortcut
    assert all(not list(m.parameters()) and not list(m.buffers()) for m in norms)
    assert not any(isinstance(m, InstanceNorm) for m in net.patchify.inet.modules())


@pytest.mark.parametrize("shape", [(1, 8, 90, 120), (2, 16, 45, 60), (1, 3, 5, 7)])
def test_instance_norm_kernel_matches_torch(shape):
    """Channels-last float32 without gradient takes the numba kernel; anything else torch's."""
    g = torch.Generator().manual_seed(0)
    # a mean far from zero against the spread: the two-pass variance keeps its digits
    x = (torch.randn(shape, generator=g) * torch.rand(shape[1], 1, 1, generator=g) + 30.0 * torch.randn(shape[1], 1, 1, generator=g))
    x = x.contiguous(memory_format=torch.channels_last)
    norm = InstanceNorm()
    fast = norm(x)
    assert fast.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(fast, torch.nn.functional.instance_norm(x.contiguous(), eps=1e-5), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(norm(x.contiguous()), fast, rtol=1e-4, atol=1e-4)  # the torch path
    x[0, 0, 1, 2] = float("nan")
    out = norm(x)
    assert out[0, 0].isnan().all() and torch.isfinite(out[:, 1:]).all()


@pytest.mark.parametrize("preset", ["devo", "compact"])
def test_patchify_shapes(preset):
    cfg = ModelConfig.preset(preset)
    net = DEVONet(cfg).eval()
    voxel = torch.randn(2, 5, 48, 64)
    with torch.no_grad():
        out = net.patchify(voxel, patches_per_frame=8, generator=torch.Generator().manual_seed(0))
    m, p = 8, cfg.patch_size
    assert out.fmap.shape == (2, cfg.matching_dim, 12, 16)
    assert out.gmap.shape == (2, m, cfg.matching_dim, p, p)
    assert out.imap.shape == (2, m, cfg.context_dim, 1, 1)
    assert out.patches.shape == (2, m, 3, p, p)
    assert out.scores.shape == (2, m)
    assert out.score_map.shape == (2, 10, 14)


def test_patchify_contents():
    net = DEVONet(small()).eval()
    voxel = torch.randn(1, 5, 40, 52)
    disps = torch.rand(1, 10, 13)
    with torch.no_grad():
        out = net.patchify(voxel, patches_per_frame=8, generator=torch.Generator().manual_seed(3), disps=disps)
        fmap = net.patchify.fnet(voxel) / 4
        ctx = net.patchify.inet(voxel) / 4
    torch.testing.assert_close(out.fmap, fmap)
    for k in range(8):
        cx, cy = int(out.patches[0, k, 0, 1, 1]), int(out.patches[0, k, 1, 1, 1])
        assert 1 <= cx <= 13 - 2 and 1 <= cy <= 10 - 2
        torch.testing.assert_close(out.gmap[0, k], fmap[0, :, cy - 1 : cy + 2, cx - 1 : cx + 2])
        torch.testing.assert_close(out.imap[0, k, :, 0, 0], ctx[0, :, cy, cx])
        assert out.patches[0, k, 0].tolist() == [[cx - 1, cx, cx + 1]] * 3
        assert out.patches[0, k, 1].tolist() == [[cy - 1] * 3, [cy] * 3, [cy + 1] * 3]
        torch.testing.assert_close(out.patches[0, k, 2], disps[0, cy - 1 : cy + 2, cx - 1 : cx + 2])
        # The patch's score is the score-map value one pixel up-left of its centre.
        torch.testing.assert_close(out.scores[0, k], out.score_map[0, cy - 1, cx - 1])


def test_default_method_follows_mode():
    net = DEVONet(small(sampling=SamplingConfig(method="top_p", train_method="random")))
    voxel = torch.randn(1, 5, 48, 64)
    with torch.no_grad():
        a = net.eval().patchify(voxel, patches_per_frame=4).patches
        b = net.eval().patchify(voxel, patches_per_frame=4).patches
        assert torch.equal(a, b)  # top_p is deterministic
        g = torch.Generator().manual_seed(0)
        c = net.train().patchify(voxel, patches_per_frame=4, generator=g).patches
        g = torch.Generator().manual_seed(0)
        x = torch.randint(0, 14, (1, 4), generator=g) + 1
        assert torch.equal(c[0, :, 0, 1, 1], x[0].float())


@pytest.mark.parametrize("score_map", ["gradient", "none"])
def test_other_score_sources(score_map):
    sampling = SamplingConfig(method="random", train_method="random") if score_map == "none" else SamplingConfig()
    net = DEVONet(small(score_map=score_map, sampling=sampling)).eval()
    assert net.patchify.scorer is None
    assert not any(k.startswith("patchify.scorer") for k in net.state_dict())
    with torch.no_grad():
        out = net.patchify(torch.randn(2, 5, 48, 64), patches_per_frame=8)
    assert out.patches.shape == (2, 8, 3, 3, 3)
    assert (out.scores is None) == (score_map == "none")
    if score_map == "none":
        with pytest.raises(ConfigError, match="needs a score map"):
            net.patchify(torch.randn(1, 5, 48, 64), method="top_p")


def test_patchify_rejects_bad_input():
    net = DEVONet(small()).eval()
    with pytest.raises(InputError, match=r"shape \(B, 5, H, W\)"):
        net.patchify(torch.randn(5, 48, 64))
    with pytest.raises(InputError, match="too small"):
        net.patchify(torch.randn(1, 5, 8, 64))


def test_gradients_flow_through_patchify_corr_update():
    torch.manual_seed(0)
    cfg = small()
    net = DEVONet(cfg).train()
    voxel = torch.randn(3, 5, 48, 64)
    out = net.patchify(voxel, patches_per_frame=6, generator=torch.Generator().manual_seed(1))
    n, m = 3, 6
    kk = torch.arange(n * m).repeat_interleave(n)
    jj = torch.arange(n).repeat(n * m)
    ii = kk // m
    gmap = out.gmap.reshape(1, n * m, *out.gmap.shape[2:])
    imap = out.imap.reshape(1, n * m, -1)
    patches = out.patches.reshape(1, n * m, 3, 3, 3)
    coords = patches[:, kk, :2] + 0.3  # a made-up reprojection
    levels = net.pyramid(out.fmap[None])
    corr = net.correlation(gmap, levels, coords, kk, jj)
    assert corr.shape == (1, kk.numel(), cfg.corr_dim)
    hidden = torch.zeros(1, kk.numel(), cfg.context_dim)
    hidden, delta, weight = net.update(hidden, imap[:, kk], corr, ii, jj, kk)
    loss = delta.square().mean() + weight.mean() + hidden.square().mean() - torch.log(out.scores).mean()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
    assert net.patchify.fnet.conv1.weight.grad.abs().sum() > 0
    assert net.patchify.scorer.scorer[0].weight.grad.abs().sum() > 0
