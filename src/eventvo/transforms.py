"""Rigid-body helpers in numpy (float64) for I/O, ground truth and evaluation.

The differentiable, batched Lie groups used by the network and bundle adjustment live in
:mod:`eventvo.geometry` (torch); this module is the small numpy toolbox that the data layers
(readers, simulator, metrics) share. Quaternions are (qx, qy, qz, qw), Hamilton convention;
a 7-vector pose is (tx, ty, tz, qx, qy, qz, qw).
"""

from __future__ import annotations

import numpy as np


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions with qw >= 0."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def rotation_entries(x, y, z, w):
    """The nine entries of the rotation matrix of the unit quaternion (x, y, z, w), row by row.

    Plain arithmetic, so that one formula serves numpy arrays (:func:`quat_to_matrix`), torch
    tensors (:func:`eventvo.geometry.lie.quat_to_matrix`) and scalars inside numba kernels
    (:func:`eventvo.geometry.kernels.quat_matrix`, which jits it).
    """
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) -> (..., 3, 3) rotation matrices (normalised first)."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    r = np.stack(rotation_entries(*np.moveaxis(q, -1, 0)), axis=-1)
    return r.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w), qw >= 0.

    Uses the largest-diagonal branch per matrix, which is stable for every rotation.
    """
    r = np.asarray(r, np.float64)
    batch = r.shape[:-2]
    m = r.reshape(-1, 3, 3)
    q = np.empty((len(m), 4))
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1)
    case = np.argmax(diag, axis=1)
    for k in range(4):
        s = case == k
        if not s.any():
            continue
        a = m[s]
        if k == 3:
            w = np.sqrt(1.0 + tr[s]) * 2
            q[s] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / w, (a[:, 0, 2] - a[:, 2, 0]) / w,
                             (a[:, 1, 0] - a[:, 0, 1]) / w, w / 4], axis=1)
        else:
            i, j, l = k, (k + 1) % 3, (k + 2) % 3
            d = np.sqrt(1.0 + a[:, i, i] - a[:, j, j] - a[:, l, l]) * 2
            qq = np.empty((len(a), 4))
            qq[:, i] = d / 4
            qq[:, j] = (a[:, j, i] + a[:, i, j]) / d
            qq[:, l] = (a[:, l, i] + a[:, i, l]) / d
            qq[:, 3] = (a[:, l, j] - a[:, j, l]) / d
            q[s] = qq
    return quat_normalize(q).reshape(batch + (4,))


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """(..., 7) poses (t, q) -> (..., 4, 4) homogeneous matrices."""
    pose = np.asarray(pose, np.float64)
    m = np.zeros(pose.shape[:-1] + (4, 4))
    m[..., :3, :3] = quat_to_matrix(pose[..., 3:])
    m[..., :3, 3] = pose[..., :3]
    m[..., 3, 3] = 1.0
    return m


def matrix_to_pose(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) homogeneous matrices -> (..., 7) poses (t, q)."""
    m = np.asarray(m, np.float64)
    return np.concatenate([m[..., :3, 3], matrix_to_quat(m[..., :3, :3])], axis=-1)


def invert_matrix(m: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4, 4) rigid transforms without a general matrix inverse."""
    m = np.asarray(m, np.float64)
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ m[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Spherical interpolation between (N, 4) quaternions with (N,) fractions in [0, 1]."""
    q0 = quat_normalize(q0)
    q1 = quat_normalize(q1)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1 - a, np.sin((1 - a) * theta) / safe)
    w1 = np.where(small, a, np.sin(a * theta) / safe)
    return quat_normalize(w0[:, None] * q0 + w1[:, None] * q1)
