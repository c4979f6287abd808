"""Benchmark runs: every (sequence, trial) of a dataset tracked, evaluated and summarised as the paper does.

A benchmark is a list of *work items* ``(sequence, trial)``, sequence-major in the order given;
trial ``k`` tracks with seed ``k``. Every item writes, atomically, under ``<out>/trials/<sequence>/``:
``trial_<k>.txt`` (the TUM trajectory, when tracking produced one) and ``trial_<k>.json`` (status,
failure reason, metrics); each sequence's ground truth goes to ``groundtruth.txt`` beside them.
``<out>/benchmark.json`` records the benchmark (dataset, sequences, trials, settings).

The report (``report.md``, ``report.csv``, ``report.json``, ``plots/``) is built from these files
alone, so ``--shard i/n`` parts, each run anywhere, merge (:func:`merge`) into exactly the report
of a single run over the same items.

Per sequence the report gives the median over trials of ATE, R_rmse and MPE, as the paper. A
failed trial (tracker error, lost tracking, or the evaluation's failure rule) counts as an infinite
error, so the median is a failure ("--") once half of the trials or more have failed.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ConfigError, EventvoError, InputError
from ..events.recording import Recording
from ..fileio import atomic_path
from ..model.network import DEVONet
from ..sim.sequence import SimSequence, read_sequence
from ..trajectory import read_tum, write_tum
from ..vo.config import VOConfig
from ..vo.pipeline import RunResult, track_windows
from ..vo.sources import UpdateSource
from ..vo.tracker import Tracker, undistorter_for
from . import paper_results
from .datasets import SequenceSpec, dataset, list_sequences, load_sequence
from .metrics import EvalConfig, Metrics, evaluate
from .plots import plot_evaluation, plot_summary

#: What tracks a sequence: given its spec, the network or an update source (e.g. an oracle).
SourceFactory = Callable[[SequenceSpec], DEVONet | UpdateSource]

MANIFEST = "benchmark.json"
FAILED_CELL = "--"


@dataclass(frozen=True)
class FixedModel:
    """A :data:`SourceFactory` that tracks every sequence with the same network (picklable)."""

    model: DEVONet

    def __call__(self, spec: SequenceSpec) -> DEVONet:
        return self.model


@dataclass(frozen=True)
class Benchmark:
    """What to run.

    Attributes:
        dataset: dataset key (see :data:`eventvo.eval.datasets.DATASETS`).
        root: the dataset's root folder.
        sequences: sequence names, in report order.
        trials: trials per sequence; trial k uses seed k.
        config: tracker settings; each dataset's own settings (keyframe threshold, hot-voxel
            filter) are applied on top.
        eval_config: how trajectories are evaluated.
    """

    dataset: str
    root: str
    sequences: tuple[str, ...]
    trials: int = 5
    config: VOConfig = field(default_factory=VOConfig)
    eval_config: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ConfigError(f"--trials must be >= 1, got {self.trials}")
        if not self.sequences:
            raise ConfigError(f"no {self.dataset} sequence to run under {self.root}")
        if len(set(self.sequences)) != len(self.sequences):
            raise ConfigError("a sequence is listed twice")

    @property
    def items(self) -> list[tuple[str, int]]:
        """Every (sequence, trial), sequence-major."""
        return [(s, k) for s in self.sequences for k in range(self.trials)]

    def manifest(self) -> dict[str, Any]:
        """What identifies the benchmark (shards of one benchmark share it), JSON-normalised; the
        root is left out, as each shard may find the dataset at another path."""
        data = {"dataset": self.dataset, "sequences": list(self.sequences), "trials": self.trials,
                "config": dataclasses.asdict(self.config), "eval_config": dataclasses.asdict(self.eval_config)}
        return json.loads(json.dumps(data))


def make_benchmark(dataset_name: str, root: str | Path, sequences: Sequence[str] | None = None, trials: int = 5,
                   config: VOConfig | None = None, eval_config: EvalConfig | None = None) -> Benchmark:
    """A :class:`Benchmark` over ``sequences`` (default: every sequence present under ``root``).

    Raises:
        ConfigError: unknown dataset or bad trial count; InputError: missing root or sequence.
    """
    dataset(dataset_name)
    present = list_sequences(dataset_name, root)
    if sequences:
        for name in sequences:
            if name not in present:
                load_sequence(dataset_name, root, name)  # raises the loader's error naming what is there
    names = tuple(sequences) if sequences else tuple(present)
    return Benchmark(dataset_name, str(root), names, trials, config or VOConfig(), eval_config or EvalConfig())


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` -> (i, n) with 0 <= i < n."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ConfigError(f"--shard: expected i/n (e.g. 0/4), got {text!r}") from None
    if not 0 <= i < n:
        raise ConfigError(f"--shard {text}: need 0 <= i < n")
    return i, n


def shard_items(items: Sequence[tuple[str, int]], index: int, count: int) -> list[tuple[str, int]]:
    """Part ``index`` of ``count``: every count-th item from ``index`` on (parts are disjoint, cover
    all items, and balance sequences of different lengths)."""
    return list(items[index::count])


# -- one trial ----------------------------------------------------------------------------------


def trial_dir(out: Path, sequence: str) -> Path:
    return out / "trials" / sequence


def _write_json(data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def settings_config(config: VOConfig, spec: SequenceSpec) -> VOConfig:
    """``config`` with the dataset's keyframe threshold (unchanged where the dataset has none)."""
    if spec.settings.keyframe_threshold is None:
        return config
    return dataclasses.replace(config, keyframe_threshold=spec.settings.keyframe_threshold)


