"""The benchmark runner on two tiny simulated sequences with the oracle update source."""

from __future__ import annotations

import csv
import dataclasses
import io
import json

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from eventvo.cli import main
from eventvo.config import save_yaml
from eventvo.errors import ConfigError, InputError, TrackingError
from eventvo.eval import benchmark as bm
from eventvo.eval.datasets import load_sequence
from eventvo.eval.datasets._base import TrackerSettings
from eventvo.model import DEVONet, ModelConfig, SamplingConfig, save_checkpoint
from eventvo.sim import SimConfig, read_sequence, simulate_sequence
from eventvo.sim.scene import SceneConfig
from eventvo.trajectory import read_tum
from eventvo.vo import OracleSource, VOConfig

SIMS = [SimConfig(preset="fast_handheld", duration_s=0.6, resolution=(64, 48), seed=s,
                  scene=SceneConfig(kind="room", num_photos=2, num_procedural=2)) for s in (1, 2)]
#: Windows sized for these 12-grid, 64x48 sequences (16x12 feature maps), probe off.
CONFIG = VOConfig(patches_per_frame=16, removal_window=6, optimization_window=5, patch_lifetime=4, motion_probe_px=0.0)
REPORTS = ("report.md", "report.csv", "report.json")


def oracle(spec):
    """The ground-truth update source of a simulated sequence (module level: picklable)."""
    seq = read_sequence(spec.events_path)
    return OracleSource(seq.depth_t, seq.inv_depth(np.arange(len(seq))), seq.depth_poses)


def broken(spec):
    raise TrackingError("the network diverged")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bench_root")
    for cfg in SIMS:
        simulate_sequence(cfg, folder)
    return folder


@pytest.fixture(scope="module")
def bench(root):
    return bm.make_benchmark("simulated", root, trials=2, config=CONFIG)


