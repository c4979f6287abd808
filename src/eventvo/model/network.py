"""The DEVO network: patch extraction (encoders + patch selection) and the update operator.

Module names and parameter shapes of :class:`DEVONet` are those of the official checkpoint
(``patchify.fnet``, ``patchify.inet``, ``patchify.scorer``, ``update``), so for the ``devo`` size
``DEVONet().state_dict()`` has exactly the official keys.

Typical use (one voxel grid per batch entry; the tracker stacks frames itself)::

    net = DEVONet(ModelConfig.preset("devo")).eval()
    out = net.patchify(voxel, generator=torch.Generator().manual_seed(0))
    levels = net.pyramid(fmaps)                      # fmaps (B, N, C, h, w) of N frames
    corr = net.correlation(gmap, levels, coords, kk, jj)
    hidden, delta, weight = net.update(hidden, imap[:, kk], corr, ii, jj, kk)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ..errors import ConfigError, InputError
from .config import ModelConfig
from .correlation import CHUNK_BYTES, SPREAD, correlation, pyramid
from .encoders import Encoder, feature_size
from .selector import Scorer, event_gradient, gather_scores, random_positions, select_patches
from .update import UpdateOperator

#: The encoders' outputs are divided by this before use (the official network's scale).
FEATURE_SCALE = 4.0


class PatchifyOutput(NamedTuple):
    """Features and patches of B voxel grids (M patches each, h x w = 1/4 resolution).

    Attributes:
        fmap: (B, matching_dim, h, w) matching features.
        gmap: (B, M, matching_dim, P, P) matching features of the patches.
        imap: (B, M, context_dim, 1, 1) context feature at each patch centre.
        patches: (B, M, 3, P, P) per patch pixel: x, y (feature pixels) and inverse depth
            (1, or ``disps`` where given).
        scores: (B, M) score of each patch (differentiable, for the score loss), or None
            without a score map.
        score_map: (B, hs, ws) the score map, or None without one.
    """

    fmap: Tensor
    gmap: Tensor
    imap: Tensor
    patches: Tensor
    scores: Tensor | None
    score_map: Tensor | None


class Patchifier(nn.Module):
    """Encoders, score map and patch selection (``patchify.*`` of the official network)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.fnet = Encoder(config.bins, config.encoder_dim, config.matching_dim, norm="instance")
        self.inet = Encoder(config.bins, config.encoder_dim, config.context_dim, norm="none")
        self.scorer = Scorer(config.bins, config.scorer_dims) if config.score_map == "scorer" else None

    def score_map(self, voxel: Tensor) -> Tensor | None:
        """Score map (B, hs, ws) of voxel grids (B, bins, H, W) from ``config.score_map``, or None."""
        if self.scorer is not None:
            return self.scorer(voxel)
        if self.config.score_map == "gradient":
            return event_gradient(voxel)
        return None

    def forward(
        self,
        voxel: Tensor,
        patches_per_frame: int | None = None,
        method: str | None = None,
        generator: torch.Generator | None = None,
        disps: Tensor | None = None,
    ) -> PatchifyOutput:
        """Extract features and M patches from each of B normalised voxel grids.

        Args:
            voxel: (B, bins, H, W) normalised voxel grids.
            patches_per_frame: M; default ``config.sampling.patches_per_frame``.
            method: sampling method; default ``config.sampling.train_method`` in training mode,
                ``config.sampling.method`` in eval mode.
            generator: source of randomness on the voxel's device (seeded determinism).
            disps: optional (B, h, w) inverse depth at 1/4 resolution for the patches' third
                channel (e.g. ground truth in training); default 1.

        Returns:
            :class:`PatchifyOutput`.
        """
        cfg = self.config
        if voxel.ndim != 4 or voxel.shape[1] != cfg.bins:
            raise InputError(None, f"expected voxel grids of shape (B, {cfg.bins}, H, W), got {tuple(voxel.shape)}")
        h, w = feature_size(voxel.shape[-2], voxel.shape[-1])
        if h < 3 or w < 3 or min(voxel.shape[-2:]) < 12:
            raise InputError(
                None, f"voxel grid {voxel.shape[-1]}x{voxel.shape[-2]} is too small for patches (need at least 12x12)"
            )
        count = cfg.sampling.patches_per_frame if patches_per_frame is None else patches_per_frame
        if method is None:
            method = cfg.sampling.train_method if self.training else cfg.sampling.method

        # oneDNN's convolutions with few channels run 20-30 % faster on channels-last inputs
        # (docs/design.md, "Network"); the values differ only by rounding.
        voxel = voxel.contiguous(memory_format=torch.channels_last)
        fmap = self.fnet(voxel) / FEATURE_SCALE
        ctx = self.inet(voxel) / FEATURE_SCALE
        smap = self.score_map(voxel)
        if smap is None and method != "random":
            raise ConfigError(f"sampling method {method!r} needs a score map; this network has score_map 'none'")
        if smap is None or method == "random":
            # Uniform over the centres a score map offers: feature pixels 1..h-2, 1..w-2.
            hs, ws = (h - 2, w - 2) if smap is None else smap.shape[-2:]
            x, y = random_positions(voxel.shape[0], hs, ws, count, device=voxel.device, generator=generator)
        else:
            x, y = select_patches(
                smap, count, method, grid=cfg.sampling.grid, shift_quirk=cfg.sampling.shift_quirk, generator=generator
            )
        scores = None if smap is None else gather_scores(smap, x, y)
        r = cfg.patch_size // 2
        cx = (x + 1).clamp(r, w - 1 - r)
        cy = (y + 1).clamp(r, h - 1 - r)
        return PatchifyOutput(
            fmap=fmap,
            gmap=_patches_of(fmap, cx, cy, r),
            imap=_patches_of(ctx, cx, cy, 0),
            patches=_patch_grid(cx, cy, r, disps, voxel.dtype),
            scores=scores,
            score_map=smap,
        )


