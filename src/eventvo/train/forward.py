"""The training-time forward: the network and bundle adjustment unrolled over a clip.

This is DPVO / DEVO's ``forward`` in training mode:

1. every voxel grid of the clip is patchified (``3p_random`` patch selection in training mode),
   the patches get the ground-truth inverse depth (for the ground-truth flow) and a copy gets
   random initial inverse depths in [0, 1);
2. the patch graph starts with the first ``init_frames`` frames, every patch connected to every
   one of them (its own frame included); all poses start at the identity, or at the ground
   truth in the structure-only phase;
3. each iteration reprojects the patches, computes the correlation, runs the update operator
   and ``ba_iterations`` Gauss-Newton steps of bundle adjustment (poses of frames 1..n-1 and the
   patch depths, or the depths only); poses and depths enter each iteration detached, so the
   gradient of an iteration's loss flows through that iteration's update and BA (and the
   hidden state carried over from earlier ones);
4. after the first ``init_frames`` iterations one frame joins per iteration: its pose is the
   previous frame's, its patches get the median depth of the two previous frames, edges connect
   it with all earlier patches and its patches with all frames so far; with probability
   ``edge_drop_prob`` the edges of frame n - 4 are removed (as keyframe removal would).

Per iteration the output keeps what the losses need: the predicted and ground-truth
reprojections of the edges with 0 < |i - j| <= ``flow_max_gap``, and the predicted and
ground-truth poses of the frames in the graph; after the last iteration also the terms of the
score loss over the edges with 0 < |i - j| <= ``score_max_gap``.

With ``revisions: direct`` (correspondence pre-training) steps 2-4 are replaced: no poses, no BA,
each patch connected to the frames within ``flow_max_gap`` of its own, and the revisions added to
the reprojections themselves (:meth:`UnrolledDEVO._forward_direct`).

Geometry and BA always run in float32; the network runs under bf16 autocast when asked (GPU).
"""

from __future__ import annotations

import contextlib
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ..ba import BARules, bundle_adjust
from ..geometry.lie import se3_identity, se3_inverse
from ..geometry.projective import transform
from ..model.encoders import feature_size
from ..model.network import DEVONet
from .config import UnrollConfig

#: Feature maps are at 1/4 of the voxel grid's resolution.
FEATURE_STRIDE = 4


class IterationOutput(NamedTuple):
    """One iteration's tensors for the flow and pose losses.

    Attributes:
        coords: (B, E, P, P, 2) predicted reprojection of the flow-loss edges' patch pixels
            (1/4-resolution px), differentiable.
        coords_gt: (B, E, P, P, 2) the same with ground-truth poses and depths.
        valid: (B, E) bool, the ground-truth reprojection of the patch centre is valid.
        poses: (B, n, 7) predicted world-to-camera poses of the n frames in the graph.
        poses_gt: (B, n, 7) their ground truth.
    """

    coords: Tensor
    coords_gt: Tensor
    valid: Tensor
    poses: Tensor
    poses_gt: Tensor


class ScoreTerms(NamedTuple):
    """The last iteration's tensors for the score loss (edges 0 < |i - j| <= score_max_gap).

    Attributes:
        error: (B, E) flow error of each edge (smallest over its patch pixels), detached.
        weight: (B, E) BA confidence of each edge (mean of its two components), detached.
        valid: (B, E) bool ground-truth validity.
        kk: (E,) patch of each edge.
        scores: (B, M_total) score of every patch of the clip, differentiable.
    """

    error: Tensor
    weight: Tensor
    valid: Tensor
    kk: Tensor
    scores: Tensor


class ConfidenceTerms(NamedTuple):
    """One iteration's tensors for the confidence loss (``revisions: direct`` only).

    Attributes:
        weight: (B, E, 2) predicted confidence of each edge's two flow components, differentiable.
        residual: (B, E, 2) error of the revised patch-centre reprojection against the ground
            truth (1/4-resolution px), detached; ``nan`` where the ground truth is not valid.
    """

    weight: Tensor
    residual: Tensor


class UnrollOutput(NamedTuple):
    """Result of :meth:`UnrolledDEVO.forward`.

    Attributes:
        iterations: one :class:`IterationOutput` per update iteration.
        score: the score-loss terms, or None for a network without score map.
        score_map: (B, N, hs, ws) detached score maps (for logging), or None.
        edges: number of edges in the graph after the last iteration.
        confidence: one :class:`ConfidenceTerms` per iteration with ``revisions: direct``, empty
            with BA (where the pose loss trains the confidences through BA).
    """

    iterations: list[IterationOutput]
    score: ScoreTerms | None
    score_map: Tensor | None
    edges: int
    confidence: tuple[ConfidenceTerms, ...] = ()


