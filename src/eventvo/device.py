"""Device specs of the command line and of configs (``auto``, ``cpu``, ``cuda``, ``cuda:K``)."""

from __future__ import annotations

import torch

from .errors import ConfigError


def resolve_device(spec: str, option: str = "device", index: int | None = None) -> torch.device:
    """The torch device of ``spec``.

    Args:
        spec: ``auto`` (CUDA when available, else CPU), or any torch device string.
        option: the option or config key that gave ``spec``, named in errors (``--device``,
            ``run.device``).
        index: the CUDA device for a plain ``cuda`` (a process's local rank); None keeps torch's
            current device.

    Raises:
        ConfigError: ``spec`` is no device, or names CUDA where none is available.
    """
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(spec)
    except RuntimeError:
        raise ConfigError(f"{option}: unknown device {spec!r}; use auto, cpu, cuda or cuda:K") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"{option} is {spec!r} but CUDA is not available; use cpu or auto")
        if device.index is None and index is not None:
            device = torch.device("cuda", index)
    return device


__all__ = ["resolve_device"]
