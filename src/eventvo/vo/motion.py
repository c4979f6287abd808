"""Initial pose of a new frame and the composition of stored relative poses."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..geometry import kernels
from ..geometry.lie import se3_compose, se3_inverse, se3_log, se3_retr, small_angle_sq
from ..kernels import numba_applies


def predict_pose(last: Tensor, before: Tensor | None, model: str, damping: float) -> Tensor:
    """Pose (7,) for a new frame from the last two (world-to-camera, (7,) each).

    ``damped_linear``: ``Exp(damping * Log(last * before^-1)) * last`` (the last relative motion
    repeated, damped; the quaternion renormalised); ``static`` or no ``before``: ``last``.
    """
    if model == "static" or before is None:
        return last.clone()
    if numba_applies(last, before, dtypes=(torch.float32, torch.float64)):
        # once per frame on two poses: some forty torch ops of overhead against two small kernels
        small = small_angle_sq(last.dtype)
        xi = np.empty((1, 6), dtype=last.numpy().dtype)
        kernels.se3_log_relative(last.numpy(), before.numpy(), small, xi[0])
        pose = last.numpy().copy()[None]
        kernels.se3_retract(pose, damping * xi, small)
        return torch.from_numpy(pose[0])
    return se3_retr(last, damping * se3_log(relative_pose(last, before)))


def relative_pose(pose: Tensor, reference: Tensor) -> Tensor:
    """``pose * reference^-1`` (..., 7): maps the reference's camera frame to ``pose``'s."""
    return se3_compose(pose, se3_inverse(reference))


__all__ = ["predict_pose", "relative_pose"]