class _Features(NamedTuple):
    """The network's features of B clips of N grids with M patches each (M_total = N * M).

    Attributes:
        gmap: (B, M_total, matching_dim, P, P) patch matching features.
        imap: (B, M_total, context_dim) context features.
        levels: the correlation pyramid, per level (B, N, h_l, w_l, matching_dim).
        patches: (B, M_total, 3, P, P) patch pixels (1/4 resolution) with ground-truth inverse depth.
        scores: (B, M_total) differentiable patch scores, or None.
        score_map: (B, N, hs, ws) detached score maps, or None.
    """

    gmap: Tensor
    imap: Tensor
    levels: list[Tensor]
    patches: Tensor
    scores: Tensor | None
    score_map: Tensor | None


def _meshgrid(a: Tensor, b: Tensor) -> tuple[Tensor, Tensor]:
    """All pairs (a_i, b_j), a outermost: two (len(a) * len(b),) tensors."""
    x, y = torch.meshgrid(a, b, indexing="ij")
    return x.reshape(-1), y.reshape(-1)


def min_pixel_error(coords: Tensor, coords_gt: Tensor) -> Tensor:
    """(B, E, P, P, 2) x 2 -> (B, E): the smallest distance over each edge's patch pixels."""
    return (coords - coords_gt).norm(dim=-1).flatten(2).min(dim=-1).values


