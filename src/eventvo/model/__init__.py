"""The DEVO network in pure PyTorch, parameter-compatible with the official checkpoint.

- :class:`ModelConfig` / :data:`PRESETS`: sizes (``devo``: the paper's, ``compact``: CPU real time).
- :class:`DEVONet`: ``patchify`` (encoders, score map, patch selection) and ``update``.
- :mod:`eventvo.model.correlation`: ``correlation`` / ``pyramid``, the edges' correlation features
  (also :meth:`DEVONet.correlation` / :meth:`DEVONet.pyramid`).
- :func:`load_checkpoint` / :func:`save_checkpoint`: official and eventvo checkpoint files.
- :func:`network_cost`: parameters and multiply-accumulates.
"""

from .checkpoint import infer_config, load_checkpoint, save_checkpoint
from .config import PRESETS, SAMPLING_METHODS, SCORE_MAPS, ModelConfig, SamplingConfig
from .flops import NetworkCost, network_cost
from .network import DEVONet, PatchifyOutput, Patchifier
from .selector import Scorer, event_gradient, select_patches
from .update import UpdateOperator

__all__ = [
    "DEVONet",
    "ModelConfig",
    "NetworkCost",
    "PRESETS",
    "PatchifyOutput",
    "Patchifier",
    "SAMPLING_METHODS",
    "SCORE_MAPS",
    "SamplingConfig",
    "Scorer",
    "UpdateOperator",
    "event_gradient",
    "infer_config",
    "load_checkpoint",
    "network_cost",
    "save_checkpoint",
    "select_patches",
]
