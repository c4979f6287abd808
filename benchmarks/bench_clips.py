"""The training objective's figures on clips of the training and of the held-out sequences.

    python benchmarks/bench_clips.py checkpoints/compact_finetune2.pt --config configs/train_compact_finetune4.yaml

The network of the checkpoint runs the training forward of the config (its unroll, clip sampling
and losses; no augmentation, no gradient) on ``--clips`` clips drawn with the same seed from each
folder (default data/train and data/val). Reported per folder: the last iteration's flow error
(mean and median over the clips, 1/4-resolution px), the share of edges within 1 px (``px1``) and
the pose error. Similar figures on both folders mean the network is not overfitting its training
sequences; how far they are from zero is how much of the training set it has not learned.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

import numpy as np
import torch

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
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_train_config(args.config)
    with tempfile.TemporaryDirectory() as out:
        run = dataclasses.replace(cfg.run, out_dir=out, tensorboard=False, init=args.checkpoint)
        trainer = Trainer(dataclasses.replace(cfg, run=run), progress=False)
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


if __name__ == "__main__":
    main()