class UnrolledDEVO(nn.Module):
    """A :class:`DEVONet` with the training-time unrolled forward (wrap this in DDP).

    Args:
        network: the network (its ``state_dict`` keys stay under ``network.``).
        config: the unroll settings.
        patches_per_frame: patches per voxel grid.
        flow_max_gap, score_max_gap: frame gaps of the flow- and score-loss edges.
        autocast_dtype: run the network under autocast with this dtype (None: as it is).
    """

    def __init__(self, network: DEVONet, config: UnrollConfig, patches_per_frame: int, *,
                 flow_max_gap: int = 2, score_max_gap: int = 16, autocast_dtype: torch.dtype | None = None):
        super().__init__()
        self.network = network
        self.config = config
        self.patches_per_frame = patches_per_frame
        self.flow_max_gap = flow_max_gap
        self.score_max_gap = score_max_gap
        self.autocast_dtype = autocast_dtype

    def _autocast(self, device: torch.device):
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device.type, dtype=self.autocast_dtype)

    def forward(self, voxels: Tensor, poses: Tensor, disps: Tensor, intrinsics: Tensor, *,
                structure_only: bool = False, generator: torch.Generator | None = None) -> UnrollOutput:
        """Unroll the network and BA over a batch of clips (or, with ``revisions: direct``, the
        network alone; see :meth:`_forward_direct`).

        Args:
            voxels: (B, N, bins, H, W) normalised voxel grids.
            poses: (B, N, 7) ground-truth camera-to-world poses.
            disps: (B, N, H, W) ground-truth inverse depth (0: no surface).
            intrinsics: (B, N, 4) fx fy cx cy at the voxel grids' resolution, px.
            structure_only: hold the poses at the ground truth, optimise depths only.
            generator: source of every random draw (patches, initial depths, edge removal), on
                the voxels' device.

        Returns:
            :class:`UnrollOutput`.
        """
        feats = self._features(voxels, disps, generator)
        if self.config.revisions == "direct":
            return self._forward_direct(feats, poses, intrinsics, generator)
        cfg = self.config
        net = self.network
        device = voxels.device
        b, n_frames = voxels.shape[:2]
        m = self.patches_per_frame
        p = net.config.patch_size
        c = p // 2
        h, w = feature_size(*voxels.shape[-2:])
        intr = intrinsics.float() / FEATURE_STRIDE
        gmap, imap, levels, patches_gt, scores = feats.gmap, feats.imap, feats.levels, feats.patches, feats.scores
        dim = imap.shape[-1]

        ix = torch.arange(n_frames, device=device).repeat_interleave(m)
        depth = torch.rand(b, n_frames * m, 1, 1, device=device, generator=generator)
        patches = torch.cat([patches_gt[:, :, :2], depth.expand(-1, -1, p, p)[:, :, None]], dim=2)
        init = min(cfg.init_frames, n_frames)
        kk, jj = _meshgrid(torch.nonzero(ix < init).squeeze(1), torch.arange(init, device=device))
        ii = ix[kk]
        hidden = torch.zeros(b, kk.numel(), dim, device=device)
        poses_gt = se3_inverse(poses.float())
        est = poses_gt.clone() if structure_only else se3_identity(b, n_frames, device=device)

        iterations: list[IterationOutput] = []
        score: ScoreTerms | None = None
        for it in range(cfg.iterations):
            est, patches = est.detach(), patches.detach()
            n = int(ii.max()) + 1
            if it >= cfg.init_frames and n < n_frames:
                if not structure_only:
                    est = torch.cat([est[:, :n], est[:, n - 1 : n], est[:, n + 1 :]], dim=1)
                kk1, jj1 = _meshgrid(torch.nonzero(ix < n).squeeze(1), torch.tensor([n], device=device))
                kk2, jj2 = _meshgrid(torch.nonzero(ix == n).squeeze(1), torch.arange(n + 1, device=device))
                ii = torch.cat([ix[kk1], ix[kk2], ii])
                jj = torch.cat([jj1, jj2, jj])
                kk = torch.cat([kk1, kk2, kk])
                hidden = torch.cat([hidden.new_zeros(b, kk1.numel() + kk2.numel(), dim), hidden], dim=1)
                if torch.rand((), device=device, generator=generator) < cfg.edge_drop_prob:
                    keep = (ii != n - 4) & (jj != n - 4)
                    ii, jj, kk, hidden = ii[keep], jj[keep], kk[keep], hidden[:, keep]
                recent = (ix == n - 1) | (ix == n - 2)
                median = patches[:, recent, 2].flatten(1).median(dim=1).values
                new = (ix == n).view(1, -1, 1, 1)
                depth = torch.where(new, median.view(b, 1, 1, 1), patches[:, :, 2])
                patches = torch.cat([patches[:, :, :2], depth[:, :, None]], dim=2)
                n += 1

            coords, _ = transform(est, patches, intr, ii, jj, kk)
            with self._autocast(device):
                corr = net.correlation(gmap, levels, coords.permute(0, 1, 4, 2, 3), kk, jj)
                hidden, delta, weight = net.update(hidden, imap[:, kk], corr, ii, jj, kk)
            hidden = hidden.float()
            target = coords[:, :, c, c] + delta.float()
            est, patches = bundle_adjust(
                est, patches, intr, target, weight.float(), cfg.ba_lambda, ii, jj, kk, 1, n, (h, w),
                iterations=cfg.ba_iterations, structure_only=structure_only,
                rules=BARules(pose_damping=cfg.ba_pose_damping),
            )

            gap = (ii - jj).abs()
            near = (gap > 0) & (gap <= self.flow_max_gap)
            pred, _ = transform(est, patches, intr, ii[near], jj[near], kk[near])
            with torch.no_grad():
                gt, valid = transform(poses_gt, patches_gt, intr, ii[near], jj[near], kk[near])
            iterations.append(IterationOutput(pred, gt, valid[:, :, c, c], est[:, :n], poses_gt[:, :n]))

            if it == cfg.iterations - 1 and scores is not None:
                far = (gap > 0) & (gap <= self.score_max_gap)
                with torch.no_grad():
                    pred_all, _ = transform(est, patches, intr, ii[far], jj[far], kk[far])
                    gt_all, valid_all = transform(poses_gt, patches_gt, intr, ii[far], jj[far], kk[far])
                    error = min_pixel_error(pred_all, gt_all)
                score = ScoreTerms(error, weight.detach().float()[:, far].mean(dim=-1), valid_all[:, :, c, c],
                                   kk[far], scores)

        return UnrollOutput(iterations, score, feats.score_map, int(kk.numel()))

    def _features(self, voxels: Tensor, disps: Tensor, generator: torch.Generator | None) -> _Features:
        """Patchify every grid of the clips (shapes in :class:`_Features`)."""
        net = self.network
        b, n_frames, _, height, width = voxels.shape
        m = self.patches_per_frame
        p = net.config.patch_size
        with self._autocast(voxels.device):
            out = net.patchify(voxels.flatten(0, 1), patches_per_frame=m, generator=generator,
                               disps=disps[..., ::FEATURE_STRIDE, ::FEATURE_STRIDE].flatten(0, 1))
            levels = net.pyramid(out.fmap.view(b, n_frames, *out.fmap.shape[1:]))
        score_map = out.score_map
        if score_map is not None:
            score_map = score_map.detach().float().view(b, n_frames, *score_map.shape[1:])
        return _Features(
            gmap=out.gmap.reshape(b, n_frames * m, *out.gmap.shape[2:]),
            imap=out.imap.reshape(b, n_frames * m, -1),
            levels=levels,
            patches=out.patches.reshape(b, n_frames * m, 3, p, p).float(),
            scores=None if out.scores is None else out.scores.float().reshape(b, n_frames * m),
            score_map=score_map,
        )

    def _forward_direct(self, feats: _Features, poses: Tensor, intrinsics: Tensor,
                        generator: torch.Generator | None) -> UnrollOutput:
        """Correspondence pre-training (``revisions: direct``): the update operator's revisions
        move the reprojections themselves, with no BA and no poses to estimate.

        Every patch is connected to each frame within ``flow_max_gap`` of its own (itself
        included). Edge e starts at ``gt + s_e (own - gt) + noise``: ``own`` is the patch's own
        pixel grid (the reprojection under zero motion, where the tracker starts), ``gt`` the true
        reprojection, ``s_e ~ U[0, 1)`` and the noise N(0, ``direct_noise``^2) per edge, so the
        starting errors range from the whole flow (initialisation) to a near-converged estimate
        (the motion model's prediction, later iterations). A share ``direct_far_rate`` of the edges
        start instead at ``gt`` plus a uniform error of up to ``direct_far_px`` per component, as
        the tracker's edges do where its geometry is wrong. Those within the correlation's reach
        (both components within :attr:`ModelConfig.corr_reach_px
        <eventvo.model.ModelConfig.corr_reach_px>`, the coarsest level's window) enter the flow
        loss, which teaches the update to pull such edges in; beyond it there is nothing to learn
        for the flow, so they enter only the confidence loss, which teaches the network to give
        them no weight. The score loss sees only edges started the usual way, whose error says
        something about the patch. Each iteration adds the revision to
        all P x P pixels of the edge; the coordinates enter each iteration detached, the hidden
        state does not (as in the BA mode). The iterations' outputs carry one pose per clip, so
        the pose loss is not applied; instead each iteration's confidences and the residuals of
        its revised reprojections (self-edges included, as the tracker's BA uses them) are kept for
        the confidence loss.
        """
        cfg = self.config
        net = self.network
        patches_gt = feats.patches
        b, total = patches_gt.shape[:2]
        device = patches_gt.device
        m = self.patches_per_frame
        n_frames = total // m
        c = net.config.patch_size // 2
        intr = intrinsics.float() / FEATURE_STRIDE
        ix = torch.arange(n_frames, device=device).repeat_interleave(m)
        kk, jj = _meshgrid(torch.arange(total, device=device), torch.arange(n_frames, device=device))
        ii = ix[kk]
        keep = (ii - jj).abs() <= self.flow_max_gap
        ii, jj, kk = ii[keep], jj[keep], kk[keep]
        near = ii != jj
        poses_gt = se3_inverse(poses.float())
        with torch.no_grad():
            gt, valid = transform(poses_gt, patches_gt, intr, ii, jj, kk)
            valid = valid[:, :, c, c] & torch.isfinite(gt).flatten(2).all(dim=-1)
            own = patches_gt[:, kk, :2].permute(0, 1, 3, 4, 2)
            blend = torch.rand(b, kk.numel(), 1, 1, 1, device=device, generator=generator)
            noise = cfg.direct_noise * torch.randn(b, kk.numel(), 1, 1, 2, device=device, generator=generator)
            start = torch.where(valid[:, :, None, None, None], gt + blend * (own - gt), own)
            coords = start + noise
            flow_valid = score_valid = valid
            if cfg.direct_far_rate > 0:
                far = valid & (torch.rand(b, kk.numel(), device=device, generator=generator) < cfg.direct_far_rate)
                offset = (torch.rand(b, kk.numel(), 1, 1, 2, device=device, generator=generator) * 2 - 1) * cfg.direct_far_px
                coords = torch.where(far[:, :, None, None, None], gt + offset, coords)
                unseen = far & (offset.abs().amax(dim=(2, 3, 4)) > net.config.corr_reach_px)
                flow_valid = valid & ~unseen
                score_valid = valid & ~far
        hidden = torch.zeros(b, kk.numel(), feats.imap.shape[-1], device=device)
        iterations: list[IterationOutput] = []
        confidence: list[ConfidenceTerms] = []
        for _ in range(cfg.iterations):
            coords = coords.detach()
            with self._autocast(device):
                corr = net.correlation(feats.gmap, feats.levels, coords.permute(0, 1, 4, 2, 3), kk, jj)
                hidden, delta, weight = net.update(hidden, feats.imap[:, kk], corr, ii, jj, kk)
            hidden = hidden.float()
            coords = coords + delta.float()[:, :, None, None, :]
            iterations.append(IterationOutput(coords[:, near], gt[:, near], flow_valid[:, near], poses_gt[:, :1],
                                              poses_gt[:, :1]))
            with torch.no_grad():
                residual = (coords[:, :, c, c] - gt[:, :, c, c]).masked_fill(~valid[..., None], float("nan"))
            confidence.append(ConfidenceTerms(weight.float(), residual))
        score = None
        if feats.scores is not None:
            with torch.no_grad():
                error = min_pixel_error(coords[:, near], gt[:, near])
            score = ScoreTerms(error, weight.detach().float()[:, near].mean(dim=-1), score_valid[:, near], kk[near],
                               feats.scores)
        return UnrollOutput(iterations, score, feats.score_map, int(kk.numel()), tuple(confidence))


__all__ = ["FEATURE_STRIDE", "ConfidenceTerms", "IterationOutput", "ScoreTerms", "UnrollOutput", "UnrolledDEVO", "min_pixel_error"]
