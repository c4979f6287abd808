import json

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core import trajectory as evo_trajectory

from eventvo.eval import EvalConfig, associate, evaluate, format_metrics
from eventvo.eval.metrics import pairs_by_distance, rotation_angle
from eventvo.trajectory import Trajectory
from eventvo.transforms import matrix_to_quat, quat_normalize, quat_to_matrix


def random_walk(n, seed, dt_us=50_000, t0=1_600_000_000_000_000):
    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(size=(n, 3)) * 0.05, axis=0)
    q = quat_normalize(np.cumsum(rng.normal(size=(n, 4)) * 0.05, axis=0) + [0, 0, 0, 1])
    return Trajectory.from_arrays(t0 + np.arange(n) * dt_us, np.c_[pos, q])


def noisy_estimate(gt, seed, scale=0.5):
    """A monocular-looking estimate: scaled, rotated, shifted and noisy."""
    rng = np.random.default_rng(seed)
    r = quat_to_matrix(quat_normalize(rng.normal(size=4)))
    pos = scale * gt.positions @ r.T + [3.0, -1.0, 2.0] + rng.normal(size=(len(gt), 3)) * 0.01
    rot = r @ quat_to_matrix(gt.quaternions)
    q = quat_normalize(matrix_to_quat(rot) + rng.normal(size=(len(gt), 4)) * 0.01)
    return Trajectory.from_arrays(gt.t, np.c_[pos, q])


def to_evo(traj):
    return evo_trajectory.PoseTrajectory3D(
        traj.positions.copy(), traj.quaternions[:, [3, 0, 1, 2]].copy(), traj.t / 1e6
    )


def evo_stat(metric, ref, est):
    metric.process_data((ref, est))
    return metric.get_statistic(evo_metrics.StatisticsType.rmse), len(metric.error)


@pytest.mark.parametrize("align", ["sim3", "se3"])
def test_ate_rot_and_rpe_match_evo(align):
    gt = random_walk(400, seed=1)
    est = noisy_estimate(gt, seed=2, scale=0.5 if align == "sim3" else 1.0)
    cfg = EvalConfig(align=align, rpe_deltas_m=(0.5, 1.0), rpe_deltas_frames=(1, 7))
    m = evaluate(est, gt, cfg).metrics

    ref, e = to_evo(gt), to_evo(est)
    e.align(ref, correct_scale=align == "sim3")
    ate, _ = evo_stat(evo_metrics.APE(evo_metrics.PoseRelation.translation_part), ref, e)
    rot, _ = evo_stat(evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg), ref, e)
    assert m.ate_rmse_m == pytest.approx(ate, rel=1e-9)
    assert m.rot_rmse_deg == pytest.approx(rot, rel=1e-7)
    for key, delta, unit in [("1f", 1, evo_metrics.Unit.frames), ("7f", 7, evo_metrics.Unit.frames),
                             ("0.5m", 0.5, evo_metrics.Unit.meters), ("1m", 1.0, evo_metrics.Unit.meters)]:
        for rel, ours in [(evo_metrics.PoseRelation.translation_part, m.rpe[key].trans_rmse_m),
                          (evo_metrics.PoseRelation.rotation_angle_deg, m.rpe[key].rot_rmse_deg)]:
            rpe = evo_metrics.RPE(rel, delta, unit, 0.1, all_pairs=True, pairs_from_reference=True)
            value, n = evo_stat(rpe, ref, e)
            assert ours == pytest.approx(value, rel=1e-7), (key, rel)
            assert m.rpe[key].n_pairs == n


def test_sim3_removes_scale_rotation_and_offset_exactly():
    gt = random_walk(100, seed=3)
    rng = np.random.default_rng(4)
    r = quat_to_matrix(quat_normalize(rng.normal(size=4)))
    est = Trajectory.from_arrays(gt.t, np.c_[0.2 * gt.positions @ r.T + 7.0, matrix_to_quat(r @ quat_to_matrix(gt.quaternions))])
    m = evaluate(est, gt).metrics
    assert m.ate_rmse_m < 1e-9 and m.rot_rmse_deg < 1e-6
    assert m.scale == pytest.approx(5.0)
    assert not m.failed
    m_none = evaluate(est, gt, EvalConfig(align="none")).metrics
    assert m_none.ate_rmse_m > 1.0 and m_none.scale == 1.0


