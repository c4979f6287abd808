"""The training loop: optimiser, schedule, checkpoints, resume, logs, validation.

A run lives in ``run.out_dir``:

* ``config.yaml``: the :class:`TrainConfig` it runs with;
* ``checkpoints/step_XXXXXXXX.pt``: eventvo checkpoints (:func:`eventvo.model.save_checkpoint`,
  written atomically) holding the network, and under ``training`` the optimiser, scheduler,
  step and RNG states; the newest ``run.keep_checkpoints`` are kept;
* ``metrics.jsonl``: one JSON record per logged step (losses and errors averaged over the steps
  since the previous record, lr, steps/s, validation);
* ``tb/``: tensorboard logs of the same figures, plus score-map images.

Randomness: clip ``i`` is a pure function of ``(run.seed, i)`` (see
:class:`~eventvo.train.dataset.ClipDataset`) and the draws of step ``s`` on rank ``r``
(patches, initial depths, edge removal) come from a generator seeded with
``(run.seed, s, r)``, so resuming from a checkpoint continues exactly like an uninterrupted run.
"""

from __future__ import annotations

import copy
import json
import math
import random
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..config import save_yaml, to_dict
from ..errors import CheckpointError, ConfigError, InputError
from ..fileio import atomic_path
from ..model.checkpoint import load_checkpoint, save_checkpoint
from ..model.network import DEVONet
from ..model.widen import can_widen, widen
from .config import TrainConfig
from .dataset import ClipDataset, StepSampler, find_sequences
from .ddp import DistContext, init_distributed, mean_over_processes, shutdown, wrap
from .forward import UnrolledDEVO, UnrollOutput
from .losses import Losses, devo_loss

CHECKPOINT_DIR = "checkpoints"
_CHECKPOINT_RE = re.compile(r"^step_(\d+)\.pt$")


def checkpoint_name(step: int) -> str:
    """File name of the checkpoint after ``step`` steps."""
    return f"step_{step:08d}.pt"


def latest_checkpoint(out_dir: str | Path) -> Path | None:
    """The checkpoint with the most steps in ``out_dir/checkpoints``, or None."""
    folder = Path(out_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CHECKPOINT_RE.match(p.name))]
    return max(found)[1] if found else None


def step_seed(seed: int, step: int, rank: int) -> int:
    """Seed of the generator of step ``step`` on rank ``rank``."""
    return int(np.random.SeedSequence([seed, step, rank]).generate_state(1, np.uint64)[0] >> 1)


