"""When the CPU's numba kernels may stand in for torch operations."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def numba_applies(*tensors: Tensor, dtypes: tuple[torch.dtype, ...] = (torch.float32,)) -> bool:
    """True for CPU tensors of one dtype among ``dtypes`` of which none needs a gradient (the
    kernels have no backward); anything else takes the torch path."""
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return False
    kinds = {t.dtype for t in tensors}
    return len(kinds) == 1 and kinds <= set(dtypes) and all(t.device.type == "cpu" for t in tensors)


def index_array(index: Tensor) -> np.ndarray:
    """An int64 numpy copy of a CPU index tensor, as the kernels take their indices."""
    return index.numpy().astype(np.int64)


__all__ = ["index_array", "numba_applies"]