def test_association_interpolates_inside_span_and_skips_gaps():
    t = np.array([0, 100_000, 200_000, 1_200_000, 1_300_000], np.int64)  # a 1 s drop-out after 0.2 s
    pos = np.c_[t / 1e6, np.zeros(5), np.zeros(5)]
    gt = Trajectory.from_arrays(t, np.c_[pos, np.tile([0, 0, 0, 1.0], (5, 1))])
    est_t = np.array([-50_000, 50_000, 150_000, 600_000, 1_200_000, 1_250_000, 1_400_000])
    est = Trajectory.from_arrays(est_t, np.c_[np.zeros((7, 3)), np.tile([0, 0, 0, 1.0], (7, 1))])
    a = associate(est, gt, max_gap_s=0.2)
    # outside the span (-0.05 s, 1.4 s) and inside the drop-out (0.6 s) are dropped;
    # 1.2 s sits exactly on a ground-truth sample and is kept although the gap before it is 1 s.
    assert a.t.tolist() == [50_000, 150_000, 1_200_000, 1_250_000]
    assert a.est_index.tolist() == [1, 2, 4, 5]
    assert np.allclose(a.gt_poses[:, 0], [0.05, 0.15, 1.2, 1.25])
    assert len(associate(est, gt, max_gap_s=1.5)) == 5


def test_mpe_and_ate_on_a_hand_computed_case():
    # Straight 10 m line, estimate offset by a constant 0.1 m sideways: no alignment.
    t = np.arange(11, dtype=np.int64) * 100_000
    gt_pos = np.c_[np.arange(11.0), np.zeros(11), np.zeros(11)]
    q = np.tile([0, 0, 0, 1.0], (11, 1))
    gt = Trajectory.from_arrays(t, np.c_[gt_pos, q])
    est = Trajectory.from_arrays(t, np.c_[gt_pos + [0, 0.1, 0], q])
    m = evaluate(est, gt, EvalConfig(align="none", rpe_deltas_m=(2.0,))).metrics
    assert m.ate_rmse_m == pytest.approx(0.1)
    assert m.gt_path_length_m == pytest.approx(10.0)
    assert m.mpe_pct_per_m == pytest.approx(0.1 / 10.0 * 100)  # 1 %/m
    assert m.rot_rmse_deg == pytest.approx(0.0, abs=1e-9)
    assert m.rpe["2m"].n_pairs == 9 and m.rpe["2m"].trans_rmse_m == pytest.approx(0.0, abs=1e-12)
    assert m.ate_path_pct == pytest.approx(1.0)
    # The positions 0..10 m lie around their centroid at 5 m: RMS distance sqrt(mean((k - 5)^2)) = sqrt(10).
    assert m.identity_ate_m == pytest.approx(np.sqrt(10.0))
    assert m.identity_path_pct == pytest.approx(100 * np.sqrt(10.0) / 10.0)
    d = m.to_dict()
    assert (d["ate_path_pct"], d["identity_path_pct"]) == (m.ate_path_pct, m.identity_path_pct)


def test_identity_baseline_equals_the_ate_of_a_barely_moving_estimate():
    # A constant trajectory cannot be aligned; one that jitters by 1e-9 m can, and Sim(3)
    # shrinks it onto the centroid (keeping only what the jitter happens to share with the
    # ground truth): its ATE is at most the baseline's and close to it.
    gt = random_walk(40, seed=3)
    q = np.tile([0, 0, 0, 1.0], (40, 1))
    wiggle = np.random.default_rng(0).normal(size=(40, 3)) * 1e-9
    still = evaluate(Trajectory.from_arrays(gt.t, np.c_[wiggle, q]), gt).metrics
    assert still.identity_ate_m is not None
    assert 0.95 * still.identity_ate_m < still.ate_rmse_m <= still.identity_ate_m
    stuck = evaluate(Trajectory.from_arrays(gt.t, np.c_[np.zeros((40, 3)), q]), gt).metrics
    assert stuck.failed and stuck.identity_ate_m == pytest.approx(still.identity_ate_m)
    assert stuck.gt_path_length_m == pytest.approx(still.gt_path_length_m)


def test_coverage_counts_holes_and_ignores_ground_truth_dropouts():
    gt_t = np.r_[np.arange(0, 1_000_001, 10_000), np.arange(3_000_000, 4_000_001, 10_000)]  # 1 s, gap 2 s, 1 s
    q = np.tile([0, 0, 0, 1.0], (len(gt_t), 1))
    gt = Trajectory.from_arrays(gt_t, np.c_[gt_t[:, None] / 1e6 * [1, 0, 0], q])
    # tracked 0 .. 0.5 s, a 2.5 s hole, then 3.0 .. 3.5 s: covers 1.0 s of the 2.0 s verifiable time
    est_t = np.r_[np.arange(0, 500_001, 50_000), np.arange(3_000_000, 3_500_001, 50_000)]
    est = Trajectory.from_arrays(est_t, np.c_[est_t[:, None] / 1e6 * [1, 0.01, 0.02], np.tile([0, 0, 0, 1.0], (len(est_t), 1))])
    m = evaluate(est, gt, EvalConfig(align="none")).metrics
    assert m.coverage == pytest.approx(0.5)
    assert m.failed and any("coverage" in r for r in m.failure_reasons)


