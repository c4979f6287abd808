"""Speed and memory of the VO engine on a long rendered sequence.

    python benchmarks/bench_vo.py --size compact --config cpu-fast --grids 2000 --threads 2
    python benchmarks/bench_vo.py --size devo --config paper --grids 60 --threads 1 --set keyframe_threshold=0
    python benchmarks/bench_vo.py --size devo --config paper --grids 1000 --device cuda
    python benchmarks/bench_vo.py --source classical --grids 1000 --threads 2

The input is a simulated room seen along a ``forward`` trajectory, one voxel grid per 50 ms at
240x180: frames are rendered (not event-simulated, which would take far longer than the tracking)
and each grid is the thresholded log-intensity change between two frames, spread over the bins.
The network has random weights (no trained weights are needed to time it), so the motion probe is
switched off (``motion_probe_px=0``) and every grid becomes a frame; random flows are small, so the
keyframe test removes most frames and the window holds fewer edges than with real motion:
``--set keyframe_threshold=0`` keeps every frame, the most edges the windows allow.
``--correlation torch`` times the torch correlation instead of the CPU's numba kernel;
``--system-heap`` leaves glibc's allocator as it is (the CLI keeps freed memory on the heap,
:func:`eventvo.memory.retain_heap`). ``--device cuda`` tracks on a GPU (the voxel grids are made on
the CPU and moved with each call, as ``eventvo run`` does; the clock stops after the device
has finished each grid; the matmul peak and the resident memory stay the CPU's). Only
``Tracker.track`` is timed. ``--source classical`` times the default front-end of ``eventvo run``
instead (:class:`~eventvo.vo.klt.KLTSource`, no network; its preset unless ``--config`` is given;
the motion probe stays on, since its flow is real). Reported: grids/s after the first ``--warmup`` grids, the median time per grid over grids
100-200 and over the last 100 (cost must not grow with the sequence) with the median edge count of each (the
window's size, which the keyframe test varies with the motion), edges and frames in the
window at the end, resident memory after 200 grids and at the end, peak RSS, the network's
multiply-accumulates per grid and the fraction of this CPU's float32 matmul peak they reach
(``--peak`` measures the peak alone: a 2048x2048 matmul on the same threads).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import resource
import time

import numpy as np
import torch
import yaml

from eventvo.device import resolve_device
from eventvo.errors import ConfigError
from eventvo.events import Calibration
from eventvo.memory import retain_heap
from eventvo.model import DEVONet, ModelConfig, network_cost
from eventvo.sim.render import Renderer
from eventvo.sim.scene import SceneConfig, generate_scene
from eventvo.sim.trajectories import sample_trajectory
from eventvo.vo import Tracker, default_source, load_vo_config

WIDTH, HEIGHT, INTERVAL_US = 240, 180, 50_000


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def matmul_peak(threads: int, n: int = 2048, repeats: int = 10) -> float:
    """float32 matmul GFLOP/s (best of ``repeats``) on ``threads`` threads."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def voxel_stream(grids: int, seed: int):
    """(stamp µs, voxel (5, H, W)) for ``grids`` grids of a rendered forward trajectory."""
    calib = Calibration(WIDTH, HEIGHT, 0.8 * WIDTH, 0.8 * WIDTH, (WIDTH - 1) / 2, (HEIGHT - 1) / 2)
    duration = grids * INTERVAL_US / 1e6
    rng = np.random.default_rng(seed)
    scene = generate_scene(SceneConfig(kind="room", num_photos=3, num_procedural=3), rng, duration)
    traj = sample_trajectory("forward", scene, calib, duration, rng)
    renderer = Renderer(scene, calib)
    times = np.arange(grids + 1, dtype=np.int64) * INTERVAL_US
    prev = renderer.render(traj.matrices(times[:1])[0], 0).log_intensity

    def gen():
        nonlocal prev
        for t in times[1:]:
            cur = renderer.render(traj.matrices(np.array([t]))[0], t).log_intensity
            change = cur - prev
            prev = cur
            sign = np.where(np.abs(change) > 0.15, np.sign(change), 0.0).astype(np.float32)
            yield int(t), torch.from_numpy(np.stack([sign * (1 + k) for k in range(5)]))

    return calib, gen()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="compact", help="network size (compact, devo)")
    ap.add_argument("--source", default="network", choices=("network", "classical"),
                    help="front-end: the random-weight network (default) or the feature tracks of eventvo run")
    ap.add_argument("--config", default=None, help="VO preset or YAML (default cpu-fast; classical with --source classical)")
    ap.add_argument("--grids", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="override VO config fields, e.g. keyframe_threshold=0 (keep every frame: the most edges)")
    ap.add_argument("--correlation", default="auto", choices=("auto", "torch", "numba"),
                    help="correlation kernel (default auto: numba on a CPU)")
    ap.add_argument("--peak", action="store_true", help="only measure the matmul peak")
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:K")
    ap.add_argument("--system-heap", action="store_true",
                    help="leave glibc's allocator as it is (the CLI calls eventvo.memory.retain_heap)")
    args = ap.parse_args()
    try:
        device = resolve_device(args.device, "--device")
    except ConfigError as exc:
        ap.error(str(exc))
    if not args.system_heap:
        retain_heap()

    peak = matmul_peak(args.threads)
    print(f"matmul peak ({args.threads} threads, 2048^3 float32): {peak:.1f} GFLOP/s")
    if args.peak:
        return
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    overrides = {k: yaml.safe_load(v) for k, v in (item.split("=", 1) for item in args.set)}
    if args.source == "classical":
        model, preset = default_source()
        args.config = args.config or preset
        config = dataclasses.replace(load_vo_config(args.config), **overrides)
    else:
        model = DEVONet(ModelConfig.preset(args.size)).eval()
        model.correlation = functools.partial(model.correlation, kernel=args.correlation)
        args.config = args.config or "cpu-fast"
        config = dataclasses.replace(load_vo_config(args.config), motion_probe_px=0.0, **overrides)
    calib, stream = voxel_stream(args.grids, args.seed)
    tracker = Tracker(model, calib, config, device=device, seed=args.seed)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times, edges = [], []
    rss_200 = float("nan")
    for k, (t, voxel) in enumerate(stream):
        start = time.perf_counter()
        tracker.track(t, voxel.to(device))
        sync()
        times.append(time.perf_counter() - start)
        edges.append(tracker.graph.num_edges)
        if k + 1 == 200:
            rss_200 = rss_mb()
    start = time.perf_counter()
    traj = tracker.finish()
    finish_s = time.perf_counter() - start
    times = np.asarray(times)
    steady = times[args.warmup :]
    mean_edges = float(np.mean(edges[args.warmup :]))
    s = tracker.stats
    name = "feature tracks (no network)" if args.source == "classical" else f"network {args.size}"
    print(f"{name}, config {args.config} {' '.join(args.set)} "
          f"({config.patches_per_frame} patches, windows {config.patch_lifetime}/{config.removal_window}/"
          f"{config.optimization_window}), {args.threads} threads, device {device}, "
          f"correlation kernel {args.correlation}")
    print(f"grids {len(times)}: {1 / steady.mean():.1f} grids/s after {args.warmup} (mean {1000 * steady.mean():.1f} ms, "
          f"median {1000 * np.median(steady):.1f} ms); finish {finish_s:.2f} s; trajectory {len(traj)} poses")
    if len(times) >= 200:
        print(f"median ms/grid: grids 100-200 {1000 * np.median(times[100:200]):.1f}, "
              f"last 100 {1000 * np.median(times[-100:]):.1f} (median edges {np.median(edges[100:200]):.0f} and "
              f"{np.median(edges[-100:]):.0f}: the cost follows the window's edges, not the grid count)")
    print(f"edges: mean {mean_edges:.0f}, max {max(edges)}, at the end {edges[-1]}; frames in the window "
          f"{tracker.graph.n} (capacity {config.capacity}); keyframes {s.keyframes} of {s.frames} frames")
    print(f"RSS: after 200 grids {rss_200:.0f} MB, at the end {rss_mb():.0f} MB, "
          f"peak {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    if args.source == "classical":
        return
    cost = network_cost(model, HEIGHT, WIDTH)
    macs = cost.macs_per_frame(int(mean_edges))
    print(f"network parameters {cost.parameters:,}")
    flops = 2 * macs / steady.mean()
    print(f"network MACs per grid: {macs / 1e9:.3f} G (patchify {cost.macs_per_grid / 1e9:.3f} G + {mean_edges:.0f} "
          f"edges x {cost.macs_per_edge / 1e3:.0f} k); {flops / 1e9:.2f} GFLOP/s = {100 * flops / (peak * 1e9):.1f} % "
          f"of the matmul peak")


if __name__ == "__main__":
    main()