def track_spec(spec: SequenceSpec, model: DEVONet | UpdateSource, config: VOConfig,
               device: str | torch.device | None, seed: int,
               recording: Recording | None = None) -> RunResult:
    """Track one sequence as its dataset prescribes: its windows, its camera (undistorted), its
    tracker settings and hot-voxel filter. ``recording``: the spec's stream if already read
    (:meth:`SequenceSpec.adopt`), else it is read here."""
    recording = spec.open() if recording is None else recording
    if recording.calibration is None:
        raise InputError(spec.events_path, "has no calibration")
    windows = spec.windows(recording.events)
    if len(windows) == 0:
        raise InputError(spec.events_path, "no window lies inside the ground-truth span")
    undistorter = undistorter_for(recording.calibration)
    pinhole = undistorter.pinhole if undistorter is not None else recording.calibration
    tracker = Tracker(model, pinhole, settings_config(config, spec), device=device, seed=seed)
    return track_windows(tracker, recording, windows, spec.window_rule.description, undistorter,
                         hot_voxel_sigma=spec.settings.hot_pixel_sigma)


def track_ground_truth_flow(path: str | Path, config: VOConfig, device: str | torch.device | None = None,
                            seed: int = 0) -> tuple[RunResult, SimSequence]:
    """Track a simulated sequence file (``eventvo simulate``) with its exact flow instead of a
    network (:class:`eventvo.vo.OracleSource`): the back-end check of the VO engine, which
    measures the patch graph, BA and keyframing alone.

    Returns:
        The run's report and the sequence as read (recording, calibration, ground truth), so that
        callers need not read the file again.
    """
    from ..vo.sources import OracleSource

    path = Path(path)
    seq = read_sequence(path)
    source = OracleSource(seq.depth_t, seq.inv_depth(np.arange(len(seq))), seq.depth_poses)
    spec = load_sequence("simulated", path.parent, path.stem)
    return track_spec(spec, source, config, device, seed, recording=spec.adopt(seq.recording)), seq


