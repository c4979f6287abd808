"""The network to track with: a checkpoint given by the user, else the bundled weights."""

from __future__ import annotations

from pathlib import Path

import torch

from ..errors import CheckpointError
from ..model.checkpoint import load_checkpoint
from ..model.config import PRESETS as MODEL_PRESETS
from ..model.network import DEVONet

#: The trained compact network shipped with the package (``eventvo/weights/compact.pt``).
BUNDLED_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "compact.pt"


def load_model(weights: str | Path | None = None, device: str | torch.device = "cpu") -> tuple[DEVONet, dict]:
    """The network to track with: ``weights`` (an eventvo checkpoint or the official DEVO file),
    else the bundled compact network.

    Raises:
        CheckpointError: no file given and no trained weights bundled, or an unusable file.
    """
    if weights is None:
        if not BUNDLED_WEIGHTS.is_file():
            raise CheckpointError(
                f"no trained weights are bundled with this installation (expected {BUNDLED_WEIGHTS}); "
                "pass --weights FILE (an eventvo checkpoint, or the official DEVO checkpoint with --config paper)"
            )
        weights = BUNDLED_WEIGHTS
    return load_checkpoint(weights, device)


def default_config_name(model: DEVONet) -> str:
    """``paper`` for a network of the paper's size, ``cpu-fast`` for any smaller one."""
    cfg, devo = model.config, MODEL_PRESETS["devo"]
    same = (cfg.encoder_dim, cfg.matching_dim, cfg.context_dim) == (devo.encoder_dim, devo.matching_dim, devo.context_dim)
    return "paper" if same else "cpu-fast"


__all__ = ["BUNDLED_WEIGHTS", "default_config_name", "load_model"]
