"""The ``eventvo`` command.

Each subcommand is a pair: ``_add_<name>(subparsers)`` declares its options and
``_cmd_<name>(args) -> int`` runs it. Every error that a user can cause is an
:class:`~eventvo.errors.EventvoError`, printed here as one line with exit status 2; anything else
is a bug, printed as one line too (set ``EVENTVO_DEBUG=1`` for the traceback).

Exit statuses: 0 done; 2 bad input or option (nothing written); 3 the command ran and wrote its
outputs but the result failed (``run``/``demo``: tracking never initialised or the evaluation
failed; ``eval``: the failure rule applies); 1 an internal error; 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from . import __version__
from .errors import EventvoError
from .memory import retain_heap

EXIT_OK = 0
EXIT_USER_ERROR = 2
EXIT_TRACKING_FAILED = 3
EXIT_INTERNAL_ERROR = 1

#: Modules whose numba kernels every tracking run compiles on first use (``cache=True`` keeps them).
_KERNEL_MODULES = (
    "eventvo.kernels.ba", "eventvo.kernels.geometry", "eventvo.kernels.voxel", "eventvo.kernels.network",
)  # fmt: skip


def note_kernel_compilation(modules: Sequence[str] = _KERNEL_MODULES) -> int:
    """Say on stderr, once per process, that numba is about to compile kernels; return how many of
    ``modules`` need it.

    A module needs compiling when none of its own kernels has a valid on-disk cache index (numba's
    own locator: ``__pycache__`` next to the module, or ``NUMBA_CACHE_DIR``; an index is stale once
    the source changes): the first run after an install or an update. Per module, because kernels
    inlined into others or used only by some commands never get an index of their own. Reading an
    index is cheap (no compilation, no signature matching).
    """
    import importlib
    import pickle

    import numba

    cold = 0
    for name in modules:
        own = [obj for obj in vars(importlib.import_module(name)).values()
               if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.py_func.__module__ == name]
        try:
            cold += bool(own) and not any(obj._cache._cache_file._load_index() for obj in own)
        except (AttributeError, OSError, EOFError, ValueError, pickle.UnpicklingError):
            pass  # another numba layout, or an index numba itself will discard: say nothing rather than guess
    if cold and not _NOTED:
        _NOTED.append(True)
        print("eventvo: compiling the numba kernels for this machine (first run after an install or update, "
              "about 20 s; cached afterwards)", file=sys.stderr, flush=True)
    return cold


_NOTED: list[bool] = []


_COMMANDS: list[tuple[str, str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = []


def _command(name: str, help: str):
    """Register ``_add`` / ``_cmd`` functions of a subcommand (decorates the ``_cmd`` function)."""

    def deco(run: Callable[[argparse.Namespace], int]):
        add = globals()[f"_add_{name.replace('-', '_')}"]
        _COMMANDS.append((name, help, add, run))
        return run

    return deco


def _add_common_input(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that reads an event input."""
    p.add_argument("input", help="event file or dataset folder (format detected from the path)")
    p.add_argument("--sort", action="store_true", help="sort events by time instead of rejecting unsorted input")
    p.add_argument(
        "--topic", help="event topic of a ROS bag, HDF5 group (davis/right) or AEDAT4 stream (default: auto-detected)"
    )
    p.add_argument("--resolution", type=_resolution, help="sensor size WxH when the input does not store it")
    p.add_argument("--columns", help="column order of a bare text file, e.g. txyp (default) or xytp")
    p.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="timestamp unit of a bare text file")
    p.add_argument("--format", dest="input_format", help="input format, overriding detection (ecd, txt, h5, npy, npz, rosbag1, rosbag2, aedat2, aedat3, aedat4, raw, dat)")


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 240x180, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"resolution must be positive, got {text!r}")
    return w, h


def _open_input(args: argparse.Namespace):
    """Open the input of a command that used :func:`_add_common_input`."""
    from .events.formats import open_recording

    return open_recording(
        args.input,
        sort=args.sort,
        topic=args.topic,
        columns=args.columns,
        time_unit=args.time_unit,
        resolution=args.resolution,
        format=args.input_format,
    )


def _add_info(p: argparse.ArgumentParser) -> None:
    _add_common_input(p)