def rng_states() -> dict[str, Any]:
    """The global RNG states (torch, CUDA, numpy, random) as plain values and tensors."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    states: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        "python": list(random.getstate()[1]),
    }
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict[str, Any]) -> None:
    """Restore what :func:`rng_states` returned."""
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    random.setstate((3, tuple(states["python"]), None))
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def _precision(config: TrainConfig, device: torch.device) -> torch.dtype | None:
    wanted = config.run.precision
    if wanted == "bf16" or (wanted == "auto" and device.type == "cuda"):
        return torch.bfloat16
    return None


def _batch_to(batch: dict[str, Tensor], device: torch.device) -> dict[str, Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)


@dataclass(frozen=True)
class TrainResult:
    """Outcome of :meth:`Trainer.fit`.

    Attributes:
        step: steps done in total (resumed ones included).
        checkpoint: the last checkpoint written.
        metrics: the last logged metrics.
        steps_per_s: mean speed of this run (since its start or resume).
        skipped: steps whose gradient was not finite (no parameter update).
    """

    step: int
    checkpoint: Path | None
    metrics: dict[str, float]
    steps_per_s: float
    skipped: int


class Trainer:
    """Trains a DEVO network from a :class:`TrainConfig`.

    Args:
        config: the run.
        resume: continue from the newest checkpoint in ``run.out_dir`` (error if there is none).
        progress: show a progress bar (rank 0).
        context: the process's place in a multi-process run (default: from the environment,
            see :func:`eventvo.train.ddp.init_distributed`).
    """

    def __init__(self, config: TrainConfig, *, resume: bool = False, progress: bool = True,
                 context: DistContext | None = None):
        self.config = config
        self.ctx = context if context is not None else init_distributed(config.run.device)
        self.device = self.ctx.device
        self.progress = progress
        self.out_dir = Path(config.run.out_dir)
        if config.run.threads is not None:
            torch.set_num_threads(config.run.threads)
        torch.manual_seed(config.run.seed)
        network = DEVONet(config.model)
        if config.run.init is not None:
            network.load_state_dict(_initial_weights(config).state_dict())
        self.network = network.to(self.device).train()
        if config.unroll.revisions == "direct" and config.loss.confidence_weight == 0:
            # Without BA or the confidence loss nothing uses the confidences: frozen, so that DDP
            # finds no unused parameter.
            self.network.update.w.requires_grad_(False)
        self.model = UnrolledDEVO(
            self.network, config.unroll, config.patches_per_frame, flow_max_gap=config.loss.flow_max_gap,
            score_max_gap=config.loss.score_max_gap, autocast_dtype=_precision(config, self.device),
        )
        self.parallel = wrap(self.model, self.ctx)
        opt = config.optim
        self.optimizer = torch.optim.AdamW(self.network.parameters(), lr=opt.lr, weight_decay=opt.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.OneCycleLR(
            self.optimizer, opt.lr, total_steps=opt.steps, pct_start=opt.warmup, cycle_momentum=False,
            anneal_strategy="linear",
        )
        self.step = 0
        self.skipped = 0
        self.last_checkpoint: Path | None = None
        if resume:
            path = latest_checkpoint(self.out_dir)
            if path is None:
                raise InputError(self.out_dir, f"no checkpoint to resume from in {CHECKPOINT_DIR}/; start without --resume")
            self.load(path)

    # -- state -------------------------------------------------------------------------------

    def structure_only(self, step: int | None = None) -> bool:
        """Whether step ``step`` (default: the current one) holds the poses at the ground truth
        (the first ``loss.structure_only_steps`` steps of the run)."""
        step = self.step if step is None else step
        return step < self.config.loss.structure_only_steps

    def save(self, path: str | Path | None = None, metrics: dict[str, float] | None = None) -> Path:
        """Write a checkpoint of the current state (default: ``checkpoints/step_<step>.pt``)."""
        path = Path(path) if path is not None else self.out_dir / CHECKPOINT_DIR / checkpoint_name(self.step)
        path.parent.mkdir(parents=True, exist_ok=True)
        training = {
            "step": self.step,
            "skipped": self.skipped,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "rng": rng_states(),
        }
        metadata = {"trained_steps": self.step, "train_config": to_dict(self.config), "metrics": dict(metrics or {})}
        save_checkpoint(path, self.network, metadata=metadata, training=training)
        self.last_checkpoint = path
        return path

    def load(self, path: str | Path) -> None:
        """Continue from a checkpoint written by :meth:`save`."""
        loaded, meta = load_checkpoint(path, config=self.config.model)
        training = meta.get("training")
        if not training:
            raise CheckpointError(f"{path}: holds no training state (optimiser, schedule, step) to resume from")
        total = training["scheduler"].get("total_steps")
        if total != self.config.optim.steps:
            raise ConfigError(
                f"{path}: the run was started for {total} steps, not {self.config.optim.steps}; the one-cycle "
                "schedule cannot be changed on resume (start a new run from this checkpoint with --init)"
            )
        self.network.load_state_dict(loaded.state_dict())
        self.optimizer.load_state_dict(training["optimizer"])
        self.scheduler.load_state_dict(training["scheduler"])
        self.step = int(training["step"])
        self.skipped = int(training.get("skipped", 0))
        set_rng_states(training["rng"])
        self.last_checkpoint = Path(path)

    def _prune(self) -> None:
        folder = self.out_dir / CHECKPOINT_DIR
        found = sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := _CHECKPOINT_RE.match(p.name)))
        for _, p in found[: -self.config.run.keep_checkpoints]:
            p.unlink(missing_ok=True)

    # -- one step ----------------------------------------------------------------------------

    def forward(self, batch: dict[str, Tensor], step: int | None = None) -> tuple[Losses, UnrollOutput]:
        """The unrolled forward and the losses of a batch (no update), with the random draws and
        the phase of step ``step`` (default: the current one)."""
        step = self.step if step is None else step
        batch = _batch_to(batch, self.device)
        generator = torch.Generator(device=self.device).manual_seed(step_seed(self.config.run.seed, step, self.ctx.rank))
        structure_only = self.structure_only(step)
        out = self.parallel(batch["voxels"], batch["poses"], batch["disps"], batch["intrinsics"],
                            structure_only=structure_only, generator=generator)
        return devo_loss(out, self.config.loss, structure_only), out

    def train_step(self, batch: dict[str, Tensor]) -> tuple[Losses, UnrollOutput]:
        """One optimisation step on ``batch`` (a collated batch of clips); returns its losses.

        A step whose gradient norm is not finite updates no parameter (counted in
        :attr:`skipped`); the schedule advances either way.
        """
        self.network.train()
        losses, out = self.forward(batch)
        self.optimizer.zero_grad(set_to_none=True)
        losses.total.backward()
        norm = torch.nn.utils.clip_grad_norm_(self.network.parameters(), self.config.optim.clip)
        if torch.isfinite(norm):
            self.optimizer.step()
        else:
            self.skipped += 1
        self.scheduler.step()
        self.step += 1
        losses.metrics["grad_norm"] = float(norm)
        return losses, out

    # -- the loop ----------------------------------------------------------------------------

    def dataset(self) -> ClipDataset:
        cfg = self.config
        return ClipDataset(cfg.data.paths, cfg.data, cfg.augment, cfg.model.bins, cfg.run.seed)

    def loader(self, dataset: ClipDataset) -> torch.utils.data.DataLoader:
        """Batches of clips from the current step on (this process's share)."""
        run = self.config.run
        batch = self.config.optim.batch_size
        return torch.utils.data.DataLoader(
            dataset, batch_size=batch, sampler=StepSampler(self.step, self.ctx.rank, self.ctx.world, batch),
            num_workers=run.workers, worker_init_fn=_worker_init if run.workers else None,
            persistent_workers=run.workers > 0, pin_memory=self.device.type == "cuda",
        )

    def fit(self) -> TrainResult:
        """Train until ``optim.steps``, logging, checkpointing and validating on the way; leaves
        the process group at the end."""
        cfg = self.config
        run = cfg.run
        main = self.ctx.is_main
        if main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            with atomic_path(self.out_dir / "config.yaml") as tmp:
                save_yaml(cfg, tmp)
        logger = _Logger(self.out_dir, run.tensorboard, self.step) if main else None
        validation = find_sequences(cfg.data.validation)[: run.validation_sequences] if cfg.data.validation else []
        data = iter(self.loader(self.dataset()))
        bar = _progress(cfg.optim.steps, self.step) if (main and self.progress) else None
        start_step, start_time = self.step, time.perf_counter()
        window_step, window_time = self.step, start_time
        window = _Mean()
        metrics: dict[str, float] = {}
        try:
            while self.step < cfg.optim.steps:
                losses, out = self.train_step(next(data))
                window.add(losses.metrics)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{losses.metrics['loss']:.3f}", refresh=False)
                step = self.step
                if step % run.log_every == 0 or step == cfg.optim.steps:
                    metrics = mean_over_processes(window.pop(), self.ctx)
                    now = time.perf_counter()
                    metrics["steps_per_s"] = (step - window_step) / max(now - window_time, 1e-9)
                    metrics["lr"] = self.scheduler.get_last_lr()[0]
                    metrics["skipped"] = float(self.skipped)
                    window_step, window_time = step, now
                    if logger is not None:
                        logger.scalars(step, metrics, "train")
                        _write_line(bar, step, metrics)
                if logger is not None and run.image_every and step % run.image_every == 0 and out.score_map is not None:
                    logger.image(step, "train/score_map", out.score_map[0])
                if validation and run.validate_every and step % run.validate_every == 0 and main:
                    logger.scalars(step, validate(self.network, validation, self.device, run.vo_config, run.seed), "val")
                if step % run.checkpoint_every == 0 or step == cfg.optim.steps:
                    if main:
                        self.save(metrics=metrics)
                        self._prune()
        finally:
            if bar is not None:
                bar.close()
            if logger is not None:
                logger.close()
        elapsed = time.perf_counter() - start_time
        speed = (self.step - start_step) / elapsed if elapsed > 0 else 0.0
        shutdown(self.ctx)
        return TrainResult(self.step, self.last_checkpoint, metrics, speed, self.skipped)


def validate(network: DEVONet, paths: list[Path], device: torch.device, vo_config: str | None = None,
             seed: int = 0) -> dict[str, float]:
    """Track simulated sequences with the VO engine and measure the ATE, as ``eventvo benchmark
    --dataset simulated`` does (:func:`eventvo.eval.benchmark.track_spec`: windows between
    consecutive depth-map times, the dataset's keyframe threshold); the trajectory is
    Sim(3)-aligned to the ground truth.

    Returns:
        ``ate_m`` (mean ATE RMSE, m) and ``mpe_pct`` (mean position error / path length, %) over
        the sequences where an alignment was possible, and ``failed`` (sequences that fail the
        evaluation's failure rule, :mod:`eventvo.eval.metrics`).
    """
    from ..eval.benchmark import track_spec
    from ..eval.datasets import load_sequence
    from ..eval.metrics import evaluate
    from ..vo import default_config_name, load_vo_config

    model = copy.deepcopy(network).eval()
    config = load_vo_config(vo_config or default_config_name(model))
    ates, mpes, failed = [], [], 0
    with torch.no_grad():
        for path in paths:
            spec = load_sequence("simulated", Path(path).parent, Path(path).stem)
            trajectory, _ = track_spec(spec, model, config, device, seed)
            metrics = evaluate(trajectory, spec.groundtruth).metrics
            failed += int(metrics.failed)
            if metrics.ate_rmse_m is not None:
                ates.append(metrics.ate_rmse_m)
                mpes.append(metrics.mpe_pct_per_m)
    out = {"failed": float(failed)}
    if ates:
        out.update(ate_m=float(np.mean(ates)), mpe_pct=float(np.mean(mpes)))
    return out


class _Mean:
    """Running means of the metrics of the steps since the last log."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def add(self, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.sums[k] = self.sums.get(k, 0.0) + v
            self.counts[k] = self.counts.get(k, 0) + 1

    def pop(self) -> dict[str, float]:
        out = {k: v / self.counts[k] for k, v in self.sums.items()}
        self.sums, self.counts = {}, {}
        return out


def _initial_weights(config: TrainConfig) -> DEVONet:
    """The network of ``run.init``, widened to ``model`` where it is a narrower one."""
    loaded, _ = load_checkpoint(config.run.init)
    if loaded.config == config.model:
        return loaded
    if can_widen(loaded.config, config.model):
        return widen(loaded, config.model)
    # Any other difference (e.g. sampling settings, or an official file's inferred config):
    # the weights loaded into the configured size, which reports what does not fit.
    loaded, _ = load_checkpoint(config.run.init, config=config.model)
    return loaded


def _progress(total: int, initial: int):
    from ..progress import progress_bar

    return progress_bar(total, initial=initial, unit="step", desc="training", smoothing=0.05)


def _write_line(bar, step: int, metrics: dict[str, float]) -> None:
    shown = ("loss", "flow", "pose", "score", "confidence", "px1", "steps_per_s")
    text = f"step {step}: " + " ".join(f"{k} {metrics[k]:.4g}" for k in shown if k in metrics)
    if bar is not None:
        bar.write(text)
    else:
        print(text, flush=True)


class _Logger:
    """Tensorboard (optional) and ``metrics.jsonl`` of the main process."""

    def __init__(self, out_dir: Path, tensorboard: bool, step: int):
        self.path = out_dir / "metrics.jsonl"
        _truncate_after(self.path, step)
        self.writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                raise ConfigError("tensorboard logs need the tensorboard package (pip install 'eventvo[train]'); "
                                  "or set run.tensorboard: false") from None
            self.writer = SummaryWriter(str(out_dir / "tb"), purge_step=step + 1)

    def scalars(self, step: int, values: dict[str, float], prefix: str) -> None:
        record = {"step": step, "time": time.time(), **{f"{prefix}/{k}": v for k, v in values.items()}}
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
        if self.writer is not None:
            for k, v in values.items():
                if math.isfinite(v):
                    self.writer.add_scalar(f"{prefix}/{k}", v, step)

    def image(self, step: int, tag: str, maps: Tensor) -> None:
        """(N, hs, ws) score maps in [0, 1] side by side."""
        if self.writer is not None:
            self.writer.add_image(tag, torch.cat(list(maps.cpu()), dim=1)[None], step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _truncate_after(path: Path, step: int) -> None:
    """Drop records of steps after ``step`` (written after the checkpoint a run resumes from)."""
    if not path.is_file():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and json.loads(ln)["step"] <= step]
    with atomic_path(path) as tmp:
        tmp.write_text("".join(ln + "\n" for ln in lines))


__all__ = [
    "CHECKPOINT_DIR",
    "TrainResult",
    "Trainer",
    "checkpoint_name",
    "latest_checkpoint",
    "rng_states",
    "set_rng_states",
    "step_seed",
    "validate",
]