def run_trial(bench: Benchmark, sequence: str, trial: int, factory: SourceFactory, out: str | Path,
              device: str | torch.device | None = None) -> dict[str, Any]:
    """Run one work item and write its files; a failure is recorded, never raised.

    Returns:
        The trial record (as written to ``trial_<k>.json``): sequence, trial, seed, failed, reason,
        metrics (:meth:`Metrics.to_dict`), trajectory (file name), stats (tracker counters) and
        wall_s (tracking time, s; voxelisation included).
    """
    folder = trial_dir(Path(out), sequence)
    folder.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {"sequence": sequence, "trial": trial, "seed": trial, "failed": True,
                              "reason": "", "metrics": None, "trajectory": None, "stats": None, "wall_s": None}
    try:
        spec = load_sequence(bench.dataset, bench.root, sequence)
        if spec.groundtruth is None:
            raise InputError(spec.events_path, "has no ground truth to evaluate against")
        if not (folder / "groundtruth.txt").is_file():
            write_tum(spec.groundtruth, folder / "groundtruth.txt")
        result = track_spec(spec, factory(spec), bench.config, device, trial)
    except Exception as exc:  # noqa: BLE001 - one trial's failure must not stop the benchmark
        kind = "" if isinstance(exc, EventvoError) else f"{type(exc).__name__}: "
        record["reason"] = f"tracking failed: {kind}{str(exc).splitlines()[0] if str(exc) else ''}"
        _write_json(record, folder / f"trial_{trial}.json")
        return record
    write_tum(result.trajectory, folder / f"trial_{trial}.txt")
    stats = result.stats
    metrics = evaluate(result.trajectory, spec.groundtruth, bench.eval_config, lost=stats.lost).metrics
    record.update(failed=metrics.failed, reason="; ".join(metrics.failure_reasons), metrics=metrics.to_dict(),
                  trajectory=f"trial_{trial}.txt", stats={**dataclasses.asdict(stats), "keyframes": stats.keyframes},
                  wall_s=result.wall_s)
    _write_json(record, folder / f"trial_{trial}.json")
    return record


_WORKER: dict[str, Any] = {}


def _init_worker(bench: Benchmark, factory: SourceFactory, out: str, device: str | None) -> None:
    torch.set_num_threads(1)
    _WORKER.update(bench=bench, factory=factory, out=out, device=device)


def _run_item(item: tuple[str, int]) -> dict[str, Any]:
    w = _WORKER
    return run_trial(w["bench"], item[0], item[1], w["factory"], w["out"], w["device"])


def run_benchmark(bench: Benchmark, factory: SourceFactory, out: str | Path, *, device: str | torch.device | None = None,
                  shard: tuple[int, int] = (0, 1), jobs: int = 1,
                  progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any] | None:
    """Run the benchmark's items of ``shard`` into ``out``; the full report is written when the
    shard is the whole benchmark (``(0, 1)``), else :func:`merge` the parts.

    Args:
        factory: what tracks each sequence; with ``jobs > 1`` it must be picklable.
        shard: (index, count) of the part to run (see :func:`shard_items`).
        jobs: parallel worker processes (each with one torch thread).
        progress: called with each finished trial's record.

    Returns:
        The report (see :func:`build_report`), or None for a partial shard.
    """
    if jobs < 1:
        raise ConfigError(f"jobs must be >= 1, got {jobs}")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(out, f"cannot create the output folder ({exc.strerror})") from None
    previous = out / MANIFEST
    if previous.is_file() and json.loads(previous.read_text()).get("benchmark") != bench.manifest():
        raise ConfigError(f"{out} holds results of a different benchmark; choose another --out")
    _write_json({"benchmark": bench.manifest()}, previous)
    items = shard_items(bench.items, *shard)
    dev = None if device is None else str(device)
    if jobs == 1 or len(items) <= 1:
        for seq, k in items:
            record = run_trial(bench, seq, k, factory, out, dev)
            if progress is not None:
                progress(record)
    else:
        with ProcessPoolExecutor(min(jobs, len(items)), mp_context=get_context("spawn"), initializer=_init_worker,
                                 initargs=(bench, factory, str(out), dev)) as pool:
            for record in pool.map(_run_item, items):
                if progress is not None:
                    progress(record)
    if shard[1] == 1:
        return write_report(out)
    return None


# -- the report ---------------------------------------------------------------------------------


def median_with_failures(values: Sequence[float | None], failed: Sequence[bool]) -> float | None:
    """Median over trials, a failed trial counting as +inf (None: the median is a failure, or no
    successful trial has the figure)."""
    pool = [math.inf if f else v for v, f in zip(values, failed) if f or v is not None]
    if not pool:
        return None
    m = float(np.median(pool))
    return None if math.isinf(m) else m


