"""The network's flow inside the tracker: how far each edge's reprojection is from the truth
before and after its update, by edge gap, on simulated sequences; and the trajectories' ATE.

    python benchmarks/bench_tracker_flow.py checkpoints/compact_pretrain2.pt data/val
    python benchmarks/bench_tracker_flow.py CKPT data/val --gt-confidence 1.5

Each ``*.h5`` sequence of the folder (or those named by ``--sequences``) is tracked by the
network under the VO preset (default cpu-fast, motion probe ``--probe`` px) with the simulated
dataset's windows. At every update, every edge's patch centre is reprojected with the true
depth of its pixel and the true poses (:func:`eventvo.vo.sources.true_reprojection`): the error
of the tracker's current reprojection (start), of the revised target the network hands to BA
(final), and the network's confidence. Reprojections are invariant to the gauge and scale of
the estimate, so these errors compare the network's targets with the truth whatever the
tracker's own geometry. Reported: per sequence, ATE and the identity baseline (% of the path)
and R_rmse (the measure of the rotation presets, whose paths are a few cm); over all sequences,
edges by gap j - i (median start and final error, 90th percentile of the final error, share of
finals over 2 px, mean confidence), then the mean confidence by final error.

``--gt-confidence PX`` replaces the confidences by 0 for edges whose final error exceeds PX and
keeps the network's elsewhere: the ATE that a perfect outlier rejection would give the same flows.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from eventvo.eval import evaluate
from eventvo.eval.benchmark import track_spec
from eventvo.eval.datasets import load_sequence
from eventvo.model import DEVONet, load_checkpoint
from eventvo.sim.sequence import read_sequence
from eventvo.vo import NetworkSource, load_vo_config
from eventvo.vo.sources import Edges, true_reprojection

GAPS = (-3, -2, -1, 0, 1, 2, 3, 4, 5)
FINAL_BUCKETS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, float("inf"))


class ProbedNetwork(NetworkSource):
    """The network source, recording every edge's errors against the ground truth.

    Args:
        model: the network.
        sequence: the simulated sequence (:func:`eventvo.sim.sequence.read_sequence`); grids must
            be stamped at its depth times.
        gt_confidence: if set, confidences of edges whose final error exceeds it (px) become 0.
    """

    def __init__(self, model: DEVONet, sequence, gt_confidence: float | None = None, **kw):
        super().__init__(model, **kw)
        self._index = {int(t): k for k, t in enumerate(sequence.depth_t)}
        self._inv_depth = sequence.inv_depth(np.arange(len(sequence)))
        self._poses = np.asarray(sequence.depth_poses, np.float64)
        self.gt_confidence = gt_confidence
        self.records: list[dict[str, np.ndarray]] = []

    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        super().reset(capacity, patches_per_frame, intrinsics, image_size)
        self._intrinsics = intrinsics.double().cpu().numpy()
        self._centres = np.zeros((capacity, patches_per_frame, 2))
        self._disp = np.zeros((capacity, patches_per_frame))
        self._pose = np.zeros((capacity, 7))

    def extract(self, voxel: Tensor, t_us: int, slot: int, generator: torch.Generator) -> Tensor:
        patches = super().extract(voxel, t_us, slot, generator)
        k = self._index[int(t_us)]
        c = self.patch_size // 2
        centres = patches[:, :2, c, c].double().cpu().numpy()
        depth = self._inv_depth[k]
        px = np.clip(np.round(4 * centres).astype(np.int64), 0, [depth.shape[1] - 1, depth.shape[0] - 1])
        self._centres[slot] = centres
        self._disp[slot] = depth[px[:, 1], px[:, 0]]
        self._pose[slot] = self._poses[k]
        return patches

    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        hidden, delta, weight = super().update(hidden, coords, edges)
        src, dst, p = edges.src_slot.cpu().numpy(), edges.dst_slot.cpu().numpy(), edges.patch.cpu().numpy()
        disp = self._disp[src, p]
        seen = disp > 0
        target, front = true_reprojection(self._centres[src, p], np.where(seen, disp, 1.0), self._pose[src],
                                          self._pose[dst], self._intrinsics)
        c = self.patch_size // 2
        current = coords[:, c, c].double().cpu().numpy()
        final = np.linalg.norm(current + delta.double().cpu().numpy() - target, axis=-1)
        self.records.append({
            "valid": seen & front,
            "gap": (edges.jj - edges.ii).cpu().numpy(),
            "start": np.linalg.norm(current - target, axis=-1),
            "final": final,
            "weight": weight.mean(dim=-1).cpu().numpy(),
        })
        if self.gt_confidence is not None:
            bad = torch.from_numpy(~(seen & front) | (final > self.gt_confidence)).to(weight.device)
            weight = weight.masked_fill(bad[:, None], 0.0)
        return hidden, delta, weight


def _label(lo: float, hi: float) -> str:
    return f">= {lo:g}" if hi == float("inf") else f"{lo:g}-{hi:g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("folder", type=Path, help="folder of simulated .h5 sequences")
    parser.add_argument("--sequences", nargs="+", help="sequence names (default: every file of the folder)")
    parser.add_argument("--config", default="cpu-fast", help="VO preset or YAML (default cpu-fast)")
    parser.add_argument("--probe", type=float, default=None, help="motion probe threshold, px (default: the preset's)")
    parser.add_argument("--gt-confidence", type=float, default=None, metavar="PX")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    network, _ = load_checkpoint(args.checkpoint)
    config = load_vo_config(args.config)
    if args.probe is not None:
        config = dataclasses.replace(config, motion_probe_px=args.probe)
    names = args.sequences or sorted(p.stem for p in args.folder.glob("*.h5"))
    records: list[dict[str, np.ndarray]] = []
    print("| sequence | ATE [% path] | identity [% path] | R_rmse [deg] | failed | dropped | frames |")
    print("|---|---:|---:|---:|---|---:|---:|")
    ates = []
    for name in names:
        source = ProbedNetwork(network, read_sequence(args.folder / f"{name}.h5"), args.gt_confidence,
                               sampling=config.sampling, mixed_precision=config.mixed_precision)
        spec = load_sequence("simulated", args.folder, name)
        trajectory, tracker = track_spec(spec, source, config, "cpu", args.seed)
        s = tracker.stats
        m = evaluate(trajectory, spec.groundtruth, lost=s.reinitializations > 0 or not s.initialized).metrics
        ate = "--" if m.ate_path_pct is None else f"{m.ate_path_pct:.2f}"
        ates.append(float("inf") if m.failed or m.ate_path_pct is None else m.ate_path_pct)
        rot = "--" if m.rot_rmse_deg is None else f"{m.rot_rmse_deg:.2f}"
        print(f"| {name} | {ate} | {m.identity_path_pct:.2f} | {rot} | {'yes' if m.failed else 'no'} | {s.dropped} | "
              f"{s.frames} |", flush=True)
        records.extend(source.records)
    print(f"\nmedian ATE (failures as infinite): {np.median(ates):.2f} % of the path\n")
    r = {k: np.concatenate([rec[k] for rec in records]) for k in records[0]}
    ok = r["valid"]
    print("| gap j-i | edges | start median [px] | final median [px] | final p90 [px] | final > 2 px | confidence |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for gap in GAPS:
        sel = ok & (r["gap"] == gap)
        if sel.any():
            f = r["final"][sel]
            print(f"| {gap} | {sel.sum()} | {np.median(r['start'][sel]):.2f} | {np.median(f):.2f} | "
                  f"{np.percentile(f, 90):.2f} | {np.mean(f > 2):.2f} | {np.mean(r['weight'][sel]):.2f} |")
    print("\n| final error [px] | edges | confidence |")
    print("|---|---:|---:|")
    for lo, hi in zip(FINAL_BUCKETS[:-1], FINAL_BUCKETS[1:]):
        sel = ok & (r["final"] >= lo) & (r["final"] < hi)
        if sel.any():
            print(f"| {_label(lo, hi)} | {sel.sum()} | {np.mean(r['weight'][sel]):.2f} |")


if __name__ == "__main__":
    main()
