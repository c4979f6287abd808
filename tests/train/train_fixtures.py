"""The tiny training configuration of the training tests, in a module of its own: the DDP test
pickles it into spawned processes, which must import it by a name no other test folder uses
(every folder's ``conftest`` is called ``conftest``)."""

from pathlib import Path

from eventvo.model import ModelConfig
from eventvo.train import AugmentConfig, DataConfig, LossConfig, OptimConfig, RunConfig, TrainConfig, UnrollConfig


def tiny_train_config(data: Path, out: Path, **sections) -> TrainConfig:
    """A training run small enough for a test (compact network, 6 grids of 64x48, 8 patches, 6
    updates); ``sections`` replace whole sections, e.g. ``optim=OptimConfig(steps=3)``."""
    model = ModelConfig.preset("compact")
    model.sampling.patches_per_frame = 8
    base = {
        "model": model,
        "data": DataConfig(paths=(str(data),), frames=6),
        "augment": AugmentConfig(),
        "unroll": UnrollConfig(iterations=6, init_frames=4),
        "loss": LossConfig(structure_only_steps=0),
        "optim": OptimConfig(steps=4),
        "run": RunConfig(out_dir=str(out), device="cpu", workers=0, tensorboard=False, checkpoint_every=2,
                         log_every=1, image_every=0, validate_every=0),
    }
    base.update(sections)
    return TrainConfig(**base)