@dataclass(frozen=True)
class SequenceSummary:
    """The medians of one sequence (cm, degrees, %/m; None: a failure or not computable)."""

    sequence: str
    trials: int
    failures: int
    ate_cm: float | None
    rot_rmse_deg: float | None
    mpe_pct_per_m: float | None
    failed: bool
    reasons: tuple[str, ...]
    ate_path_pct: float | None = None
    identity_path_pct: float | None = None


def summarise(sequence: str, records: Sequence[dict[str, Any]]) -> SequenceSummary:
    """Medians of one sequence's trial records."""
    failed = [bool(r["failed"]) for r in records]
    met = [r["metrics"] or {} for r in records]

    def median(key: str, scale: float) -> float | None:
        return median_with_failures([None if x.get(key) is None else x[key] * scale for x in met], failed)

    ate = median("ate_rmse_m", 100.0)
    seq_failed = sum(failed) * 2 >= len(records)
    reasons = tuple(f"trial {r['trial']}: {r['reason']}" for r in records if r["failed"])
    identity = [x["identity_path_pct"] for x in met if x.get("identity_path_pct") is not None]
    return SequenceSummary(sequence, len(records), sum(failed), None if seq_failed else ate,
                           None if seq_failed else median("rot_rmse_deg", 1.0),
                           None if seq_failed else median("mpe_pct_per_m", 1.0), seq_failed, reasons,
                           None if seq_failed else median("ate_path_pct", 1.0),
                           float(np.median(identity)) if identity else None)


def _paper(dataset_name: str, sequence: str) -> paper_results.PaperResult | None:
    if dataset_name not in paper_results.datasets() or sequence not in paper_results.sequences(dataset_name):
        return None
    return paper_results.paper_result(dataset_name, sequence, "DEVO")


