"""Held-out correspondence accuracy of a checkpoint: flow error by starting error, and how well
its confidences rank the edges.

    python benchmarks/bench_flow.py runs/pretrain/checkpoints/step_00003000.pt data/val

Fixed clips of the held-out sequences (no augmentation, centre crop of the run's size; consecutive
clip frames with a mean flow between ``--flow-min`` and ``--flow-max`` of the width, the same for
every checkpoint whatever its run trained on) go through the correspondence objective's forward (``unroll.revisions: direct``, see
:mod:`eventvo.train.forward`) with the same random draws for every checkpoint. Each edge's
starting error is measured by the same forward with the revision head zeroed. Reported per
bucket of starting error (1/4-resolution px): edges, median start, median length of the first
update's revision (what the tracker's motion probe measures), median and mean error after the
last update, and the share under 0.25 px; then the mean confidence per bucket of final
error (a network whose confidences track its errors shows them falling from left to right).

The last table is the capture range from rest, the situation of the tracker's motion probe and of
its initialisation: for frame pairs (k, k + g), g = 1..4, of every held-out sequence at full
resolution, the patches of frame k (the inference sampling) start at their own pixels (zero
motion) and are updated alone; per bucket of true flow, the median error after one update (what
the motion probe sees) and after ``--iterations`` updates.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from pathlib import Path

import numpy as np
import torch

from eventvo.config import from_dict
from eventvo.geometry.lie import se3_inverse
from eventvo.geometry.projective import transform
from eventvo.model import DEVONet, load_checkpoint
from eventvo.train import AugmentConfig, ClipDataset, DataConfig, TrainConfig, UnrolledDEVO
from eventvo.train.forward import FEATURE_STRIDE, min_pixel_error

START_BUCKETS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, float("inf"))
FINAL_BUCKETS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, float("inf"))
FLOW_BUCKETS = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, float("inf"))
GAPS = (1, 2, 3, 4)
PAIRS_PER_SEQUENCE = 4


def _run(model: UnrolledDEVO, batch: dict[str, torch.Tensor], seed: int):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        return model(batch["voxels"], batch["poses"], batch["disps"], batch["intrinsics"], generator=g)


def _from_rest(network: DEVONet, clip: dict[str, torch.Tensor], patches: int, iterations: int,
               seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Patches of the clip's first grid updated from zero motion into its second grid: (M,) true
    flow, error after one update and after ``iterations``, px at 1/4 resolution."""
    m, c = patches, network.config.patch_size // 2
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        out = network.patchify(clip["voxels"], patches_per_frame=m, generator=g)
        levels = network.pyramid(out.fmap[None])
        kk = torch.arange(m)
        ii, jj = torch.zeros_like(kk), torch.ones_like(kk)
        gmap, imap = out.gmap[:1], out.imap[:1].reshape(1, m, -1)
        own = out.patches[:1, :, :2].float()
        coords = own.clone()
        hidden = torch.zeros(1, m, imap.shape[-1])
        errors = []
        for _ in range(iterations):
            corr = network.correlation(gmap, levels, coords, kk, jj)
            hidden, delta, _ = network.update(hidden, imap, corr, ii, jj, kk)
            coords = coords + delta[..., None, None]
            errors.append(coords[0, :, :, c, c])
        pts = out.patches[:1].float().clone()
        cx, cy = pts[0, :, 0, c, c].long(), pts[0, :, 1, c, c].long()
        disp = clip["disps"][0, ::FEATURE_STRIDE, ::FEATURE_STRIDE]
        pts[0, :, 2] = disp[cy, cx][:, None, None]
        gt, valid = transform(se3_inverse(clip["poses"].float())[None], pts, clip["intrinsics"].float()[None] / FEATURE_STRIDE,
                              ii, jj, kk)
        gt, ok = gt[0, :, c, c], valid[0, :, c, c] & (disp[cy, cx] > 0)
        true = (gt - own[0, :, :, c, c]).norm(dim=-1)
        return true[ok], (errors[0] - gt).norm(dim=-1)[ok], (errors[-1] - gt).norm(dim=-1)[ok]


def capture_range(network: DEVONet, data: Path, patches: int, iterations: int) -> None:
    """Print the capture-range table (module docstring)."""
    augment = AugmentConfig(crop=None, scale_prob=0.0, photometric_prob=0.0)
    dataset = ClipDataset([data], DataConfig(frames=2), augment, bins=network.config.bins, augmentation=False)
    true, first, last = [], [], []
    for s, info in enumerate(dataset.sequences):
        for k in np.linspace(1, len(info.depth_t) - 1 - max(GAPS), PAIRS_PER_SEQUENCE).astype(int):
            for gap in GAPS:
                t, e1, en = _from_rest(network, dataset.clip(s, [int(k), int(k) + gap], None), patches, iterations,
                                       seed=int(k) * 10 + gap)
                true.append(t), first.append(e1), last.append(en)
    true, first, last = torch.cat(true), torch.cat(first), torch.cat(last)
    print(f"| true flow [px] | edges | median error after 1 update | after {iterations} |")
    print("|---|---:|---:|---:|")
    for lo, hi in zip(FLOW_BUCKETS[:-1], FLOW_BUCKETS[1:]):
        sel = (true >= lo) & (true < hi)
        if sel.any():
            print(f"| {_label(lo, hi)} | {int(sel.sum())} | {first[sel].median():.2f} | {last[sel].median():.2f} |")


