"""Settings of DEVO training: data, augmentation, the unrolled forward, losses, optimiser, run.

:class:`TrainConfig`'s field defaults are the paper's training (``devo``: the paper's network,
clips of N = 15 voxel grids, P = 80 patches, 18 updates, 240 000 steps, AdamW at 8e-5) and
:data:`PRESETS` adds ``compact``, the network for real-time CPU tracking trained on a CPU.
``configs/train_devo.yaml`` and ``configs/train_compact.yaml`` are these presets written out; the
stages of the compact network's staged training override single fields of the latter through a
``base:`` key. Load any of them (or any YAML that overrides single fields) with
:func:`load_train_config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from ..config import load_yaml
from ..errors import ConfigError
from ..model.config import ModelConfig

#: Numeric precisions of the network in training: ``auto`` = bf16 autocast on CUDA, float32 on CPU.
PRECISIONS = ("auto", "bf16", "fp32")
#: Crop placements.
CROP_MODES = ("random", "center")


@dataclass
class DataConfig:
    """Training clips drawn from simulated sequence files.

    Attributes:
        paths: sequence HDF5 files or folders searched recursively for ``*.h5`` (``eventvo
            simulate`` output, TartanAir conversions).
        frames: clip length N (the paper: 15).
        flow_min, flow_max: consecutive clip frames are drawn among the frames whose mean optical
            flow from the current one lies in (flow_min, flow_max), as a fraction of the image
            width (the paper's 10 and 75 px at 640 px).
        covisible_flow: frames with a mean flow below this (fraction of the width; the paper's
            256 px at 640 px) count as co-visible; a clip starts only at a frame with more than
            N co-visible frames.
        min_valid: a frame pair whose flow is defined for less than this fraction of the sampled
            pixels (both directions) is not co-visible.
        flow_stride: the flow matrix samples the depth maps every this many pixels.
        depth_quantile, depth_target: each clip is rescaled so that the ``depth_quantile`` of its
            inverse depths becomes ``1 / depth_target`` (DEVO: 0.98 and 0.7); translations follow,
            so the geometry is unchanged.
        cached_sequences: sequences (events in memory) kept open per data-loader worker.
        validation: sequence files or folders for the validation ATE (tracked with the VO
            engine); empty: no validation.
    """

    paths: tuple[str, ...] = ("data/train",)
    frames: int = 15
    flow_min: float = 10.0 / 640.0
    flow_max: float = 75.0 / 640.0
    covisible_flow: float = 256.0 / 640.0
    min_valid: float = 0.7
    flow_stride: int = 16
    depth_quantile: float = 0.98
    depth_target: float = 0.7
    cached_sequences: int = 8
    validation: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise ConfigError(f"data.frames must be >= 2, got {self.frames}")
        if not 0 <= self.flow_min < self.flow_max:
            raise ConfigError(f"data.flow_min must be >= 0 and below data.flow_max, got {self.flow_min} and {self.flow_max}")
        if not self.covisible_flow > 0 or not 0 < self.min_valid <= 1:
            raise ConfigError("data.covisible_flow must be > 0 and data.min_valid in (0, 1]")
        if self.flow_stride < 1 or self.cached_sequences < 1:
            raise ConfigError("data.flow_stride and data.cached_sequences must be >= 1")
        if not 0 < self.depth_quantile <= 1 or not self.depth_target > 0:
            raise ConfigError("data.depth_quantile must be in (0, 1] and data.depth_target > 0")


@dataclass
class AugmentConfig:
    """Augmentation of the clips (DEVO's, see :mod:`eventvo.train.augment`).

    Attributes:
        crop: (width, height) of the training crop, px; None = the full grid.
        crop_mode: ``random`` placement of the crop or ``center`` (DEVO's).
        scale_prob: probability of resizing the clip by a random factor before cropping.
        max_scale_log2: the factor is 2^u, u uniform up to this (DEVO: 0.25).
        photometric_prob: probability of one photometric voxel augmentation per clip (0.33).
        jitter: half-width of uniform noise added to every voxel before normalising (DEVO's code
            adds 1e-4, which makes every voxel non-zero, so its "non-zero" statistics then run
            over all voxels; 0 keeps training and inference normalisation identical).
    """

    crop: tuple[int, int] | None = None
    crop_mode: str = "random"
    scale_prob: float = 0.8
    max_scale_log2: float = 0.25
    photometric_prob: float = 0.33
    jitter: float = 0.0

    def __post_init__(self) -> None:
        if self.crop is not None:
            if len(self.crop) != 2 or min(self.crop) < 16:
                raise ConfigError(f"augment.crop must be (width, height) of at least 16 px, got {self.crop}")
            self.crop = (int(self.crop[0]), int(self.crop[1]))
        if self.crop_mode not in CROP_MODES:
            raise ConfigError(f"augment.crop_mode must be one of {', '.join(CROP_MODES)}, got {self.crop_mode!r}")
        for name in ("scale_prob", "photometric_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"augment.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.max_scale_log2 < 0 or self.jitter < 0:
            raise ConfigError("augment.max_scale_log2 and augment.jitter must be >= 0")


@dataclass
class UnrollConfig:
    """The training-time forward over a clip (DPVO / DEVO ``forward``).

    Attributes:
        iterations: update-operator iterations (18), each followed by BA.
        init_frames: frames in the graph at the start (8); one more is added per iteration after
            the first ``init_frames`` iterations.
        patches_per_frame: patches per voxel grid; None = the model's ``sampling.patches_per_frame``.
        ba_iterations: Gauss-Newton iterations per update (2).
        ba_lambda: damping of the depth block.
        ba_pose_damping: constant added to the pose block's diagonal (10 in training).
        edge_drop_prob: probability, when a frame is added, of removing the edges of frame n - 4
            (DEVO's simulation of keyframe removal).
        revisions: ``ba`` (the paper: the update operator's revisions go through bundle
            adjustment) or ``direct`` (correspondence pre-training: every patch is connected to
            the frames within ``loss.flow_max_gap`` of its own, each edge's reprojection starts
            between its own pixel and the true one and moves by the predicted revision itself,
            RAFT-style; no poses, no BA, no frame joins; see docs/design.md, "Training").
        direct_noise: standard deviation (1/4-resolution px) of the Gaussian noise added to the
            starting reprojections of the ``direct`` mode.
        direct_far_rate: share of the ``direct`` mode's edges that start far from the truth instead
            (the tracker's edges whose reprojection its geometry got wrong): those within the
            correlation's reach (``ModelConfig.corr_reach_px``) train the flow and the confidences,
            those beyond it only the confidences (to be low).
        direct_far_px: their starting error, uniform in ±``direct_far_px`` per component
            (1/4-resolution px).
    """

    iterations: int = 18
    init_frames: int = 8
    patches_per_frame: int | None = None
    ba_iterations: int = 2
    ba_lambda: float = 1e-4
    ba_pose_damping: float = 10.0
    edge_drop_prob: float = 0.1
    revisions: str = "ba"
    direct_noise: float = 0.5
    direct_far_rate: float = 0.0
    direct_far_px: float = 24.0

    def __post_init__(self) -> None:
        if self.revisions not in ("ba", "direct"):
            raise ConfigError(f"unroll.revisions must be 'ba' or 'direct', got {self.revisions!r}")
        if self.direct_noise < 0:
            raise ConfigError(f"unroll.direct_noise must be >= 0, got {self.direct_noise}")
        if not 0 <= self.direct_far_rate <= 1 or self.direct_far_px <= 0:
            raise ConfigError("unroll.direct_far_rate must be in [0, 1] and unroll.direct_far_px > 0, got "
                              f"{self.direct_far_rate} and {self.direct_far_px}")
        if self.direct_far_rate > 0 and self.revisions != "direct":
            raise ConfigError("unroll.direct_far_rate applies only with unroll.revisions: direct; set it to 0")
        if self.iterations < 1 or self.ba_iterations < 1:
            raise ConfigError("unroll.iterations and unroll.ba_iterations must be >= 1")
        if self.init_frames < 2:
            raise ConfigError(f"unroll.init_frames must be >= 2, got {self.init_frames}")
        if self.patches_per_frame is not None and self.patches_per_frame < 1:
            raise ConfigError(f"unroll.patches_per_frame must be >= 1, got {self.patches_per_frame}")
        if not 0 <= self.edge_drop_prob <= 1:
            raise ConfigError(f"unroll.edge_drop_prob must be in [0, 1], got {self.edge_drop_prob}")


@dataclass
class LossConfig:
    """Loss terms and weights (the paper: 0.1 flow + 10 pose + 0.05 score).

    Attributes:
        flow_weight, pose_weight, score_weight: weights of the three terms.
        flow_max_gap: the flow loss uses the edges with 0 < |i - j| <= this (2).
        score_max_gap: the score loss uses the edges with 0 < |i - j| <= this (16).
        score_alpha: alpha of the score loss's inverted weight 1 - alpha ln(w) (DEVO: 0.5).
        pose_from_iteration: the pose loss applies from this iteration on (2).
        max_scale: bound of the scale aligning the predicted trajectory to the ground truth.
        structure_only_steps: for the first this many steps of a run the poses are held at the
            ground truth and BA optimises depths only (1000). It applies to runs started from a
            checkpoint (``run.init``) too: a network that does not track yet needs it there as well;
            set it to 0 to fine-tune weights that already track (the official checkpoint).
        confidence_weight: weight of the confidence term (not in the paper: 0), which fits the
            confidences to the revised reprojection errors when ``unroll.revisions`` is
            ``direct``, where no BA trains them (:func:`eventvo.train.losses.confidence_loss`).
    """

    flow_weight: float = 0.1
    pose_weight: float = 10.0
    score_weight: float = 0.05
    flow_max_gap: int = 2
    score_max_gap: int = 16
    score_alpha: float = 0.5
    pose_from_iteration: int = 2
    max_scale: float = 10.0
    structure_only_steps: int = 1000
    confidence_weight: float = 0.0

    def __post_init__(self) -> None:
        if min(self.flow_weight, self.pose_weight, self.score_weight, self.confidence_weight) < 0:
            raise ConfigError("loss weights must be >= 0")
        if self.flow_max_gap < 1 or self.score_max_gap < 1:
            raise ConfigError("loss.flow_max_gap and loss.score_max_gap must be >= 1")
        if not self.max_scale > 0 or self.structure_only_steps < 0 or self.pose_from_iteration < 0:
            raise ConfigError("loss.max_scale must be > 0, loss.structure_only_steps and loss.pose_from_iteration >= 0")


@dataclass
class OptimConfig:
    """AdamW with a one-cycle schedule (1 % warm-up, linear anneal) and gradient clipping.

    Attributes:
        steps: optimiser steps in total (all processes together take one step each).
        lr: peak learning rate.
        weight_decay: AdamW weight decay.
        warmup: fraction of the steps spent warming up.
        clip: bound of the global gradient norm.
        batch_size: clips per process and step (DEVO: 1).
    """

    steps: int = 240_000
    lr: float = 8e-5
    weight_decay: float = 1e-6
    warmup: float = 0.01
    clip: float = 10.0
    batch_size: int = 1

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ConfigError("optim.steps and optim.batch_size must be >= 1")
        if not self.lr > 0 or self.weight_decay < 0 or not 0 < self.warmup < 1 or not self.clip > 0:
            raise ConfigError("optim.lr and optim.clip must be > 0, optim.weight_decay >= 0, optim.warmup in (0, 1)")


@dataclass
class RunConfig:
    """Where and how a training run executes.

    Attributes:
        out_dir: checkpoints (``checkpoints/step_XXXXXXXX.pt``), tensorboard logs (``tb/``) and
            ``metrics.jsonl``.
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:K``.
        precision: one of :data:`PRECISIONS`.
        threads: torch intra-op threads per process (None: torch's default).
        workers: data-loader worker processes per training process (0: load in the main process).
        seed: every random draw (clips, augmentation, patches, initial depths) follows from it and
            the step number, so a resumed run continues exactly as an uninterrupted one.
        checkpoint_every: steps between checkpoints (K); one is also written at the end.
        keep_checkpoints: checkpoints kept on disk (the newest).
        log_every: steps between logged metrics (tensorboard, metrics.jsonl, a line on stdout); the
            losses and errors logged are the means over these steps.
        image_every: steps between score-map images in tensorboard (0: none).
        validate_every: steps between validation runs (0: none; needs ``data.validation``).
        validation_sequences: at most this many validation sequences per run.
        vo_config: tracker preset or YAML for validation (None: ``paper`` for the paper's network
            size, ``cpu-fast`` for smaller ones).
        init: checkpoint to fine-tune from (an eventvo checkpoint or the official DEVO file).
            A checkpoint whose network is narrower than ``model`` in ``encoder_dim`` or
            ``matching_dim`` (and equal otherwise) is widened to it without changing what it
            computes (:func:`eventvo.model.widen`).
        tensorboard: write tensorboard logs (needs the ``tensorboard`` package, ``eventvo[train]``).
    """

    out_dir: str = "runs/devo"
    device: str = "auto"
    precision: str = "auto"
    threads: int | None = None
    workers: int = 2
    seed: int = 0
    checkpoint_every: int = 10_000
    keep_checkpoints: int = 3
    log_every: int = 10
    image_every: int = 1000
    validate_every: int = 10_000
    validation_sequences: int = 4
    vo_config: str | None = None
    init: str | None = None
    tensorboard: bool = True

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ConfigError(f"run.precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"run.threads must be >= 1, got {self.threads}")
        if self.workers < 0 or self.seed < 0:
            raise ConfigError("run.workers and run.seed must be >= 0")
        if self.checkpoint_every < 1 or self.keep_checkpoints < 1 or self.log_every < 1:
            raise ConfigError("run.checkpoint_every, run.keep_checkpoints and run.log_every must be >= 1")
        if min(self.image_every, self.validate_every, self.validation_sequences) < 0:
            raise ConfigError("run.image_every, run.validate_every and run.validation_sequences must be >= 0")


@dataclass
class TrainConfig:
    """Everything a training run needs (defaults: the paper's training of the paper's network)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    unroll: UnrollConfig = field(default_factory=UnrollConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        if self.unroll.revisions == "ba" and self.unroll.init_frames > self.data.frames:
            raise ConfigError(
                f"unroll.init_frames ({self.unroll.init_frames}) cannot exceed data.frames ({self.data.frames})"
            )
        if self.loss.confidence_weight > 0 and self.unroll.revisions != "direct":
            raise ConfigError(
                "loss.confidence_weight applies only with unroll.revisions: direct (with BA the pose loss trains "
                "the confidences); set it to 0"
            )

    @property
    def patches_per_frame(self) -> int:
        """Patches per voxel grid in training."""
        p = self.unroll.patches_per_frame
        return self.model.sampling.patches_per_frame if p is None else p

    @classmethod
    def preset(cls, name: str) -> TrainConfig:
        """A copy of a named preset from :data:`PRESETS` (``devo`` or ``compact``)."""
        try:
            return _copy(PRESETS[name])
        except KeyError:
            raise ConfigError(f"unknown training preset {name!r}; choose one of {', '.join(PRESETS)}") from None


def _copy(config: TrainConfig) -> TrainConfig:
    return dataclasses.replace(
        config,
        **{f.name: _copy_nested(getattr(config, f.name)) for f in dataclasses.fields(config)},
    )


def _copy_nested(value):
    if dataclasses.is_dataclass(value):
        return dataclasses.replace(value, **{f.name: _copy_nested(getattr(value, f.name)) for f in dataclasses.fields(value)})
    return value


def load_train_config(spec: str | Path) -> TrainConfig:
    """A training config from a preset name (``devo``, ``compact``) or a YAML file."""
    if str(spec) in PRESETS:
        return TrainConfig.preset(str(spec))
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"{spec}: no such training config file (or preset: {', '.join(PRESETS)})")
    return load_yaml(TrainConfig, path)


#: Named trainings. ``devo``: the paper's. ``compact``: the compact network on one CPU core
#: (clips of 10 grids cropped to 160x120, 12 updates, 20 000 steps; the reasons and timings are
#: in docs/design.md, "Training").
PRESETS: dict[str, TrainConfig] = {
    "devo": TrainConfig(),
    "compact": TrainConfig(
        model=ModelConfig.preset("compact"),
        data=DataConfig(frames=10, validation=("data/val",)),
        augment=AugmentConfig(crop=(160, 120)),
        unroll=UnrollConfig(iterations=12),
        optim=OptimConfig(steps=20_000),
        run=RunConfig(
            out_dir="runs/compact",
            device="cpu",
            threads=1,
            workers=0,
            checkpoint_every=200,
            image_every=200,
            validate_every=1000,
            validation_sequences=2,
        ),
    ),
}
