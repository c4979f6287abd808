"""The default front-end on simulated clips with a nuisance, each beside the same clip without it.

    python benchmarks/bench_robust.py
    python benchmarks/bench_robust.py --cases hdr_sweep sensor --out data/robust

Each case simulates one clip twice with the same seed (scene, trajectory and sensor draws): once
as ``eventvo simulate`` makes it by default, once with one thing changed, and tracks both as the
plain ``eventvo run FILE`` does (the default front-end, the ``classical`` preset) with patch
seeds 0 and 1. Cases (3 s, 240x180 unless named):

- ``flicker_slow``, ``flicker_fast``: mains flicker of the illumination (100 Hz), slow and fast
  hand-held motion;
- ``hdr_sweep``: the illumination brightening 100x over the clip (slow hand-held);
- ``dimming``: slow periodic dimming (forward motion);
- ``sensor_slow``, ``sensor_fast``: a real sensor's faults: 0.3 Hz of shot noise and 0.1 Hz of
  leak events per pixel, a 100 µs refractory period, 50 µs of timestamp jitter and 0.05 % hot
  pixels at 500 Hz;
- ``sensor_346``: a 346x260 sensor instead of 240x180 (same field of view).

Reported per case: events of both clips, ATE % of the path without / with the change for both
patch seeds, and the failure verdicts. The clips are written under ``--out`` and reused.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch
from bench_frontend import add_set_argument, default_front_end

from eventvo.eval import evaluate
from eventvo.sim import SimConfig, simulate_many
from eventvo.vo import track_file

#: Realistic sensor faults (the ``sensor_*`` cases).
SENSOR_FAULTS = dict(shot_noise_hz=0.3, leak_hz=0.1, refractory_us=100.0, jitter_us=50.0,
                     hot_pixel_fraction=0.0005, hot_pixel_hz=500.0)


def cases() -> dict[str, tuple[SimConfig, SimConfig]]:
    """Every case's (plain, changed) simulator configs."""
    def plain(preset: str, seed: int) -> SimConfig:
        return SimConfig(preset=preset, duration_s=3.0, seed=seed)

    def lit(config: SimConfig, illumination: str) -> SimConfig:
        return dataclasses.replace(config, scene=dataclasses.replace(config.scene, illumination=illumination))

    def faulty(config: SimConfig) -> SimConfig:
        return dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, **SENSOR_FAULTS))

    out = {}
    for name, preset, seed, change in (
        ("flicker_slow", "slow_handheld", 7200, lambda c: lit(c, "flicker")),
        ("flicker_fast", "fast_handheld", 7201, lambda c: lit(c, "flicker")),
        ("hdr_sweep", "slow_handheld", 7202, lambda c: lit(c, "hdr_sweep")),
        ("dimming", "forward", 7203, lambda c: lit(c, "dimming")),
        ("sensor_slow", "slow_handheld", 7300, faulty),
        ("sensor_fast", "fast_handheld", 7301, faulty),
        ("sensor_346", "slow_handheld", 7206, lambda c: dataclasses.replace(c, resolution=(346, 260))),
    ):
        base = plain(preset, seed)
        out[name] = (base, change(base))
    return out


def clip(config: SimConfig, folder: Path) -> Path:
    """The clip of ``config`` under ``folder`` (simulated once, then reused)."""
    path = folder / f"{config.preset}_{config.seed:06d}.h5"
    if not path.exists():
        simulate_many(config, folder, 1)
    return path


def main() -> None:
    table = cases()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", choices=list(table), default=list(table), help="cases to run")
    parser.add_argument("--out", type=Path, default=Path("data/robust"), help="folder for the clips (reused)")
    add_set_argument(parser)
    args = parser.parse_args()
    torch.set_num_threads(1)  # as eventvo run tracks
    source, config = default_front_end(args.set)
    print("| case | events without / with | ATE [% path] without / with, patch seed 0 | seed 1 | failed (seed 0, 1) |")
    print("|---|---:|---:|---:|---|")
    for name in args.cases:
        paths = [clip(c, args.out / name / kind) for c, kind in zip(table[name], ("plain", "changed"))]
        ates, failed, events = {}, {}, []
        for kind, path in zip(("plain", "changed"), paths):
            for seed in (0, 1):
                result = track_file(path, source, config, seed=seed)
                m = evaluate(result.trajectory, result.recording.groundtruth, lost=result.stats.lost).metrics
                ates[kind, seed], failed[kind, seed] = m.ate_path_pct, m.failed
            events.append(len(result.recording.events))
        verdict = ", ".join("/".join("yes" if failed[k, s] else "no" for k in ("plain", "changed")) for s in (0, 1))
        print(f"| {name} | {events[0]:,} / {events[1]:,} | {ates['plain', 0]:.2f} / {ates['changed', 0]:.2f} | "
              f"{ates['plain', 1]:.2f} / {ates['changed', 1]:.2f} | {verdict} |", flush=True)


if __name__ == "__main__":
    main()
