"""The start's rotation-translation ambiguity, on slider-like simulated clips.

    python benchmarks/bench_slide.py
    python benchmarks/bench_slide.py --set init_mirror=false
    python benchmarks/bench_slide.py --seeds 7000 7001 --duration 0.3 --speed 1.5 --out data/slide

Each clip is the ``slow_handheld`` preset's scene, sensor and viewpoint for one simulator seed
(240x180), with the camera's rotation held fixed and its centre sliding along its own +x axis at
``--speed`` m/s for ``--duration`` s, as on the Event Camera Dataset's slider sequences (the
slide is a sinusoid of 0.05 Hz from its zero crossing: over 0.3 s within 0.15 % of a straight
line). Every clip is tracked as the plain ``eventvo run FILE`` does (the default front-end, the
``classical`` preset) with patch seeds 0-7. Reported per clip: how many of the 8 runs move along
+x (the unit step from the first to the last estimated pose, whose axes are the first camera's,
has an x-component above 0.5), those x-components, and the median ATE % of the path. Over a
short clip a translation, and a larger rotation with the camera moving the other way and the
depths' order reversed, explain the flow about equally well; the runs that move along -x took
the second.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch
from bench_frontend import add_set_argument, default_front_end

from eventvo.eval import evaluate
from eventvo.sim import SimConfig, draw_trajectory, simulate, write_sequence
from eventvo.vo import track_file

#: Frequency of the sinusoid that makes the slide, Hz (low: nearly straight over a clip).
SLIDE_HZ = 0.05


def slide_clip(seed: int, duration_s: float, speed_mps: float, out: Path) -> Path:
    """Simulate one slider-like clip and write it to ``out/slide_<seed>.h5``."""
    config = SimConfig(preset="slow_handheld", duration_s=duration_s, seed=seed)
    drawn = draw_trajectory(config)
    right = drawn.rotations(np.zeros(1))[0][:, 0]  # the first camera's x axis in the world
    amp = speed_mps / (2 * np.pi * SLIDE_HZ)
    still = np.zeros((3, 1))
    slide = dataclasses.replace(
        drawn, pos_amp=np.abs(amp * right)[:, None], pos_freq=np.full((3, 1), SLIDE_HZ),
        pos_phase=np.where(right >= 0, 0.0, np.pi)[:, None], rot_amp=still, rot_freq=still + 1.0, rot_phase=still,
    )
    return write_sequence(simulate(config, trajectory=slide), out / f"slide_{seed:06d}.h5")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(7000, 7006)), help="simulator seeds")
    parser.add_argument("--duration", type=float, default=0.3, help="clip length, s")
    parser.add_argument("--speed", type=float, default=1.5, help="slide speed, m/s")
    parser.add_argument("--out", type=Path, default=Path("data/slide"), help="folder for the clips (reused)")
    add_set_argument(parser)
    args = parser.parse_args()
    torch.set_num_threads(1)  # as eventvo run tracks
    source, config = default_front_end(args.set)
    args.out.mkdir(parents=True, exist_ok=True)
    print("| clip | events | runs along +x | x-components, patch seeds 0-7 | median ATE [% path] |")
    print("|---|---:|---:|---|---:|")
    total = 0
    for seed in args.seeds:
        path = args.out / f"slide_{seed:06d}.h5"
        if not path.exists():
            slide_clip(seed, args.duration, args.speed, args.out)
        along, ates = [], []
        for patch_seed in range(8):
            result = track_file(path, source, config, seed=patch_seed)
            poses = result.trajectory.poses
            step = poses[-1, :3] - poses[0, :3]
            along.append(float(step[0] / np.linalg.norm(step)))
            ates.append(evaluate(result.trajectory, result.recording.groundtruth).metrics.ate_path_pct)
        plus = sum(x > 0.5 for x in along)
        total += plus
        print(f"| {path.stem} | {len(result.recording.events):,} | {plus} of 8 | "
              f"{' '.join(f'{x:+.2f}' for x in along)} | {float(np.median(ates)):.2f} |", flush=True)
    print(f"\n{total} of {8 * len(args.seeds)} runs move along +x")


if __name__ == "__main__":
    main()
