"""The unrolled training forward: graph growth, phases, determinism, gradients."""

import pytest
import torch

from eventvo.model import DEVONet, ModelConfig
from eventvo.train import AugmentConfig, ClipDataset, DataConfig, UnrollConfig, UnrolledDEVO


@pytest.fixture(scope="module")
def batch(tiny_data):
    ds = ClipDataset([tiny_data], DataConfig(frames=6), AugmentConfig(), bins=5, seed=1)
    return torch.utils.data.default_collate([ds[0]])


def _model(m: int = 8, **unroll) -> UnrolledDEVO:
    torch.manual_seed(0)
    cfg = ModelConfig.preset("compact")
    return UnrolledDEVO(DEVONet(cfg).train(), UnrollConfig(**{"iterations": 6, "init_frames": 4, **unroll}), m)


def _run(model, batch, seed=0, **kw):
    g = torch.Generator().manual_seed(seed)
    return model(batch["voxels"], batch["poses"], batch["disps"], batch["intrinsics"], generator=g, **kw)


def test_graph_grows_one_frame_per_iteration(batch):
    m, init, frames = 8, 4, 6
    out = _run(_model(m, edge_drop_prob=0.0), batch)
    assert len(out.iterations) == 6
    assert [it.poses.shape[1] for it in out.iterations] == [4, 4, 4, 4, 5, 6]
    # every patch of the first frames to every one of them, then per new frame n: all older
    # patches to it and its patches to frames 0..n
    expected = init * m * init + sum(n * m + m * (n + 1) for n in range(init, frames))
    assert out.edges == expected
    last = out.iterations[-1]
    assert last.coords.shape[2:] == (3, 3, 2) and last.coords.shape == last.coords_gt.shape
    assert last.valid.shape == last.coords.shape[:2]
    assert out.score is not None and out.score.scores.shape == (1, frames * m)
    assert out.score_map.shape[:2] == (1, frames)


def test_structure_only_keeps_the_ground_truth_poses(batch):
    out = _run(_model(), batch, structure_only=True)
    for it in out.iterations:
        torch.testing.assert_close(it.poses, it.poses_gt)


def test_poses_start_at_the_identity_and_move(batch):
    out = _run(_model(), batch)
    first = out.iterations[0].poses
    assert torch.equal(first[:, 0], torch.tensor([[0.0, 0, 0, 0, 0, 0, 1]]))  # the gauge frame stays
    assert not torch.allclose(first[:, 1:], first[:, :1].expand_as(first[:, 1:]))


def test_same_generator_same_result(batch):
    model = _model()
    a, b, c = _run(model, batch, 5), _run(model, batch, 5), _run(model, batch, 6)
    assert torch.equal(a.iterations[-1].coords, b.iterations[-1].coords)
    assert not torch.equal(a.iterations[-1].coords, c.iterations[-1].coords)


def test_gradients_reach_every_part_of_the_network(batch):
    from eventvo.train import LossConfig, devo_loss

    model = _model()
    out = _run(model, batch)
    devo_loss(out, LossConfig()).total.backward()
    net = model.network
    for name in ("patchify.fnet", "patchify.inet", "patchify.scorer", "update.corr", "update.gru", "update.d", "update.w"):
        grads = [p.grad for n, p in net.named_parameters() if n.startswith(name)]
        assert grads and all(g is not None and torch.isfinite(g).all() for g in grads), name
        assert any(g.abs().sum() > 0 for g in grads), name


def test_bf16_autocast_runs_on_cpu(batch):
    model = _model(iterations=2, init_frames=4)
    model.autocast_dtype = torch.bfloat16
    out = _run(model, batch)
    assert out.iterations[-1].coords.dtype == torch.float32
    assert torch.isfinite(out.iterations[-1].coords).all()


def test_direct_mode_connects_each_patch_to_the_frames_within_the_gap(batch):
    m, frames, gap = 8, 6, 2
    model = _model(m, revisions="direct")
    out = _run(model, batch)
    # per patch of frame i: the frames j with |i - j| <= 2 (itself included)
    targets = sum(min(frames - 1, i + gap) - max(0, i - gap) + 1 for i in range(frames))
    assert out.edges == m * targets
    assert len(out.iterations) == 6
    last = out.iterations[-1]
    assert last.coords.shape[1] == m * (targets - frames)  # the flow loss skips the self edges
    assert last.poses.shape[1] == 1  # one pose: no pose loss
    assert out.score is not None and torch.isfinite(out.score.error).all()


