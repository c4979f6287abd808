import pytest
import torch
import torch.nn.functional as F

from eventvo.model.update import (
    GradientClip,
    UpdateOperator,
    group_index,
    scatter_softmax_sum,
    trajectory_neighbours,
)


def random_graph(seed, patches=6, frames=7, edges=25):
    g = torch.Generator().manual_seed(seed)
    pairs = torch.randperm(patches * frames, generator=g)[:edges]
    kk, jj = pairs // frames, pairs % frames
    ii = torch.randint(0, frames, (patches,), generator=g)[kk]
    return ii, jj, kk


def loop_neighbours(kk, jj):
    prev, nxt = [-1] * len(kk), [-1] * len(kk)
    for k in set(kk.tolist()):
        idx = sorted((i for i in range(len(kk)) if kk[i] == k), key=lambda i: (jj[i].item(), i))
        for a, b in zip(idx[:-1], idx[1:]):
            nxt[a], prev[b] = b, a
    return torch.tensor(prev), torch.tensor(nxt)


@pytest.mark.parametrize("seed", range(5))
def test_trajectory_neighbours_match_loop(seed):
    _, jj, kk = random_graph(seed)
    if seed % 2:  # repeated (patch, frame) pairs: ties go by edge order
        kk, jj = torch.cat([kk, kk[:7]]), torch.cat([jj, jj[:7]])
    want_prev, want_next = loop_neighbours(kk, jj)
    prev, nxt = trajectory_neighbours(kk, jj)
    assert torch.equal(prev, want_prev) and torch.equal(nxt, want_next)


def test_neighbours_ignore_frame_gaps():
    kk = torch.tensor([0, 0, 0, 1])
    jj = torch.tensor([9, 1, 4, 2])
    prev, nxt = trajectory_neighbours(kk, jj)
    assert prev.tolist() == [2, -1, 1, -1] and nxt.tolist() == [-1, 2, 0, -1]


def test_group_index_has_no_collisions():
    ii = torch.tensor([0, 1, 12345, 0, 1])
    jj = torch.tensor([12345, 0, 0, 12345, 1])
    group, n = group_index(ii, jj)
    assert n == 4
    assert group[0] == group[3] and len(set(group[[0, 1, 2, 4]].tolist())) == 4


def test_scatter_softmax_sum_matches_loop():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 9, 4, generator=g, dtype=torch.float64) * 30  # large: needs the max shift
    values = torch.randn(2, 9, 4, generator=g, dtype=torch.float64)
    group = torch.tensor([0, 2, 1, 0, 2, 2, 0, 1, 3])
    got = scatter_softmax_sum(logits, values, group, 4)
    for gi in range(4):
        members = group == gi
        w = torch.softmax(logits[:, members], dim=1)
        torch.testing.assert_close(got[:, gi], (w * values[:, members]).sum(dim=1))


@pytest.mark.parametrize("edges,channels,groups", [(9, 4, 4), (500, 64, 37), (1, 3, 1)])
def test_scatter_softmax_sum_numba_matches_torch(edges, channels, groups):
    g = torch.Generator().manual_seed(edges)
    logits = torch.randn(2, edges, channels, generator=g) * 30
    values = torch.randn(2, edges, channels, generator=g)
    group = torch.cat([torch.arange(groups), torch.randint(0, groups, (edges - groups,), generator=g)])
    fast = scatter_softmax_sum(logits, values, group, groups)  # float32, no gradient: numba
    reference = scatter_softmax_sum(logits.requires_grad_(), values, group, groups)  # torch ops
    torch.testing.assert_close(fast, reference.detach(), rtol=1e-5, atol=1e-6)


def test_scatter_softmax_sum_numba_propagates_nan():
    logits = torch.zeros(1, 4, 2)
    logits[0, 1, 0] = float("nan")
    values = torch.ones(1, 4, 2)
    group = torch.tensor([0, 0, 1, 1])
    out = scatter_softmax_sum(logits, values, group, 2)
    assert torch.isnan(out[0, 0, 0]) and torch.isfinite(out[0, 0, 1]) and torch.isfinite(out[0, 1]).all()
    assert torch.equal(torch.isnan(out), torch.isnan(scatter_softmax_sum(logits.requires_grad_(), values, group, 2)))


