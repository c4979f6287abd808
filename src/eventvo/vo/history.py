"""The pose of every input grid: what the tracker knows about each, resolved at the end.

Every grid the tracker is given gets exactly one record:

* **absolute**: a frame whose optimised pose is final (it left the window, or tracking ended);
* **relative**: a frame removed by the keyframe test, kept relative to the frames around it at
  the time of removal (see below);
* **interpolated**: a grid that never became a frame (skipped for lack of events, invalid, or
  dropped by the motion probe before initialisation): its pose is interpolated in time between
  the resolved grids around it (linear position, SLERP rotation), or held at the ends.

Removed frames. DEVO stores ``dP = T_k T_{k-1}^-1`` and composes it onto the final pose of the
previous frame (``neighbours=False`` here). That freezes the scale the window had at removal
time, and the window's scale still moves afterwards (until it holds more than the optimisation
window, only the first frame fixes the gauge), so removed frames end up off the keyframes'
path. By default the removed camera is instead stored relative to the interpolation of its two
neighbours at their removal-time poses, ``D = I(C_{k-1}, C_{k+1}, a)^-1 C_k`` (camera-to-world,
``a`` its time fraction), and placed at ``I(C'_{k-1}, C'_{k+1}, a) D'`` between the neighbours'
final poses, with D's translation scaled by the change of the neighbours' distance (bounded by
:data:`MAX_RESCALE`). Both
neighbours were frames when ``k`` left, so they are resolved before it when the records are
processed in reverse order of removal.

Storage is O(grids): the poses in one growing array (:class:`~eventvo.memory.RowBuffer`), a few
integers per record; nothing else grows with the sequence length.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from ..geometry.lie import se3_inverse
from ..memory import RowBuffer
from ..trajectory import Trajectory
from ..rigid import invert_matrix, matrix_to_pose, pose_to_matrix, slerp


#: Bound on the rescaling of a removed frame's offset: a larger change of its neighbours' distance
#: is not a drift of the window's scale but neighbours that nearly coincided at removal time.
MAX_RESCALE = 4.0


class _Removed(NamedTuple):
    """A removed frame and its neighbours' grids, with the rows of their world-to-camera poses at
    removal time (the offsets are computed when the trajectory is resolved, not in the tracking
    loop)."""

    pose: int
    left: int
    left_pose: int
    right: int
    right_pose: int


class PoseHistory:
    """Per-grid pose records and their resolution into a camera-to-world trajectory.

    Args:
        neighbours: keep removed frames relative to both neighbours (default) or, as DEVO, to
            the previous frame only (see the module docstring).
    """

    def __init__(self, neighbours: bool = True) -> None:
        self.neighbours = neighbours
        self.t: list[int] = []
        self._poses = RowBuffer(7)
        self._absolute: dict[int, int] = {}  # grid -> row of its pose
        self._removed: dict[int, _Removed] = {}

    def __len__(self) -> int:
        return len(self.t)

    @property
    def num_absolute(self) -> int:
        return len(self._absolute)

    @property
    def num_removed(self) -> int:
        return len(self._removed)

    def add_grid(self, t_us: int) -> int:
        """Register a new grid (interpolated until told otherwise); returns its index."""
        if self.t and t_us <= self.t[-1]:
            raise ValueError(f"grid timestamps must increase: {t_us} µs after {self.t[-1]} µs")
        self.t.append(int(t_us))
        return len(self.t) - 1

    def retime(self, grid: int, t_us: int) -> None:
        """Give the newest grid the time its pose stands for (a front-end whose image sums
        earlier grids shows an earlier time than the grid's stamp): after the previous grid's, at
        most its own."""
        if grid != len(self.t) - 1:
            raise ValueError(f"only the newest grid ({len(self.t) - 1}) can be retimed, not {grid}")
        earliest = self.t[grid - 1] + 1 if grid else t_us
        self.t[grid] = min(max(int(t_us), earliest), self.t[grid])

    def set_absolute(self, grid: int, pose: torch.Tensor | np.ndarray) -> None:
        """Final world-to-camera pose (7,) of a frame."""
        self._absolute[grid] = self._poses.append(_np(pose))

    def set_removed(self, grid: int, pose: torch.Tensor | np.ndarray, left: int, left_pose: torch.Tensor | np.ndarray,
                    right: int, right_pose: torch.Tensor | np.ndarray) -> None:
        """A frame removed by the keyframe test, with its neighbours' grids and current poses
        (world-to-camera (7,) each)."""
        if not left < grid < right:
            raise ValueError(f"neighbours {left}, {right} must bracket grid {grid}")
        rows = self._poses.append(np.stack([_np(pose), _np(left_pose), _np(right_pose)]))
        self._removed[grid] = _Removed(rows, left, rows + 1, right, rows + 2)

    def camera_to_world(self, live: dict[int, torch.Tensor | np.ndarray] | None = None) -> np.ndarray | None:
        """(N, 4, 4) camera-to-world transforms of all N grids, or None if no grid has a pose.

        Args:
            live: current world-to-camera poses (7,) of the frames still in the tracker's window.
        """
        poses = self._poses.array()
        known = {g: _c2w(poses[r]) for g, r in self._absolute.items()}
        if live:
            known.update({g: _c2w(p) for g, p in live.items()})
        if not known:
            return None
        for g in reversed(list(self._removed)):
            rec = self._removed[g]
            if rec.left not in known or (self.neighbours and rec.right not in known):
                continue
            c, cl = _c2w(poses[rec.pose]), _c2w(poses[rec.left_pose])
            if not self.neighbours:
                known[g] = known[rec.left] @ invert_matrix(cl) @ c
                continue
            cr = _c2w(poses[rec.right_pose])
            alpha = (self.t[g] - self.t[rec.left]) / (self.t[rec.right] - self.t[rec.left])
            delta = invert_matrix(_interpolate(cl, cr, alpha)) @ c
            span = float(np.linalg.norm(cr[:3, 3] - cl[:3, 3]))
            final_l, final_r = known[rec.left], known[rec.right]
            if span > 0:
                ratio = float(np.linalg.norm(final_r[:3, 3] - final_l[:3, 3])) / span
                delta[:3, 3] *= min(max(ratio, 1 / MAX_RESCALE), MAX_RESCALE)
            known[g] = _interpolate(final_l, final_r, alpha) @ delta
        t = np.asarray(self.t, np.int64)
        have = np.zeros(len(t), bool)
        out = np.zeros((len(t), 4, 4))
        for g, m in known.items():
            out[g], have[g] = m, True
        if not have.all():
            resolved = Trajectory(t[have], matrix_to_pose(out[have]))
            out[~have] = pose_to_matrix(resolved.interpolate(t[~have]))
        return out

    def trajectory(self, live: dict[int, torch.Tensor | np.ndarray] | None = None) -> Trajectory | None:
        """:class:`~eventvo.trajectory.Trajectory` with one camera-to-world pose per grid (None:
        no pose known)."""
        c2w = self.camera_to_world(live)
        if c2w is None:
            return None
        return Trajectory(np.asarray(self.t, np.int64), matrix_to_pose(c2w))


def _np(pose: torch.Tensor | np.ndarray) -> np.ndarray:
    """A (7,) float64 numpy copy."""
    if isinstance(pose, torch.Tensor):
        return pose.detach().cpu().double().numpy().reshape(7)
    return np.array(pose, np.float64).reshape(7)


def _c2w(pose: torch.Tensor | np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world of a world-to-camera pose (7,)."""
    return pose_to_matrix(se3_inverse(torch.from_numpy(_np(pose))).numpy())


def _interpolate(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    """Camera-to-world transform a fraction ``alpha`` from ``a`` to ``b`` (linear, SLERP)."""
    pa, pb = matrix_to_pose(a), matrix_to_pose(b)
    q = slerp(pa[None, 3:], pb[None, 3:], np.array([alpha]))[0]
    return pose_to_matrix(np.concatenate([(1 - alpha) * pa[:3] + alpha * pb[:3], q]))


__all__ = ["PoseHistory"]
