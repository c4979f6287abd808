"""Loading the official DEVO checkpoint and saving/loading eventvo's own checkpoints.

Accepted layouts:

- the official files: ``{'model_state_dict': state_dict, ...}``, or a bare state dict whose keys
  carry DistributedDataParallel's ``module.`` prefix and may hold an unused ``update.lmbda``;
  the network size is inferred from the parameter shapes;
- eventvo's files (:func:`save_checkpoint`): the weights beside the :class:`ModelConfig`, free
  metadata and optional training state.

Files are read with ``torch.load(weights_only=True)``: no code runs while loading. A file that
pickles other objects is refused unless the caller passes ``trusted=True``.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from ..config import from_dict, to_dict
from ..errors import CheckpointError, ConfigError
from ..fileio import atomic_path
from .config import ModelConfig
from .network import DEVONet

#: ``format`` entry of eventvo's checkpoint files.
FORMAT = "eventvo-devo"
FORMAT_VERSION = 1
#: Entries of the official files that the network does not use.
IGNORED_KEYS = ("update.lmbda",)
_PREFIX = "module."
_LISTED = 8


def load_checkpoint(
    path: str | Path,
    device: str | torch.device = "cpu",
    *,
    config: ModelConfig | None = None,
    trusted: bool = False,
) -> tuple[DEVONet, dict[str, Any]]:
    """Load a DEVO network from an official or an eventvo checkpoint.

    Args:
        path: checkpoint file.
        device: device of the returned network.
        config: network configuration to load into; default the one stored in an eventvo file,
            or for an official file the ``devo`` configuration with the sizes read off the
            parameter shapes.
        trusted: allow files that pickle objects other than tensors and plain containers
            (``torch.load(weights_only=False)`` runs code from the file: only for files you trust).

    Returns:
        The network in eval mode on ``device``, and metadata: for eventvo files the stored
        ``metadata`` (plus ``training`` when saved); for official files ``source``, ``layout``
        and ``ignored_keys``.

    Raises:
        CheckpointError: unreadable or corrupt file, not a checkpoint, or weights that do not fit
            the network (the message lists missing, unexpected and mis-shaped entries).
    """
    path = Path(path)
    obj = _read(path, trusted)
    state, stored_config, metadata = _unpack(path, obj)
    if config is None:
        config = stored_config if stored_config is not None else infer_config(state)
    model = DEVONet(config)
    _check_fit(path, model, state)
    model.load_state_dict(state)
    return model.to(device).eval(), metadata


def save_checkpoint(
    path: str | Path,
    model: DEVONet,
    metadata: Mapping[str, Any] | None = None,
    training: Mapping[str, Any] | None = None,
) -> None:
    """Write the network's weights with its config, metadata and optional training state.

    Args:
        path: output file (written atomically: complete or absent).
        model: the network.
        metadata: plain values (str, int, float, bool, None, lists, dicts with str keys), e.g.
            the data it was trained on.
        training: state to resume training (optimizer/scheduler state dicts, step, ...): plain
            values and tensors.
    """
    _check_plain("metadata", metadata or {}, tensors=False)
    _check_plain("training", training or {}, tensors=True)
    payload = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "config": to_dict(model.config),
        "model_state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "metadata": dict(metadata or {}),
    }
    if training is not None:
        payload["training"] = dict(training)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def infer_config(state: Mapping[str, torch.Tensor], base: ModelConfig | None = None) -> ModelConfig:
    """``base`` (default: the ``devo`` size) with the sizes read off a state dict's shapes.

    Read off: bins, encoder, matching, context and scorer widths, and the correlation radius (from
    the correlation MLP's input, for ``base``'s levels and patch size). Entries that are absent
    keep ``base``'s values; :func:`load_checkpoint` then reports them as missing.
    """
    cfg = ModelConfig.preset("devo") if base is None else base
    sizes: dict[str, Any] = {}
    if "patchify.fnet.conv1.weight" in state:
        sizes["encoder_dim"], sizes["bins"] = state["patchify.fnet.conv1.weight"].shape[:2]
    if "patchify.fnet.conv2.weight" in state:
        sizes["matching_dim"] = state["patchify.fnet.conv2.weight"].shape[0]
    if "patchify.inet.conv2.weight" in state:
        sizes["context_dim"] = state["patchify.inet.conv2.weight"].shape[0]
    scorer = [f"patchify.scorer.scorer.{i}.weight" for i in (0, 2, 4)]
    if all(k in state for k in scorer):
        sizes["scorer_dims"] = tuple(state[k].shape[0] for k in scorer)
    if "update.corr.0.weight" in state:
        # corr_dim = levels x (2r+1)² x P²: the radius, for base's levels and patch size.
        per_offset = len(cfg.corr_levels) * cfg.patch_size**2
        offsets, rest = divmod(state["update.corr.0.weight"].shape[1], per_offset)
        side = math.isqrt(offsets)
        if not rest and side * side == offsets and side % 2:
            sizes["corr_radius"] = side // 2
    try:
        return dataclasses.replace(cfg, **sizes)
    except ConfigError as exc:
        raise CheckpointError(f"checkpoint has unusable sizes: {exc}") from None


#: What a file torch.save wrote starts with: a zip archive (PyTorch >= 1.6) or a pickle (protocol >= 2).
_SIGNATURES = (b"PK\x03\x04", b"\x80")


def _read(path: Path, trusted: bool) -> Any:
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc.strerror or exc})") from None
    if not head.startswith(_SIGNATURES):
        raise CheckpointError(f"{path}: not a PyTorch checkpoint (neither the zip archive nor the pickle that "
                              "torch.save writes)")
    try:
        return torch.load(path, map_location="cpu", weights_only=not trusted)
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc.strerror or exc})") from None
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(exc))
        if found:
            raise CheckpointError(
                f"{path}: the file pickles objects other than tensors ({found.group(1)}), so it was not "
                f"loaded; pass trusted=True only if you trust where it comes from"
            ) from None
        raise CheckpointError(f"{path}: corrupt PyTorch checkpoint (it cannot be unpickled)") from None
    except (RuntimeError, EOFError, ValueError, KeyError, AttributeError) as exc:
        raise CheckpointError(f"{path}: not a PyTorch checkpoint or corrupt ({_first_line(exc)})") from None


def _unpack(path: Path, obj: Any) -> tuple[dict[str, torch.Tensor], ModelConfig | None, dict[str, Any]]:
    """(state dict without prefix and ignored keys, stored config or None, metadata)."""
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"{path}: not a DEVO checkpoint (holds a {type(obj).__name__}, expected a dict)")
    if obj.get("format") == FORMAT:
        if obj.get("version") != FORMAT_VERSION:
            raise CheckpointError(
                f"{path}: eventvo checkpoint version {obj.get('version')!r} is not supported (expected {FORMAT_VERSION})"
            )
        try:
            config = from_dict(ModelConfig, obj.get("config"), source=f"{path}: config")
        except ConfigError as exc:
            raise CheckpointError(str(exc)) from None
        metadata = dict(obj.get("metadata") or {})
        if "training" in obj:
            metadata["training"] = obj["training"]
        return _state_of(path, obj.get("model_state_dict")), config, metadata
    if "model_state_dict" in obj:
        state, ignored = _strip(_state_of(path, obj["model_state_dict"]))
        return state, None, {"source": "official", "layout": "model_state_dict", "ignored_keys": ignored}
    state, ignored = _strip(_state_of(path, obj))
    return state, None, {"source": "official", "layout": "state_dict", "ignored_keys": ignored}


def _state_of(path: Path, state: Any) -> dict[str, torch.Tensor]:
    if not isinstance(state, Mapping) or not state:
        raise CheckpointError(f"{path}: not a DEVO checkpoint (no state dict of weights)")
    bad = [str(k) for k, v in state.items() if not (isinstance(k, str) and isinstance(v, torch.Tensor))]
    if bad:
        raise CheckpointError(f"{path}: not a DEVO checkpoint (entries that are not named tensors: {_names(bad)})")
    return dict(state)


def _strip(state: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], list[str]]:
    """Drop DistributedDataParallel's ``module.`` prefix and the unused entries."""
    if all(k.startswith(_PREFIX) for k in state):
        state = {k[len(_PREFIX) :]: v for k, v in state.items()}
    ignored = [k for k in IGNORED_KEYS if k in state]
    return {k: v for k, v in state.items() if k not in ignored}, ignored