@pytest.fixture(scope="module")
def single(bench, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_single")
    return out, bm.run_benchmark(bench, oracle, out)


def test_run_writes_trials_reports_and_plots(single, bench):
    out, report = single
    assert [r["sequence"] for r in report["sequences"]] == list(bench.sequences) == [c.name for c in SIMS]
    for seq in bench.sequences:
        folder = out / "trials" / seq
        gt = read_tum(folder / "groundtruth.txt")
        for k in range(2):
            record = json.loads((folder / f"trial_{k}.json").read_text())
            assert record["seed"] == k and not record["failed"], record["reason"]
            assert record["wall_s"] > 0 and record["stats"]["initialized"]
            traj = read_tum(folder / f"trial_{k}.txt")
            assert len(traj) > 3 and traj.t[0] >= gt.t[0]
            # the oracle is exact: the trajectory matches the ground truth up to a similarity
            assert record["metrics"]["ate_rmse_m"] < 0.02 * record["metrics"]["gt_path_length_m"]
        assert not list(folder.glob(".*"))  # no temporary files left behind
    rows = list(csv.DictReader(io.StringIO((out / "report.csv").read_text())))
    assert [r["sequence"] for r in rows] == list(bench.sequences)
    for row, seq in zip(rows, bench.sequences):
        ates = [json.loads((out / "trials" / seq / f"trial_{k}.json").read_text())["metrics"]["ate_rmse_m"] * 100
                for k in range(2)]
        assert float(row["ate_cm"]) == pytest.approx(np.median(ates))
        assert row["failures"] == "0" and row["failed"] == "0" and row["paper_ate_cm"] == ""
        paths = [json.loads((out / "trials" / seq / f"trial_{k}.json").read_text())["metrics"]["gt_path_length_m"]
                 for k in range(2)]
        assert float(row["ate_path_pct"]) == pytest.approx(np.median([a / p for a, p in zip(ates, paths)]))
        # the exact oracle beats the estimate that never moves by far
        assert float(row["identity_path_pct"]) > 10 * float(row["ate_path_pct"])
    summary = report["summary"]
    assert summary["sequences"] == len(SIMS) and summary["failed_sequences"] == 0
    assert summary["median_ate_path_pct"] == pytest.approx(np.median([r["ate_path_pct"] for r in report["sequences"]]))
    assert summary["identity_over_ours"] > 10
    md = (out / "report.md").read_text()
    assert "median ATE" in md and "the identity pose for every grid" in md
    assert all(f"| {seq} |" in md for seq in bench.sequences) and "--" not in md.split("|---")[-1]
    assert json.loads((out / "report.json").read_text()) == report
    for seq in bench.sequences:
        assert (out / "plots" / f"{seq}.png").stat().st_size > 5000
    assert (out / "plots" / "summary.png").stat().st_size > 5000


def test_shards_merge_into_the_single_run_report(single, bench, tmp_path):
    out, _ = single
    parts = [tmp_path / "a", tmp_path / "b"]
    items = []
    for i, part in enumerate(parts):
        assert bm.run_benchmark(bench, oracle, part, shard=(i, 2)) is None
        items += [(p.parent.name, int(p.stem.split("_")[1])) for p in part.glob("trials/*/trial_*.json")]
    assert sorted(items) == sorted(bench.items)
    with pytest.raises(InputError, match="2 trial"):
        bm.merge(parts[:1], tmp_path / "partial")
    bm.merge(parts, tmp_path / "merged")
    for name in REPORTS:
        assert (tmp_path / "merged" / name).read_text() == (out / name).read_text()
    assert (tmp_path / "merged" / "plots" / "summary.png").is_file()


@pytest.mark.slow
def test_parallel_jobs_give_the_same_trials(single, root, tmp_path):
    out, _ = single
    one = bm.make_benchmark("simulated", root, [SIMS[0].name], trials=2, config=CONFIG)
    bm.run_benchmark(one, oracle, tmp_path, jobs=2)
    for k in range(2):
        name = f"trials/{SIMS[0].name}/trial_{k}.txt"
        assert (tmp_path / name).read_text() == (out / name).read_text()


def test_failed_trials_are_recorded_and_marked(root, tmp_path):
    one = bm.make_benchmark("simulated", root, [SIMS[1].name], trials=1, config=CONFIG)
    report = bm.run_benchmark(one, broken, tmp_path)
    record = json.loads((tmp_path / "trials" / SIMS[1].name / "trial_0.json").read_text())
    assert record["failed"] and "the network diverged" in record["reason"]
    row = report["sequences"][0]
    assert row["failed"] and row["ate_cm"] is None and row["failures"] == 1
    md = (tmp_path / "report.md").read_text()
    assert f"| {SIMS[1].name} | -- | -- | -- | -- |  | 1/1 |" in md and "the network diverged" in md
    assert report["summary"]["failed_sequences"] == 1 and report["summary"]["median_ate_path_pct"] is None


def test_other_benchmark_in_the_same_folder_is_refused(single, root):
    out, _ = single
    other = bm.make_benchmark("simulated", root, trials=3, config=CONFIG)
    with pytest.raises(ConfigError, match="different benchmark"):
        bm.run_benchmark(other, oracle, out)


def test_dataset_settings_apply_on_top_of_the_config(root):
    simulated = load_sequence("simulated", root, SIMS[0].name)
    mine = dataclasses.replace(CONFIG, keyframe_threshold=3.0)
    assert bm.settings_config(mine, simulated) == mine  # no prescribed threshold: the config's
    rpg_like = dataclasses.replace(simulated, settings=TrackerSettings(keyframe_threshold=5.0))
    applied = bm.settings_config(mine, rpg_like)
    assert applied.keyframe_threshold == 5.0
    assert applied.patches_per_frame == mine.patches_per_frame


def record(trial, ate_m, failed=False, rot=1.0, mpe=0.5):
    metrics = {"ate_rmse_m": ate_m, "rot_rmse_deg": rot, "mpe_pct_per_m": mpe}
    return {"sequence": "s", "trial": trial, "seed": trial, "failed": failed, "reason": "lost" if failed else "",
            "metrics": metrics, "trajectory": None}


def test_median_counts_failures_as_infinite():
    assert bm.median_with_failures([3.0, 1.0, 2.0], [False] * 3) == 2.0
    assert bm.median_with_failures([1.0, 2.0, 9.0], [False, True, False]) == 9.0
    assert bm.median_with_failures([1.0, 2.0], [False, True]) is None
    assert bm.median_with_failures([1.0, None, 3.0], [False] * 3) == 2.0
    assert bm.median_with_failures([None], [False]) is None
    s = bm.summarise("s", [record(0, 0.01), record(1, 0.05, True), record(2, 0.03), record(3, 0.02),
                           record(4, 0.5, True)])
    assert (s.failures, s.failed) == (2, False)
    assert s.ate_cm == pytest.approx(3.0)  # 1, 2, 3, inf, inf: the failed trials' own errors do not count
    assert len(s.reasons) == 2 and s.reasons[0].startswith("trial 1:")
    s = bm.summarise("s", [record(0, 0.01), record(1, 0.05, True), record(2, 0.03, True)])
    assert s.failed and s.ate_cm is None and s.rot_rmse_deg is None


def test_report_puts_the_papers_devo_beside_ours():
    manifest = {"dataset": "uzh_fpv", "sequences": ["indoor_forward_3", "mine"], "trials": 2,
                "eval_config": {"align": "sim3"}}
    records = {"indoor_forward_3": [record(0, 0.01, mpe=0.3), record(1, 0.02, mpe=0.5)],
               "mine": [record(0, 0.01, True), record(1, 0.01)]}
    report = bm.build_report(manifest, records)
    md = bm.report_markdown(report)
    assert "| indoor_forward_3 | 1.50 | 1.00 | 0.40 |  |  | 0/2 |  |  | 0.37 |" in md
    assert "| mine | -- | -- | -- | -- |  | 1/2 |  |  |  |" in md
    rows = list(csv.DictReader(io.StringIO(bm.report_csv(report))))
    assert rows[0]["paper_mpe_pct_per_m"] == "0.37" and rows[0]["paper_failed"] == "0"
    assert rows[1]["failed"] == "1" and rows[1]["ate_cm"] == "" and rows[1]["paper_failed"] == ""


def test_paper_failure_is_marked():
    manifest = {"dataset": "uzh_fpv", "sequences": ["indoor_forward_7"], "trials": 1, "eval_config": {"align": "sim3"}}
    report = bm.build_report(manifest, {"indoor_forward_7": [record(0, 0.01)]})
    report["sequences"][0]["paper"]["failed"] = True  # DEVO never fails there; DPVO does
    assert "| indoor_forward_7 | 1.00 | 1.00 | 0.50 |  |  | 0/1 | -- | -- | -- |" in bm.report_markdown(report)


@given(st.integers(1, 30), st.integers(1, 5), st.integers(1, 7))
def test_shards_partition_the_items(sequences, trials, count):
    items = [(f"s{i}", k) for i in range(sequences) for k in range(trials)]
    parts = [bm.shard_items(items, i, count) for i in range(count)]
    assert sorted(x for p in parts for x in p) == sorted(items)
    assert max(map(len, parts)) - min(map(len, parts)) <= 1


def expect_error(capsys, argv, *words):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("eventvo: error:"), err
    for w in words:
        assert w in err, err


def test_cli_bad_input_gives_one_line_errors(root, tmp_path, capsys):
    expect_error(capsys, ["benchmark", "--root", str(root)], "--dataset")
    expect_error(capsys, ["benchmark", "--dataset", "nope", "--root", str(root)], "unknown dataset")
    expect_error(capsys, ["benchmark", "--dataset", "simulated", "--root", str(tmp_path / "missing")], "missing")
    expect_error(capsys, ["benchmark", "--dataset", "simulated", "--root", str(root), "--sequences", "absent"], "absent")
    expect_error(capsys, ["benchmark", "--dataset", "simulated", "--root", str(root), "--shard", "2/2"], "--shard")
    expect_error(capsys, ["benchmark", "--dataset", "simulated", "--root", str(root), "--trials", "0"], "--trials")
    expect_error(capsys, ["benchmark", "--dataset", "simulated", "--root", str(root), "--jobs", "0"], "--jobs")
    expect_error(capsys, ["benchmark", "--merge", str(tmp_path), "--out", str(tmp_path / "m")], "benchmark.json")
    expect_error(capsys, ["benchmark", "--dataset", "simulated", "--root", str(root), "--weights",
                          str(tmp_path / "none.pt"), "--out", str(tmp_path / "o")], "none.pt")


def test_cli_runs_shards_with_a_random_network_and_merges(root, tmp_path, capsys):
    torch.manual_seed(0)
    net = DEVONet(ModelConfig(encoder_dim=8, matching_dim=16, context_dim=16, scorer_dims=(2, 2, 2), corr_radius=1,
                              sampling=SamplingConfig(patches_per_frame=16)))
    weights, config = tmp_path / "tiny.pt", tmp_path / "vo.yaml"
    save_checkpoint(weights, net, {"note": "random weights for tests"})
    save_yaml(CONFIG, config)
    common = ["benchmark", "--dataset", "simulated", "--root", str(root), "--trials", "1", "--weights", str(weights),
              "--config", str(config), "--device", "cpu"]
    for i in range(2):
        assert main(common + ["--shard", f"{i}/2", "--out", str(tmp_path / f"part{i}")]) == 0
    assert "--merge" in capsys.readouterr().out
    assert main(["benchmark", "--merge", str(tmp_path / "part0"), str(tmp_path / "part1"),
                 "--out", str(tmp_path / "all")]) == 0
    text = capsys.readouterr().out
    assert all(f"| {c.name} |" in text for c in SIMS)
    assert all((tmp_path / "all" / name).is_file() for name in REPORTS)
    manifest = json.loads((tmp_path / "all" / "benchmark.json").read_text())["benchmark"]
    assert manifest["config"]["patches_per_frame"] == 16 and manifest["trials"] == 1
