import numpy as np

from eventvo.eval import EvalConfig, evaluate
from eventvo.eval.paper_results import results
from eventvo.eval.plots import plot_evaluation, plot_summary
from eventvo.trajectory import Trajectory
from eventvo.rigid import quat_normalize

PNG = b"\x89PNG\r\n\x1a\n"


def walk(n, seed):
    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(size=(n, 3)) * 0.05, axis=0)
    q = quat_normalize(np.cumsum(rng.normal(size=(n, 4)) * 0.05, axis=0) + [0, 0, 0, 1])
    return Trajectory.from_arrays(np.arange(n) * 50_000, np.c_[pos, q])


def test_evaluation_plot_is_written(tmp_path):
    gt = walk(150, 0)
    est = Trajectory(gt.t.copy(), np.c_[gt.positions * 2 + 0.01, gt.quaternions])
    out = plot_evaluation(evaluate(est, gt), tmp_path / "ev.png")
    assert out.read_bytes()[:8] == PNG


def test_plot_of_a_failed_evaluation_is_written(tmp_path):
    gt = walk(50, 1)
    ev = evaluate(Trajectory(gt.t[:2].copy(), gt.poses[:2].copy()), gt, EvalConfig())
    assert ev.metrics.failed
    assert plot_evaluation(ev, tmp_path / "failed.png").read_bytes()[:8] == PNG


def test_summary_plot_with_paper_reference_and_failures(tmp_path):
    gt = walk(100, 2)
    good = evaluate(Trajectory(gt.t.copy(), gt.poses.copy()), gt).metrics
    bad = evaluate(gt, gt, lost=True).metrics
    paper = {k: (v.ate_cm if not v.failed else None) for k, v in results("mvsec", "DPVO-E2VID").items()}
    runs = {"indoor_flying1": good, "indoor_flying2": bad, "indoor_flying3": None, "indoor_flying4": good}
    out = plot_summary(runs, tmp_path / "summary.png", reference=paper, reference_label="DPVO-E2VID")
    assert out.read_bytes()[:8] == PNG
    assert plot_summary(runs, tmp_path / "plain.png").read_bytes()[:8] == PNG
