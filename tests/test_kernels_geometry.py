"""The geometry's numba kernels against the torch operations they stand in for."""

from __future__ import annotations

import pytest
import torch

from eventvo.geometry import flow_mag, se3_exp, se3_retr
from eventvo.kernels.geometry import se3_retract
from eventvo.geometry.lie import small_angle_sq


def _graph(dtype, frames=5, patches=30, seed=0):
    """Two batch entries of random poses and patches, every patch to every frame, with some
    points pushed behind their target cameras (invalid, projected through the depth clamp)."""
    g = torch.Generator().manual_seed(seed)
    xi = torch.cat([0.5 * torch.randn(2, frames, 3, generator=g, dtype=dtype),
                    0.3 * torch.randn(2, frames, 3, generator=g, dtype=dtype)], dim=-1)
    poses = se3_exp(xi)
    intrinsics = (torch.tensor([60.0, 58.0, 30.0, 22.0], dtype=dtype)
                  + torch.rand(2, frames, 4, generator=g, dtype=dtype))
    xy = torch.rand(2, patches, 2, 1, 1, generator=g, dtype=dtype) * torch.tensor([60.0, 45.0], dtype=dtype).view(2, 1, 1)
    off = torch.arange(3, dtype=dtype) - 1
    x = xy[:, :, :1] + off.view(1, 3)
    y = xy[:, :, 1:] + off.view(3, 1)
    d = (0.1 + 2.0 * torch.rand(2, patches, 1, 1, 1, generator=g, dtype=dtype)).expand(-1, -1, 1, 3, 3)
    patches_ = torch.cat([x.expand(-1, -1, 1, 3, 3), y.expand(-1, -1, 1, 3, 3), d], dim=2).contiguous()
    kk = torch.arange(patches).repeat_interleave(frames)
    jj = torch.arange(frames).repeat(patches)
    ii = kk % frames
    return poses, patches_, intrinsics, ii, jj, kk


def test_numba_flow_magnitude_matches_the_torch_path():
    poses, patches, intrinsics, ii, jj, kk = _graph(torch.float64)
    fast = flow_mag(poses, patches, intrinsics, ii, jj, kk)
    slow = flow_mag(poses.clone().requires_grad_(), patches, intrinsics, ii, jj, kk)
    torch.testing.assert_close(fast, slow.detach(), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 2e-6)])
def test_numba_retraction_matches_se3_retr(dtype, tol):
    """Both branches of the exponential: angles below and above the series threshold."""
    g = torch.Generator().manual_seed(0)
    poses = se3_retr(torch.zeros(6, 7, dtype=dtype).index_fill(1, torch.tensor([6]), 1.0),
                     torch.randn(6, 6, generator=g, dtype=dtype))
    dx = torch.randn(6, 6, generator=g, dtype=dtype)
    dx[:, 3:] *= torch.tensor([1e-5, 1e-3, 0.05, 0.3, 1.0, 3.0], dtype=dtype)[:, None]
    out = poses.numpy().copy()
    se3_retract(out, dx.numpy(), small_angle_sq(dtype))
    torch.testing.assert_close(torch.from_numpy(out), se3_retr(poses, dx), rtol=tol, atol=tol)