def reference_update(op: UpdateOperator, net, inp, corr, ii, jj, kk):
    """The operator as devo_details.md describes it, with explicit loops for graph operations."""
    eps = 1e-3

    def ln(x, m):
        return F.layer_norm(x, (x.shape[-1],), m.weight, m.bias, eps)

    def agg(mod, x, keys):
        out = torch.zeros_like(x)
        for key in set(keys):
            members = torch.tensor([k == key for k in keys])
            w = torch.softmax(mod.g(x[:, members]), dim=1)
            out[:, members] = mod.h((mod.f(x[:, members]) * w).sum(dim=1, keepdim=True))
        return out

    def gated(mod, x):
        return x + torch.sigmoid(mod.gate[0](x)) * mod.res[2](torch.relu(mod.res[0](x)))

    c = op.corr
    corr_feat = c[5](torch.relu(ln(c[2](torch.relu(c[0](corr))), c[3])))
    net = ln(net + inp + corr_feat, op.norm)
    prev, nxt = loop_neighbours(kk, jj)
    for mod, nb in ((op.c1, prev), (op.c2, nxt)):
        msg = torch.stack([net[:, i] if i >= 0 else torch.zeros_like(net[:, 0]) for i in nb.tolist()], dim=1)
        net = net + mod[2](torch.relu(mod[0](msg)))
    net = net + agg(op.agg_kk, net, kk.tolist())
    net = net + agg(op.agg_ij, net, list(zip(ii.tolist(), jj.tolist())))
    net = gated(op.gru[3], ln(gated(op.gru[1], ln(net, op.gru[0])), op.gru[2]))
    delta = op.d[1](torch.relu(net))
    weight = torch.sigmoid(op.w[1](torch.relu(net)))
    return net, delta, weight


def test_update_matches_reference():
    torch.manual_seed(0)
    op = UpdateOperator(dim=16, corr_dim=20).double().eval()
    for p in op.parameters():
        torch.nn.init.normal_(p, std=0.3)
    ii, jj, kk = random_graph(3)
    e = kk.numel()
    g = torch.Generator().manual_seed(1)
    net = torch.randn(1, e, 16, generator=g, dtype=torch.float64)
    inp = torch.randn(1, e, 16, generator=g, dtype=torch.float64)
    corr = torch.randn(1, e, 20, generator=g, dtype=torch.float64)
    got = op(net, inp, corr, ii, jj, kk)
    want = reference_update(op, net, inp, corr, ii, jj, kk)
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b)
    assert got[0].shape == (1, e, 16) and got[1].shape == (1, e, 2) and got[2].shape == (1, e, 2)
    assert ((got[2] > 0) & (got[2] < 1)).all()


def test_layer_norm_eps():
    op = UpdateOperator(dim=8, corr_dim=10)
    norms = [m for m in op.modules() if isinstance(m, torch.nn.LayerNorm)]
    assert len(norms) == 4 and all(m.eps == 1e-3 for m in norms)


def test_gradient_clip_only_in_training():
    clip = GradientClip()
    x = torch.tensor([1.0, 2.0, 3.0], requires_grad=True)
    (clip(x) * torch.tensor([5.0, -5.0, 0.001])).sum().backward()
    assert x.grad.tolist() == pytest.approx([0.01, -0.01, 0.001])
    x.grad = None
    y = clip(x)
    y.backward(torch.tensor([float("nan"), 1.0, -1.0]))
    assert x.grad.tolist() == pytest.approx([0.0, 0.01, -0.01])
    clip.eval()
    x.grad = None
    (clip(x) * 5).sum().backward()
    assert x.grad.tolist() == [5.0, 5.0, 5.0]


@pytest.mark.parametrize("training", [True, False])
def test_output_gradients_are_clamped_in_training(training):
    op = UpdateOperator(dim=8, corr_dim=10).train(training)
    ii, jj, kk = random_graph(0)
    e = kk.numel()
    _, delta, weight = op(torch.zeros(1, e, 8), torch.randn(1, e, 8), torch.randn(1, e, 10), ii, jj, kk)
    (delta * 1e6).sum().backward()
    # The bias gradient of d's linear layer sums the (clamped) gradient reaching its output.
    want = e * (0.01 if training else 1e6)
    torch.testing.assert_close(op.d[1].bias.grad, torch.full((2,), want))
