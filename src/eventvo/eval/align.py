"""Least-squares alignment of an estimated trajectory onto the ground truth (Umeyama 1991).

Monocular VO recovers a trajectory up to a similarity: Sim(3) alignment (rotation, translation
and one global scale) is the default; SE(3) fixes the scale to 1, ``none`` compares raw poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..trajectory import Trajectory
from ..transforms import matrix_to_quat, quat_to_matrix

#: Alignment modes accepted everywhere (config, CLI).
ALIGN_MODES = ("sim3", "se3", "none")


class DegenerateAlignmentError(ValueError):
    """The positions do not determine an alignment (fewer than 3 points, coincident, or, for
    :func:`umeyama`, all on one line)."""


def _umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """(R, t, s, collinear) of :func:`umeyama`; collinear points give one of the optimal rotations.

    With the positions on one line (rank-1 covariance) every rotation that maps the estimate's line
    onto the ground truth's is optimal, and all of them give the same aligned positions: the SVD's
    choice is kept and ``collinear`` is True. Only coincident points (or N < 3) raise.
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"expected two (N, 3) arrays, got {src.shape} and {dst.shape}")
    n = len(src)
    if n < 3:
        raise DegenerateAlignmentError(f"need at least 3 matched positions to align, got {n}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / n
    u, d, vt = np.linalg.svd(cov)
    if not d[0] > 0:
        raise DegenerateAlignmentError("matched positions are coincident (no motion); nothing to align")
    collinear = bool(d[1] <= 1e-12 * d[0])
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    r = u @ sign @ vt
    if with_scale:
        var_s = float((xs**2).sum() / n)
        s = float(np.trace(np.diag(d) @ sign) / var_s)
    else:
        s = 1.0
    t = mu_d - s * r @ mu_s
    return r, t, s, collinear


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Similarity ``dst ≈ s R src + t`` minimising the summed squared residuals.

    Args:
        src: (N, 3) points to move (estimate positions).
        dst: (N, 3) target points (ground-truth positions).
        with_scale: estimate ``s``; otherwise ``s = 1`` (rigid alignment).

    Returns:
        R (3, 3) rotation (det +1), t (3,), s (float).

    Raises:
        DegenerateAlignmentError: N < 3, or the points span less than a plane (the rotation about
            their line is then undetermined; :meth:`Alignment.fit` accepts that case).
    """
    r, t, s, collinear = _umeyama(src, dst, with_scale)
    if collinear:
        raise DegenerateAlignmentError("matched positions are collinear; the rotation about their line is undetermined")
    return r, t, s


def orientation_alignment(r_est: np.ndarray, r_gt: np.ndarray) -> np.ndarray:
    """(3, 3) constant rotation ``R0`` minimising ``sum_i |R_gt,i - R0 R_est,i|_F^2``.

    Args:
        r_est, r_gt: (N, 3, 3) camera-to-world rotations of matched poses.

    The minimiser is the rotation nearest (SVD projection onto SO(3)) to ``sum_i R_gt,i R_est,i^T``;
    it aligns the orientations alone, so their error does not depend on the positions' alignment.
    """
    m = np.einsum("nij,nkj->ik", np.asarray(r_gt, np.float64), np.asarray(r_est, np.float64))
    u, _, vt = np.linalg.svd(m)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    return u @ sign @ vt


@dataclass(frozen=True)
class Alignment:
    """A similarity applied to an estimate: ``p -> s R p + t``, ``R_wc -> R R_wc``.

    Attributes:
        mode: ``sim3``, ``se3`` or ``none``.
        R: (3, 3) rotation.
        t: (3,) translation, ground-truth units.
        s: scale (1 unless ``mode == "sim3"``).
        collinear: the positions lie on one line, so ``R`` is one of the rotations that differ by a
            turn about it (the aligned positions are the same for all; the orientations are not).
    """

    mode: str
    R: np.ndarray
    t: np.ndarray
    s: float
    collinear: bool = False

    @classmethod
    def identity(cls) -> "Alignment":
        return cls("none", np.eye(3), np.zeros(3), 1.0)

    @classmethod
    def fit(cls, est_positions: np.ndarray, gt_positions: np.ndarray, mode: str = "sim3") -> "Alignment":
        """Alignment of (N, 3) estimate positions onto (N, 3) ground-truth positions."""
        if mode not in ALIGN_MODES:
            raise ValueError(f"unknown alignment {mode!r}; use one of {', '.join(ALIGN_MODES)}")
        if mode == "none":
            return cls.identity()
        r, t, s, collinear = _umeyama(est_positions, gt_positions, with_scale=mode == "sim3")
        return cls(mode, r, t, s, collinear)

    def matrix(self) -> np.ndarray:
        """(4, 4) similarity matrix ``[[s R, t], [0, 1]]``."""
        m = np.eye(4)
        m[:3, :3] = self.s * self.R
        m[:3, 3] = self.t
        return m

    def apply_positions(self, p: np.ndarray) -> np.ndarray:
        """(N, 3) -> (N, 3) aligned positions."""
        return self.s * np.asarray(p, np.float64) @ self.R.T + self.t

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """(N, 7) camera-to-world poses -> (N, 7) aligned poses (orientation rotated, not scaled)."""
        poses = np.asarray(poses, np.float64)
        rot = self.R @ quat_to_matrix(poses[:, 3:])
        return np.concatenate([self.apply_positions(poses[:, :3]), matrix_to_quat(rot)], axis=1)

    def apply(self, traj: Trajectory) -> Trajectory:
        """The aligned trajectory (same timestamps)."""
        return Trajectory(traj.t.copy(), self.apply_poses(traj.poses))
