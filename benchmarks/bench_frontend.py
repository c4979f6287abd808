"""The default front-end (no trained weights) on recordings with ground truth, as ``eventvo run`` tracks them.

    python benchmarks/bench_frontend.py data/heldout data/heldout/distorted
    python benchmarks/bench_frontend.py data/val --config classical --window-ms 50
    python benchmarks/bench_frontend.py data/heldout/fast_handheld_009000.h5 --blackout 2.5
    python benchmarks/bench_frontend.py data/heldout --hot-pixels 30 --set hot_pixel_ratio=0
    python benchmarks/bench_frontend.py data/heldout --noise-hz 1
    python benchmarks/bench_frontend.py data/heldout --first-events 50000

Every ``*.h5`` file and every folder with an ``events.txt`` under the given folder(s) is tracked
with :func:`eventvo.vo.track_file` exactly as the plain ``eventvo run FILE`` does (the
:class:`~eventvo.vo.klt.KLTSource` front-end, the ``classical`` preset, the default windows), and
compared with its ground truth (Sim(3) alignment). Reported per recording: ATE as % of the path,
ATE over the identity baseline's ATE, R_rmse (after the Sim(3) alignment), the rotation drift
(RMS angle between estimated and true rotation relative to the first pose, no alignment: the
measure for the rotation preset), the failure verdict, grids and grids/s; then the median ATE %
of path. ``--blackout S`` removes the events of [S, S + 0.6) s after the
recording's start (a sensor blackout) before tracking, and also reports whether every pose is finite.
``--hot-pixels N`` adds N hot pixels (random places, each firing at ``--hot-hz`` with random
polarity through the whole recording, as a real sensor's do) before tracking; ``--set
FIELD=VALUE`` changes a field of the VO config (``hot_pixel_ratio=0`` switches off the filter that
``eventvo run`` applies against them). ``--noise-hz R`` adds background activity: events at
uniformly random pixels and times, random polarity, R per pixel per second (a real sensor's
shot noise and leak). ``--first-events N`` keeps only the first N events of each recording (a
clip as short as the first 50k events of a real recording), judged as ``eventvo run`` judges a
recording cut from a longer sequence: on the ground truth over its own time span.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from eventvo.config import from_dict, to_dict
from eventvo.eval import evaluate
from eventvo.events import EventArray
from eventvo.events.formats import open_recording
from eventvo.rigid import quat_to_matrix
from eventvo.trajectory import Trajectory
from eventvo.vo import UpdateSource, VOConfig, default_source, load_vo_config, track_file


def rotation_drift_deg(est: Trajectory, gt: Trajectory) -> float:
    """RMS angle (deg) between the estimated and the true rotation relative to the first pose:
    the rotation error with no alignment fitted to positions (which is undetermined when the
    camera barely translates, as in the rotation preset)."""
    inside = (est.t >= gt.t[0]) & (est.t <= gt.t[-1])
    t = est.t[inside]
    r_est = quat_to_matrix(est.poses[inside, 3:])
    r_gt = quat_to_matrix(gt.interpolate(t)[:, 3:])
    rel_est = np.einsum("ba,nbc->nac", r_est[0], r_est)
    rel_gt = np.einsum("ba,nbc->nac", r_gt[0], r_gt)
    diff = np.einsum("nba,nbc->nac", rel_gt, rel_est)
    cos = np.clip((np.trace(diff, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    return float(np.degrees(np.sqrt(np.mean(np.arccos(cos) ** 2))))


def recordings(folders: list[Path]) -> list[Path]:
    found: list[Path] = []
    for folder in folders:
        if folder.is_file():
            found.append(folder)
            continue
        found += sorted(folder.glob("*.h5"))
        found += sorted(p.parent for p in folder.glob("*/events.txt"))
    return found


def blackout(events: EventArray, start_s: float, length_s: float) -> EventArray:
    """The events without those of [start, start + length) s after the first event."""
    t0 = events.t_start + int(start_s * 1e6)
    a, b = events.index_at(t0), events.index_at(t0 + int(length_s * 1e6))
    return EventArray.concatenate([events.slice_index(0, a), events.slice_index(b, len(events))])


def add_hot_pixels(events: EventArray, count: int, rate_hz: float, seed: int = 0) -> EventArray:
    """The events with ``count`` hot pixels added: random pixels, each firing at uniformly random
    times at ``rate_hz`` over the recording's span, random polarity (a stable sort keeps the
    recording's own order)."""
    rng = np.random.default_rng(seed)
    x = rng.integers(0, events.width, count)
    y = rng.integers(0, events.height, count)
    t0, t1 = int(events.t[0]), int(events.t[-1])
    per_pixel = int((t1 - t0) * 1e-6 * rate_hz)
    t = np.concatenate([events.t, rng.integers(t0, t1 + 1, count * per_pixel)])
    order = np.argsort(t, kind="stable")
    xs = np.concatenate([events.x, np.repeat(x, per_pixel).astype(events.x.dtype)])
    ys = np.concatenate([events.y, np.repeat(y, per_pixel).astype(events.y.dtype)])
    ps = np.concatenate([events.p, rng.choice(np.array([-1, 1], events.p.dtype), count * per_pixel)])
    return EventArray(xs[order], ys[order], t[order], ps[order], events.height, events.width)