def test_failure_rule_lost_ate_bound_and_too_few_matches():
    gt = random_walk(200, seed=5)
    est = noisy_estimate(gt, seed=6)
    ok = evaluate(est, gt).metrics
    assert not ok.failed and ok.failure_reasons == ()
    lost = evaluate(est, gt, lost=True).metrics
    assert lost.failed and lost.lost and "lost" in lost.failure_reasons[0]
    tight = evaluate(est, gt, EvalConfig(max_ate_m=ok.ate_rmse_m / 2)).metrics
    assert tight.failed and any("exceeds the bound" in r for r in tight.failure_reasons)
    relative = evaluate(est, gt, EvalConfig(max_ate_path_fraction=ok.ate_rmse_m / ok.gt_path_length_m / 2)).metrics
    assert relative.failed and any("ground-truth path" in r for r in relative.failure_reasons)
    two = Trajectory(gt.t[:2].copy(), est.poses[:2].copy())
    few = evaluate(two, gt).metrics
    assert few.failed and few.ate_rmse_m is None and few.scale is None
    assert any("only 2" in r for r in few.failure_reasons)
    apart = Trajectory(gt.t[-1:] + 10**9, est.poses[:1].copy())
    none = evaluate(apart, gt).metrics
    assert none.n_matched == 0 and none.failed and none.coverage == 0.0


def test_to_dict_is_json_with_required_keys_and_nulls():
    gt = random_walk(120, seed=7)
    d = evaluate(noisy_estimate(gt, seed=8), gt).metrics.to_dict()
    for key in ("ate_rmse_m", "rot_rmse_deg", "mpe_pct_per_m", "rpe", "coverage", "n_matched", "scale", "failed"):
        assert key in d
    assert json.loads(json.dumps(d)) == d
    failed = evaluate(Trajectory(gt.t[:1].copy(), gt.poses[:1].copy()), gt).metrics.to_dict()
    assert failed["ate_rmse_m"] is None and failed["failed"] is True
    json.dumps(failed)


def test_format_metrics_mentions_the_verdict():
    gt = random_walk(120, seed=9)
    text = format_metrics(evaluate(noisy_estimate(gt, seed=10), gt).metrics)
    assert "ATE" in text and "RPE 1m" in text and text.splitlines()[-1].endswith("ok")
    failed = format_metrics(evaluate(noisy_estimate(gt, seed=10), gt, lost=True).metrics)
    assert "FAILED" in failed


def test_rotation_angle_matches_quaternion_angle_over_the_whole_range():
    rng = np.random.default_rng(11)
    angles = np.r_[0.0, 1e-8, rng.uniform(0, np.pi, 200), np.pi - 1e-9, np.pi]
    axes = rng.normal(size=(len(angles), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    q = np.c_[axes * np.sin(angles / 2)[:, None], np.cos(angles / 2)]
    assert np.allclose(rotation_angle(quat_to_matrix(q)), angles, atol=1e-7)


def test_pairs_by_distance_keeps_the_first_of_equal_distances():
    # stationary at 1 m for three samples: the pair from 0 with delta 1 m is the first of them
    pos = np.c_[[0.0, 0.5, 1.0, 1.0, 1.0, 2.0], np.zeros(6), np.zeros(6)]
    i, j = pairs_by_distance(pos, 1.0, 0.1)
    pairs = dict(zip(i.tolist(), j.tolist()))
    assert pairs[0] == 2
    assert 1 not in pairs  # 1.5 m along the path: no sample within 0.1 m of it
    brute = {}
    dist = np.r_[0, np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))]
    for a in range(len(pos) - 1):
        cand = dist[a + 1:] - dist[a]
        k = int(np.argmin(np.abs(cand - 1.0)))
        if abs(cand[k] - 1.0) <= 0.1:
            brute[a] = k + a + 1
    assert pairs == brute


