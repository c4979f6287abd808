"""The ground-truth flow with the errors a network makes: how much flow error the back-end tolerates.

Used by ``benchmarks/bench_oracle.py`` (``--noise``, ``--outliers``, ``--capture``, ``--far-weight``,
``--exact-frames``); the product's :class:`eventvo.vo.OracleSource` gives the exact flow with weight 1.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from eventvo.vo.sources import Edges, OracleSource


class PerturbedOracle(OracleSource):
    """:class:`~eventvo.vo.OracleSource` whose targets are perturbed the way a network errs.

    Every edge (patch, target frame) gets one fixed offset for its whole life, drawn
    N(0, ``noise_px``^2) per component, or with probability ``outlier_rate`` uniform in
    ±``outlier_px`` (weights stay 1: an untrained confidence). ``capture_px`` mimics a network's
    limited reach: an edge whose current reprojection is further than that from the truth is not
    revised and gets weight ``far_weight`` (0: a perfectly rejected edge the correlation cannot
    see; > 0: a confidence that does not reject it fully). With ``exact_frames`` K, all of these
    apply only once more than K grids were seen (extracted or observed): an exact initialisation.

    Args:
        stamps_us, inv_depth, poses, bins, patch_size: as :class:`~eventvo.vo.OracleSource`.
        noise_px: standard deviation of the per-edge target error, px at 1/4 resolution.
        outlier_rate: share of edges whose error is an outlier instead.
        outlier_px: half-width of the outliers' uniform error, px at 1/4 resolution.
        capture_px: largest distance from the truth an edge is revised from, px at 1/4 resolution.
        far_weight: weight of the edges beyond ``capture_px``.
        exact_frames: grids tracked with the exact oracle before the errors and the reach apply.
    """

    def __init__(self, stamps_us: np.ndarray, inv_depth: np.ndarray, poses: np.ndarray, bins: int = 5,
                 patch_size: int = 3, noise_px: float = 0.0, outlier_rate: float = 0.0, outlier_px: float = 4.0,
                 capture_px: float = float("inf"), far_weight: float = 0.0, exact_frames: int = 0):
        super().__init__(stamps_us, inv_depth, poses, bins, patch_size)
        if noise_px < 0 or not 0 <= outlier_rate <= 1 or outlier_px < 0 or not capture_px > 0:
            raise ValueError("noise_px and outlier_px must be >= 0, outlier_rate in [0, 1] and capture_px > 0")
        if not 0 <= far_weight <= 1 or exact_frames < 0:
            raise ValueError("far_weight must be in [0, 1] and exact_frames >= 0")
        self.noise_px = noise_px
        self.outlier_rate = outlier_rate
        self.outlier_px = outlier_px
        self.capture_px = capture_px
        self.far_weight = far_weight
        self.exact_frames = exact_frames

    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        super().reset(capacity, patches_per_frame, intrinsics, image_size)
        # (source slot, patch, target slot, 2) fixed target errors; None without errors to draw.
        perturbed = self.noise_px > 0 or self.outlier_rate > 0
        self._error = np.zeros((capacity, patches_per_frame, capacity, 2)) if perturbed else None

    def _draw_errors(self, slot: int, generator: torch.Generator) -> None:
        """New fixed errors of the edges from and into ``slot`` (its frame is new)."""
        if self._error is None:
            return
        cap, m = self._error.shape[:2]

        def draw(shape: tuple[int, ...]) -> np.ndarray:
            noise = torch.randn(shape, generator=generator, device=generator.device, dtype=torch.float64) * self.noise_px
            wild = (torch.rand(shape, generator=generator, device=generator.device, dtype=torch.float64) * 2 - 1) * self.outlier_px
            hit = torch.rand(shape[:-1], generator=generator, device=generator.device) < self.outlier_rate
            return torch.where(hit[..., None], wild, noise).cpu().numpy()

        self._error[slot] = draw((m, cap, 2))
        self._error[:, :, slot] = draw((cap, m, 2))

    def observe(self, t_us: int, slot: int, centres: np.ndarray, generator: torch.Generator) -> None:
        super().observe(t_us, slot, centres, generator)
        self._draw_errors(slot, generator)

    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        target, current, valid = self.truth(coords, edges)
        weight = valid.astype(np.float64)
        if self.frames_seen > self.exact_frames:
            far = valid & (np.linalg.norm(target - current, axis=1) > self.capture_px)
            valid &= ~far
            weight = np.where(far, self.far_weight, weight)
            if self._error is not None:
                src, p, dst = (edges.src_slot.cpu().numpy(), edges.patch.cpu().numpy(), edges.dst_slot.cpu().numpy())
                target = target + self._error[src, p, dst]
        delta, weight = self.revisions(target, current, valid, weight, coords.device)
        return hidden, delta, weight


__all__ = ["PerturbedOracle"]