def test_direct_mode_revisions_move_the_reprojections(batch):
    """The k-th iteration's coordinates are the starting ones plus the sum of k revisions, and
    with zero revisions they stay at the start, which lies between the patch's own pixels and the
    ground truth (noise 0)."""
    model = _model(revisions="direct", direct_noise=0.0, iterations=3)
    with torch.no_grad():
        model.network.update.d[1].weight.zero_()
        model.network.update.d[1].bias.zero_()
        out = _run(model, batch)
    first = out.iterations[0]
    for it in out.iterations[1:]:
        torch.testing.assert_close(it.coords, first.coords)
    err = (first.coords - first.coords_gt).norm(dim=-1)[first.valid]
    assert err.max() > 0.05  # not started at the truth
    with torch.no_grad():
        model.network.update.d[1].bias.fill_(0.25)
        moved = _run(model, batch)
    step = moved.iterations[2].coords - moved.iterations[1].coords
    torch.testing.assert_close(step, torch.full_like(step, 0.25))


@pytest.mark.parametrize("far_px", [7.5, 12.0, 80.0])
def test_direct_mode_far_edges_train_the_flow_only_within_reach(batch, far_px):
    """With every edge started far (zero revisions), the edges whose start is within the
    correlation's reach (8 px for the compact network) enter the flow loss and the others do not;
    the confidence residuals are the starting errors: within ±direct_far_px, mostly beyond the
    noise."""
    model = _model(revisions="direct", direct_noise=0.0, iterations=2, direct_far_rate=1.0, direct_far_px=far_px)
    reach = model.network.config.corr_reach_px
    assert reach == 8
    with torch.no_grad():
        model.network.update.d[1].weight.zero_()
        model.network.update.d[1].bias.zero_()
        out = _run(model, batch)
        near = _run(_model(revisions="direct", direct_noise=0.0, iterations=2), batch)
    assert near.iterations[-1].valid.any()
    last = out.iterations[-1]
    start = (last.coords - last.coords_gt)[..., 1, 1, :]  # zero revisions: still the starting offset
    inside = start.abs().amax(dim=-1) <= reach
    assert torch.equal(last.valid, near.iterations[-1].valid & inside)
    # The uniform start puts (reach / far_px)² of the edges within reach.
    share = last.valid.sum() / near.iterations[-1].valid.sum()
    assert abs(float(share) - min(1.0, reach / far_px) ** 2) < 0.1
    residual = out.confidence[-1].residual
    ok = torch.isfinite(residual).all(dim=-1)
    assert ok.any()
    r = residual[ok]
    assert r.abs().max() <= far_px + 1e-4
    assert r.norm(dim=-1).median() > 0.3 * far_px


@pytest.mark.slow
def test_direct_mode_learns_on_one_batch(batch):
    """The correspondence objective is learnable: 40 AdamW steps on one clip reduce the flow loss."""
    from eventvo.train import LossConfig, devo_loss

    model = _model(revisions="direct", iterations=4)
    opt = torch.optim.AdamW(model.network.parameters(), lr=2e-3)
    losses = []
    for _ in range(40):
        loss = devo_loss(_run(model, batch, seed=3), LossConfig(score_weight=0.0))
        opt.zero_grad()
        loss.total.backward()
        opt.step()
        losses.append(loss.metrics["flow"])
    assert sum(losses[-5:]) / 5 < 0.6 * sum(losses[:5]) / 5, losses


@pytest.mark.slow
def test_confidence_loss_fits_the_confidences_to_the_residuals(batch):
    """With the confidence loss alone, 60 steps on one clip give the edges that end far from the
    truth clearly lower confidences than those that end close, which they did not have before.

    Judged by a margin and a ranking, not by a threshold near the measured value: on this clip
    the mean gap goes from 0.02 to 0.20 and the share of (close, far) pairs that the
    confidences order rightly from 0.64 to 0.93 (x86 CPUs differ in the last digits)."""
    from eventvo.train import LossConfig, devo_loss

    model = _model(revisions="direct", iterations=2, direct_noise=2.0)
    opt = torch.optim.AdamW(model.network.parameters(), lr=2e-3)
    config = LossConfig(flow_weight=0.0, score_weight=0.0, confidence_weight=1.0)

    def separation(out) -> tuple[float, float]:
        """(mean confidence of the close edges minus that of the far ones, share of the
        (close, far) pairs in which the close edge has the higher confidence)."""
        terms = out.confidence[-1]
        w = terms.weight.detach().mean(dim=-1)[0]
        r = terms.residual.norm(dim=-1)[0]
        close, far = r < 1.0, ~(r < 3.0)  # far includes the edges without a valid ground truth (nan)
        assert close.any() and far.any()
        ordered = (w[close][:, None] > w[far][None, :]).double().mean()
        return float(w[close].mean() - w[far].mean()), float(ordered)

    gap_before, _ = separation(_run(model, batch, seed=3))
    for _ in range(60):
        out = _run(model, batch, seed=3)
        loss = devo_loss(out, config)
        opt.zero_grad()
        loss.total.backward()
        opt.step()
    gap_after, ordered_after = separation(out)
    assert abs(gap_before) < 0.05
    assert gap_after > 0.1
    assert ordered_after > 0.8
