"""Resolution of the per-grid pose records, against direct matrix computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo.rigid import invert_matrix, matrix_to_pose, pose_to_matrix
from eventvo.vo import PoseHistory


def random_c2w(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4, 4) camera-to-world transforms along a smooth, curving path."""
    t = np.linspace(0, 1, n)
    pos = np.stack([np.sin(2 * t + rng.uniform()), np.cos(3 * t), t ** 2], axis=1) * rng.uniform(0.5, 2)
    angles = np.stack([0.3 * np.sin(4 * t), 0.2 * t, rng.uniform(-1, 1) * t], axis=1)
    out = np.zeros((n, 4, 4))
    for i, (p, a) in enumerate(zip(pos, angles)):
        out[i] = pose_to_matrix(np.concatenate([p, _quat(a)]))
    return out


def _quat(rotvec: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(rotvec)
    axis = rotvec / angle if angle > 0 else np.zeros(3)
    return np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])


def w2c(c2w: np.ndarray) -> np.ndarray:
    return matrix_to_pose(invert_matrix(c2w))


def similarity(s: float, rotvec, t) -> np.ndarray:
    m = pose_to_matrix(np.concatenate([t, _quat(np.asarray(rotvec, float))]))
    m[:3, :3] *= s
    return m


def apply(sim: np.ndarray, c2w: np.ndarray) -> np.ndarray:
    """A camera moved with the world by a similarity (rotation and position, no scaled axes)."""
    out = sim @ c2w
    s = np.cbrt(np.linalg.det(sim[:3, :3]))
    out[..., :3, :3] /= s
    return out


def remove_some(history: PoseHistory, poses: np.ndarray, order: list[int], n: int) -> list[int]:
    """Remove frames in ``order`` (window indices of the remaining frames) as the tracker does:
    each against its current neighbours. Returns the grids that stay keyframes."""
    frames = list(range(n))
    for k in order:
        k = 1 + k % (len(frames) - 2)
        g, left, right = frames[k], frames[k - 1], frames[k + 1]
        history.set_removed(g, w2c(poses[g]), left, w2c(poses[left]), right, w2c(poses[right]))
        frames.pop(k)
    return frames


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.lists(st.integers(0, 50), min_size=1, max_size=9), st.floats(0.3, 3.0))
def test_removed_frames_follow_a_similarity_of_their_neighbours(seed, order, scale):
    """If the keyframes end up moved by a similarity (the window's gauge drifted), removed frames
    resolve to the same similarity of their removal-time poses."""
    rng = np.random.default_rng(seed)
    n = 12
    poses = random_c2w(rng, n)
    h = PoseHistory()
    for k in range(n):
        h.add_grid(1000 * k + int(rng.integers(0, 500)))
    keep = remove_some(h, poses, order, n)
    sim = similarity(scale, rng.normal(size=3) * 0.5, rng.normal(size=3))
    for g in keep:
        h.set_absolute(g, w2c(apply(sim, poses[g])))
    np.testing.assert_allclose(h.camera_to_world(), apply(sim, poses), atol=1e-9)


def test_devo_rule_composes_onto_the_previous_frame():
    rng = np.random.default_rng(0)
    poses = random_c2w(rng, 4)
    h = PoseHistory(neighbours=False)
    for k in range(4):
        h.add_grid(k)
    h.set_removed(2, w2c(poses[2]), 1, w2c(poses[1]), 3, w2c(poses[3]))
    h.set_removed(1, w2c(poses[1]), 0, w2c(poses[0]), 3, w2c(poses[3]))
    final = [pose_to_matrix(w2c(p)) for p in apply(similarity(2.0, [0, 0.3, 0], [1, 0, 0]), poses)]
    h.set_absolute(0, matrix_to_pose(final[0]))
    h.set_absolute(3, matrix_to_pose(final[3]))
    t = [pose_to_matrix(w2c(p)) for p in poses]  # world-to-camera matrices T
    t1 = (t[1] @ np.linalg.inv(t[0])) @ final[0]  # DEVO: dP * T_ref
    t2 = (t[2] @ np.linalg.inv(t[1])) @ t1
    got = h.camera_to_world()
    np.testing.assert_allclose(got[1], np.linalg.inv(t1), atol=1e-9)
    np.testing.assert_allclose(got[2], np.linalg.inv(t2), atol=1e-9)


def test_grids_without_a_frame_are_interpolated_or_held():
    h = PoseHistory()
    for t in (0, 10, 20, 30, 40, 50):
        h.add_grid(t)
    a = pose_to_matrix(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    b = pose_to_matrix(np.array([2, 0, 0, 0, 0, np.sin(0.25), np.cos(0.25)]))
    h.set_absolute(1, w2c(a))
    h.set_absolute(3, w2c(b))
    out = h.camera_to_world()
    np.testing.assert_allclose(out[0], a, atol=1e-12)  # held before the first
    np.testing.assert_allclose(out[4], b, atol=1e-12)  # and after the last
    np.testing.assert_allclose(out[5], b, atol=1e-12)
    mid = matrix_to_pose(out[2])
    np.testing.assert_allclose(mid[:3], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(mid[3:], [0, 0, np.sin(0.125), np.cos(0.125)], atol=1e-12)


def test_live_frames_and_nothing_known():
    h = PoseHistory()
    assert h.trajectory() is None
    h.add_grid(5)
    assert h.trajectory() is None
    traj = h.trajectory({0: np.array([1.0, 2, 3, 0, 0, 0, 1])})
    np.testing.assert_allclose(traj.poses[0], [-1, -2, -3, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="increase"):
        h.add_grid(5)
    with pytest.raises(ValueError, match="bracket"):
        h.set_removed(0, traj.poses[0], 0, traj.poses[0], 0, traj.poses[0])


def test_retime_moves_the_newest_grid_back_but_never_past_the_previous_one():
    h = PoseHistory()
    h.add_grid(100)
    h.retime(0, 40)  # the first grid may go anywhere earlier
    h.add_grid(200)
    h.retime(1, 30)  # before the previous grid: just after it
    h.add_grid(300)
    h.retime(2, 350)  # never later than the grid's own stamp
    assert h.t == [40, 41, 300]
    with pytest.raises(ValueError, match="newest"):
        h.retime(1, 45)
