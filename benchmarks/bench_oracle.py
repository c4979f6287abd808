"""The VO back-end with exact flow (no network) on simulated sequences: ATE and rotation error.

    python benchmarks/bench_oracle.py data/val --config cpu-fast
    python benchmarks/bench_oracle.py data/val --config paper
    python benchmarks/bench_oracle.py data/val --config cpu-fast --noise 0.5 --outliers 0.1
    python benchmarks/bench_oracle.py data/val --config cpu-fast --noise 0.35 --capture 6
    python benchmarks/bench_oracle.py data/val --noise 0.35 --capture 4 --far-weight 0.1 --exact-frames 12 --probe 1

Every ``*.h5`` sequence of the folder (``eventvo simulate``) is tracked with
:class:`eventvo.vo.OracleSource` (the exact reprojection of every patch centre, weight 1) under
the given VO settings and the simulated dataset's windows, and compared with its ground truth
(Sim(3) alignment). This measures the patch graph, BA, keyframing and motion model alone: the
error a perfect network would leave. Reported per sequence: ATE as % of the path, the identity
baseline in % of the path, R_rmse, frames dropped by the motion probe, frames kept.
``--noise`` / ``--outliers`` give every edge a fixed flow error (``PerturbedOracle`` in
tools/diagnostics/perturbed_oracle.py): how accurate a
network's flow must be for a given ATE. ``--capture PX`` leaves edges that start further than PX
from the truth unrevised with weight 0: how far a network must reach (its capture range) when it
rejects what it cannot see perfectly; ``--far-weight W`` gives those edges weight W instead (a
confidence that does not reject them fully). ``--exact-frames K`` applies the errors and the reach
only after the first K grids (an exact initialisation); ``--probe`` overrides the preset's motion
probe threshold (px).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from eventvo.eval import evaluate
from eventvo.eval.benchmark import track_ground_truth_flow, track_spec
from eventvo.eval.datasets import load_sequence
from eventvo.sim.sequence import read_sequence
from eventvo.vo import load_vo_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools" / "diagnostics"))
from perturbed_oracle import PerturbedOracle  # noqa: E402


#: The options' defaults: no error, unlimited reach.
EXACT = {"noise_px": 0.0, "outlier_rate": 0.0, "capture_px": float("inf"), "far_weight": 0.0, "exact_frames": 0}


def track(path: Path, config, seed: int, **errors):
    """(run report, sequence) of one simulated sequence: the product's exact oracle, or the
    perturbed one when any error is asked for."""
    if errors == EXACT:
        return track_ground_truth_flow(path, config, "cpu", seed)
    seq = read_sequence(path)
    source = PerturbedOracle(seq.depth_t, seq.inv_depth(np.arange(len(seq))), seq.depth_poses, **errors)
    spec = load_sequence("simulated", path.parent, path.stem)
    return track_spec(spec, source, config, "cpu", seed, recording=spec.adopt(seq.recording)), seq


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="folder of simulated .h5 sequences")
    parser.add_argument("--config", default="cpu-fast", help="VO preset or YAML (default cpu-fast)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=0.0, help="per-edge flow error std, px at 1/4 resolution")
    parser.add_argument("--outliers", type=float, default=0.0, help="share of edges with a uniform +-4 px error")
    parser.add_argument("--capture", type=float, default=float("inf"),
                        help="edges further than this from the truth are not revised (px at 1/4 resolution)")
    parser.add_argument("--far-weight", type=float, default=0.0, help="weight of the edges beyond --capture")
    parser.add_argument("--exact-frames", type=int, default=0, metavar="K", help="exact flow for the first K grids")
    parser.add_argument("--probe", type=float, default=None, help="motion probe threshold, px (default: the preset's)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = load_vo_config(args.config)
    if args.probe is not None:
        config = dataclasses.replace(config, motion_probe_px=args.probe)
    print("| sequence | ATE [% path] | identity [% path] | R_rmse [deg] | failed | dropped | frames | wall [s] |")
    print("|---|---:|---:|---:|---|---:|---:|---:|")
    for path in sorted(args.folder.glob("*.h5")):
        start = time.perf_counter()
        result, seq = track(path, config, args.seed, noise_px=args.noise, outlier_rate=args.outliers,
                            capture_px=args.capture, far_weight=args.far_weight, exact_frames=args.exact_frames)
        wall = time.perf_counter() - start
        s = result.stats
        m = evaluate(result.trajectory, seq.groundtruth, lost=s.lost).metrics
        ate = "--" if m.ate_path_pct is None else f"{m.ate_path_pct:.3f}"
        ident = "--" if m.identity_path_pct is None else f"{m.identity_path_pct:.2f}"
        rot = "--" if m.rot_rmse_deg is None else f"{m.rot_rmse_deg:.3f}"
        print(f"| {path.stem} | {ate} | {ident} | {rot} | {'yes' if m.failed else 'no'} | {s.dropped} | {s.frames} | "
              f"{wall:.1f} |", flush=True)


if __name__ == "__main__":
    main()
