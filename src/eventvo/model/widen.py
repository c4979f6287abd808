"""Widening a trained network's encoders without changing what it computes.

A network trained at one size can continue training at a larger ``encoder_dim`` or
``matching_dim`` (Net2Net-style growth, Chen et al. 2016): every old weight keeps its place,
the new output channels of each convolution get a fresh initialisation, and the old output
channels read nothing from the new input channels (zero columns). The encoders' instance norms
work per channel and their residual additions channel by channel, so the old channels, and
with them the context features and the score map, are exactly those of the narrow network.

The one exception is the matching features: the correlation is a sum over their channels, so a
new channel changes it unless it is zero, and a zero channel never gets a gradient (the
correlation's derivative with respect to one side's channel is the other side's). The new
matching channels therefore start at ``matching_scale`` times a fresh initialisation; with the
default 0.05 the correlation moves by a fraction of a percent and training can grow them.
"""

from __future__ import annotations

import dataclasses

import torch

from ..errors import ConfigError
from .config import ModelConfig
from .network import DEVONet

#: Fields of :class:`ModelConfig` that :func:`widen` may increase; all others must agree.
WIDENABLE = ("encoder_dim", "matching_dim")
#: The last layer of the matching encoder, whose new output rows are scaled down.
_MATCHING_OUT = "patchify.fnet.conv2"


def can_widen(narrow: ModelConfig, wide: ModelConfig) -> bool:
    """Whether :func:`widen` maps a ``narrow`` network to ``wide``: equal but for larger or equal
    :data:`WIDENABLE` sizes."""
    same = dataclasses.replace(narrow, **{name: getattr(wide, name) for name in WIDENABLE}) == wide
    return same and all(getattr(wide, name) >= getattr(narrow, name) for name in WIDENABLE)


def widen(
    model: DEVONet,
    config: ModelConfig,
    *,
    matching_scale: float = 0.05,
) -> DEVONet:
    """A network of size ``config`` that computes what ``model`` does (up to the new matching
    channels, see the module docstring).

    Args:
        model: the trained narrow network.
        config: the wider size (see :func:`can_widen`).
        matching_scale: scale of the new matching channels' initial weights.

    The new channels are initialised as a new network's layers are, from torch's global
    generator (seed it for a reproducible widening).

    Returns:
        The wide network on ``model``'s device, in ``model``'s training mode.

    Raises:
        ConfigError: ``config`` is not a widening of ``model.config``.
    """
    if not can_widen(model.config, config):
        changes = [
            f"{f.name} {getattr(model.config, f.name)!r} -> {getattr(config, f.name)!r}"
            for f in dataclasses.fields(ModelConfig)
            if getattr(model.config, f.name) != getattr(config, f.name)
        ]
        raise ConfigError(
            f"cannot widen the network ({'; '.join(changes) or 'no change'}): only "
            f"{' and '.join(WIDENABLE)} may grow, every other size must stay"
        )
    wide = DEVONet(config)
    old = model.state_dict()
    new = wide.state_dict()
    with torch.no_grad():
        for name, target in new.items():
            source = old[name].to(target.dtype)
            if source.shape == target.shape:
                target.copy_(source)
                continue
            if name.startswith(_MATCHING_OUT) and target.shape[0] > source.shape[0]:
                target[source.shape[0]:] *= matching_scale
            if target.ndim > 1:
                # Old outputs must not read the new inputs.
                target[: source.shape[0], source.shape[1]:] = 0
            target[tuple(slice(0, n) for n in source.shape)] = source
    wide.load_state_dict(new)
    return wide.to(next(model.parameters()).device).train(model.training)


__all__ = ["WIDENABLE", "can_widen", "widen"]
