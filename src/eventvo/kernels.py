"""When the CPU's numba kernels may stand in for torch operations."""

from __future__ import annotations

import torch
from torch import Tensor


def numba_applies(*tensors: Tensor, dtypes: tuple[torch.dtype, ...] = (torch.float32,)) -> bool:
    """True for CPU tensors of one dtype among ``dtypes`` of which none needs a gradient (the
    kernels have no backward); anything else takes the torch path."""
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return False
    kinds = {t.dtype for t in tensors}
    return len(kinds) == 1 and kinds <= set(dtypes) and all(t.device.type == "cpu" for t in tensors)


__all__ = ["numba_applies"]
