"""Voxel-grid speed: eventvo's numba kernels against the paper's torch implementation, on one core.

The reference below reproduces the paper's ``to_voxel_grid`` step by step (features stacked in
float64, eight masked ``index_add_`` passes). Both run on the same events; the script checks that
they agree (bit-identical for integer coordinates, float32 rounding for float ones) and prints
events per second, best of ``--repeat`` runs, including the allocation of the grid.

    python benchmarks/bench_voxel.py                 # 5 M events, both sizes, both coordinate types
    python benchmarks/bench_voxel.py --events 1000000 --repeat 3
    python benchmarks/bench_voxel.py --sizes 640x480 --coords float --reference-repeat 0   # no reference timing
    git show HEAD:src/eventvo/events/voxel.py > voxel_head.py   # before/after a change, interleaved:
    python benchmarks/bench_voxel.py --baseline voxel_head.py --reference-repeat 0
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

import numpy as np
import torch

from eventvo.events.voxel import voxel_grid


def reference_to_voxel_grid(xs, ys, ts, ps, height, width, bins=5) -> torch.Tensor:
    """The paper's binning as its code writes it (CPU)."""
    grid = torch.zeros(bins, height, width, dtype=torch.float32)
    flat = grid.flatten()
    ps = ps.astype(np.int8)
    ps[ps == 0] = -1
    duration = ts[-1] - ts[0]
    start = ts[0]
    features = torch.from_numpy(np.stack([xs.astype(np.float32), ys.astype(np.float32), ts, ps], axis=1))
    x, y = features[:, 0], features[:, 1]
    polarity = features[:, 3].float()
    t = ((features[:, 2] - start) * (bins - 1) / duration).to(torch.float64)
    left_t, right_t = t.floor(), t.floor() + 1
    left_x, right_x = x.floor(), x.floor() + 1
    left_y, right_y = y.floor(), y.floor() + 1
    for lim_x in (left_x, right_x):
        for lim_y in (left_y, right_y):
            for lim_t in (left_t, right_t):
                mask = (
                    (0 <= lim_x) & (0 <= lim_y) & (0 <= lim_t)
                    & (lim_x <= width - 1) & (lim_y <= height - 1) & (lim_t <= bins - 1)
                )
                index = lim_x.long() + lim_y.long() * width + lim_t.long() * width * height
                weight = polarity * (1 - (lim_x - x).abs()) * (1 - (lim_y - y).abs()) * (1 - (lim_t - t).abs())
                flat.index_add_(dim=0, index=index[mask], source=weight[mask].float())
    return grid


def make_events(n: int, height: int, width: int, scene: str, floats: bool, seed: int = 0):
    """``n`` time-sorted events over 50 ms: ``uniform`` positions, or ``edges``.

    ``edges``: 8 straight edges at fixed angles, each sweeping across the image during the
    window with 1 px of noise (positions wrap around the image borders), which is closer to the
    spatial coherence of real event streams than uniform noise.
    """
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 50_000, n)).astype(np.int64)
    if scene == "uniform":
        x = rng.random(n) * width
        y = rng.random(n) * height
    elif scene == "edges":
        edge = rng.integers(0, 8, n)
        angle = edge * (np.pi / 8) + 0.1
        along = rng.random(n) * max(width, height)
        offset = (t / 50_000.0) * 0.5 * min(width, height) + edge * 37.0 + rng.normal(0.0, 1.0, n)
        x = np.mod(along * np.cos(angle) - offset * np.sin(angle), width)
        y = np.mod(along * np.sin(angle) + offset * np.cos(angle), height)
    else:
        raise SystemExit(f"unknown scene {scene!r}; use uniform or edges")
    p = rng.integers(0, 2, n).astype(np.int8)
    if floats:
        return x.astype(np.float32), y.astype(np.float32), t, p
    return np.minimum(x, width - 1).astype(np.uint16), np.minimum(y, height - 1).astype(np.uint16), t, p


def best_times(fns, repeat: int) -> list[float]:
    """Best wall time of each function over ``repeat`` rounds, the functions run in turn each round
    (so that a change in the machine's load affects all of them alike)."""
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            start = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - start)
    return best