@_command("info", "describe an event recording: format, events, duration, rate, calibration, ground truth")
def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    rec = _open_input(args)
    ev = rec.events
    n = len(ev)
    dur_s = ev.duration_us / 1e6
    pos = int(np.count_nonzero(ev.p > 0))
    rows = [
        ("file", str(rec.source)),
        ("format", rec.format),
        ("events", f"{n:,}"),
        ("time span", f"{ev.t_start / 1e6:.6f} .. {ev.t_end / 1e6:.6f} s ({dur_s:.3f} s)"),
        ("event rate", f"{n / dur_s / 1e6:.3f} M events/s" if dur_s > 0 else "n/a"),
        ("resolution", f"{ev.width}x{ev.height}"),
        ("polarity", f"{pos:,} positive / {n - pos:,} negative" + (f" (neg/pos {(n - pos) / pos:.2f})" if pos else "")),
    ]
    c = rec.calibration
    if c is None:
        rows.append(("calibration", "none found (use --calib or --intrinsics when tracking)"))
    else:
        dist = f", {c.distortion_model} {list(c.distortion)}" if c.distortion_model != "none" else ", no distortion"
        rows.append(("calibration", f"fx={c.fx:g} fy={c.fy:g} cx={c.cx:g} cy={c.cy:g}{dist}"))
    g = rec.groundtruth
    rows.append(
        ("ground truth", f"{len(g)} poses, {g.t[0] / 1e6:.3f} .. {g.t[-1] / 1e6:.3f} s, path {g.path_length():.2f} m"
         if g is not None else "none")
    )
    if g is not None and ev.duration_us > 0 and g.t[-1] > g.t[0]:
        both = max(0, min(ev.t_end, int(g.t[-1])) - max(ev.t_start, int(g.t[0])))
        of_events, of_gt = both / ev.duration_us, both / (int(g.t[-1]) - int(g.t[0]))
        if min(of_events, of_gt) < 0.9:
            rows.append(("warning", f"events and ground truth overlap for {both / 1e6:.3f} s: the ground truth covers "
                                    f"{of_events:.0%} of the events, the events {of_gt:.0%} of the ground truth; "
                                    "only the overlap can be evaluated"))
    it = rec.image_timestamps
    if it is not None and len(it) > 1:
        rows.append(("image stamps", f"{len(it)} ({1e6 / np.mean(np.diff(it)):.1f} Hz)"))
    for key, value in rec.metadata.items():
        if isinstance(value, (str, int, float)):
            rows.append((str(key), str(value)))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    return 0


def colour_limit(values, quantile: float = 0.99, floor: float = 1.0) -> float:
    """Symmetric colour-scale limit of an event image: the ``quantile`` of ``|values|`` over the
    non-zero pixels, at least ``floor``.

    A few hot pixels (dozens of events each against a median of one) would set a max-based scale
    and leave the picture blank; a quantile over active pixels ignores them (they saturate).
    """
    import numpy as np

    a = np.abs(np.asarray(values, np.float64))
    a = a[a > 0]
    return max(float(np.quantile(a, quantile)) if len(a) else 0.0, floor)


def _add_show(p: argparse.ArgumentParser) -> None:
    _add_common_input(p)
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--t0", type=float, default=None, help="window start, s (default: the first event)")
    p.add_argument("--window-ms", type=float, default=50.0, help="window length, ms (default 50)")


