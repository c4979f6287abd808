"""Held-out correspondence accuracy of a checkpoint: flow error by starting error, and how well
its confidences rank the edges.

    python tools/diagnostics/bench_flow.py runs/pretrain/checkpoints/step_00003000.pt data/val

Fixed clips of the held-out sequences (no augmentation, centre crop of the run's size; consecutive
clip frames with a mean flow between ``--flow-min`` and ``--flow-max`` of the width, the same for
every checkpoint whatever its run trained on) go through the correspondence objective's forward (``unroll.revisions: direct``, see
:mod:`eventvo.train.forward`; no far-started edges, whatever the run's ``direct_far_rate``) with the
same random draws for every checkpoint. Each edge's
starting error is measured by the same forward with the revision head zeroed. Reported per
bucket of starting error (1/4-resolution px): edges, median start, median length of the first
update's revision (what the tracker's motion probe measures), median and mean error after the
last update, and the share under 0.25 px; then the mean confidence per bucket of final
error (a network whose confidences track its errors shows them falling from left to right).

The last table is the capture range from rest, the situation of the tracker's motion probe and of
its initialisation: for frame pairs (k, k + g), g = 1..4, of every held-out sequence at full
resolution, the patches of frame k (the inference sampling) start at their own pixels (zero
motion) and are updated alone; per bucket of true flow, the median error after one update (what
the motion probe sees) and after ``--iterations`` updates. A last table asks where the precision
is lost: for the same patches started at their true reprojection, the distance from the truth of
the matching features' own correlation peak (finest level, summed over the patch pixels, refined
by a parabola per axis) and of the network's estimate after ``--iterations`` updates.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from pathlib import Path
from typing import NamedTuple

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


class _Pair(NamedTuple):
    """Per patch of one frame pair (valid ground truth only), px at 1/4 resolution."""

    flow: torch.Tensor  # true flow of the patch centre
    rest_first: torch.Tensor  # error after one update from zero motion
    rest_last: torch.Tensor  # ... after ``iterations`` updates
    truth_last: torch.Tensor  # error after ``iterations`` updates started at the truth
    peak: torch.Tensor  # distance of the correlation peak from the truth


def _pair_edges(m: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``ii, jj, kk`` (M,) of the edges from frame 0's M patches into frame 1."""
    kk = torch.arange(m)
    return torch.zeros_like(kk), torch.ones_like(kk), kk


def _updates(network: DEVONet, out, levels, coords: torch.Tensor, iterations: int) -> list[torch.Tensor]:
    """Patch-centre reprojections (M, 2) after each of ``iterations`` updates of the edges from
    frame 0's patches into frame 1, started at ``coords`` (1, M, 2, P, P)."""
    m, c = coords.shape[1], network.config.patch_size // 2
    ii, jj, kk = _pair_edges(m)
    imap = out.imap[:1].reshape(1, m, -1)
    hidden = torch.zeros(1, m, imap.shape[-1])
    centres = []
    for _ in range(iterations):
        corr = network.correlation(out.gmap[:1], levels, coords, kk, jj)
        hidden, delta, _ = network.update(hidden, imap, corr, ii, jj, kk)
        coords = coords + delta[..., None, None]
        centres.append(coords[0, :, :, c, c])
    return centres


