"""How far simulated sequences move per voxel grid, against a training config's clip range.

    python tools/diagnostics/bench_motion.py configs/train_compact_finetune.yaml data/val data/train

For every ``*.h5`` sequence of the folders: the mean optical flow (full-resolution px, from the
ground-truth depth and poses, as the training dataset's frame graph computes it) between
consecutive depth-map times, i.e. per grid of the tracker's windows on that sequence; median, 90th
percentile and largest over the sequence, and the range ``(flow_min, flow_max)`` of the config's
clip sampling in the same unit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eventvo.train import load_train_config
from eventvo.train.dataset import index_sequence


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", help="TrainConfig YAML (its data section)")
    ap.add_argument("folders", nargs="+", type=Path)
    args = ap.parse_args()
    data = load_train_config(args.config).data
    print("| sequence | grid [ms] | median [px] | p90 [px] | max [px] | clip range [px] |")
    print("|---|---:|---:|---:|---:|---|")
    for folder in args.folders:
        for path in sorted(folder.glob("*.h5")):
            info = index_sequence(path, data)
            consecutive = np.diagonal(info.flow, offset=1)
            finite = consecutive[np.isfinite(consecutive)]
            width = info.size[1]
            grid_ms = float(np.diff(info.depth_t).mean()) / 1e3
            print(f"| {path.stem} | {grid_ms:.0f} | {np.median(finite):.1f} | {np.percentile(finite, 90):.1f} | "
                  f"{consecutive.max():.1f} | {data.flow_min * width:.1f}-{data.flow_max * width:.1f} |")


if __name__ == "__main__":
    main()
