"""Training DEVO on simulated event sequences (the paper's recipe, on CPU or GPUs).

- :class:`TrainConfig` / :data:`PRESETS` / :func:`load_train_config`: every setting of a run
  (``devo``: the paper's training; ``compact``: the CPU network on one core).
- :class:`ClipDataset`: clips of N voxel grids with ground-truth poses and depth, drawn through
  flow-based frame graphs, augmented as DEVO does (:mod:`eventvo.train.augment`).
- :class:`UnrolledDEVO`: the training-time forward (network + BA over a clip);
  :func:`devo_loss`: flow, pose and score losses.
- :class:`Trainer`: AdamW + one-cycle schedule, checkpoints and resume, tensorboard and
  ``metrics.jsonl``, validation ATE, DistributedDataParallel under ``torchrun``
  (:mod:`eventvo.train.ddp`).
"""

from .augment import OPERATIONS, STRENGTHS, photometric_augment, random_photometric, spatial_augment
from .config import (
    AugmentConfig,
    DataConfig,
    LossConfig,
    OptimConfig,
    PRESETS,
    RunConfig,
    TrainConfig,
    UnrollConfig,
    load_train_config,
)
from .dataset import (
    ClipDataset,
    StepSampler,
    find_sequences,
    flow_matrix,
    index_sequence,
    sample_clip_frames,
    simulate_training_set,
)
from .ddp import DistContext, init_distributed
from .forward import ConfidenceTerms, IterationOutput, ScoreTerms, UnrolledDEVO, UnrollOutput
from .losses import Losses, alignment_scale, confidence_loss, devo_loss, flow_loss, pose_errors, score_loss
from .trainer import TrainResult, Trainer, latest_checkpoint, validate

__all__ = [
    "AugmentConfig",
    "ClipDataset",
    "ConfidenceTerms",
    "DataConfig",
    "DistContext",
    "IterationOutput",
    "LossConfig",
    "Losses",
    "OPERATIONS",
    "OptimConfig",
    "PRESETS",
    "RunConfig",
    "STRENGTHS",
    "ScoreTerms",
    "StepSampler",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "UnrollConfig",
    "UnrollOutput",
    "UnrolledDEVO",
    "alignment_scale",
    "confidence_loss",
    "devo_loss",
    "find_sequences",
    "flow_loss",
    "flow_matrix",
    "index_sequence",
    "init_distributed",
    "latest_checkpoint",
    "load_train_config",
    "photometric_augment",
    "pose_errors",
    "random_photometric",
    "sample_clip_frames",
    "score_loss",
    "simulate_training_set",
    "spatial_augment",
    "validate",
]
