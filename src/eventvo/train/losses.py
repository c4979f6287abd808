"""DEVO's training losses: flow, pose (after scale alignment) and score (the paper's eq. 2).

* Flow, per iteration: over the edges with 0 < |i - j| <= 2 whose ground-truth reprojection is
  valid, the mean of the smallest distance (over the patch's P x P pixels) between the predicted
  and the ground-truth reprojection, 1/4-resolution px.
* Pose, per iteration from the third on (never in the structure-only phase): the predicted
  camera-to-world translations are scaled by the factor that best fits them to the ground truth
  (:func:`alignment_scale`), then for every ordered pair of frames i != j the relative motions
  are compared, ``e = log(dP_ij * dG_ij^-1)`` with ``dP_ij = P_i^-1 P_j``; the loss is the mean
  translation norm plus the mean rotation norm of e.
* Score, after the last iteration only:
  ``mean_e[(1 - alpha ln w_e) s_k(e) r_e] + mean_k[-ln s_k]`` over the valid edges with
  0 < |i - j| <= 16, r the (detached) flow error, w the (detached) BA confidence, s the scores of
  the selected patches (alpha = 0.5, as DEVO's code).

The total is ``sum over iterations of (flow_weight * flow + pose_weight * pose) + score_weight *
score`` (0.1, 10, 0.05).

* Confidence (not in the paper; correspondence pre-training only, ``loss.confidence_weight``),
  per iteration: without BA nothing else trains the confidences, so they are fitted as the inverse
  variance of the revised reprojection's error, by the Gaussian negative log-likelihood
  ``mean over edges and components of 0.5 (w r^2 - ln w)``, r the detached residual of the patch
  centre (capped at ``MAX_RESIDUAL``; edges without a valid ground truth count as the cap). Its
  minimiser is ``w = min(1, 1 / r^2)``: full weight for sub-pixel edges, a Cauchy-like fall-off
  for the others, which is the weighting BA wants of its residuals.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ..geometry.lie import se3_compose, se3_inverse, se3_log
from .config import LossConfig
from .forward import ConfidenceTerms, IterationOutput, ScoreTerms, UnrollOutput, min_pixel_error

#: Scores (DEVO's value) and BA weights are clamped to at least this before the logarithm.
MIN_SCORE = 1e-6
#: Flow errors below this (1/4-resolution px) count as accurate in the ``px1`` metric.
ACCURATE_PX = 0.25
#: Residuals of the confidence loss are capped at this (1/4-resolution px); invalid edges count as it.
MAX_RESIDUAL = 8.0


class Losses(NamedTuple):
    """The total loss (differentiable) and detached metrics of its parts.

    Attributes:
        total: scalar to back-propagate.
        metrics: float values, keyed ``loss``, ``flow``, ``pose``, ``translation``, ``rotation``,
            ``score``, ``confidence``, ``px1`` (last-iteration values, except ``loss``).
    """

    total: Tensor
    metrics: dict[str, float]


def flow_loss(it: IterationOutput) -> tuple[Tensor, Tensor]:
    """Flow loss of one iteration and the per-edge errors of the valid edges (B * E_valid,)."""
    err = min_pixel_error(it.coords, it.coords_gt)[it.valid]
    if err.numel() == 0:
        return it.coords.sum() * 0.0, err
    return err.mean(), err


def alignment_scale(pred: Tensor, gt: Tensor, max_scale: float = 10.0) -> Tensor:
    """Scale s with ``s * pred ~ R gt + t`` in the least-squares sense (Umeyama), detached.

    Args:
        pred: (B, n, 3) predicted positions.
        gt: (B, n, 3) ground-truth positions.
        max_scale: upper bound of s.

    Returns:
        (B,) ``var(gt) / trace(D)``, D the singular values of the cross-covariance; 1 where it is
        not defined (no motion).
    """
    with torch.no_grad():
        pc = pred - pred.mean(dim=1, keepdim=True)
        gc = gt - gt.mean(dim=1, keepdim=True)
        var = gc.square().sum(dim=-1).mean(dim=1)
        cross = gc.transpose(1, 2) @ pc / pred.shape[1]
        trace = torch.linalg.svdvals(cross.double()).sum(dim=-1).to(pred.dtype)
        scale = var / trace
        scale = torch.where(torch.isfinite(scale) & (scale > 0), scale, torch.ones_like(scale))
        return scale.clamp(max=max_scale)


def pose_errors(poses: Tensor, poses_gt: Tensor, max_scale: float = 10.0) -> tuple[Tensor, Tensor]:
    """Relative-pose errors over all ordered frame pairs after scale alignment.

    Args:
        poses: (B, n, 7) predicted world-to-camera poses.
        poses_gt: (B, n, 7) ground truth.

    Returns:
        translation and rotation error norms, (B, n * (n - 1)) each.
    """
    pred = se3_inverse(poses)
    gt = se3_inverse(poses_gt)
    s = alignment_scale(pred[..., :3], gt[..., :3], max_scale)
    pred = torch.cat([pred[..., :3] * s[:, None, None], pred[..., 3:]], dim=-1)
    n = poses.shape[1]
    i, j = torch.meshgrid(torch.arange(n, device=poses.device), torch.arange(n, device=poses.device), indexing="ij")
    off = i != j
    i, j = i[off], j[off]
    dp = se3_compose(se3_inverse(pred[:, i]), pred[:, j])
    dg = se3_compose(se3_inverse(gt[:, i]), gt[:, j])
    e = se3_log(se3_compose(dp, se3_inverse(dg)))
    return e[..., :3].norm(dim=-1), e[..., 3:].norm(dim=-1)


def score_loss(terms: ScoreTerms, alpha: float = 0.5) -> Tensor:
    """The paper's eq. 2 (see the module docstring)."""
    valid = terms.valid
    s = terms.scores[:, terms.kk]
    inverted = 1.0 - alpha * torch.log(terms.weight.clamp(min=MIN_SCORE))
    tracking = (inverted * s * terms.error)[valid]
    tracking = tracking.mean() if tracking.numel() else s.sum() * 0.0
    return tracking - torch.log(terms.scores.clamp(min=MIN_SCORE)).mean()


