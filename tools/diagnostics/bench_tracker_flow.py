"""The network's flow inside the tracker: how far each edge's reprojection is from the truth
before and after its update, by edge gap, on simulated sequences; and the trajectories' ATE.

    python tools/diagnostics/bench_tracker_flow.py runs/pretrain2/checkpoints/step_00002000.pt data/val
    python tools/diagnostics/bench_tracker_flow.py CKPT data/val --gt-confidence 1.5

Each ``*.h5`` sequence of the folder (or those named by ``--sequences``) is tracked by the
network under the VO preset (default cpu-fast, motion probe ``--probe`` px) with the simulated
dataset's windows. At every update, every edge's patch centre is reprojected with the true
depth of its pixel and the true poses (the exact oracle's revision for the network's patches,
:meth:`eventvo.vo.OracleSource.observe`): the error
of the tracker's current reprojection (start), of the revised target the network hands to BA
(final), and the network's confidence. Reprojections are invariant to the gauge and scale of
the estimate, so these errors compare the network's targets with the truth whatever the
tracker's own geometry. Reported: per sequence, ATE and the identity baseline (% of the path)
and R_rmse (the measure of the rotation presets, whose paths are a few cm); over all sequences,
edges by gap j - i (median start and final error, 90th percentile of the final error, share of
finals over 2 px, mean confidence), then the mean confidence by final error.

``--gt-confidence PX`` replaces the confidences by 0 for edges whose final error exceeds PX and
keeps the network's elsewhere: the ATE that a perfect outlier rejection would give the same flows.

``--oracle-frames K`` hands BA the exact oracle's revisions (weight 1) instead of the network's
while the tracker has seen at most K grids, dropped ones included: an exact initialisation, which
separates what goes wrong while the tracker starts from what goes wrong while it tracks. Edge
errors are recorded from the network's own revisions either way.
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
from eventvo.vo.sources import Edges, OracleSource

GAPS = (-3, -2, -1, 0, 1, 2, 3, 4, 5)
FINAL_BUCKETS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, float("inf"))


class ProbedNetwork(NetworkSource):
    """The network source, recording every edge's errors against the exact oracle's revisions
    for the network's own patches (:meth:`OracleSource.observe`).

    Args:
        model: the network.
        truth: the exact oracle of the sequence (grids must be stamped at its depth times).
        gt_confidence: if set, confidences of edges whose final error exceeds it (px) become 0.
        oracle_frames: while at most this many grids were extracted, BA gets the oracle's revisions.
    """

    def __init__(self, model: DEVONet, truth: OracleSource, gt_confidence: float | None = None,
                 oracle_frames: int = 0, **kw):
        super().__init__(model, **kw)
        self.truth = truth
        self.gt_confidence = gt_confidence
        self.oracle_frames = oracle_frames
        self.records: list[dict[str, np.ndarray]] = []

    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        super().reset(capacity, patches_per_frame, intrinsics, image_size)
        self.truth.reset(capacity, patches_per_frame, intrinsics, image_size)

    def extract(self, voxel: Tensor, t_us: int, slot: int, generator: torch.Generator) -> Tensor:
        patches = super().extract(voxel, t_us, slot, generator)
        c = self.patch_size // 2
        self.truth.observe(t_us, slot, patches[:, :2, c, c].double().cpu().numpy(), generator)
        return patches

    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        hidden, delta, weight = super().update(hidden, coords, edges)
        # The oracle's revision is the true target minus the current reprojection.
        _, true_delta, true_weight = self.truth.update(hidden[:, :0], coords, edges)
        valid = (true_weight[:, 0] > 0).cpu().numpy()
        final = (delta - true_delta).norm(dim=-1).cpu().numpy()
        self.records.append({
            "valid": valid,
            "gap": (edges.jj - edges.ii).cpu().numpy(),
            "start": true_delta.norm(dim=-1).cpu().numpy(),
            "final": final,
            "weight": weight.mean(dim=-1).cpu().numpy(),
        })
        if self.truth.frames_seen <= self.oracle_frames:
            return hidden, true_delta, true_weight
        if self.gt_confidence is not None:
            bad = torch.from_numpy(~valid | (final > self.gt_confidence)).to(weight.device)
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
    parser.add_argument("--oracle-frames", type=int, default=0, metavar="K",
                        help="exact revisions while at most K grids were seen (an exact initialisation)")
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
        seq = read_sequence(args.folder / f"{name}.h5")
        truth = OracleSource(seq.depth_t, seq.inv_depth(np.arange(len(seq))), seq.depth_poses, network.config.bins,
                             network.config.patch_size)
        source = ProbedNetwork(network, truth, args.gt_confidence, args.oracle_frames, sampling=config.sampling,
                               mixed_precision=config.mixed_precision)
        spec = load_sequence("simulated", args.folder, name)
        trajectory, tracker = track_spec(spec, source, config, "cpu", args.seed, recording=spec.adopt(seq.recording))
        s = tracker.stats
        m = evaluate(trajectory, spec.groundtruth, lost=s.lost).metrics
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
