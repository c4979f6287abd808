"""Initial pose of a new frame and the composition of stored relative poses."""

from __future__ import annotations

from torch import Tensor

from ..geometry.lie import se3_compose, se3_inverse, se3_log, se3_retr


def predict_pose(last: Tensor, before: Tensor | None, model: str, damping: float) -> Tensor:
    """Pose (7,) for a new frame from the last two (world-to-camera, (7,) each).

    ``damped_linear``: ``Exp(damping * Log(last * before^-1)) * last`` (the last relative motion
    repeated, damped; the quaternion renormalised); ``static`` or no ``before``: ``last``.
    """
    if model == "static" or before is None:
        return last.clone()
    return se3_retr(last, damping * se3_log(relative_pose(last, before)))


def relative_pose(pose: Tensor, reference: Tensor) -> Tensor:
    """``pose * reference^-1`` (..., 7): maps the reference's camera frame to ``pose``'s."""
    return se3_compose(pose, se3_inverse(reference))


__all__ = ["predict_pose", "relative_pose"]
