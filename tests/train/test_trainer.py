"""Training steps, overfitting, checkpoints and exact resume, logs, validation."""

import dataclasses
import json
import math

import pytest
import torch

from eventvo import CheckpointError, ConfigError, InputError
from eventvo.model import load_checkpoint
from eventvo.train import OptimConfig, RunConfig, Trainer, UnrollConfig, latest_checkpoint, validate
from eventvo.train.trainer import rng_states, set_rng_states


def _records(out_dir):
    return [json.loads(line) for line in (out_dir / "metrics.jsonl").read_text().splitlines()]


def test_one_step_is_finite_and_updates_the_weights(tiny_data, tmp_path, tiny_config):
    trainer = Trainer(tiny_config(tiny_data, tmp_path), progress=False)
    before = {k: v.clone() for k, v in trainer.network.state_dict().items()}
    batch = torch.utils.data.default_collate([trainer.dataset()[0]])
    losses, _ = trainer.train_step(batch)
    assert math.isfinite(losses.total.item()) and losses.total.item() > 0
    assert {"loss", "flow", "pose", "score", "px1", "grad_norm"} <= set(losses.metrics)
    assert all(math.isfinite(v) for v in losses.metrics.values())
    changed = [k for k, v in trainer.network.state_dict().items() if not torch.equal(v, before[k])]
    assert changed and trainer.step == 1 and trainer.skipped == 0


@pytest.mark.slow
def test_thirty_steps_overfit_one_batch(tiny_data, tmp_path, tiny_config):
    cfg = tiny_config(tiny_data, tmp_path, optim=OptimConfig(steps=30, lr=3e-3, warmup=0.1),
                      unroll=UnrollConfig(iterations=6, init_frames=4, edge_drop_prob=0.0))
    trainer = Trainer(cfg, progress=False)
    batch = torch.utils.data.default_collate([trainer.dataset()[0]])

    def loss():  # the same random draws (those of steps 0-4) before and after
        with torch.no_grad():
            return sum(trainer.forward(batch, step=s)[0].metrics["loss"] for s in range(5)) / 5

    before = loss()
    for _ in range(30):
        trainer.train_step(batch)
    after = loss()
    # A broken gradient leaves the ratio near 1; a working one gives 0.55-0.65 depending on the
    # CPU's float paths (the pose terms converge slower than the flow term).
    assert after < 0.75 * before, (before, after)


def test_resume_continues_exactly(tiny_data, tmp_path, tiny_config):
    run_a, run_b = tmp_path / "a", tmp_path / "b"
    Trainer(tiny_config(tiny_data, run_a), progress=False).fit()
    uninterrupted = {r["step"]: r for r in _records(run_a)}
    assert sorted(uninterrupted) == [1, 2, 3, 4]

    # the same run stopped after the checkpoint of step 2, then resumed
    cfg = tiny_config(tiny_data, run_b)
    first = Trainer(cfg, progress=False)
    loader = iter(first.loader(first.dataset()))
    for _ in range(2):
        first.train_step(next(loader))
    first.save()
    resumed = Trainer(cfg, resume=True, progress=False)
    assert resumed.step == 2
    result = resumed.fit()
    assert result.step == 4
    again = {r["step"]: r for r in _records(run_b)}
    for step in (3, 4):
        for key in ("train/loss", "train/flow", "train/score", "train/lr"):
            assert again[step][key] == pytest.approx(uninterrupted[step][key], rel=1e-6, abs=1e-9), (step, key)
    a = load_checkpoint(latest_checkpoint(run_a))[0].state_dict()
    b = load_checkpoint(latest_checkpoint(run_b))[0].state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-7)


def test_checkpoints_are_eventvo_checkpoints(tiny_data, tmp_path, tiny_config):
    cfg = tiny_config(tiny_data, tmp_path, optim=OptimConfig(steps=6),
                      run=RunConfig(out_dir=str(tmp_path), device="cpu", workers=0, tensorboard=False, checkpoint_every=2,
                                    keep_checkpoints=2, log_every=3, image_every=2, validate_every=0))
    result = Trainer(cfg, progress=False).fit()
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["step_00000004.pt", "step_00000006.pt"]
    assert result.checkpoint == tmp_path / "checkpoints" / "step_00000006.pt"
    model, meta = load_checkpoint(result.checkpoint)
    assert model.config == cfg.model and meta["trained_steps"] == 6
    assert meta["train_config"]["optim"]["steps"] == 6 and meta["training"]["step"] == 6
    assert [r["step"] for r in _records(tmp_path)] == [3, 6]
    assert (tmp_path / "config.yaml").is_file()
    assert not (tmp_path / "tb").exists()


def test_tensorboard_logs(tiny_data, tmp_path, tiny_config):
    pytest.importorskip("torch.utils.tensorboard", reason="tensorboard is an optional dependency (eventvo[train])")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = tiny_config(tiny_data, tmp_path, optim=OptimConfig(steps=2),
                      run=RunConfig(out_dir=str(tmp_path), device="cpu", workers=0, tensorboard=True,
                                    checkpoint_every=2, log_every=1, image_every=2, validate_every=0))
    Trainer(cfg, progress=False).fit()
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = events.Tags()
    assert {"train/loss", "train/flow", "train/pose", "train/score", "train/lr", "train/steps_per_s"} <= set(tags["scalars"])
    assert [e.step for e in events.Scalars("train/loss")] == [1, 2]
    assert tags["images"] == ["train/score_map"]


