"""The flow, pose and score losses against direct computations."""

import numpy as np
import pytest
import torch

from eventvo.geometry.lie import se3_compose, se3_exp, se3_inverse
from eventvo.errors import ConfigError
from eventvo.train import (LossConfig, TrainConfig, UnrollConfig, alignment_scale, confidence_loss, devo_loss,
                           flow_loss, pose_errors, score_loss)
from eventvo.train.forward import ConfidenceTerms, IterationOutput, ScoreTerms, UnrollOutput
from eventvo.rigid import quat_to_matrix


def _random_poses(n: int, seed: int, spread: float = 0.3) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(1, n, 6, generator=g, dtype=torch.float64) * spread
    return se3_exp(xi)


def test_flow_loss_takes_the_closest_patch_pixel():
    coords_gt = torch.zeros(1, 3, 3, 3, 2)
    coords = coords_gt.clone()
    coords[0, 0] += torch.tensor([3.0, 4.0])  # every pixel 5 px off
    coords[0, 0, 1, 2] = torch.tensor([0.6, 0.8])  # one pixel 1 px off
    coords[0, 1] += 2.0  # 2 sqrt 2
    coords[0, 2] += 100.0  # invalid edge, ignored
    valid = torch.tensor([[True, True, False]])
    loss, err = flow_loss(IterationOutput(coords, coords_gt, valid, None, None))
    assert err.tolist() == pytest.approx([1.0, 2 * 2**0.5])
    assert loss.item() == pytest.approx((1.0 + 2 * 2**0.5) / 2)


def test_flow_loss_without_valid_edges_is_zero_with_a_gradient():
    coords = torch.ones(1, 2, 3, 3, 2, requires_grad=True)
    loss, _ = flow_loss(IterationOutput(coords, torch.zeros_like(coords), torch.zeros(1, 2, dtype=torch.bool), None, None))
    loss.backward()
    assert loss.item() == 0.0 and coords.grad is not None


def test_alignment_scale_inverts_a_similarity():
    g = torch.Generator().manual_seed(1)
    gt = torch.randn(2, 6, 3, generator=g, dtype=torch.float64)
    rot = torch.from_numpy(quat_to_matrix(np.array([0.2, -0.3, 0.1, 0.9]) / np.linalg.norm([0.2, -0.3, 0.1, 0.9])))
    pred = 0.25 * gt @ rot.T + torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    torch.testing.assert_close(alignment_scale(pred, gt), torch.full((2,), 4.0, dtype=torch.float64))
    assert alignment_scale(pred * 0.01, gt, max_scale=10.0).tolist() == [10.0, 10.0]
    assert alignment_scale(torch.zeros_like(gt), gt).tolist() == [1.0, 1.0]


def test_pose_errors_vanish_up_to_a_similarity():
    gt = _random_poses(5, 0)  # world-to-camera
    # another world frame and scale: c2w' = A * c2w with the translations scaled by 1/3
    a = se3_exp(torch.tensor([[0.4, -0.2, 0.1, 0.3, 0.2, -0.1]], dtype=torch.float64))
    c2w = se3_compose(a[:, None], se3_inverse(gt))
    c2w = torch.cat([c2w[..., :3] / 3.0, c2w[..., 3:]], dim=-1)
    tr, ro = pose_errors(se3_inverse(c2w), gt)
    assert tr.shape == (1, 20) and tr.max() < 1e-6 and ro.max() < 1e-6


def test_pose_errors_against_matrices():
    gt = _random_poses(3, 2)
    pred = se3_compose(se3_exp(torch.randn(1, 3, 6, generator=torch.Generator().manual_seed(3), dtype=torch.float64) * 0.05), gt)
    tr, ro = pose_errors(pred, gt, max_scale=1e9)

    def mats(w2c):
        out = []
        for p in se3_inverse(w2c)[0].numpy():
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = quat_to_matrix(p[3:]), p[:3]
            out.append(m)
        return out

    P, G = mats(pred), mats(gt)
    s = alignment_scale(se3_inverse(pred)[..., :3], se3_inverse(gt)[..., :3], 1e9).item()
    for m in P:
        m[:3, 3] *= s
    k = 0
    for i in range(3):
        for j in range(3):
            if i == j:
                continue
            e = (np.linalg.inv(P[i]) @ P[j]) @ np.linalg.inv(np.linalg.inv(G[i]) @ G[j])
            angle = np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1, 1))
            axis = np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]]) / (2 * np.sin(angle))
            hat = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) * angle
            v = (np.eye(3) + (1 - np.cos(angle)) / angle**2 * hat
                 + (angle - np.sin(angle)) / angle**3 * hat @ hat)  # left Jacobian: t = V tau
            assert ro[0, k].item() == pytest.approx(angle, abs=1e-9)
            assert tr[0, k].item() == pytest.approx(np.linalg.norm(np.linalg.solve(v, e[:3, 3])), rel=1e-6)
            k += 1