def confidence_loss(terms: ConfidenceTerms) -> Tensor:
    """Gaussian negative log-likelihood of the residuals under the confidences (module docstring)."""
    r = torch.nan_to_num(terms.residual.abs(), nan=MAX_RESIDUAL).clamp(max=MAX_RESIDUAL)
    w = terms.weight.clamp(min=MIN_SCORE)
    return 0.5 * (w * r.square() - torch.log(w)).mean()


def devo_loss(output: UnrollOutput, config: LossConfig, structure_only: bool = False) -> Losses:
    """Total loss of an unrolled forward (module docstring) and its metrics."""
    total = output.iterations[0].coords.new_zeros(())
    flow = tr = ro = None
    err = None
    for k, it in enumerate(output.iterations):
        flow, err = flow_loss(it)
        total = total + config.flow_weight * flow
        if it.poses.shape[1] > 1:
            tr, ro = pose_errors(it.poses, it.poses_gt, config.max_scale)
            if not structure_only and k >= config.pose_from_iteration:
                total = total + config.pose_weight * (tr.mean() + ro.mean())
    score = None
    if output.score is not None:
        score = score_loss(output.score, config.score_alpha)
        total = total + config.score_weight * score
    confidence = None
    if config.confidence_weight > 0:
        for terms in output.confidence:
            confidence = confidence_loss(terms)
            total = total + config.confidence_weight * confidence
    metrics = {
        "loss": float(total.detach()),
        "flow": float(flow.detach()),
        "px1": float((err < ACCURATE_PX).float().mean()) if err is not None and err.numel() else 0.0,
    }
    if tr is not None:
        tr, ro = tr.detach().mean(), ro.detach().mean()
        metrics.update(translation=float(tr), rotation=float(ro), pose=float(tr + ro))
    if score is not None:
        metrics["score"] = float(score.detach())
    if confidence is not None:
        metrics["confidence"] = float(confidence.detach())
    return Losses(total, metrics)


__all__ = [
    "ACCURATE_PX", "MAX_RESIDUAL", "MIN_SCORE", "Losses", "alignment_scale", "confidence_loss", "devo_loss", "flow_loss",
    "pose_errors", "score_loss",
]