def read_records(out: Path, manifest: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Sequence -> its trial records (trial order) under ``out``.

    Raises:
        InputError: a trial of the benchmark has no record (a shard not run or not merged).
    """
    missing, records = [], {}
    for seq in manifest["sequences"]:
        records[seq] = []
        for k in range(manifest["trials"]):
            path = trial_dir(out, seq) / f"trial_{k}.json"
            if path.is_file():
                records[seq].append(json.loads(path.read_text()))
            else:
                missing.append(f"{seq} trial {k}")
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise InputError(out, f"{len(missing)} trial(s) have no result ({shown}): run the missing shards or merge "
                              "every shard's folder")
    return records


def _cell(value: float | None, failed: bool) -> str:
    if failed:
        return FAILED_CELL
    return "" if value is None else f"{value:.2f}"


def build_report(manifest: dict[str, Any], records: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """The report (JSON-ready): per-sequence medians beside the paper's DEVO figures, and every trial."""
    name = manifest["dataset"]
    rows = []
    for seq in manifest["sequences"]:
        s = summarise(seq, records[seq])
        paper = _paper(name, seq)
        rows.append({
            "sequence": seq, "trials": s.trials, "failures": s.failures, "failed": s.failed,
            "ate_cm": s.ate_cm, "rot_rmse_deg": s.rot_rmse_deg, "mpe_pct_per_m": s.mpe_pct_per_m,
            "ate_path_pct": s.ate_path_pct, "identity_path_pct": s.identity_path_pct,
            "failure_reasons": list(s.reasons),
            "paper": None if paper is None else {
                "label": paper_results.paper_label(name, seq), "failed": paper.failed, "ate_cm": paper.ate_cm,
                "rot_rmse_deg": paper.rot_rmse_deg, "mpe_pct_per_m": paper.mpe_pct_per_m},
            "runs": [{k: r[k] for k in ("trial", "seed", "failed", "reason")}
                     | {"ate_cm": None if not r["metrics"] or r["metrics"]["ate_rmse_m"] is None
                        else r["metrics"]["ate_rmse_m"] * 100} for r in records[seq]],
        })
    return {"benchmark": manifest, "sequences": rows, "summary": overall_summary(rows)}


def overall_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Across sequences: the median ATE as % of path length (a failed sequence counting as +inf),
    the failed sequences, and the same median for the trivial estimate that never moves."""
    failed = [bool(r["failed"]) for r in rows]
    ours = median_with_failures([r.get("ate_path_pct") for r in rows], failed)
    identity = [r["identity_path_pct"] for r in rows if r.get("identity_path_pct") is not None]
    base = float(np.median(identity)) if identity else None
    return {"sequences": len(rows), "failed_sequences": sum(failed), "median_ate_path_pct": ours,
            "median_identity_path_pct": base,
            "identity_over_ours": None if ours is None or base is None or ours <= 0 else base / ours}


def report_markdown(report: dict[str, Any]) -> str:
    """The report as a Markdown table (medians over trials; "--": failure, as in the paper)."""
    bench = report["benchmark"]
    has_paper = any(r["paper"] is not None for r in report["sequences"])
    head = ["Sequence", "ATE [cm]", "R_rmse [deg]", "MPE [%/m]", "ATE [% path]", "identity [% path]",
            "failed trials"]
    if has_paper:
        head += ["DEVO ATE [cm]", "DEVO R_rmse [deg]", "DEVO MPE [%/m]"]
    lines = [f"# eventvo benchmark: {bench['dataset']}", "",
             f"Median over {bench['trials']} trial(s) per sequence (trial k uses seed k), "
             f"{bench['eval_config']['align']} alignment; \"{FAILED_CELL}\": the median run failed.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in report["sequences"]:
        cells = [r["sequence"], _cell(r["ate_cm"], r["failed"]), _cell(r["rot_rmse_deg"], r["failed"]),
                 _cell(r["mpe_pct_per_m"], r["failed"]), _cell(r.get("ate_path_pct"), r["failed"]),
                 _cell(r.get("identity_path_pct"), False), f"{r['failures']}/{r['trials']}"]
        if has_paper:
            p = r["paper"]
            cells += ["", "", ""] if p is None else [_cell(p[k], p["failed"]) for k in
                                                    ("ate_cm", "rot_rmse_deg", "mpe_pct_per_m")]
        lines.append("| " + " | ".join(cells) + " |")
    summary = report["summary"]
    if summary["sequences"]:
        def pct(v: float | None) -> str:
            return FAILED_CELL if v is None else f"{v:.2f} %"
        ratio = summary["identity_over_ours"]
        lines += ["", f"Over {summary['sequences']} sequence(s): median ATE {pct(summary['median_ate_path_pct'])} of "
                      f"the path length, {summary['failed_sequences']} failed; the identity pose for every grid: "
                      f"{pct(summary['median_identity_path_pct'])}"
                      + ("" if ratio is None else f" ({ratio:.1f}x the error)") + "."]
    failures = [(r["sequence"], reason) for r in report["sequences"] for reason in r["failure_reasons"]]
    if failures:
        lines += ["", "## Failed trials", ""] + [f"- {seq}, {reason}" for seq, reason in failures]
    return "\n".join(lines) + "\n"


def report_csv(report: dict[str, Any]) -> str:
    """One row per sequence; empty cells for failures and missing figures (``failed`` says which)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = ("ate_cm", "rot_rmse_deg", "mpe_pct_per_m")
    ours = (*keys, "ate_path_pct", "identity_path_pct")
    w.writerow(["sequence", "trials", "failures", "failed", *ours, "paper_failed", *(f"paper_{k}" for k in keys)])
    for r in report["sequences"]:
        p = r["paper"] or {}
        w.writerow([r["sequence"], r["trials"], r["failures"], int(r["failed"]),
                    *("" if r.get(k) is None else repr(r[k]) for k in ours),
                    "" if not p else int(p["failed"]), *("" if p.get(k) is None else repr(p[k]) for k in keys)])
    return buf.getvalue()


def _slug(sequence: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in sequence)


def _median_trial(records: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The lower-median trial by ATE (failures last) among those with a trajectory."""
    ranked = sorted((r for r in records if r["trajectory"] and r["metrics"] and r["metrics"]["ate_rmse_m"] is not None),
                    key=lambda r: (r["failed"], r["metrics"]["ate_rmse_m"], r["trial"]))
    return ranked[min((len(records) - 1) // 2, len(ranked) - 1)] if ranked else None


def write_plots(out: Path, report: dict[str, Any], records: dict[str, list[dict[str, Any]]]) -> None:
    """``plots/<sequence>.png`` (the median trial against the aligned ground truth, position error
    over time) and ``plots/summary.png`` (median ATE per sequence beside the paper's DEVO)."""
    bench = report["benchmark"]
    eval_cfg = EvalConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in bench["eval_config"].items()})
    (out / "plots").mkdir(exist_ok=True)
    summary: dict[str, Metrics | None] = {}
    for row in report["sequences"]:
        seq = row["sequence"]
        pick = _median_trial(records[seq])
        summary[seq] = None
        if pick is None:
            continue
        folder = trial_dir(out, seq)
        ev = evaluate(read_tum(folder / pick["trajectory"]), read_tum(folder / "groundtruth.txt"), eval_cfg)
        plot_evaluation(ev, out / "plots" / f"{_slug(seq)}.png", title=f"{seq}, trial {pick['trial']} (median)")
        if not row["failed"]:
            summary[seq] = dataclasses.replace(
                ev.metrics, ate_rmse_m=row["ate_cm"] / 100, rot_rmse_deg=row["rot_rmse_deg"],
                mpe_pct_per_m=row["mpe_pct_per_m"], failed=False, failure_reasons=())
    reference = {r["sequence"]: (None if r["paper"]["failed"] else r["paper"]["ate_cm"])
                 for r in report["sequences"] if r["paper"] is not None}
    plot_summary(summary, out / "plots" / "summary.png", reference=reference or None, reference_label="DEVO (paper)",
                 title=f"{bench['dataset']}: median ATE over {bench['trials']} trial(s)")


def write_report(out: str | Path) -> dict[str, Any]:
    """Build the report from the trial files under ``out`` and write ``report.md``, ``report.csv``,
    ``report.json`` and ``plots/``."""
    out = Path(out)
    manifest = load_manifest(out)
    records = read_records(out, manifest)
    report = build_report(manifest, records)
    for name, text in (("report.md", report_markdown(report)), ("report.csv", report_csv(report)),
                       ("report.json", json.dumps(report, indent=2, sort_keys=True) + "\n")):
        with atomic_path(out / name) as tmp:
            tmp.write_text(text)
    write_plots(out, report, records)
    return report


def load_manifest(folder: Path) -> dict[str, Any]:
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise InputError(path, "not found: not a benchmark output folder (run `eventvo benchmark --out DIR` first)")
    try:
        return json.loads(path.read_text())["benchmark"]
    except (json.JSONDecodeError, KeyError):
        raise InputError(path, "is not a benchmark manifest") from None


def merge(parts: Sequence[str | Path], out: str | Path) -> dict[str, Any]:
    """Combine shard folders of one benchmark into ``out`` (trial files copied) and write the report.

    Raises:
        InputError: a folder is not a benchmark output, or trials are missing; ConfigError: the
            folders hold different benchmarks.
    """
    parts = [Path(p) for p in parts]
    if not parts:
        raise ConfigError("--merge needs at least one folder")
    manifests = [load_manifest(p) for p in parts]
    for p, m in zip(parts[1:], manifests[1:]):
        if m != manifests[0]:
            raise ConfigError(f"{p} holds a different benchmark than {parts[0]} (dataset, sequences, trials or "
                              "settings differ)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    own = out / MANIFEST
    if own.is_file() and load_manifest(out) != manifests[0]:
        raise ConfigError(f"{out} holds results of a different benchmark; choose another --out")
    _write_json({"benchmark": manifests[0]}, own)
    for part in parts:
        if part.resolve() == out.resolve() or not (part / "trials").is_dir():
            continue
        for src in sorted((part / "trials").rglob("*")):
            if src.is_file() and not src.name.startswith("."):
                dst = out / src.relative_to(part)
                dst.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(dst) as tmp:
                    shutil.copyfile(src, tmp)
    return write_report(out)


__all__ = [
    "Benchmark",
    "FixedModel",
    "SequenceSummary",
    "SourceFactory",
    "build_report",
    "make_benchmark",
    "median_with_failures",
    "merge",
    "parse_shard",
    "report_csv",
    "report_markdown",
    "run_benchmark",
    "run_trial",
    "settings_config",
    "shard_items",
    "summarise",
    "track_ground_truth_flow",
    "track_spec",
    "write_report",
]