def load_voxel_module(path: str):
    """Import another version of ``eventvo/events/voxel.py`` (e.g. from ``git show``) as a module of
    ``eventvo.events``, so that its relative imports resolve."""
    spec = importlib.util.spec_from_file_location("eventvo.events._baseline_voxel", path)
    if spec is None:
        raise SystemExit(f"{path}: not a Python file")
    module = importlib.util.module_from_spec(spec)
    # numba's cache finds a kernel's module by name when it loads the kernel again.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=5_000_000)
    parser.add_argument("--repeat", type=int, default=5, help="runs of eventvo's kernel (best is reported)")
    parser.add_argument("--reference-repeat", type=int, default=2, help="runs of the reference (0: check only)")
    parser.add_argument("--scenes", default="uniform,edges")
    parser.add_argument("--sizes", default="640x480,240x180", help="comma-separated WIDTHxHEIGHT")
    parser.add_argument("--coords", default="int,float", help="int (raw events), float (undistorted), or both")
    parser.add_argument(
        "--baseline", metavar="VOXEL_PY", help="another voxel.py to time too, interleaved run by run with eventvo's"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    sizes = [tuple(int(v) for v in size.split("x"))[::-1] for size in args.sizes.split(",")]
    coords = args.coords.split(",")
    if not set(coords) <= {"int", "float"}:
        raise SystemExit(f"unknown --coords {args.coords!r}; use int, float or int,float")
    baseline = load_voxel_module(args.baseline).voxel_grid if args.baseline else None
    load_before = os.getloadavg()

    rows = []
    for height, width in sizes:
        for scene in args.scenes.split(","):
            for floats in [c == "float" for c in coords]:
                x, y, t, p = make_events(args.events, height, width, scene, floats)
                ours = voxel_grid(x, y, t, p, height, width)  # also compiles / loads the numba cache
                ref = reference_to_voxel_grid(x, y, t, p.copy(), height, width)
                if floats:
                    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-5)
                    diff = (ours - ref).abs().max().item()
                    agree = f"max abs diff {diff:.1e}"
                else:
                    if not torch.equal(ours, ref):
                        raise SystemExit(f"integer grids differ for {width}x{height} {scene}")
                    agree = "bit-identical"
                fns = [lambda: voxel_grid(x, y, t, p, height, width)]
                if baseline is not None:
                    same = torch.equal(baseline(x, y, t, p, height, width), ours)
                    agree += ", baseline " + ("identical" if same else "differs")
                    fns.append(lambda: baseline(x, y, t, p, height, width))
                t_ours, *t_base = best_times(fns, args.repeat)
                t_ref = best_times(
                    [lambda: reference_to_voxel_grid(x, y, t, p.copy(), height, width)], args.reference_repeat
                )[0]
                rate = args.events / 1e6
                rows.append((f"{width}x{height}", scene, "float" if floats else "int", rate / t_ref,
                             rate / t_base[0] if t_base else None, rate / t_ours, t_ref / t_ours, agree))
                print(*rows[-1], flush=True)

    load = ", ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(load_before, os.getloadavg()))
    print(f"\n{args.events / 1e6:g} M events, 5 bins, one thread (torch.set_num_threads(1)); M events/s, best run")
    print(f"load average (1/5/15 min) before/after: {load}")
    base_head = " baseline |" if baseline is not None else ""
    print(f"| size | scene | coords | reference (torch) |{base_head} eventvo (numba) | speed-up | agreement |")
    print("|---" * (7 + (baseline is not None)) + "|")
    for size, scene, coords, ref_rate, base_rate, our_rate, speedup, agree in rows:
        timed = args.reference_repeat > 0
        ref_cell, speedup_cell = (f"{ref_rate:.2f}", f"{speedup:.0f}x") if timed else ("-", "-")
        base_cell = f" {base_rate:.1f} |" if baseline is not None else ""
        print(f"| {size} | {scene} | {coords} | {ref_cell} |{base_cell} {our_rate:.1f} | {speedup_cell} | {agree} |")


if __name__ == "__main__":
    main()
