import numpy as np
import pytest

from eventvo import InputError, Trajectory, read_tum, write_tum
from eventvo.rigid import (
    invert_matrix,
    matrix_to_pose,
    matrix_to_quat,
    pose_to_matrix,
    quat_normalize,
    quat_to_matrix,
    slerp,
)


def random_quats(n, seed=0):
    return quat_normalize(np.random.default_rng(seed).normal(size=(n, 4)))


def test_quat_matrix_round_trip_and_orthonormal():
    q = random_quats(500)
    r = quat_to_matrix(q)
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1)
    assert np.allclose(matrix_to_quat(r), q, atol=1e-10)
    # 180-degree rotations exercise the non-trace branches
    for axis in np.eye(3):
        qq = np.r_[axis, 0.0]
        assert np.allclose(np.abs(matrix_to_quat(quat_to_matrix(qq))), np.abs(qq), atol=1e-12)


def test_pose_matrix_inverse():
    poses = np.concatenate([np.random.default_rng(1).normal(size=(20, 3)), random_quats(20, 2)], 1)
    m = pose_to_matrix(poses)
    assert np.allclose(invert_matrix(m) @ m, np.eye(4), atol=1e-12)
    assert np.allclose(matrix_to_pose(m), poses, atol=1e-10)


def test_slerp_midpoint_of_rotation_about_z():
    q0 = np.array([[0, 0, 0, 1.0]])
    q1 = np.array([[0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]])  # 90 deg about z
    mid = slerp(q0, q1, np.array([0.5]))
    assert np.allclose(mid, [[0, 0, np.sin(np.pi / 8), np.cos(np.pi / 8)]])


def test_interpolate_linear_and_clamped():
    poses = np.array([[0, 0, 0, 0, 0, 0, 1.0], [2, 0, 0, 0, 0, 0, 1.0]])
    tr = Trajectory.from_arrays(np.array([0, 1_000_000]), poses)
    out = tr.interpolate(np.array([-5, 250_000, 2_000_000]))
    assert np.allclose(out[:, 0], [0, 0.5, 2])
    assert tr.path_length() == pytest.approx(2.0)


def test_during_spans_the_samples_that_interpolate_the_span():
    t = np.arange(10) * 100_000
    tr = Trajectory.from_arrays(t, np.tile([0, 0, 0, 0, 0, 0, 1.0], (10, 1)))
    # brute force: the samples inside [a, b], plus the last one at or before a and the first one
    # at or after b
    for a, b in [(250_000, 420_000), (200_000, 400_000), (0, 900_000), (-50, 2_000_000), (310_000, 320_000)]:
        inside = np.flatnonzero((t >= a) & (t <= b))
        before, after = np.flatnonzero(t <= a), np.flatnonzero(t >= b)
        want = sorted(set(inside) | set(before[-1:]) | set(after[:1]))
        np.testing.assert_array_equal(tr.during(a, b).t, t[want])
    assert tr.during(5_000_000, 6_000_000) is tr  # nothing left: the whole trajectory


def test_tum_round_trip(tmp_path):
    t = np.arange(10) * 33_333 + 1_500_000_000_000_000 // 1000
    poses = np.concatenate([np.random.default_rng(3).normal(size=(10, 3)), random_quats(10)], 1)
    tr = Trajectory.from_arrays(t, poses)
    write_tum(tr, tmp_path / "a.txt")
    back = read_tum(tmp_path / "a.txt")
    assert np.array_equal(back.t, tr.t)
    assert np.allclose(back.poses, tr.poses, atol=1e-8)
    assert not list(tmp_path.glob("*.part*"))


def test_tum_bad_input(tmp_path):
    f = tmp_path / "gt.txt"
    f.write_text("# header\n0.0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0\n")
    with pytest.raises(InputError, match=r"gt.txt: line 3: expected 8 columns"):
        read_tum(f)
    f.write_text("")
    with pytest.raises(InputError, match="empty"):
        read_tum(f)
    with pytest.raises(InputError, match="cannot read"):
        read_tum(tmp_path / "missing.txt")


def test_tum_with_id_column(tmp_path):
    f = tmp_path / "groundtruth.txt"
    f.write_text("# id timestamp tx ty tz qx qy qz qw\n1 0.5 1 2 3 0 0 0 1\n2 0.6 1 2 4 0 0 0 1\n")
    tr = read_tum(f)
    assert list(tr.t) == [500_000, 600_000]


def test_tum_binary_file(tmp_path):
    f = tmp_path / "gt.txt"
    f.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(InputError, match="gt.txt: not a text file"):
        read_tum(f)
