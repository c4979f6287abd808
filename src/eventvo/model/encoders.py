"""Feature encoders of DEVO: voxel grid -> features at 1/4 resolution.

The layer names and shapes are those of the official checkpoint (``patchify.fnet.*`` and
``patchify.inet.*``): a 7x7 stride-2 convolution, two stages of two residual blocks (the second
stage halves the resolution again) and a 1x1 output convolution.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..kernels import numba_applies
from ..kernels.network import instance_norm_nhwc

#: Epsilon of the instance norms (``nn.InstanceNorm2d``'s default, as in the official network).
NORM_EPS = 1e-5


class InstanceNorm(nn.Module):
    """``nn.InstanceNorm2d`` without affine parameters or running statistics, on (B, C, H, W).

    No parameters and no buffers, so no checkpoint entries (the official network's
    ``InstanceNorm2d`` has none either). Channels-last CPU float32 input without gradient, what
    the encoders see in tracking, is normalised by a numba kernel (a fifth of the time of torch's,
    whose reductions over a few channels were a sixth of the encoders' time); anything else by
    ``F.instance_norm``. The two agree up to float32 rounding.
    """

    def forward(self, x: Tensor) -> Tensor:
        if numba_applies(x) and x.ndim == 4 and x.is_contiguous(memory_format=torch.channels_last):
            out = torch.empty_like(x)  # channels-last too
            instance_norm_nhwc(x.permute(0, 2, 3, 1).numpy(), NORM_EPS, out.permute(0, 2, 3, 1).numpy())
            return out
        return F.instance_norm(x, eps=NORM_EPS)


def _norm(kind: str) -> nn.Module:
    if kind == "instance":
        return InstanceNorm()
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}; expected 'instance' or 'none'")


class ResidualBlock(nn.Module):
    """ReLU(shortcut(x) + ReLU(norm(conv3x3(ReLU(norm(conv3x3(x))))))).

    With ``stride`` 2 the first convolution halves the resolution and the shortcut is a 1x1
    stride-2 convolution followed by the same norm (``downsample.0`` / ``downsample.1``).
    """

    def __init__(self, in_dim: int, out_dim: int, norm: str, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_dim, out_dim, kernel_size=3, padding=1, stride=stride)
        self.conv2 = nn.Conv2d(out_dim, out_dim, kernel_size=3, padding=1)
        self.norm1 = _norm(norm)
        self.norm2 = _norm(norm)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = (
            None
            if stride == 1 and in_dim == out_dim
            else nn.Sequential(nn.Conv2d(in_dim, out_dim, kernel_size=1, stride=stride), _norm(norm))
        )

    def forward(self, x: Tensor) -> Tensor:
        y = self.relu(self.norm1(self.conv1(x)))
        y = self.relu(self.norm2(self.conv2(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return self.relu(x + y)


class Encoder(nn.Module):
    """Voxel grid (B, bins, H, W) -> features (B, output_dim, ceil(H/4), ceil(W/4)).

    Args:
        bins: input channels (temporal bins of the voxel grid).
        dim: width of the first stage; the second stage has ``2 * dim`` channels.
        output_dim: channels of the output (1x1 convolution).
        norm: ``"instance"`` (matching encoder ``fnet``) or ``"none"`` (context encoder ``inet``).

    The output is the raw 1x1 convolution; :class:`~eventvo.model.network.Patchifier` divides it
    by 4 as the official network does.
    """

    def __init__(self, bins: int, dim: int, output_dim: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(bins, dim, kernel_size=7, stride=2, padding=3)
        self.norm1 = _norm(norm)
        self.relu1 = nn.ReLU(inplace=True)
        self.layer1 = nn.Sequential(ResidualBlock(dim, dim, norm), ResidualBlock(dim, dim, norm))
        self.layer2 = nn.Sequential(ResidualBlock(dim, 2 * dim, norm, stride=2), ResidualBlock(2 * dim, 2 * dim, norm))
        self.conv2 = nn.Conv2d(2 * dim, output_dim, kernel_size=1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, voxel: Tensor) -> Tensor:
        x = self.relu1(self.norm1(self.conv1(voxel)))
        return self.conv2(self.layer2(self.layer1(x)))


def feature_size(height: int, width: int) -> tuple[int, int]:
    """Size (h, w) of the encoders' output for an (height, width) voxel grid: ceil of 1/4."""
    return -(-height // 4), -(-width // 4)


__all__ = ["Encoder", "InstanceNorm", "NORM_EPS", "ResidualBlock", "feature_size"]
