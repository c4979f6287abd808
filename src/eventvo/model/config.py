"""Sizes and patch-selection settings of the DEVO network.

:class:`ModelConfig` is the single source of defaults: its field defaults are the paper's network
(the official checkpoint's sizes) and :data:`PRESETS` holds the named sizes (``devo``, ``compact``).
The YAML files in ``configs/`` are these presets written out for reading and for overriding single
fields with :func:`eventvo.config.load_yaml`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..errors import ConfigError

#: Patch-selection methods (see :mod:`eventvo.model.selector` for what each one does).
SAMPLING_METHODS = ("random", "3p_random", "top_p", "multinomial", "pooled_multinomial")
#: Sources of the score map the sampling methods read.
SCORE_MAPS = ("scorer", "gradient", "none")


@dataclass
class SamplingConfig:
    """How patch centres are chosen in each voxel grid.

    Attributes:
        method: method at inference (``network.eval()``); the paper's default is pooled
            multinomial sampling on a ``grid`` x ``grid`` grid.
        train_method: method in training (``network.train()``); the paper trains with
            ``3p_random`` (3P uniform candidates, keep the P best scored).
        patches_per_frame: patches P per voxel grid; the grid methods need a multiple of grid².
        grid: grid cells per image side; P / grid² patches are drawn in every cell. 1 = no grid.
        shift_quirk: reproduce the official code's in-window draw of pooled multinomial sampling,
            which reads its 4x4 weights one pixel up-left of the drawn pooled cell (see
            :func:`eventvo.model.selector.pooled_multinomial`). On by default for checkpoint
            equivalence.
    """

    method: str = "pooled_multinomial"
    train_method: str = "3p_random"
    patches_per_frame: int = 80
    grid: int = 2
    shift_quirk: bool = True

    def __post_init__(self) -> None:
        for name in ("method", "train_method"):
            value = getattr(self, name)
            if value not in SAMPLING_METHODS:
                raise ConfigError(
                    f"sampling.{name}: unknown method {value!r}; choose one of {', '.join(SAMPLING_METHODS)}"
                )
        if self.grid < 1:
            raise ConfigError(f"sampling.grid must be >= 1, got {self.grid}")
        if self.patches_per_frame < 1:
            raise ConfigError(f"sampling.patches_per_frame must be >= 1, got {self.patches_per_frame}")


@dataclass
class ModelConfig:
    """Sizes of the DEVO network (defaults: the paper's network, 3,397,061 parameters).

    Attributes:
        bins: temporal bins of the input voxel grid.
        encoder_dim: width of the encoders' first stage (the second stage has twice as many).
        matching_dim: channels of the matching features (``fnet``) that the correlation compares.
        context_dim: channels of the context features (``inet``); also the hidden-state size of the
            update operator, since the operator adds the context to its hidden state.
        scorer_dims: widths of the score network's three hidden 3x3 convolutions.
        score_map: where the sampling methods get their scores: the learned ``scorer``, the
            event-``gradient`` magnitude of the voxel grid, or ``none`` (random sampling only;
            the network then has no scorer).
        patch_size: side P of the square patches (and of the correlation's patch grid).
        corr_radius: correlation neighbourhood radius r: (2r+1)² offsets per patch pixel.
        corr_levels: pooling factors of the correlation pyramid over the 1/4-resolution features.
        sampling: patch selection settings.
    """

    bins: int = 5
    encoder_dim: int = 32
    matching_dim: int = 128
    context_dim: int = 384
    scorer_dims: tuple[int, ...] = (8, 16, 32)
    score_map: str = "scorer"
    patch_size: int = 3
    corr_radius: int = 3
    corr_levels: tuple[int, ...] = (1, 4)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)

    def __post_init__(self) -> None:
        positive = ("bins", "encoder_dim", "matching_dim", "context_dim", "patch_size")
        for name in positive:
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.patch_size % 2 == 0:
            raise ConfigError(f"patch_size must be odd (patches are centred on a pixel), got {self.patch_size}")
        if self.corr_radius < 0:
            raise ConfigError(f"corr_radius must be >= 0, got {self.corr_radius}")
        if len(self.scorer_dims) != 3 or min(self.scorer_dims) < 1:
            raise ConfigError(
                f"scorer_dims must be three positive widths (the score map's alignment with the "
                f"features relies on four unpadded convolutions), got {self.scorer_dims}"
            )
        if not self.corr_levels or min(self.corr_levels) < 1:
            raise ConfigError(f"corr_levels must be positive pooling factors, got {self.corr_levels}")
        if self.score_map not in SCORE_MAPS:
            raise ConfigError(f"score_map: unknown source {self.score_map!r}; choose one of {', '.join(SCORE_MAPS)}")
        if self.score_map == "none":
            for name in ("method", "train_method"):
                if getattr(self.sampling, name) != "random":
                    raise ConfigError(f"score_map 'none' has no scores to sample from: set sampling.{name} to 'random'")

    @property
    def corr_dim(self) -> int:
        """Length of one edge's correlation feature: levels x (2r+1)² x P²."""
        return len(self.corr_levels) * (2 * self.corr_radius + 1) ** 2 * self.patch_size**2

    @property
    def corr_reach_px(self) -> int:
        """Largest offset per component (1/4-resolution px) at which the correlation still sees a
        match: the coarsest level's window, radius x pooling factor."""
        return self.corr_radius * max(self.corr_levels)

    @classmethod
    def preset(cls, name: str) -> ModelConfig:
        """A copy of a named size from :data:`PRESETS` (``devo`` or ``compact``)."""
        try:
            return dataclasses.replace(PRESETS[name], sampling=dataclasses.replace(PRESETS[name].sampling))
        except KeyError:
            raise ConfigError(f"unknown model size {name!r}; choose one of {', '.join(PRESETS)}") from None


#: Named sizes. ``devo``: the paper's network, loadable from the official checkpoint.
#: ``compact``: a network for real-time tracking on a 2-core CPU (rationale and timings in
#: docs/design.md, "Network"; it has to be trained, there are no official weights for it).
PRESETS: dict[str, ModelConfig] = {
    "devo": ModelConfig(),
    "compact": ModelConfig(
        encoder_dim=8,
        matching_dim=32,
        context_dim=64,
        scorer_dims=(2, 4, 8),
        corr_radius=2,
        sampling=SamplingConfig(patches_per_frame=48),
    ),
}