@_command("show", "render an event frame and the 5 voxel-grid bins of one window to a PNG")
def _cmd_show(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .errors import ConfigError, InputError
    from .events.voxel import voxel_grid
    from .fileio import atomic_path

    if not args.window_ms > 0:
        raise ConfigError(f"--window-ms must be positive, got {args.window_ms}")
    _check_out_folder(args.out)
    rec = _open_input(args)
    ev = rec.events
    t0 = ev.t_start if args.t0 is None else int(round(args.t0 * 1e6))
    win = ev.slice_time(t0, t0 + int(round(args.window_ms * 1000)))
    if len(win) == 0:
        raise InputError(rec.source, f"no events in [{t0 / 1e6:.6f}, {t0 / 1e6 + args.window_ms / 1e3:.6f}) s")
    frame = np.zeros((ev.height, ev.width), np.float32)
    np.add.at(frame, (win.y.astype(np.intp), win.x.astype(np.intp)), win.p)
    vox = voxel_grid(win.x, win.y, win.t, win.p, ev.height, ev.width, bins=5).numpy()
    fig, axes = plt.subplots(1, 6, figsize=(18, 3.8), layout="constrained")
    lim = colour_limit(frame)
    im = axes[0].imshow(frame, cmap="bwr", vmin=-lim, vmax=lim)
    axes[0].set_title(f"events ({len(win):,}, {args.window_ms:g} ms)")
    fig.colorbar(im, ax=axes[0], orientation="horizontal", fraction=0.08, pad=0.02,
                 label=f"ON - OFF events per pixel\n(red ON, blue OFF; clipped at ±{lim:g})")
    vlim = colour_limit(vox, floor=1e-6)
    for b in range(5):
        im = axes[b + 1].imshow(vox[b], cmap="bwr", vmin=-vlim, vmax=vlim)
        axes[b + 1].set_title(f"voxel bin {b}")
    fig.colorbar(im, ax=list(axes[1:]), orientation="horizontal", fraction=0.08, pad=0.02, shrink=0.5,
                 label=f"voxel value (polarity spread linearly over the two nearest bins)\nclipped at ±{vlim:.3g}")
    for a in axes:
        a.axis("off")
    fig.suptitle(f"{rec.source.name}  t0 = {t0 / 1e6:.6f} s  (colour scales: 99th percentile of the active pixels)")
    try:
        with atomic_path(args.out) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    except OSError as exc:
        raise InputError(args.out, f"cannot write ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    print(f"wrote {args.out}")
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors on one line (``eventvo run: error: ...``) with exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message} (see --help)\n")


def _add_eval(p: argparse.ArgumentParser) -> None:
    p.add_argument("estimate", help="estimated trajectory, TUM format (t tx ty tz qx qy qz qw)")
    p.add_argument("groundtruth", help="ground truth, TUM format (also the ECD / UZH-FPV groundtruth.txt layout)")
    p.add_argument("--align", choices=("sim3", "se3", "none"), default="sim3",
                   help="alignment before the errors (default sim3: monocular scale)")
    p.add_argument("--max-gap", type=float, default=None, metavar="S",
                   help="largest ground-truth sample gap bridged by interpolation, s (default 0.2)")
    p.add_argument("--rpe-m", type=float, nargs="+", default=None, metavar="M",
                   help="RPE pair distances along the ground truth, m (default 1)")
    p.add_argument("--rpe-frames", type=int, nargs="+", default=None, metavar="K",
                   help="RPE pair offsets in matched poses (default 1)")
    p.add_argument("--time-unit", choices=("auto", "s", "us"), default="auto",
                   help="unit of the first column of both files (default: auto)")
    p.add_argument("--plot", metavar="PNG", help="write trajectories (top, side) and the position error over time")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")


@_command("eval", "compare an estimated trajectory with the ground truth: ATE, R_rmse, MPE, RPE, coverage")
def _cmd_eval(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    from .errors import ConfigError
    from .eval import EvalConfig, evaluate, format_metrics
    from .trajectory import read_tum

    overrides = {"align": args.align}
    if args.max_gap is not None:
        overrides["max_gap_s"] = args.max_gap
    if args.rpe_m is not None:
        overrides["rpe_deltas_m"] = tuple(args.rpe_m)
    if args.rpe_frames is not None:
        overrides["rpe_deltas_frames"] = tuple(args.rpe_frames)
    try:
        config = dataclasses.replace(EvalConfig(), **overrides)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if args.plot:
        _check_out_folder(args.plot)
    est = read_tum(args.estimate, time_unit=args.time_unit)
    gt = read_tum(args.groundtruth, time_unit=args.time_unit)
    ev = evaluate(est, gt, config)
    if args.plot:
        from .eval.plots import plot_evaluation

        plot_evaluation(ev, args.plot, title=f"{args.estimate} vs {args.groundtruth}")
    if args.json:
        print(json.dumps({"estimate": args.estimate, "groundtruth": args.groundtruth, **ev.metrics.to_dict()}))
    else:
        print(f"estimate      {args.estimate}\nground truth  {args.groundtruth}")
        print(format_metrics(ev.metrics))
        if args.plot:
            print(f"wrote {args.plot}")
    return EXIT_TRACKING_FAILED if ev.metrics.failed else EXIT_OK


def _add_simulate(p: argparse.ArgumentParser) -> None:
    p.add_argument("out_dir", help="folder for the sequences (<preset>_<seed>.h5 and/or <preset>_<seed>/)")
    p.add_argument("--preset", help="camera motion: slow_handheld (default), fast_handheld, drone, rotation, forward")
    p.add_argument("--duration", metavar="S", help="seconds per sequence (default 2)")
    p.add_argument("--resolution", metavar="WxH", help="sensor size (default 240x180)")
    p.add_argument("--seed", metavar="N", help="seed of the first sequence; sequence k uses N + k (default 0)")
    p.add_argument("--num", metavar="K", default="1", help="number of sequences (default 1)")
    p.add_argument("--workers", metavar="J", default="1", help="processes for bulk generation (default 1)")
    p.add_argument("--format", help="h5 (default), ecd (Event Camera Dataset folder) or both")
    p.add_argument("--scene", help="room, corridor, open or random (default)")
    p.add_argument("--illumination", help="none (default), dimming, flicker, hdr_sweep or random")
    p.add_argument("--config", metavar="YAML", help="SimConfig file; the options above override it")


@_command("simulate", "simulate event sequences with ground-truth poses and depth from synthetic scenes")
def _cmd_simulate(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from .config import load_yaml
    from .errors import ConfigError
    from .progress import progress_bar
    from .sim import SimConfig, simulate_many

    def number(text: str, option: str, kind: type, minimum: float):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not value >= minimum:
            raise ConfigError(f"{option} must be {'an integer' if kind is int else 'a number'} >= {minimum}, got {text!r}")
        return value

    base = load_yaml(SimConfig, args.config) if args.config else SimConfig()
    over: dict = {}
    if args.preset is not None:
        over["preset"] = args.preset
    if args.duration is not None:
        over["duration_s"] = number(args.duration, "--duration", float, 1e-3)
    if args.resolution is not None:
        try:
            over["resolution"] = _resolution(args.resolution)
        except argparse.ArgumentTypeError as exc:
            raise ConfigError(f"--resolution: {exc}") from None
    if args.seed is not None:
        over["seed"] = number(args.seed, "--seed", int, 0)
    if args.format is not None:
        over["format"] = args.format
    scene = {k: v for k, v in (("kind", args.scene), ("illumination", args.illumination)) if v is not None}
    num = number(args.num, "--num", int, 1)
    workers = number(args.workers, "--workers", int, 1)
    try:
        if scene:
            over["scene"] = dataclasses.replace(base.scene, **scene)
        config = dataclasses.replace(base, **over)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    with progress_bar(num * config.duration_s, unit="s", desc="simulating",
                      bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]") as bar:
        paths = simulate_many(config, args.out_dir, num, workers, progress=bar.update)
        bar.n = bar.total  # the per-step increments are floats; show the end exactly
    for path in paths:
        print(path)
        if config.format == "both":  # the HDF5 file <name>.h5 and the ECD folder <name>/ beside it
            print(Path(path).with_suffix(""))
    return 0


def _add_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="compact", metavar="SPEC",
                   help="training preset (compact, devo) or TrainConfig YAML (default compact)")
    p.add_argument("--data", nargs="+", metavar="DIR", help="training sequences (files or folders), overriding data.paths")
    p.add_argument("--val", nargs="+", metavar="DIR", help="validation sequences, overriding data.validation")
    p.add_argument("--out", metavar="DIR", help="run folder (checkpoints, logs), overriding run.out_dir")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in the run folder")
    p.add_argument("--steps", type=int, metavar="N", help="total optimiser steps, overriding optim.steps")
    p.add_argument("--init", metavar="CKPT", help="start from a checkpoint (eventvo's or the official DEVO file); set loss.structure_only_steps: 0 in the config when it already tracks")
    p.add_argument("--simulate", type=int, metavar="K",
                   help="first simulate the missing ones of K training sequences (4 s, 240x180) into the first --data folder")
    p.add_argument("--device", help="auto (default: CUDA when available), cpu, cuda, cuda:K")
    p.add_argument("--threads", type=int, metavar="N", help="torch threads per process, overriding run.threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (the log lines stay)")


@_command("train", "train a DEVO network on simulated event sequences (multi-GPU: run under torchrun)")
def _cmd_train(args: argparse.Namespace) -> int:
    import dataclasses

    from .errors import ConfigError
    from .progress import progress_bar
    from .train import Trainer, load_train_config, simulate_training_set

    config = load_train_config(args.config)
    data, run, optim = {}, {}, {}
    if args.data is not None:
        data["paths"] = tuple(args.data)
    if args.val is not None:
        data["validation"] = tuple(args.val)
    for key, value in (("out_dir", args.out), ("init", args.init), ("device", args.device), ("threads", args.threads)):
        if value is not None:
            run[key] = value
    if args.steps is not None:
        optim["steps"] = args.steps
    try:
        config = dataclasses.replace(
            config,
            data=dataclasses.replace(config.data, **data),
            run=dataclasses.replace(config.run, **run),
            optim=dataclasses.replace(config.optim, **optim),
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    if args.simulate is not None:
        if args.simulate < 1:
            raise ConfigError(f"--simulate must be >= 1, got {args.simulate}")
        folder = config.data.paths[0]
        with progress_bar(args.simulate * 4.0, unit="s", desc=f"simulating into {folder}") as bar:
            simulate_training_set(folder, args.simulate, progress=bar.update)
    trainer = Trainer(config, resume=args.resume, progress=not args.no_progress)
    result = trainer.fit()
    if trainer.ctx.is_main:
        print(f"trained {result.step} steps ({result.steps_per_s:.3g} steps/s in this run, {result.skipped} skipped); "
              f"checkpoint {result.checkpoint}")
    return 0


def _add_network_options(p: argparse.ArgumentParser, config_help: str) -> None:
    """``--weights``, ``--config`` and ``--device``, as :func:`_tracking_setup` reads them."""
    p.add_argument("--weights", metavar="CKPT",
                   help="network checkpoint: an eventvo checkpoint or the official DEVO file (default for run and "
                        "demo: feature tracks that need no trained weights; for benchmark: the bundled network)")
    p.add_argument("--config", metavar="SPEC", help=config_help)
    p.add_argument("--device", default="auto", help="auto (default: CUDA when available), cpu, cuda, cuda:K")


def _add_tracking_options(p: argparse.ArgumentParser) -> None:
    """Options shared by ``run`` and ``demo``: the network, the tracker settings, where to run."""
    _add_network_options(p, "VO settings: a preset (paper, rpg, mvsec, uzh-fpv, eds, cpu-fast, classical) or a YAML file "
                            "(default: classical for the feature-track front-end, cpu-fast for the compact network, paper for "
                            "the paper's)")
    p.add_argument("--set", dest="settings", type=_setting, action="append", default=[], metavar="KEY=VALUE",
                   help="override one VO setting of --config (repeatable), e.g. --set motion_probe_px=0.5 "
                        "--set patches_per_frame=16")
    p.add_argument("--seed", type=int, default=0, help="seed of the patch sampling (same seed, same trajectory)")
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="CPU threads of torch (default 1: the per-grid operations are too small to gain from more, "
                        "and slow down badly when the cores are shared)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _setting(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` of ``--set``: KEY a :class:`~eventvo.vo.VOConfig` field, VALUE read as YAML (numbers, true)."""
    import dataclasses

    import yaml

    from .vo import VOConfig

    key, sep, value = text.partition("=")
    key = key.strip()
    names = sorted(f.name for f in dataclasses.fields(VOConfig))
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    if key not in names:
        raise argparse.ArgumentTypeError(f"unknown VO setting {key!r}; settings: {', '.join(names)}")
    try:
        return key, yaml.safe_load(value)
    except yaml.YAMLError:
        return key, value


def _with_settings(config, settings: Sequence[tuple[str, object]]):
    """``config`` with the ``--set`` overrides applied (checked like a YAML file's values)."""
    if not settings:
        return config
    from .config import from_dict, to_dict
    from .errors import ConfigError

    try:
        return from_dict(type(config), {**to_dict(config), **dict(settings)}, source="--set")
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith("--set") else f"--set: {text}") from None


def _check_out_folder(path) -> None:
    """An output path whose folder is missing is a bad option, found before any work is done."""
    from pathlib import Path

    from .errors import ConfigError

    folder = Path(path).parent
    if not folder.is_dir():
        raise ConfigError(f"{path}: the folder {folder} does not exist")


def _tracking_setup(args: argparse.Namespace, need_model: bool = True, feature_tracks: bool = False):
    """(network or update source, VO config, device) from the options of :func:`_add_tracking_options`.

    With ``need_model`` False no network is loaded (None) and the config defaults to cpu-fast.
    With ``feature_tracks`` and no ``--weights``, the front-end is the one that needs no trained
    weights (:func:`eventvo.vo.default_source`) and the config defaults to its preset.
    """
    import torch

    from .device import resolve_device
    from .errors import ConfigError
    from .vo import VOConfig, default_config_name, default_source, load_model, load_vo_config

    device = resolve_device(args.device, "--device")
    if args.threads < 1:
        raise ConfigError(f"--threads must be >= 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    settings = getattr(args, "settings", ())
    if not need_model:
        return None, _with_settings(load_vo_config(args.config or "cpu-fast"), settings), device
    if feature_tracks and args.weights is None:
        source, preset = default_source()
        return source, _with_settings(load_vo_config(args.config or preset), settings), device
    model, _ = load_model(args.weights, device)
    config = load_vo_config(args.config) if args.config else VOConfig.preset(default_config_name(model))
    return model, _with_settings(config, settings), device


def _front_end(model) -> str:
    """One line naming the front-end that tracks."""
    from .vo import KLTSource

    if isinstance(model, KLTSource):
        return "feature tracks (Lucas-Kanade on event images; no trained weights). --weights CKPT uses a DEVO network"
    return f"DEVO network ({type(model).__name__}, {sum(p.numel() for p in model.parameters()):,} parameters)"


def _track_with_ground_truth_flow(path, config, device, seed: int):
    """Track a simulated sequence file with its exact flow (:class:`eventvo.vo.OracleSource`)."""
    from .eval.benchmark import track_ground_truth_flow

    return track_ground_truth_flow(path, config, device, seed)[0]


def _track_with_progress(source, model, config, device, seed: int, quiet: bool, **options):
    """:func:`eventvo.vo.track_file` with a progress bar (grids/s)."""
    from .progress import progress_bar
    from .vo import track_file

    # the bar opens once the windows are cut, after every check of the input, so that a bad
    # input prints its one error line and no empty bar
    bars = []

    def on_windows(n: int) -> None:
        bars.append(progress_bar(n, unit="grid", desc="tracking", disable=quiet))

    def step(estimate) -> None:
        bars[0].update(1)
        bars[0].set_postfix_str(estimate.status, refresh=False)

    try:
        return track_file(source, model, config, device=device, seed=seed, progress=step, on_windows=on_windows,
                          **options)
    finally:
        for bar in bars:
            bar.close()


def _not_initialised(stats, config, events, windows: str) -> str:
    """Why tracking never started, and which setting to change."""
    why = []
    # with init_min_frames a stream that ends early starts from that many frames, else init_frames
    needed = config.init_min_frames or config.init_frames
    name = "init_min_frames" if config.init_min_frames else "init_frames"
    if stats.grids < needed:
        ms = max(1, int(events.duration_us / 1e3 / (2 * config.init_frames)))
        why.append(f"the {stats.grids} windows ({windows}) are fewer than the {name}={needed} frames "
                   f"needed to start: use shorter windows (--window-ms {ms})")
    if stats.dropped:
        why.append(f"{stats.dropped} of {stats.grids} grids moved less than motion_probe_px={config.motion_probe_px:g} "
                   f"px (at 1/4 resolution) and were dropped: on a short or slow clip lower the probe "
                   f"(--set motion_probe_px={config.motion_probe_px / 4:g})")
    if stats.skipped:
        why.append(f"{stats.skipped} grids had too few events (--window-ms longer, or --set min_nonzero=...)")
    return "tracking never initialised (every pose is the first one): " + ("; ".join(why) or "too little motion")


def _report_run(result, config, out: str, plot: str | None, ply: str | None, title: str) -> bool:
    """Write the outputs of a run (trajectory, plot, point cloud) and print its summary and metrics;
    True when tracking initialised and the evaluation (if there is ground truth) did not fail."""
    from .trajectory import write_tum
    from .vo import plot_trajectory, write_ply
    from .vo.output import drop_far_points

    s = result.stats
    gt = result.recording.groundtruth
    evaluation = None
    if gt is not None:
        from .eval import evaluate

        events = result.recording.events
        # a recording cut from a longer sequence is judged on its part
        evaluation = evaluate(result.trajectory, gt.during(events.t_start, events.t_end))
    write_tum(result.trajectory, out)
    if plot:
        if evaluation is not None:
            from .eval.plots import plot_evaluation

            plot_evaluation(evaluation, plot, title=title)
        else:
            plot_trajectory(result.trajectory, plot, title=title)
    far = 0
    if ply:
        points = drop_far_points(result.points)
        far = len(result.points) - len(points)
        write_ply(points, ply)
    rows = [
        ("windows", result.windows),
        ("grids", f"{s.grids} ({s.frames} frames, {s.keyframes} keyframes; {s.skipped} skipped, {s.invalid} invalid, "
                  f"{s.dropped} dropped before initialisation)"),
        ("wall time", f"{result.wall_s:.2f} s ({result.grids_per_s:.1f} grids/s)"),
    ]
    if s.failed_updates or s.sanitized_edges or s.reinitializations:
        rows.append(("recovered", f"{s.failed_updates} failed updates, {s.sanitized_edges} non-finite revisions, "
                                  f"{s.reinitializations} re-initialisations"))
    if not s.initialized:
        rows.append(("warning", _not_initialised(s, config, result.recording.events, result.windows)))
    rows.append(("trajectory", str(out)))
    rows += [(name, str(path)) for name, path in (("plot", plot), ("point cloud", ply)) if path]
    if far:
        rows[-1] = ("point cloud", f"{ply} ({far} of {len(result.points)} points left out: degenerate depths, "
                                   "far beyond the others)")
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    if evaluation is not None:
        from .eval import format_metrics

        print(format_metrics(evaluation.metrics))
    return s.initialized and not (evaluation is not None and evaluation.metrics.failed)


def _add_run(p: argparse.ArgumentParser) -> None:
    _add_common_input(p)
    p.add_argument("--out", metavar="TXT", help="trajectory, TUM format (default: <input>_traj.txt next to the input)")
    p.add_argument("--calib", metavar="FILE", help="calibration file (Kalibr, OpenCV/ROS YAML, Basalt JSON, ECD calib.txt, eventvo), "
                                                   "overriding the input's")
    p.add_argument("--camera", type=int, metavar="K",
                   help="camera K of a --calib file that holds several (Kalibr camK, Basalt's K-th)")
    p.add_argument("--intrinsics", metavar="FX,FY,CX,CY", help="pinhole intrinsics (px), overriding the input's")
    windows = p.add_mutually_exclusive_group()
    windows.add_argument("--window-ms", type=float, metavar="MS",
                         help="back-to-back windows of MS ms (default: the input's image timestamps, else the config's)")
    windows.add_argument("--window-events", type=int, metavar="N", help="windows of N events")
    p.add_argument("--plot", metavar="PNG", help="top and side views of the trajectory (with the aligned ground truth)")
    p.add_argument("--ply", metavar="PLY", help="point cloud of the keyframes' patches")
    _add_tracking_options(p)


@_command("run", "track an event recording: write the camera trajectory (TUM format), with ATE/MPE when it has ground truth")
def _cmd_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .errors import InputError
    from .vo import VOConfig, check_camera_options, check_window_options

    source = Path(args.input)
    if not source.exists():
        raise InputError(source, "does not exist")
    out = Path(args.out) if args.out else source.parent / f"{source.stem if source.is_file() else source.name}_traj.txt"
    for path in (out, args.plot, args.ply):
        if path is not None:
            _check_out_folder(path)
    # every option is checked before the network and the events are loaded
    check_window_options(args.window_ms, args.window_events)
    check_camera_options(args.calib, args.intrinsics, args.camera)
    _with_settings(VOConfig(), args.settings)
    model, config, device = _tracking_setup(args, feature_tracks=True)
    recording = _open_input(args)
    note_kernel_compilation()
    print(f"front-end  {_front_end(model)}", flush=True)
    result = _track_with_progress(
        recording, model, config, device, args.seed, args.quiet, calib=args.calib,
        intrinsics=args.intrinsics, camera=args.camera, window_ms=args.window_ms, window_events=args.window_events,
    )
    ok = _report_run(result, config, str(out), args.plot, args.ply, f"eventvo run {source.name}")
    return EXIT_OK if ok else EXIT_TRACKING_FAILED


def _add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="eventvo-demo", metavar="DIR", help="output folder (default ./eventvo-demo)")
    p.add_argument("--refresh", action="store_true", help="simulate the demo sequence again instead of using the cache")
    p.add_argument("--ground-truth-flow", action="store_true",
                   help="track with the simulator's exact flow (weights 1) instead of the front-end: a check of the "
                        "patch graph, bundle adjustment and keyframing that involves no learning")
    _add_tracking_options(p)


@_command("demo", "simulate (once, cached) a short sequence, track it (feature tracks, or --weights), print the metrics")
def _cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .errors import InputError
    from .progress import progress_bar
    from .vo.demo import DEMO_SEQUENCE, demo_path, demo_sequence

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    model, config, device = _tracking_setup(args, need_model=not args.ground_truth_flow, feature_tracks=True)
    note_kernel_compilation()
    seq = DEMO_SEQUENCE
    if args.refresh or not demo_path(seq).is_file():
        total = seq.duration_s
        with progress_bar(total, unit="s", desc=f"simulating the demo sequence (once, into {demo_path(seq).parent})",
                          disable=args.quiet, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]") as bar:
            path, _ = demo_sequence(seq, refresh=args.refresh, progress=lambda t_us: bar.update(t_us / 1e6 - bar.n))
            bar.n = bar.total  # the increments are floats; show the end exactly
    else:
        path, _ = demo_sequence(seq)
    print(f"sequence    {path} ({seq.preset}, {seq.duration_s:g} s, {seq.resolution[0]}x{seq.resolution[1]}, seed {seq.seed})")
    if args.ground_truth_flow:
        result = _track_with_ground_truth_flow(path, config, device, args.seed)
        print("source      ground-truth flow (no network: this checks the geometric back-end only)")
    else:
        print(f"front-end   {_front_end(model)}", flush=True)
        result = _track_with_progress(path, model, config, device, args.seed, args.quiet)
    from .trajectory import write_tum

    try:  # created only now, so that a demo that stops early leaves no empty folder behind
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(out, f"cannot create the output folder ({exc.strerror})") from None
    write_tum(result.recording.groundtruth, out / "groundtruth.txt")
    ok = _report_run(result, config, str(out / "trajectory.txt"), str(out / "trajectory.png"), None, "eventvo demo")
    return EXIT_OK if ok else EXIT_TRACKING_FAILED


def _add_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", help="dataset key (uzh_fpv, vector, hku, eds, tum_vie, rpg, mvsec, tartanair, simulated)")
    p.add_argument("--root", metavar="PATH", help="the dataset's root folder, as downloaded")
    p.add_argument("--sequences", nargs="+", metavar="SEQ", help="sequences to run (default: every one under --root)")
    p.add_argument("--trials", type=int, default=5, help="trials per sequence, trial k with seed k (default 5)")
    _add_network_options(p, "VO settings: a preset or a YAML file (default: cpu-fast for the compact network, paper "
                            "for the paper's); each dataset's keyframe threshold and hot-voxel filter apply on top")
    p.add_argument("--out", default="eventvo-benchmark", metavar="DIR", help="output folder (default ./eventvo-benchmark)")
    p.add_argument("--shard", default="0/1", metavar="I/N",
                   help="run only part I of N of the (sequence, trial) items; combine the parts with --merge")
    p.add_argument("--jobs", type=int, default=1, metavar="J", help="trials run in parallel processes (default 1)")
    p.add_argument("--merge", nargs="+", metavar="DIR", help="combine the shard folders DIR... into --out's report")
    p.add_argument("--quiet", action="store_true", help="no per-trial lines")
    p.set_defaults(threads=1)


@_command("benchmark", "run a dataset's sequences over several trials: median ATE / R_rmse / MPE beside the paper's")
def _cmd_benchmark(args: argparse.Namespace) -> int:
    import dataclasses

    from .errors import ConfigError
    from .eval import benchmark as bm

    if args.merge:
        report = bm.merge(args.merge, args.out)
    else:
        if not args.dataset or not args.root:
            raise ConfigError("benchmark needs --dataset and --root (or --merge DIR...)")
        shard = bm.parse_shard(args.shard)
        if args.jobs < 1:
            raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
        bench = bm.make_benchmark(args.dataset, args.root, args.sequences, args.trials)
        model, config, device = _tracking_setup(args)
        note_kernel_compilation()
        bench = dataclasses.replace(bench, config=config)

        def show(record: dict) -> None:
            if not args.quiet:
                verdict = f"FAILED: {record['reason']}" if record["failed"] else (
                    f"ATE {record['metrics']['ate_rmse_m'] * 100:.2f} cm")
                print(f"{record['sequence']} trial {record['trial']}: {verdict}", flush=True)

        report = bm.run_benchmark(bench, bm.FixedModel(model), args.out, device=device, shard=shard,
                                  jobs=args.jobs, progress=show)
        if report is None:
            print(f"shard {args.shard} written to {args.out}; combine the parts with "
                  f"`eventvo benchmark --merge DIR... --out OUT`")
            return 0
    from pathlib import Path

    print(bm.report_markdown(report), end="")
    print(f"report: {Path(args.out) / 'report.md'} (and report.csv, report.json, plots/)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="eventvo",
        description="Deep Event Visual Odometry (DEVO) in pure PyTorch.",
    )
    parser.add_argument("--version", action="version", version=f"eventvo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)
    for name, help_, add, run in _COMMANDS:
        p = sub.add_parser(name, help=help_, description=help_)
        add(p)
        p.set_defaults(_run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    retain_heap()
    try:
        return int(args._run(args) or 0)
    except EventvoError as exc:
        print(f"eventvo: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("eventvo: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the CLI never shows a bare traceback
        if os.environ.get("EVENTVO_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else ""
        print(
            f"eventvo: internal error: {type(exc).__name__}: {msg} (set EVENTVO_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