def add_noise(events: EventArray, rate_hz: float, seed: int = 0) -> EventArray:
    """The events with background activity added: ``rate_hz`` events per pixel per second at
    uniformly random pixels and times over the recording's span, random polarity (a stable sort
    keeps the recording's own order)."""
    rng = np.random.default_rng(seed)
    t0, t1 = int(events.t[0]), int(events.t[-1])
    n = int(rng.poisson(rate_hz * events.width * events.height * (t1 - t0) * 1e-6))
    t = np.concatenate([events.t, rng.integers(t0, t1 + 1, n)])
    order = np.argsort(t, kind="stable")
    xs = np.concatenate([events.x, rng.integers(0, events.width, n).astype(events.x.dtype)])
    ys = np.concatenate([events.y, rng.integers(0, events.height, n).astype(events.y.dtype)])
    ps = np.concatenate([events.p, rng.choice(np.array([-1, 1], events.p.dtype), n)])
    return EventArray(xs[order], ys[order], t[order], ps[order], events.height, events.width)


def vo_config(spec: str, settings: list[str]) -> VOConfig:
    """The VO preset or YAML ``spec`` with ``FIELD=VALUE`` settings (YAML values) applied, checked
    like a YAML file's values: an unknown field or a wrong type is a ConfigError."""
    values = {}
    for item in settings:
        field, _, value = item.partition("=")
        values[field] = yaml.safe_load(value)
    return from_dict(VOConfig, {**to_dict(load_vo_config(spec)), **values}, source="--set")


def add_set_argument(parser: argparse.ArgumentParser) -> None:
    """The ``--set FIELD=VALUE`` option of the benchmarks that track as ``eventvo run`` does."""
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="change a field of the VO config (repeatable; YAML values)")


def default_front_end(settings: list[str]) -> tuple[UpdateSource, VOConfig]:
    """``eventvo run``'s default source and its config with ``FIELD=VALUE`` settings applied."""
    source, preset = default_source()
    return source, vo_config(preset, settings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", type=Path, nargs="+", help="folders of recordings (or recordings)")
    parser.add_argument("--config", default=None, help="VO preset or YAML (default: the front-end's, classical)")
    parser.add_argument("--window-ms", type=float, default=None, help="back-to-back windows (default: eventvo run's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--blackout", type=float, default=None, metavar="S",
                        help="remove the events of [S, S + 0.6) s after the start before tracking")
    parser.add_argument("--hot-pixels", type=int, default=0, metavar="N", help="add N hot pixels before tracking")
    parser.add_argument("--hot-hz", type=float, default=1000.0, help="event rate of each added hot pixel, Hz")
    parser.add_argument("--noise-hz", type=float, default=0.0, metavar="R",
                        help="add background activity, R events per pixel per second, before tracking")
    parser.add_argument("--first-events", type=int, default=None, metavar="N",
                        help="track only the first N events of each recording")
    add_set_argument(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("| recording | ATE [% path] | ATE / identity | R_rmse [deg] | R drift [deg] | failed | grids | grids/s |")
    print("|---|---:|---:|---:|---:|---|---:|---:|")
    ates = []
    for path in recordings(args.folders):
        source, name = default_source()
        config = vo_config(args.config or name, args.set)
        recording = open_recording(path)
        if args.blackout is not None:
            recording = dataclasses.replace(recording, events=blackout(recording.events, args.blackout, 0.6))
        if args.hot_pixels:
            recording = dataclasses.replace(recording, events=add_hot_pixels(recording.events, args.hot_pixels,
                                                                              args.hot_hz, args.seed))
        groundtruth = recording.groundtruth
        if args.first_events is not None:
            events = recording.events.slice_index(0, min(args.first_events, len(recording.events)))
            recording = dataclasses.replace(recording, events=events)
            groundtruth = groundtruth.during(events.t_start, events.t_end)
        if args.noise_hz:
            recording = dataclasses.replace(recording, events=add_noise(recording.events, args.noise_hz, args.seed))
        start = time.perf_counter()
        result = track_file(recording, source, config, window_ms=args.window_ms, seed=args.seed)
        wall = time.perf_counter() - start
        m = evaluate(result.trajectory, groundtruth, lost=result.stats.lost).metrics
        ate = "--" if m.ate_path_pct is None else f"{m.ate_path_pct:.2f}"
        ratio = "--" if not m.identity_ate_m or m.ate_rmse_m is None else f"{m.ate_rmse_m / m.identity_ate_m:.3f}"
        rot = "--" if m.rot_rmse_deg is None else f"{m.rot_rmse_deg:.2f}"
        if m.ate_path_pct is not None:
            ates.append(m.ate_path_pct)
        finite = "" if args.blackout is None else f" all poses finite: {bool(np.isfinite(result.trajectory.poses).all())} |"
        drift = rotation_drift_deg(result.trajectory, groundtruth)
        print(f"| {path.stem if path.is_file() else path.name} | {ate} | {ratio} | {rot} | {drift:.2f} | "
              f"{'yes' if m.failed else 'no'} | "
              f"{result.stats.grids} | {result.stats.grids / wall:.1f} |{finite}", flush=True)
    if ates:
        print(f"\nmedian ATE {float(np.median(ates)):.2f} % of path over {len(ates)} recordings")


if __name__ == "__main__":
    main()