def _check_fit(path: Path, model: DEVONet, state: Mapping[str, torch.Tensor]) -> None:
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    misshaped = [
        f"{k} {tuple(state[k].shape)} in the file, {tuple(v.shape)} in the network"
        for k, v in expected.items()
        if k in state and state[k].shape != v.shape
    ]
    if not (missing or unexpected or misshaped):
        return
    cfg = model.config
    problems = []
    if missing:
        problems.append(f"missing {len(missing)}: {_names(missing)}")
    if unexpected:
        problems.append(f"unexpected {len(unexpected)}: {_names(unexpected)}")
    if misshaped:
        problems.append(f"mis-shaped {len(misshaped)}: {_names(misshaped)}")
    if any(k.startswith("patchify.scorer.") for k in missing):
        problems.append("pass a config with score_map 'gradient' or 'none' for a network without scorer")
    raise CheckpointError(
        f"{path}: weights do not fit the DEVO network (encoder {cfg.encoder_dim}, matching {cfg.matching_dim}, "
        f"context {cfg.context_dim}, score map {cfg.score_map!r}, correlation {cfg.corr_dim}): " + "; ".join(problems)
    )


def _names(items: list[str]) -> str:
    shown = ", ".join(items[:_LISTED])
    return shown if len(items) <= _LISTED else f"{shown}, ... ({len(items) - _LISTED} more)"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _check_plain(name: str, value: Any, *, tensors: bool) -> None:
    """Reject values that ``torch.load(weights_only=True)`` could not read back."""
    if value is None or isinstance(value, (str, int, float, bool)):
        return
    if tensors and isinstance(value, torch.Tensor):
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_plain(f"{name}[{i}]", v, tensors=tensors)
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, (str, int)):
                raise TypeError(f"{name}: key {k!r} must be a str or int")
            _check_plain(f"{name}[{k!r}]", v, tensors=tensors)
        return
    allowed = "plain values or tensors" if tensors else "plain values"
    raise TypeError(f"{name}: {type(value).__name__} cannot be stored in a checkpoint; use {allowed}")


__all__ = ["FORMAT", "FORMAT_VERSION", "infer_config", "load_checkpoint", "save_checkpoint"]
