"""Timestamped 6-DoF trajectories and their TUM text format.

A :class:`Trajectory` is what the tracker outputs, what ground truth is read into, and what the
metrics compare. Poses are camera-to-world, (tx, ty, tz, qx, qy, qz, qw), timestamps in µs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .fileio import atomic_path, read_text
from .rigid import pose_to_matrix, quat_normalize, slerp


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Poses over time.

    Attributes:
        t: (N,) int64 timestamps, µs, strictly increasing.
        poses: (N, 7) float64 camera-to-world poses (tx, ty, tz [m or arbitrary scale], qx, qy, qz, qw).
    """

    t: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        if self.t.ndim != 1 or self.poses.shape != (len(self.t), 7):
            raise ValueError(f"expected t (N,) and poses (N, 7), got {self.t.shape} and {self.poses.shape}")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera centres in the world frame."""
        return self.poses[:, :3]

    @property
    def quaternions(self) -> np.ndarray:
        """(N, 4) camera-to-world rotations (x, y, z, w)."""
        return self.poses[:, 3:]

    def matrices(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world transforms."""
        return pose_to_matrix(self.poses)

    def path_length(self) -> float:
        """Sum of distances between consecutive positions (same unit as the positions)."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())

    def interpolate(self, t_us: np.ndarray) -> np.ndarray:
        """(M, 7) poses at ``t_us`` (M,), linear in position and SLERP in rotation.

        Times outside [t[0], t[-1]] are clamped to the ends; callers that must not extrapolate
        check coverage first.
        """
        t_us = np.asarray(t_us, np.int64)
        if len(self) == 1:
            return np.repeat(self.poses, len(t_us), axis=0)
        i = np.clip(np.searchsorted(self.t, t_us, side="right") - 1, 0, len(self) - 2)
        t0, t1 = self.t[i], self.t[i + 1]
        a = np.clip((t_us - t0) / np.maximum(t1 - t0, 1), 0.0, 1.0)
        pos = self.positions[i] * (1 - a)[:, None] + self.positions[i + 1] * a[:, None]
        q = slerp(self.quaternions[i], self.quaternions[i + 1], a)
        return np.concatenate([pos, q], axis=1)

    def during(self, t_start_us: int, t_end_us: int) -> "Trajectory":
        """The samples from the last at or before ``t_start`` to the first at or after ``t_end``
        (µs), so that poses over the whole span interpolate (a recording cut from a longer
        sequence is judged on its part); the whole trajectory when fewer than two would remain."""
        i = max(int(np.searchsorted(self.t, t_start_us, "right")) - 1, 0)
        j = min(int(np.searchsorted(self.t, t_end_us, "left")) + 1, len(self))
        return Trajectory(self.t[i:j], self.poses[i:j]) if j - i >= 2 else self

    @classmethod
    def from_arrays(cls, t_us: np.ndarray, poses: np.ndarray, source: str | None = None) -> "Trajectory":
        """Validated construction: sorts by time, drops exact duplicate stamps, normalises quaternions."""
        t_us = np.asarray(t_us, np.int64)
        poses = np.asarray(poses, np.float64)
        if poses.ndim != 2 or poses.shape[1] != 7 or len(poses) != len(t_us):
            raise InputError(source, f"expected N x 7 poses for {len(t_us)} timestamps, got {poses.shape}")
        if not np.isfinite(poses).all():
            raise InputError(source, "trajectory contains NaN or infinite values")
        order = np.argsort(t_us, kind="stable")
        t_us, poses = t_us[order], poses[order]
        keep = np.concatenate([[True], np.diff(t_us) > 0])
        poses = poses[keep].copy()
        poses[:, 3:] = quat_normalize(poses[:, 3:])
        return cls(t_us[keep], poses)


def read_tum(path: str | Path, time_unit: str = "auto") -> Trajectory:
    """Read a TUM-format file ``t tx ty tz qx qy qz qw`` (``#`` comments, spaces or commas).

    Also accepts the 9-column layout with a leading id (UZH-FPV ``groundtruth.txt`` as some tools
    write it). ``time_unit``: ``s``, ``us``, or ``auto`` (µs when the stamps exceed 1e11, else s).
    """
    path = Path(path)
    lines = read_text(path, "trajectory").splitlines()
    rows = []
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#") or line[0].isalpha():
            continue
        parts = line.replace(",", " ").split()
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise InputError(path, f"line {n}: not a number in {line[:60]!r}") from None
        if len(vals) == 9:
            vals = vals[1:]
        if len(vals) != 8:
            raise InputError(path, f"line {n}: expected 8 columns (t tx ty tz qx qy qz qw), got {len(vals)}")
        rows.append(vals)
    if not rows:
        raise InputError(path, "no poses found (empty trajectory file)")
    a = np.asarray(rows)
    if time_unit == "auto":
        time_unit = "us" if np.abs(a[:, 0]).max() > 1e11 else "s"
    t = np.round(a[:, 0] * (1.0 if time_unit == "us" else 1e6)).astype(np.int64)
    return Trajectory.from_arrays(t, a[:, 1:], source=str(path))


def write_tum(traj: Trajectory, path: str | Path) -> None:
    """Write ``t tx ty tz qx qy qz qw`` with t in seconds (µs precision), atomically."""
    data = np.concatenate([traj.t[:, None] / 1e6, traj.poses], axis=1)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, fmt=["%.6f"] + ["%.9f"] * 7, header="timestamp tx ty tz qx qy qz qw")
