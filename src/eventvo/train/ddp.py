"""Multi-process training: process groups, devices and DistributedDataParallel.

Launch with ``torchrun`` (one process per GPU, or several CPU processes), on one node::

    torchrun --nproc_per_node 2 -m eventvo.cli train --config configs/train_devo.yaml

or on several (``--nnodes``, ``--node_rank``, ``--rdzv_endpoint``). torchrun sets ``RANK``,
``LOCAL_RANK``, ``WORLD_SIZE``, ``MASTER_ADDR`` and ``MASTER_PORT``; :func:`init_distributed`
reads them (or explicit arguments, e.g. for ``torch.multiprocessing.spawn`` with a ``file://``
init method) and joins the group: NCCL on CUDA, gloo on CPU. Without them it is a single process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn

from ..device import resolve_device


@dataclass(frozen=True)
class DistContext:
    """Where this process stands in the run.

    Attributes:
        rank: global rank (0 writes logs and checkpoints).
        local_rank: rank on this node (selects the GPU).
        world: number of processes.
        device: this process's device.
    """

    rank: int
    local_rank: int
    world: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def init_distributed(device: str = "auto", *, rank: int | None = None, world: int | None = None,
                     local_rank: int | None = None, init_method: str | None = None) -> DistContext:
    """Join the process group of a multi-process run (or describe a single process).

    Args:
        device: device spec (see :func:`eventvo.device.resolve_device`).
        rank, world, local_rank: this process's place; default the torchrun environment
            (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``), else a single process.
        init_method: rendezvous URL (default ``env://``, torchrun's).
    """
    world = int(os.environ.get("WORLD_SIZE", "1")) if world is None else world
    rank = int(os.environ.get("RANK", "0")) if rank is None else rank
    local_rank = int(os.environ.get("LOCAL_RANK", str(rank))) if local_rank is None else local_rank
    dev = resolve_device(device, "run.device", local_rank)
    if world > 1 and not dist.is_initialized():
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo", init_method=init_method or "env://",
                                rank=rank, world_size=world)
    return DistContext(rank, local_rank, world, dev)


def wrap(model: nn.Module, ctx: DistContext) -> nn.Module:
    """``model`` in DistributedDataParallel for a multi-process run, else as it is."""
    if not ctx.distributed:
        return model
    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    # The encoders see channels-last inputs (Patchifier.forward), so their weight gradients come
    # out channels-last; weights in the same layout give DDP's buckets matching strides (else it
    # warns and copies every step). The values are unchanged.
    model = model.to(memory_format=torch.channels_last)
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def mean_over_processes(values: dict[str, float], ctx: DistContext) -> dict[str, float]:
    """The mean of each value over all processes (every process must call it with the same keys)."""
    if not ctx.distributed or not values:
        return dict(values)
    keys = sorted(values)
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=ctx.device)
    dist.all_reduce(t)
    return {k: float(v) / ctx.world for k, v in zip(keys, t.tolist())}


def barrier(ctx: DistContext) -> None:
    """Wait for every process (no-op for a single process)."""
    if ctx.distributed:
        dist.barrier()


def shutdown(ctx: DistContext) -> None:
    """Leave the process group."""
    if ctx.distributed and dist.is_initialized():
        dist.destroy_process_group()


__all__ = ["DistContext", "barrier", "init_distributed", "mean_over_processes", "shutdown", "wrap"]
