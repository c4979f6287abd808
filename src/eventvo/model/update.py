"""The recurrent update operator of DEVO (DPVO's), with torch's own scatter operations (and a
numba kernel for the soft aggregation on a CPU when no gradient is needed).

Every edge e = (patch kk[e] from frame ii[e], seen in frame jj[e]) carries a hidden state. One
update mixes in the edge's context and correlation features, messages from the previous and next
edge along the patch's trajectory, soft aggregations over the edges of the same patch and of the
same frame pair, and two gated residual layers; it predicts a flow revision and a confidence.
Layer names and shapes are those of the official checkpoint (``update.*``).
"""

from __future__ import annotations


import numpy as np
import torch
from torch import Tensor, nn

from ..kernels import index_array, numba_applies
from ..kernels.network import softmax_sum_kernel

#: LayerNorm epsilon of every norm in the operator (the official value).
NORM_EPS = 1e-3
#: Gradient clamp on the operator's outputs in training.
GRAD_CLIP = 0.01


class _ClampGrad(torch.autograd.Function):
    """Identity whose backward replaces NaN by 0 and clamps the gradient to ±GRAD_CLIP."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        return torch.nan_to_num(grad, nan=0.0).clamp(-GRAD_CLIP, GRAD_CLIP)


class GradientClip(nn.Module):
    """Clamps the gradient flowing back through it (NaN -> 0, ±0.01), only in training mode."""

    def forward(self, x: Tensor) -> Tensor:
        if self.training and torch.is_grad_enabled():
            return _ClampGrad.apply(x)
        return x


class GatedResidual(nn.Module):
    """x + sigmoid(gate(x)) * res(x), res = Linear ReLU Linear."""

    def __init__(self, dim: int):
        super().__init__()
        self.gate = nn.Sequential(nn.Linear(dim, dim), nn.Sigmoid())
        self.res = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))

    def forward(self, x: Tensor) -> Tensor:
        return x + self.gate(x) * self.res(x)


def group_index(*keys: Tensor) -> tuple[Tensor, int]:
    """Dense group id (E,) of every edge for the groups of equal key tuples, and the group count.

    Ids follow the sorted order of the key tuples.

    Args:
        keys: (E,) non-negative int64 keys (e.g. kk, or ii and jj).
    """
    key = keys[0]
    for k in keys[1:]:
        # Mixed radix: exact for non-negative keys, unlike a fixed multiplier.
        key = key * (int(k.max()) + 1 if k.numel() else 1) + k
    uniq, inverse = torch.unique(key, return_inverse=True)
    return inverse, uniq.numel()


def scatter_softmax_sum(weights_logits: Tensor, values: Tensor, group: Tensor, groups: int) -> Tensor:
    """Per group and channel: sum over the group's edges of values * softmax(logits).

    Args:
        weights_logits: (B, E, D) logits g(x).
        values: (B, E, D) values f(x).
        group: (E,) group id in [0, groups).

    Returns:
        (B, groups, D).
    """
    b, e, d = weights_logits.shape
    if numba_applies(weights_logits, values):
        return _numba_softmax_sum(weights_logits, values, group, groups)
    idx = group.view(1, e, 1).expand(b, e, d)
    # The softmax is shift-invariant: the detached group maximum only keeps exp() in range.
    peak = weights_logits.new_full((b, groups, d), float("-inf"))
    peak = peak.scatter_reduce(1, idx, weights_logits.detach(), reduce="amax", include_self=True)
    ex = torch.exp(weights_logits - peak.gather(1, idx))
    den = weights_logits.new_zeros(b, groups, d).index_add(1, group, ex)
    num = weights_logits.new_zeros(b, groups, d).index_add(1, group, values * ex)
    return num / den


def _numba_softmax_sum(logits: Tensor, values: Tensor, group: Tensor, groups: int) -> Tensor:
    """:func:`scatter_softmax_sum` by :func:`softmax_sum_kernel` (same shapes and values up to
    rounding; NaN and infinite logits give NaN for their group and channel, as there)."""
    lg = np.ascontiguousarray(logits.detach().numpy())
    vl = np.ascontiguousarray(values.detach().numpy())
    gr = index_array(group)
    out = np.empty((lg.shape[0], groups, lg.shape[2]), dtype=np.float32)
    for i in range(lg.shape[0]):
        softmax_sum_kernel(lg[i], vl[i], gr, out[i])
    return torch.from_numpy(out)


class SoftAgg(nn.Module):
    """Soft aggregation over groups of edges: h(sum_group f(x) * softmax_group(g(x))), copied back
    to every edge of the group."""

    def __init__(self, dim: int):
        super().__init__()
        self.f = nn.Linear(dim, dim)
        self.g = nn.Linear(dim, dim)
        self.h = nn.Linear(dim, dim)

    def forward(self, x: Tensor, group: Tensor, groups: int) -> Tensor:
        """x (B, E, D), group (E,) dense ids -> (B, E, D)."""
        y = scatter_softmax_sum(self.g(x), self.f(x), group, groups)
        return self.h(y)[:, group]


def trajectory_neighbours(kk: Tensor, jj: Tensor) -> tuple[Tensor, Tensor]:
    """Previous and next edge of every edge along its patch's trajectory.

    The edges of each patch kk are ordered by target frame jj (ties by edge order); an edge's
    previous/next neighbour is the edge before/after it in that order, -1 at the ends.

    Args:
        kk, jj: (E,) int64.

    Returns:
        prev, next: (E,) int64 edge indices or -1.
    """
    e = kk.numel()
    prev = torch.full_like(kk, -1)
    nxt = torch.full_like(kk, -1)
    if e == 0:
        return prev, nxt
    order = torch.sort(jj, stable=True).indices
    order = order[torch.sort(kk[order], stable=True).indices]
    same = kk[order[1:]] == kk[order[:-1]]
    prev[order[1:][same]] = order[:-1][same]
    nxt[order[:-1][same]] = order[1:][same]
    return prev, nxt


class UpdateOperator(nn.Module):
    """One recurrent update of the edges' hidden states.

    Args:
        dim: hidden size (= context feature size).
        corr_dim: length of an edge's correlation feature.
    """

    def __init__(self, dim: int = 384, corr_dim: int = 882):
        super().__init__()
        self.c1 = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.c2 = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.norm = nn.LayerNorm(dim, eps=NORM_EPS)
        self.agg_kk = SoftAgg(dim)
        self.agg_ij = SoftAgg(dim)
        self.gru = nn.Sequential(
            nn.LayerNorm(dim, eps=NORM_EPS),
            GatedResidual(dim),
            nn.LayerNorm(dim, eps=NORM_EPS),
            GatedResidual(dim),
        )
        self.corr = nn.Sequential(
            nn.Linear(corr_dim, dim),
            nn.ReLU(inplace=True),
            nn.Linear(dim, dim),
            nn.LayerNorm(dim, eps=NORM_EPS),
            nn.ReLU(inplace=True),
            nn.Linear(dim, dim),
        )
        self.d = nn.Sequential(nn.ReLU(inplace=False), nn.Linear(dim, 2), GradientClip())
        self.w = nn.Sequential(nn.ReLU(inplace=False), nn.Linear(dim, 2), GradientClip(), nn.Sigmoid())

    def forward(
        self, net: Tensor, inp: Tensor, corr: Tensor, ii: Tensor, jj: Tensor, kk: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Update the hidden states of E edges.

        Args:
            net: (B, E, D) hidden states (zeros for new edges).
            inp: (B, E, D) context feature of each edge's patch (``imap[:, kk]``).
            corr: (B, E, corr_dim) correlation features.
            ii: (E,) source frame of each edge's patch.
            jj: (E,) target frame.
            kk: (E,) patch index.

        Returns:
            net: (B, E, D) new hidden states.
            delta: (B, E, 2) flow revision of the patch centre, 1/4-resolution pixels.
            weight: (B, E, 2) confidence in (0, 1) of each flow component.
        """
        net = self.norm(net + inp + self.corr(corr))
        prev, nxt = trajectory_neighbours(kk, jj)
        net = net + self.c1(_neighbour_states(net, prev))
        net = net + self.c2(_neighbour_states(net, nxt))
        net = net + self.agg_kk(net, *group_index(kk))
        net = net + self.agg_ij(net, *group_index(ii, jj))
        net = self.gru(net)
        return net, self.d(net), self.w(net)


def _neighbour_states(net: Tensor, neighbour: Tensor) -> Tensor:
    """net[:, neighbour], zero where the neighbour is -1."""
    mask = (neighbour >= 0).to(net.dtype).view(1, -1, 1)
    return mask * net[:, neighbour.clamp(min=0)]


__all__ = [
    "GatedResidual",
    "GradientClip",
    "SoftAgg",
    "UpdateOperator",
    "group_index",
    "scatter_softmax_sum",
    "trajectory_neighbours",
]