def test_score_loss_is_the_papers_equation():
    g = torch.Generator().manual_seed(4)
    scores = torch.rand(1, 6, generator=g).requires_grad_()
    kk = torch.tensor([0, 1, 1, 3, 5])
    error = torch.rand(1, 5, generator=g) * 3
    weight = torch.rand(1, 5, generator=g)
    valid = torch.tensor([[True, True, False, True, True]])
    loss = score_loss(ScoreTerms(error, weight, valid, kk, scores), alpha=0.5)
    s, e, w = scores.detach().numpy()[0], error.numpy()[0], weight.numpy()[0]
    terms = [(1 - 0.5 * np.log(w[i])) * s[kk[i]] * e[i] for i in range(5) if valid[0, i]]
    expected = np.mean(terms) - np.mean(np.log(s))
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    loss.backward()
    assert scores.grad[0, 2] < 0  # no edge: only -log s pulls its score up
    assert scores.grad[0, 1] != scores.grad[0, 2]


def _iteration(n_frames: int, seed: int, offset: float) -> IterationOutput:
    gt = _random_poses(n_frames, seed).float()
    coords_gt = torch.zeros(1, 4, 3, 3, 2)
    coords = (coords_gt + offset).requires_grad_()
    pred = se3_compose(se3_exp(torch.full((1, n_frames, 6), 0.01)), gt)
    return IterationOutput(coords, coords_gt, torch.ones(1, 4, dtype=torch.bool), pred, gt)


def test_total_loss_weights_and_phases():
    its = [_iteration(3, k, 0.5) for k in range(4)]
    out = UnrollOutput(its, None, None, 10)
    cfg = LossConfig(flow_weight=0.1, pose_weight=10.0, pose_from_iteration=2)
    flow = 0.5 * 2**0.5
    pose = [float(sum(t.mean() for t in pose_errors(it.poses, it.poses_gt))) for it in its]
    full = devo_loss(out, cfg)
    assert full.total.item() == pytest.approx(4 * 0.1 * flow + 10 * (pose[2] + pose[3]), rel=1e-5)
    assert full.metrics["flow"] == pytest.approx(flow) and full.metrics["pose"] == pytest.approx(pose[3], rel=1e-5)
    structure = devo_loss(out, cfg, structure_only=True)
    assert structure.total.item() == pytest.approx(4 * 0.1 * flow, rel=1e-5)
    full.total.backward()
    assert all(it.coords.grad is not None for it in its)


def test_confidence_loss_is_minimised_by_the_inverse_variance():
    """0.5 (w r^2 - ln w) per component: over a grid of w its minimum sits at min(1, 1/r^2);
    invalid residuals (nan) count as MAX_RESIDUAL."""
    from eventvo.train.losses import MAX_RESIDUAL

    w = torch.linspace(0.005, 0.999, 2000)
    for r in [0.3, 1.5, 4.0]:
        terms = ConfidenceTerms(w.view(1, -1, 1), torch.full((1, w.numel(), 1), r))
        per = 0.5 * (w * r * r - torch.log(w))
        assert torch.isclose(confidence_loss(terms), per.mean())
        assert abs(float(w[per.argmin()]) - min(1.0, 1 / r**2)) < 0.01
    nan = ConfidenceTerms(torch.full((1, 1, 2), 0.5), torch.full((1, 1, 2), float("nan")))
    big = ConfidenceTerms(torch.full((1, 1, 2), 0.5), torch.full((1, 1, 2), MAX_RESIDUAL))
    assert torch.equal(confidence_loss(nan), confidence_loss(big))


def test_confidence_weight_needs_the_direct_objective():
    with pytest.raises(ConfigError, match="confidence_weight"):
        TrainConfig(loss=LossConfig(confidence_weight=0.1))
    TrainConfig(unroll=UnrollConfig(revisions="direct"), loss=LossConfig(confidence_weight=0.1))
