import dataclasses

import pytest
import torch

from eventvo import ConfigError
from eventvo.model import DEVONet, ModelConfig, can_widen, widen


def narrow_net() -> DEVONet:
    torch.manual_seed(0)
    cfg = ModelConfig(encoder_dim=4, matching_dim=8, context_dim=16, scorer_dims=(2, 2, 2), corr_radius=2)
    net = DEVONet(cfg)
    with torch.no_grad():
        # Non-zero biases everywhere, so that a wrongly placed old block would show.
        for name, p in net.named_parameters():
            if name.endswith("bias"):
                p.uniform_(-0.2, 0.2)
    return net.eval()


def wide_config(net: DEVONet, **sizes) -> ModelConfig:
    return dataclasses.replace(net.config, **(sizes or {"encoder_dim": 8, "matching_dim": 16}))


def patchify(net: DEVONet, voxel: torch.Tensor):
    return net.patchify(voxel, patches_per_frame=8, generator=torch.Generator().manual_seed(3))


def test_widened_network_computes_the_same_features_and_patches():
    net = narrow_net()
    wide = widen(net, wide_config(net)).eval()
    voxel = torch.randn(2, 5, 48, 64)
    a, b = patchify(net, voxel), patchify(wide, voxel)
    c = net.config.matching_dim
    assert b.fmap.shape[1] == 16
    torch.testing.assert_close(b.fmap[:, :c], a.fmap, rtol=0, atol=1e-6)
    torch.testing.assert_close(b.imap, a.imap, rtol=0, atol=1e-6)
    torch.testing.assert_close(b.score_map, a.score_map, rtol=0, atol=0)
    assert torch.equal(b.patches, a.patches)
    # The new matching channels are small but alive.
    ratio = b.fmap[:, c:].abs().mean() / a.fmap.abs().mean()
    assert 0.005 < ratio < 0.2


def test_widened_network_keeps_the_correlation_and_the_update():
    net = narrow_net()
    wide = widen(net, wide_config(net)).eval()
    voxel = torch.randn(2, 5, 48, 64)
    outs = []
    for model in (net, wide):
        p = patchify(model, voxel)
        levels = model.pyramid(p.fmap.unsqueeze(0))
        gmap = p.gmap.reshape(1, -1, *p.gmap.shape[2:])
        m = p.gmap.shape[1]
        kk = torch.arange(2 * m)
        jj = 1 - kk // m
        coords = p.patches.reshape(1, -1, 3, 3, 3)[:, :, :2] + 0.3
        corr = model.correlation(gmap, levels, coords, kk, jj)
        hidden = torch.zeros(1, kk.numel(), model.config.context_dim)
        imap = p.imap.reshape(1, -1, model.config.context_dim)
        outs.append((corr, *model.update(hidden, imap[:, kk], corr, kk // m, jj, kk)))
    (corr_a, *upd_a), (corr_b, *upd_b) = outs
    # Only the new matching channels change the correlation, by well under a percent.
    assert (corr_b - corr_a).abs().max() < 0.01 * corr_a.abs().max()
    for x, y in zip(upd_a, upd_b):
        torch.testing.assert_close(y, x, rtol=0.02, atol=0.02)


def test_new_channels_get_gradients():
    net = narrow_net()
    wide = widen(net, wide_config(net)).train()
    p = patchify(wide, torch.randn(2, 5, 48, 64))
    (p.fmap[0] * p.fmap[1]).sum().backward()
    old_out, old_in = 8, 8  # matching channels, second-stage channels of the narrow network
    grad = wide.patchify.fnet.conv2.weight.grad
    assert grad[old_out:].abs().sum() > 0  # new matching channels
    assert grad[:old_out, old_in:].abs().sum() > 0  # old channels reading new second-stage ones


def test_only_encoder_and_matching_widths_may_grow():
    net = narrow_net()
    assert can_widen(net.config, net.config)
    assert can_widen(net.config, wide_config(net, encoder_dim=6))
    for bad in ({"context_dim": 32}, {"encoder_dim": 2}, {"corr_radius": 3}):
        cfg = dataclasses.replace(net.config, **bad)
        assert not can_widen(net.config, cfg)
        with pytest.raises(ConfigError, match="only encoder_dim and matching_dim may grow"):
            widen(net, cfg)
