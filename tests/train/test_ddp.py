"""Two-process training with gloo: torchrun through the CLI, and gradient synchronisation."""

import os
import subprocess
import sys

import pytest
import torch
import torch.multiprocessing as mp

from eventvo.config import save_yaml
from eventvo.model import DEVONet, load_checkpoint
from eventvo.train import LossConfig, OptimConfig, Trainer, UnrollConfig, init_distributed


@pytest.mark.slow
def test_torchrun_two_processes(tiny_data, tmp_path, tiny_config):
    config = tmp_path / "tiny.yaml"
    out = tmp_path / "run"
    save_yaml(tiny_config(tiny_data, out, optim=OptimConfig(steps=2)), config)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         "-m", "eventvo.cli", "train", "--config", str(config), "--no-progress"],
        capture_output=True, text=True, env=env, timeout=170,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.count("trained 2 steps") == 1  # only rank 0 reports
    assert "Grad strides do not match bucket view strides" not in proc.stderr  # layouts agree
    _, meta = load_checkpoint(out / "checkpoints" / "step_00000002.pt")
    assert meta["trained_steps"] == 2


def _worker(rank: int, data: str, out: str, init: str, tiny_config, revisions: str, confidence: float) -> None:
    torch.set_num_threads(1)
    ctx = init_distributed("cpu", rank=rank, world=2, init_method=init)
    unroll = UnrollConfig(iterations=6, init_frames=4, revisions=revisions)
    config = tiny_config(data, out, optim=OptimConfig(steps=2), unroll=unroll, loss=LossConfig(confidence_weight=confidence))
    trainer = Trainer(config, progress=False, context=ctx)
    trainer.fit()
    torch.save(trainer.network.state_dict(), os.path.join(out, f"rank{rank}.pt"))


@pytest.mark.slow
@pytest.mark.parametrize(("revisions", "confidence"), [("ba", 0.0), ("direct", 0.0), ("direct", 0.1)])
def test_processes_stay_in_sync(tiny_data, tmp_path, tiny_config, revisions, confidence):
    """Both objectives; ``direct`` without the confidence loss leaves the confidence head out of
    the loss (frozen), which DDP would otherwise refuse as an unused parameter."""
    init = f"file://{tmp_path / 'rendezvous'}"
    mp.spawn(_worker, args=(str(tiny_data), str(tmp_path), init, tiny_config, revisions, confidence), nprocs=2,
             join=True)
    a, b = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    # the ranks trained on different clips, and still hold the same, updated weights
    torch.manual_seed(0)
    initial = DEVONet(tiny_config(tiny_data, tmp_path).model).state_dict()
    assert any(not torch.equal(a[k], initial[k]) for k in a)
    for key in a:
        assert torch.equal(a[key], b[key]), key
