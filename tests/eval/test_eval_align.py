import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo.eval import Alignment, DegenerateAlignmentError, umeyama
from eventvo.trajectory import Trajectory
from eventvo.transforms import quat_normalize, quat_to_matrix


def random_rotation(rng):
    return quat_to_matrix(quat_normalize(rng.normal(size=4)))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.05, 20.0), n=st.integers(3, 60))
def test_umeyama_recovers_a_known_similarity(seed, scale, n):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n, 3)) * rng.uniform(0.1, 10)
    r, t = random_rotation(rng), rng.normal(size=3) * 5
    dst = scale * src @ r.T + t
    r_hat, t_hat, s_hat = umeyama(src, dst, with_scale=True)
    assert np.allclose(r_hat, r, atol=1e-8)
    assert np.isclose(s_hat, scale, rtol=1e-8)
    assert np.allclose(t_hat, t, atol=1e-6 * max(1.0, np.abs(dst).max()))
    assert np.isclose(np.linalg.det(r_hat), 1.0)


def test_se3_keeps_unit_scale_and_recovers_rigid_motion():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(50, 3))
    r, t = random_rotation(rng), np.array([1.0, -2.0, 0.5])
    r_hat, t_hat, s = umeyama(src, src @ r.T + t, with_scale=False)
    assert s == 1.0
    assert np.allclose(r_hat, r) and np.allclose(t_hat, t)


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(40, 3))
    dst = src * np.array([1.0, 1.0, -1.0])  # a mirror image: best proper rotation, not the mirror
    r, _, _ = umeyama(src, dst, with_scale=True)
    assert np.isclose(np.linalg.det(r), 1.0)


def test_umeyama_is_least_squares_against_perturbations():
    rng = np.random.default_rng(5)
    src = rng.normal(size=(100, 3))
    dst = 2.0 * src @ random_rotation(rng).T + rng.normal(size=3) + 0.05 * rng.normal(size=(100, 3))
    r, t, s = umeyama(src, dst)
    best = np.sum((s * src @ r.T + t - dst) ** 2)
    for _ in range(20):  # no small perturbation of the solution does better
        dr = quat_to_matrix(quat_normalize(np.r_[rng.normal(size=3) * 1e-3, 1.0]))
        cost = np.sum(((s * 1.001) * src @ (dr @ r).T + t + 1e-3 - dst) ** 2)
        assert cost > best


@pytest.mark.parametrize("points", [np.zeros((2, 3)), np.outer(np.arange(10.0), [1.0, 2.0, 3.0])])
def test_degenerate_inputs_raise(points):
    with pytest.raises(DegenerateAlignmentError):
        umeyama(points, points + 1.0)


def test_alignment_apply_moves_positions_and_rotates_orientations():
    rng = np.random.default_rng(6)
    r = random_rotation(rng)
    al = Alignment("sim3", r, np.array([1.0, 2.0, 3.0]), 2.0)
    q = quat_normalize(rng.normal(size=(5, 4)))
    traj = Trajectory(np.arange(5, dtype=np.int64), np.c_[rng.normal(size=(5, 3)), q])
    out = al.apply(traj)
    assert np.allclose(out.positions, 2.0 * traj.positions @ r.T + [1, 2, 3])
    assert np.allclose(quat_to_matrix(out.quaternions), r @ quat_to_matrix(q))
    m = al.matrix()
    homog = np.c_[traj.positions, np.ones(5)] @ m.T
    assert np.allclose(homog[:, :3], out.positions)


def test_fit_none_is_identity_and_unknown_mode_rejected():
    p = np.random.default_rng(7).normal(size=(10, 3))
    al = Alignment.fit(p, p + 5, "none")
    assert al.s == 1.0 and np.allclose(al.R, np.eye(3)) and np.allclose(al.t, 0)
    with pytest.raises(ValueError, match="unknown alignment"):
        Alignment.fit(p, p, "sim2")


def test_orientation_alignment_recovers_a_constant_rotation():
    from eventvo.eval import orientation_alignment

    rng = np.random.default_rng(8)
    r0 = random_rotation(rng)
    r_gt = np.stack([random_rotation(rng) for _ in range(10)])
    np.testing.assert_allclose(orientation_alignment(r0.T @ r_gt, r_gt), r0, atol=1e-12)


def test_alignment_fit_accepts_collinear_positions():
    rng = np.random.default_rng(9)
    line = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
    r = random_rotation(rng)
    al = Alignment.fit(line, 2.0 * line @ r.T + 1.0, "sim3")
    assert al.collinear
    np.testing.assert_allclose(al.apply_positions(line), 2.0 * line @ r.T + 1.0, atol=1e-9)
    with pytest.raises(DegenerateAlignmentError, match="coincident"):
        Alignment.fit(np.zeros((5, 3)), np.ones((5, 3)), "sim3")