def test_eval_config_rejects_bad_values():
    with pytest.raises(ValueError):
        EvalConfig(align="sim2")
    with pytest.raises(ValueError):
        EvalConfig(max_gap_s=0)
    with pytest.raises(ValueError):
        EvalConfig(rpe_deltas_frames=(0,))
    with pytest.raises(ValueError):
        EvalConfig(min_coverage=1.5)


def test_eval_config_loads_from_yaml(tmp_path):
    from eventvo.config import load_yaml
    from eventvo.errors import ConfigError

    path = tmp_path / "eval.yaml"
    path.write_text("align: se3\nrpe_deltas_m: [0.5, 2.0]\nmax_ate_path_fraction: null\n")
    cfg = load_yaml(EvalConfig, path)
    assert cfg.align == "se3" and cfg.rpe_deltas_m == (0.5, 2.0) and cfg.max_ate_path_fraction is None
    path.write_text("align: sim2\n")
    with pytest.raises(ConfigError, match="align"):
        load_yaml(EvalConfig, path)


def slider(n=60, seed=0):
    """Ground truth of a linear slider: positions on one line, a fixed orientation."""
    rng = np.random.default_rng(seed)
    u = quat_to_matrix(quat_normalize(rng.normal(size=4)))[:, 0]
    pos = np.outer(np.linspace(0.0, 0.4, n), u) + [0.1, 0.2, 0.3]
    q = np.tile(quat_normalize(rng.normal(size=4)), (n, 1))
    return Trajectory.from_arrays(1_000_000 + np.arange(n) * 20_000, np.c_[pos, q])


@pytest.mark.parametrize("align", ["sim3", "se3"])
def test_slider_ground_truth_gives_a_finite_ate_and_says_the_rotation_is_undetermined(align):
    gt = slider()
    est = noisy_estimate(gt, seed=3, scale=1.0 if align == "se3" else 0.5)
    m = evaluate(est, gt, EvalConfig(align=align, min_coverage=0.0)).metrics
    assert m.rotation_undetermined and m.rot_rmse_deg is None and not m.failed
    # Independent closed form for a ground truth on a line with unit direction u: the optimal
    # rotation maps the estimate direction v ∝ sum_i a_i xs_i onto u (a_i = u·xd_i), then
    # s = sum a_i (v·xs_i) / sum |xs_i|^2 and the residual is |s xs_i|^2 - 2 s a_i (v·xs_i) + a_i^2.
    xs = est.positions - est.positions.mean(0)
    xd = gt.positions - gt.positions.mean(0)
    u = xd[-1] - xd[0]
    u /= np.linalg.norm(u)
    a = xd @ u
    v = (a[:, None] * xs).sum(0)
    v /= np.linalg.norm(v)
    b = xs @ v
    s = (a * b).sum() / (xs**2).sum() if align == "sim3" else 1.0
    ate = np.sqrt(np.mean(s**2 * (xs**2).sum(1) - 2 * s * a * b + a**2))
    assert m.ate_rmse_m == pytest.approx(ate, rel=1e-6)
    assert m.rot_rmse_orient_deg < 2.0  # the estimate's orientations carry 0.01 quaternion noise
    text = format_metrics(m)
    assert "undetermined" in text and "R_orient" in text


def test_perfect_slider_estimate():
    gt = slider()
    est = Trajectory.from_arrays(gt.t, np.c_[0.3 * gt.positions, gt.quaternions])
    m = evaluate(est, gt).metrics
    assert m.ate_rmse_m < 1e-9 and m.rot_rmse_orient_deg < 1e-6 and m.rotation_undetermined


def test_orientation_aligned_rotation_error_on_a_rotation_dominant_path():
    """A path of a few mm: the positions' alignment picks a wrong rotation, but the orientations are
    one constant rotation away from the truth, which the orientation alignment recovers."""
    rng = np.random.default_rng(5)
    n = 80
    gt = random_walk(n, seed=4)
    gt = Trajectory.from_arrays(gt.t, np.c_[gt.positions * 0.02, gt.quaternions])
    r0 = quat_to_matrix(quat_normalize(rng.normal(size=4)))
    q_est = matrix_to_quat(r0 @ quat_to_matrix(gt.quaternions))
    pos_est = gt.positions + rng.normal(size=(n, 3)) * 0.01  # position noise as large as the path
    m = evaluate(Trajectory.from_arrays(gt.t, np.c_[pos_est, q_est]), gt, EvalConfig(min_coverage=0.0)).metrics
    assert m.rot_rmse_orient_deg == pytest.approx(0.0, abs=1e-6)
    assert m.rot_rmse_deg > 5.0 and not m.rotation_undetermined