def _peak(network: DEVONet, out, levels, gt: torch.Tensor) -> torch.Tensor:
    """(M,) distance from the truth of the finest level's correlation peak, summed over the patch
    pixels and refined by a parabola per axis: how well the matching features alone localise."""
    cfg = network.config
    r, p, m = cfg.corr_radius, cfg.patch_size, gt.shape[1]
    _, jj, kk = _pair_edges(m)
    corr = network.correlation(out.gmap[:1], levels, gt, kk, jj)
    v = corr.reshape(m, 2 * r + 1, 2 * r + 1, p * p, len(cfg.corr_levels))[..., 0].sum(dim=-1)  # (M, o_x, o_y)
    best = v.flatten(1).argmax(dim=1)
    ox, oy = best // (2 * r + 1), best % (2 * r + 1)
    rows = torch.arange(m)

    def refine(lo: torch.Tensor, mid: torch.Tensor, hi: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
        inner = (at > 0) & (at < 2 * r)
        curve = lo - 2 * mid + hi
        shift = torch.where(curve < 0, 0.5 * (lo - hi) / curve.clamp(max=-1e-12), torch.zeros_like(curve))
        return at.float() - r + torch.where(inner, shift.clamp(-0.5, 0.5), torch.zeros_like(shift))

    xm, xp = (ox - 1).clamp(min=0), (ox + 1).clamp(max=2 * r)
    ym, yp = (oy - 1).clamp(min=0), (oy + 1).clamp(max=2 * r)
    px = refine(v[rows, xm, oy], v[rows, ox, oy], v[rows, xp, oy], ox)
    py = refine(v[rows, ox, ym], v[rows, ox, oy], v[rows, ox, yp], oy)
    return torch.stack([px, py], dim=-1).norm(dim=-1)


def _pair(network: DEVONet, clip: dict[str, torch.Tensor], patches: int, iterations: int, seed: int) -> _Pair:
    """The patches of the clip's first grid in its second: updated from zero motion, updated from
    the truth, and the correlation peak at the truth."""
    m, c = patches, network.config.patch_size // 2
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        out = network.patchify(clip["voxels"], patches_per_frame=m, generator=g)
        levels = network.pyramid(out.fmap[None])
        ii, jj, kk = _pair_edges(m)
        own = out.patches[:1, :, :2].float()
        pts = out.patches[:1].float().clone()
        cx, cy = pts[0, :, 0, c, c].long(), pts[0, :, 1, c, c].long()
        disp = clip["disps"][0, ::FEATURE_STRIDE, ::FEATURE_STRIDE]
        pts[0, :, 2] = disp[cy, cx][:, None, None]
        gt, valid = transform(se3_inverse(clip["poses"].float())[None], pts, clip["intrinsics"].float()[None] / FEATURE_STRIDE,
                              ii, jj, kk)
        ok = valid[0, :, c, c] & (disp[cy, cx] > 0)
        gt = gt.permute(0, 1, 4, 2, 3).contiguous()  # (1, M, 2, P, P), as the correlation takes it
        centre = gt[0, :, :, c, c]
        rest = _updates(network, out, levels, own.clone(), iterations)
        truth = _updates(network, out, levels, gt.clone(), iterations)
        peak = _peak(network, out, levels, gt)
    return _Pair(
        (centre - own[0, :, :, c, c]).norm(dim=-1)[ok], (rest[0] - centre).norm(dim=-1)[ok],
        (rest[-1] - centre).norm(dim=-1)[ok], (truth[-1] - centre).norm(dim=-1)[ok], peak[ok],
    )


def capture_range(network: DEVONet, data: Path, patches: int, iterations: int) -> None:
    """Print the capture-range and precision tables (module docstring)."""
    augment = AugmentConfig(crop=None, scale_prob=0.0, photometric_prob=0.0)
    dataset = ClipDataset([data], DataConfig(frames=2), augment, bins=network.config.bins, augmentation=False)
    pairs = []
    for s, info in enumerate(dataset.sequences):
        for k in np.linspace(1, len(info.depth_t) - 1 - max(GAPS), PAIRS_PER_SEQUENCE).astype(int):
            for gap in GAPS:
                pairs.append(_pair(network, dataset.clip(s, [int(k), int(k) + gap], None), patches, iterations,
                                   seed=int(k) * 10 + gap))
    r = _Pair(*(torch.cat(t) for t in zip(*pairs)))
    print(f"| true flow [px] | edges | median error after 1 update | after {iterations} |")
    print("|---|---:|---:|---:|")
    for lo, hi in zip(FLOW_BUCKETS[:-1], FLOW_BUCKETS[1:]):
        sel = (r.flow >= lo) & (r.flow < hi)
        if sel.any():
            print(f"| {_label(lo, hi)} | {int(sel.sum())} | {r.rest_first[sel].median():.2f} | "
                  f"{r.rest_last[sel].median():.2f} |")
    print()
    print("| the same pairs, started at the truth | median [px] | mean [px] | 90th percentile [px] |")
    print("|---|---:|---:|---:|")
    for name, e in (("correlation peak (finest level, patch sum, parabola)", r.peak),
                    (f"network after {iterations} updates", r.truth_last)):
        print(f"| {name} | {e.median():.3f} | {e.mean():.3f} | {e.quantile(0.9):.3f} |")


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
    unroll = dataclasses.replace(train.unroll, revisions="direct", iterations=args.iterations, direct_far_rate=0.0)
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