def _patches_of(maps: Tensor, cx: Tensor, cy: Tensor, radius: int) -> Tensor:
    """(B, C, h, w) maps, centres (B, M) -> (B, M, C, 2r+1, 2r+1) windows (all inside the map)."""
    b, c = maps.shape[:2]
    steps = torch.arange(-radius, radius + 1, device=maps.device)
    rows = (cy[..., None] + steps)[..., :, None]  # (B, M, D, 1)
    cols = (cx[..., None] + steps)[..., None, :]  # (B, M, 1, D)
    bi = torch.arange(b, device=maps.device).view(b, 1, 1, 1)
    return maps.permute(0, 2, 3, 1)[bi, rows, cols].permute(0, 1, 4, 2, 3)


def _patch_grid(cx: Tensor, cy: Tensor, radius: int, disps: Tensor | None, dtype: torch.dtype) -> Tensor:
    """(B, M, 3, P, P): pixel x, y of every patch pixel and its inverse depth."""
    steps = torch.arange(-radius, radius + 1, device=cx.device)
    d = steps.numel()
    xs = (cx[..., None, None] + steps.view(1, d)).expand(*cx.shape, d, d)
    ys = (cy[..., None, None] + steps.view(d, 1)).expand(*cx.shape, d, d)
    if disps is None:
        depth = torch.ones(xs.shape, dtype=dtype, device=cx.device)
    else:
        bi = torch.arange(cx.shape[0], device=cx.device).view(-1, 1, 1, 1)
        depth = disps[bi, ys, xs].to(dtype)
    return torch.stack([xs.to(dtype), ys.to(dtype), depth], dim=2)


class DEVONet(nn.Module):
    """The DEVO network (the official ``eVONet``'s parameters): ``patchify`` and ``update``.

    Args:
        config: sizes; default the paper's network.
    """

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = ModelConfig() if config is None else config
        self.patchify = Patchifier(self.config)
        self.update = UpdateOperator(self.config.context_dim, self.config.corr_dim)

    def pyramid(self, fmap: Tensor) -> list[Tensor]:
        """Correlation pyramid of (B, N, C, h, w) feature maps: per level (B, N, h_l, w_l, C)."""
        return pyramid(fmap, self.config.corr_levels)

    def correlation(
        self,
        gmap: Tensor,
        levels: Sequence[Tensor],
        coords: Tensor,
        kk: Tensor,
        jj: Tensor,
        chunk_bytes: int = CHUNK_BYTES,
        spread: int = SPREAD,
        kernel: str = "auto",
    ) -> Tensor:
        """Correlation features (B, E, corr_dim) with this network's radius and levels.

        See :func:`eventvo.model.correlation.correlation` for the arguments.
        """
        cfg = self.config
        return correlation(
            gmap,
            levels,
            coords,
            kk,
            jj,
            radius=cfg.corr_radius,
            levels=cfg.corr_levels,
            chunk_bytes=chunk_bytes,
            spread=spread,
            kernel=kernel,
        )


__all__ = ["DEVONet", "FEATURE_SCALE", "PatchifyOutput", "Patchifier"]
