"""The training objective's figures on clips of the training and of the held-out sequences.

    python tools/diagnostics/bench_clips.py runs/finetune/checkpoints/step_00000400.pt --config configs/train_compact_long.yaml

The network of the checkpoint runs the training forward of the config (its unroll, clip sampling
and losses; no augmentation, no gradient) on ``--clips`` clips drawn with the same seed from each
folder (default data/train and data/val). Reported per folder: the last iteration's flow error
(mean and median over the clips, 1/4-resolution px), the share of edges within 1 px (``px1``) and
the pose error. Similar figures on both folders mean the network is not overfitting its training
sequences; how far they are from zero is how much of the training set it has not learned.

``--consecutive S`` measures what the tracker needs instead: clips of grids k, k + S, ..., one
starting every 4 grids of every sequence of the folders (not the frame graph's draws), and per
4-frame step of the last iteration the angle between the estimated and the true displacement
(each in the step's first camera), and per clip the ratio of the last step's scale to the first's
(1: no drift within the clip); ``--clips`` does not apply. The per-clip pose error does not see
either: its clips move little and it is scored after a scale fit.

    python tools/diagnostics/bench_clips.py CKPT --config configs/train_compact_long.yaml --folders data/val --consecutive 1
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

import numpy as np
import torch

from eventvo.geometry import se3_compose, se3_inverse
from eventvo.train import load_train_config
from eventvo.train.dataset import ClipDataset
from eventvo.train.trainer import Trainer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--config", required=True, help="TrainConfig YAML")
    ap.add_argument("--folders", nargs="+", default=["data/train", "data/val"])
    ap.add_argument("--clips", type=int, default=16)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--consecutive", type=int, default=0, metavar="S",
                    help="direction and scale drift on clips of every S-th grid instead")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_train_config(args.config)
    with tempfile.TemporaryDirectory() as out:
        run = dataclasses.replace(cfg.run, out_dir=out, tensorboard=False, init=args.checkpoint)
        trainer = Trainer(dataclasses.replace(cfg, run=run), progress=False)
        if args.consecutive:
            consecutive(trainer, cfg, args.folders, args.consecutive, args.seed)
            return
        print("| folder | clips | flow mean [px] | flow median [px] | px1 | pose mean | pose median |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for folder in args.folders:
            clips = ClipDataset([folder], cfg.data, cfg.augment, cfg.model.bins, seed=args.seed, augmentation=False)
            rows = []
            for i in range(args.clips):
                batch = torch.utils.data.default_collate([clips[i]])
                with torch.no_grad():
                    losses, _ = trainer.forward(batch, step=cfg.loss.structure_only_steps + i)
                rows.append([losses.metrics[k] for k in ("flow", "px1", "pose")])
            r = np.array(rows)
            print(f"| {folder} | {len(r)} | {r[:, 0].mean():.3f} | {np.median(r[:, 0]):.3f} | {r[:, 1].mean():.3f} | "
                  f"{r[:, 2].mean():.4f} | {np.median(r[:, 2]):.4f} |", flush=True)


def _steps(poses: torch.Tensor) -> np.ndarray:
    """(n, 7) world-to-camera poses -> (n // 4, 3) displacement over every 4 frames, in the
    step's first camera."""
    return se3_compose(poses[:-4:4], se3_inverse(poses[4::4]))[:, :3].numpy()


def consecutive(trainer: Trainer, cfg, folders: list[str], stride: int, seed: int) -> None:
    print("| folder | clips | direction error median [deg] | p90 [deg] | scale last / first step, median |")
    print("|---|---:|---:|---:|---:|")
    for folder in folders:
        clips = ClipDataset([folder], cfg.data, cfg.augment, cfg.model.bins, seed=seed, augmentation=False)
        angles, ratios = [], []
        for index, info in enumerate(clips.sequences):
            last_start = len(info.depth_t) - 1 - (cfg.data.frames - 1) * stride
            for k in range(1, last_start + 1, 4):
                frames = [k + stride * i for i in range(cfg.data.frames)]
                batch = torch.utils.data.default_collate([clips.clip(index, frames, None)])
                with torch.no_grad():
                    _, out = trainer.forward(batch, step=cfg.loss.structure_only_steps + k)
                est, gt = _steps(out.iterations[-1].poses[0]), _steps(out.iterations[-1].poses_gt[0])
                ne, ng = np.linalg.norm(est, axis=1), np.linalg.norm(gt, axis=1)
                cos = (est * gt).sum(axis=1) / np.maximum(ne * ng, 1e-12)
                angles.extend(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
                ratios.append(ne[-1] / ne[0] * ng[0] / ng[-1])
        a = np.array(angles)
        print(f"| {folder} | {len(ratios)} | {np.median(a):.1f} | {np.percentile(a, 90):.1f} | "
              f"{np.median(ratios):.2f} |", flush=True)


if __name__ == "__main__":
    main()