def test_resume_errors(tiny_data, tmp_path, tiny_config):
    with pytest.raises(InputError, match="no checkpoint to resume from"):
        Trainer(tiny_config(tiny_data, tmp_path), resume=True, progress=False)
    trainer = Trainer(tiny_config(tiny_data, tmp_path), progress=False)
    trainer.save()
    with pytest.raises(ConfigError, match="started for 4 steps"):
        Trainer(tiny_config(tiny_data, tmp_path, optim=OptimConfig(steps=8)), resume=True, progress=False)
    from eventvo.model import save_checkpoint

    save_checkpoint(tmp_path / "checkpoints" / "step_00000009.pt", trainer.network)
    with pytest.raises(CheckpointError, match="no training state"):
        Trainer(tiny_config(tiny_data, tmp_path), resume=True, progress=False)


def test_fine_tuning_starts_from_the_given_weights(tiny_data, tmp_path, tiny_config):
    source = Trainer(tiny_config(tiny_data, tmp_path / "src"), progress=False)
    with torch.no_grad():
        for p in source.network.parameters():
            p.add_(0.5)
    path = source.save(tmp_path / "init.pt")
    cfg = tiny_config(tiny_data, tmp_path / "dst")
    cfg.run.init = str(path)
    tuned = Trainer(cfg, progress=False)
    for k, v in source.network.state_dict().items():
        assert torch.equal(tuned.network.state_dict()[k], v)
    assert tuned.structure_only(0) == (cfg.loss.structure_only_steps > 0)
    cfg.loss.structure_only_steps = 5
    assert Trainer(cfg, progress=False).structure_only(4) and not Trainer(cfg, progress=False).structure_only(5)


def test_fine_tuning_from_an_official_layout_file(tiny_data, tmp_path, tiny_config):
    """The official DEVO files hold DDP-prefixed weights under model_state_dict (and an unused lmbda)."""
    source = Trainer(tiny_config(tiny_data, tmp_path / "src"), progress=False).network
    state = {f"module.{k}": v + 1.0 for k, v in source.state_dict().items()}
    state["module.update.lmbda"] = torch.tensor([1e-4])
    torch.save({"model_state_dict": state, "steps": 240000}, tmp_path / "official.pth")
    cfg = tiny_config(tiny_data, tmp_path / "dst")
    cfg.run.init = str(tmp_path / "official.pth")
    tuned = Trainer(cfg, progress=False).network.state_dict()
    for k, v in source.state_dict().items():
        assert torch.equal(tuned[k], v + 1.0), k


def test_rng_states_round_trip():
    import random

    import numpy as np

    states = rng_states()
    a = (torch.rand(3), np.random.rand(3), random.random())
    set_rng_states(states)
    b = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_validation_tracks_a_sequence(tiny_data, tmp_path, tiny_config):
    trainer = Trainer(tiny_config(tiny_data, tmp_path), progress=False)
    paths = sorted(tiny_data.glob("*.h5"))[:1]
    vo = tmp_path / "vo.yaml"
    vo.write_text("patches_per_frame: 8\n")  # 64x48 grids hold few patches
    out = validate(trainer.network, paths, torch.device("cpu"), str(vo))
    assert "failed" in out and (out["failed"] == 1.0 or ("ate_m" in out and math.isfinite(out["ate_m"])))
    assert trainer.network.training  # validation works on a copy


def test_missing_tensorboard_is_a_config_error(tiny_data, tmp_path, tiny_config, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import now fails
    cfg = tiny_config(tiny_data, tmp_path, run=RunConfig(out_dir=str(tmp_path), device="cpu", workers=0, tensorboard=True))
    with pytest.raises(ConfigError, match="tensorboard: false"):
        Trainer(cfg, progress=False).fit()


def test_logged_metrics_are_means_over_the_interval(tiny_data, tmp_path, tiny_config):
    every = {}
    for log_every in (1, 2):
        out = tmp_path / f"log{log_every}"
        cfg = tiny_config(tiny_data, out, run=RunConfig(out_dir=str(out), device="cpu", workers=0, tensorboard=False,
                                                        checkpoint_every=4, log_every=log_every))
        Trainer(cfg, progress=False).fit()
        every[log_every] = {r["step"]: r for r in _records(out)}
    assert sorted(every[2]) == [2, 4]
    for step in (2, 4):
        for key in ("train/loss", "train/flow", "train/score"):
            mean = (every[1][step - 1][key] + every[1][step][key]) / 2
            assert every[2][step][key] == pytest.approx(mean, rel=1e-6), (step, key)


def test_fine_tuning_starts_from_the_checkpoint_and_refuses_another_size(tiny_data, tmp_path, tiny_config):
    source = Trainer(tiny_config(tiny_data, tmp_path / "src"), progress=False)
    path = source.save(tmp_path / "init.pt")
    cfg = tiny_config(tiny_data, tmp_path / "dst")
    cfg.run.init = str(path)
    started = Trainer(cfg, progress=False).network.state_dict()
    for k, v in source.network.state_dict().items():
        assert torch.equal(started[k], v), k
    for field in ("encoder_dim", "context_dim"):
        cfg.model = dataclasses.replace(source.config.model, **{field: 2 * getattr(source.config.model, field)})
        with pytest.raises(CheckpointError, match="weights do not fit"):
            Trainer(cfg, progress=False)