def _label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}" if hi != float("inf") else f">= {lo:g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("data", type=Path, help="folder of held-out simulated sequences")
    parser.add_argument("--clips", type=int, default=12)
    parser.add_argument("--iterations", type=int, default=8, help="updates per clip")
    parser.add_argument("--flow-min", type=float, default=1 / 64, help="clip frames' flow range, x width")
    parser.add_argument("--flow-max", type=float, default=1 / 16)
    parser.add_argument("--patches", type=int, default=32, help="patches per grid of the capture-range table")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    network, meta = load_checkpoint(args.checkpoint)
    network.eval()
    train = from_dict(TrainConfig, meta["train_config"])
    unroll = dataclasses.replace(train.unroll, revisions="direct", iterations=args.iterations)
    augment = AugmentConfig(crop=train.augment.crop, crop_mode="center", scale_prob=0.0, photometric_prob=0.0)
    data = dataclasses.replace(train.data, flow_min=args.flow_min, flow_max=args.flow_max)
    dataset = ClipDataset([args.data], data, augment, bins=network.config.bins, seed=0, augmentation=False)
    model = UnrolledDEVO(network, unroll, train.patches_per_frame, flow_max_gap=train.loss.flow_max_gap)
    still = copy.deepcopy(model)
    still.network.update.d[1].weight.data.zero_()
    still.network.update.d[1].bias.data.zero_()

    c = network.config.patch_size // 2
    starts, firsts, finals, weights, residuals = [], [], [], [], []
    for i in range(args.clips):
        batch = torch.utils.data.default_collate([dataset[i]])
        out, ref = _run(model, batch, i), _run(still, batch, i)
        last, first = out.iterations[-1], ref.iterations[0]
        valid = last.valid
        starts.append(min_pixel_error(first.coords, first.coords_gt)[valid])
        firsts.append((out.iterations[0].coords - first.coords)[..., c, c, :].norm(dim=-1)[valid])
        finals.append(min_pixel_error(last.coords, last.coords_gt)[valid])
        terms = out.confidence[-1]
        weights.append(terms.weight.mean(dim=-1).flatten())
        residuals.append(torch.nan_to_num(terms.residual.norm(dim=-1), nan=float("inf")).flatten())
    start, step1, final = torch.cat(starts), torch.cat(firsts), torch.cat(finals)
    weight, residual = torch.cat(weights), torch.cat(residuals)

    step = meta.get("trained_steps", "?")
    print(f"{args.checkpoint} (step {step}), {args.clips} clips of {args.data}, {args.iterations} updates")
    print("| start error [px] | edges | median start | median first update | median final | mean final | "
          "final < 0.25 px |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for lo, hi in zip(START_BUCKETS[:-1], START_BUCKETS[1:]):
        sel = (start >= lo) & (start < hi)
        if not sel.any():
            continue
        s, f = start[sel], final[sel]
        print(f"| {_label(lo, hi)} | {int(sel.sum())} | {s.median():.2f} | {step1[sel].median():.2f} | "
              f"{f.median():.2f} | {f.mean():.2f} | "
              f"{(f < 0.25).float().mean() * 100:.0f} % |")
    print(f"| all | {start.numel()} | {start.median():.2f} | {step1.median():.2f} | {final.median():.2f} | {final.mean():.2f} | "
          f"{(final < 0.25).float().mean() * 100:.0f} % |")
    print()
    print("| final error [px] | " + " | ".join(_label(lo, hi) for lo, hi in zip(FINAL_BUCKETS[:-1], FINAL_BUCKETS[1:]))
          + " | no ground truth |")
    print("|---|" + "---:|" * len(FINAL_BUCKETS))
    cells = []
    for lo, hi in zip(FINAL_BUCKETS[:-1], FINAL_BUCKETS[1:]):
        sel = (residual >= lo) & (residual < hi)
        cells.append(f"{weight[sel].mean():.2f} ({int(sel.sum())})" if sel.any() else "-")
    sel = torch.isinf(residual)
    cells.append(f"{weight[sel].mean():.2f} ({int(sel.sum())})" if sel.any() else "-")
    print("| mean confidence (edges) | " + " | ".join(cells) + " |")
    print()
    capture_range(network, args.data, args.patches, args.iterations)


if __name__ == "__main__":
    main()
