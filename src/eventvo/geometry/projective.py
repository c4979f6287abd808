"""Projective operations on inverse-depth patches, with analytic Jacobians.

Conventions (as in the paper's code):

* ``poses`` (B, N, 7): world-to-camera SE(3) per frame, ``tx ty tz qx qy qz qw``.
* ``patches`` (B, M, 3, P, P): per patch pixel ``(x, y, inverse depth)`` at feature resolution
  (1/4 of the sensor); the P x P pixels of a patch share one inverse depth.
* ``intrinsics`` (B, N, 4): ``fx fy cx cy`` per frame, at the same resolution as the patches.
* Edges ``ii, jj, kk`` (E,) int64: patch ``kk[e]``, extracted in source frame ``ii[e]``, is
  reprojected into target frame ``jj[e]``; the same graph is used for every batch element.

A patch pixel back-projects to the homogeneous point ``(xn, yn, 1, d)`` with
``xn = (x - cx) / fx``: inverse depth is the fourth coordinate, so rigid motion acts on it
linearly. "Depth" in the two thresholds below is the Z of that homogeneous point after the
motion, as in the paper's code: the target-frame depth divided by the source-frame depth. This
ratio is what the network was trained with, and unlike a metric depth it does not depend on the
(unobservable) scale of a monocular reconstruction. Projection divides by it clamped to at least
:data:`PROJ_MIN_DEPTH`; a point is valid in the target frame when it exceeds :data:`MIN_DEPTH`.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch import Tensor

from ..kernels import index_array, numba_applies
from ..kernels.geometry import flow_magnitude
from .lie import quat_to_matrix, se3_act4, se3_compose, se3_inverse

MIN_DEPTH = 0.2
"""A reprojected point is valid when its (relative) depth in the target frame is above this."""

PROJ_MIN_DEPTH = 0.1
"""Projection divides by ``max(depth, PROJ_MIN_DEPTH)``, so points behind the camera stay finite."""


def _normalise(x: Tensor, y: Tensor, intrinsics: tuple[Tensor, ...]) -> tuple[Tensor, Tensor]:
    """Pixels -> normalised image coordinates ``((x - cx) / fx, (y - cy) / fy)``."""
    fx, fy, cx, cy = intrinsics
    return (x - cx) / fx, (y - cy) / fy


def _pixel(x: Tensor, y: Tensor, z: Tensor,
           intrinsics: tuple[Tensor, ...]) -> tuple[Tensor, Tensor]:
    """Camera-frame (X, Y, Z) -> pixels, dividing by ``max(Z, PROJ_MIN_DEPTH)``."""
    fx, fy, cx, cy = intrinsics
    inv_z = 1.0 / z.clamp(min=PROJ_MIN_DEPTH)
    return fx * x * inv_z + cx, fy * y * inv_z + cy


def iproj(patches: Tensor, intrinsics: Tensor) -> Tensor:
    """Back-project patches to homogeneous points.

    Args:
        patches: (..., 3, P, P) pixel x, y (px) and inverse depth.
        intrinsics: (..., 4) fx fy cx cy, broadcastable to the patches' leading dimensions.

    Returns:
        (..., P, P, 4) points ``(xn, yn, 1, d)``.
    """
    x, y, d = patches.unbind(dim=-3)
    xn, yn = _normalise(x, y, intrinsics[..., None, None, :].unbind(dim=-1))
    return torch.stack([xn, yn, torch.ones_like(d), d], dim=-1)


def proj(points: Tensor, intrinsics: Tensor) -> Tensor:
    """Project points to pixels.

    Args:
        points: (..., 4) homogeneous (X, Y, Z, W) or (..., 3) Euclidean points (only X, Y, Z are
            used: the pixel does not depend on W).
        intrinsics: (..., 4) fx fy cx cy, broadcastable to the points' leading dimensions.

    Returns:
        (..., 2) pixel coordinates (px), dividing by ``max(Z, PROJ_MIN_DEPTH)`` (the clamp is
        on the Z given, for homogeneous points the relative depth).
    """
    u, v = _pixel(points[..., 0], points[..., 1], points[..., 2], intrinsics.unbind(dim=-1))
    return torch.stack([u, v], dim=-1)


def relative_poses(poses: Tensor, ii: Tensor, jj: Tensor) -> Tensor:
    """Relative transforms ``G_ij = T_j * T_i^-1`` (B, E, 7) mapping frame-i to frame-j points."""
    return se3_compose(poses[:, jj], se3_inverse(poses[:, ii]))


def _edge_motions(poses: Tensor, ii: Tensor, jj: Tensor) -> tuple[Tensor, Tensor]:
    """``G_ij`` (B, E, 7) of every edge and its rotation matrix (B, E, 3, 3).

    With more edges than frame pairs (a patch graph: every patch of a frame meets the same few
    frames) both are computed once per pair of the N frames and gathered per edge: the same
    values, N² instead of E quaternion products.
    """
    n = poses.shape[1]
    if ii.numel() <= n * n:
        gij = relative_poses(poses, ii, jj)
        return gij, quat_to_matrix(gij[..., 3:])
    frames = torch.arange(n, device=ii.device)
    table = relative_poses(poses, frames.repeat(n), frames.repeat_interleave(n))  # pair j * N + i
    pair = jj * n + ii
    return table[:, pair], quat_to_matrix(table[..., 3:])[:, pair]


def _row_times_adjoint(row: list[Tensor], r: list[Tensor], t: list[Tensor]) -> list[Tensor]:
    """``row @ Ad(G)`` for a Jacobian row ``(a, b)`` (6 components) and G = (R, t) given by its
    9 row-major rotation entries and 3 translation components: ``(a R, (b + a x t) R)``."""
    a0, a1, a2, b0, b1, b2 = row
    v = (b0 + a1 * t[2] - a2 * t[1], b1 + a2 * t[0] - a0 * t[2], b2 + a0 * t[1] - a1 * t[0])
    return [a0 * r[c] + a1 * r[3 + c] + a2 * r[6 + c] for c in range(3)] + [
        v[0] * r[c] + v[1] * r[3 + c] + v[2] * r[6 + c] for c in range(3)]


def _centre_jacobians(
    point: tuple[Tensor, Tensor, Tensor, Tensor], r: list[Tensor], t: list[Tensor],
    intrinsics_j: tuple[Tensor, ...],
) -> tuple[Tensor, Tensor, Tensor]:
    """Jacobians of the projection of ``G_ij X`` w.r.t. the poses and the inverse depth.

    Args:
        point: (X, Y, Z, W) of the centre pixels' homogeneous points in the target frame, (B, E)
            each (W is the source inverse depth).
        r, t: the 9 rotation entries and 3 translation components of G_ij, (B, E) each.
        intrinsics_j: (fx, fy, cx, cy) of the target frames, (B, E) each.

    Returns:
        ``(Ji, Jj, Jz)``: (B, E, 2, 6), (B, E, 2, 6), (B, E, 2, 1); zero where the point is not
        valid (relative depth <= MIN_DEPTH), so that invalid edges contribute nothing to the
        normal equations.
    """
    x, y, z, w = point
    fx, fy = intrinsics_j[0], intrinsics_j[1]
    valid = z > MIN_DEPTH
    d = torch.where(valid, 1.0 / torch.where(valid, z, torch.ones_like(z)), torch.zeros_like(z))
    d2 = d * d
    o = torch.zeros_like(d)
    # d(pixel)/d(point) (2 x 4) times d(Exp(dx) X)/d(dx) = [[W I, -hat(X)], [0, 0]] (4 x 6)
    rows = [
        [fx * w * d, o, -fx * x * w * d2, -fx * x * y * d2, fx * (d * z + x * x * d2), -fx * y * d],
        [o, fy * w * d, -fy * y * w * d2, -fy * (d * z + y * y * d2), fy * x * y * d2, fy * x * d],
    ]
    # G_ij = T_j T_i^-1 and Exp(dx_i) on T_i gives G_ij Exp(-dx_i) = Exp(-Ad_Gij dx_i) G_ij
    ji = [-c for row in rows for c in _row_times_adjoint(row, r, t)]
    shape = x.shape + (2, 6)
    jj_ = torch.stack(rows[0] + rows[1], dim=-1).reshape(shape)
    # the inverse depth W enters G_ij (xn, yn, 1, W) through the translation column
    jz = torch.stack([fx * (t[0] * d - t[2] * x * d2), fy * (t[1] * d - t[2] * y * d2)], dim=-1)
    return torch.stack(ji, dim=-1).reshape(shape), jj_, jz[..., None]


def transform(
    poses: Tensor,
    patches: Tensor,
    intrinsics: Tensor,
    ii: Tensor,
    jj: Tensor,
    kk: Tensor,
    jacobian: bool = False,
    translation_only: bool = False,
) -> tuple[Tensor, Tensor] | tuple[Tensor, Tensor, tuple[Tensor, Tensor, Tensor]]:
    """Reproject patch ``kk`` from its source frame ``ii`` into the target frame ``jj``.

    Args:
        poses: (B, N, 7) world-to-camera poses.
        patches: (B, M, 3, P, P) patches (x, y, inverse depth).
        intrinsics: (B, N, 4) fx fy cx cy.
        ii, jj, kk: (E,) source frame, target frame and patch of each edge.
        jacobian: also return the Jacobians of the centre pixel ``(P // 2, P // 2)``.
        translation_only: replace the relative rotation by the identity (for the flow
            magnitude of the keyframe test).

    Returns:
        ``coords`` (B, E, P, P, 2) target pixels (px), ``valid`` (B, E, P, P) bool (target
        depth / source depth > MIN_DEPTH) and, with ``jacobian=True``, ``(Ji, Jj, Jz)``: the
        Jacobians of the centre's coordinates w.r.t. the tangent (translation, rotation) of the
        left retraction of pose ii (B, E, 2, 6) and pose jj (B, E, 2, 6), and w.r.t. the patch's
        inverse depth (B, E, 2, 1). The Jacobians are zero where the centre is not valid.
    """
    # Component-wise arithmetic on (B, E[, P, P]) tensors: on CPU, batched 3 x 3 products and
    # stacking along a last dimension of size 3 or 4 cost several times more than the maths.
    gij, rot = _edge_motions(poses, ii, jj)
    if translation_only:
        rot = torch.eye(3, dtype=rot.dtype, device=rot.device).expand_as(rot)
    r = list(rot.flatten(-2).unbind(dim=-1))
    t = list(gij[..., :3].unbind(dim=-1))
    x, y, d = patches[:, kk].unbind(dim=2)
    xn, yn = _normalise(x, y, tuple(k[..., None, None] for k in intrinsics[:, ii].unbind(dim=-1)))
    rp = [e[..., None, None] for e in r]
    tp = [e[..., None, None] for e in t]
    moved = [rp[3 * a] * xn + rp[3 * a + 1] * yn + rp[3 * a + 2] + tp[a] * d for a in range(3)]
    intr_j = intrinsics[:, jj].unbind(dim=-1)
    u, v = _pixel(*moved, tuple(k[..., None, None] for k in intr_j))
    coords = torch.stack([u, v], dim=-1)
    valid = moved[2] > MIN_DEPTH
    if not jacobian:
        return coords, valid
    c = patches.shape[-1] // 2
    centre = (moved[0][..., c, c], moved[1][..., c, c], moved[2][..., c, c], d[..., c, c])
    return coords, valid, _centre_jacobians(centre, r, t, intr_j)


def _kernel_inputs(poses: Tensor, patches: Tensor, intrinsics: Tensor, ii: Tensor, jj: Tensor,
                   kk: Tensor) -> Iterator[tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]]:
    """Per batch element, the (poses, patches, intrinsics) numpy arrays and the (ii, jj, kk) int64
    arrays that :mod:`eventvo.kernels.geometry` takes."""
    edges = tuple(index_array(t) for t in (ii, jj, kk))
    arrays = [np.ascontiguousarray(t.numpy()) for t in (poses, patches, intrinsics)]
    for x in range(poses.shape[0]):
        yield tuple(a[x] for a in arrays), edges


def flow_mag(
    poses: Tensor,
    patches: Tensor,
    intrinsics: Tensor,
    ii: Tensor,
    jj: Tensor,
    kk: Tensor,
    beta: float = 0.5,
) -> Tensor:
    """Optical-flow magnitude of edges, as used by the keyframe test.

    ``beta * |full flow| + (1 - beta) * |translation-only flow|`` per patch pixel, averaged over
    the P x P pixels; the flow is measured from the patch's own pixels (its reprojection into its
    own frame).

    Returns:
        (B, E) flow magnitudes (px).
    """
    if numba_applies(poses, patches, intrinsics, dtypes=(torch.float32, torch.float64)):
        # the keyframe test's measure, once per frame: one kernel call for both reprojections
        out = np.empty((poses.shape[0], ii.numel()), dtype=poses.numpy().dtype)
        for x, (state, edges) in enumerate(_kernel_inputs(poses, patches, intrinsics, ii, jj, kk)):
            flow_magnitude(*state, *edges, float(beta), PROJ_MIN_DEPTH, out[x])
        return torch.from_numpy(out)
    # the reprojection into the patch's own frame is the patch's own pixels
    coords0 = patches[:, kk, :2].permute(0, 1, 3, 4, 2)
    coords1, _ = transform(poses, patches, intrinsics, ii, jj, kk)
    coords2, _ = transform(poses, patches, intrinsics, ii, jj, kk, translation_only=True)
    full = (coords1 - coords0).norm(dim=-1)
    tonly = (coords2 - coords0).norm(dim=-1)
    return (beta * full + (1.0 - beta) * tonly).mean(dim=(-2, -1))


def point_cloud(poses: Tensor, patches: Tensor, intrinsics: Tensor, ix: Tensor) -> Tensor:
    """World coordinates of patch pixels (for export and visualisation).

    Args:
        poses: (B, N, 7) world-to-camera poses.
        patches: (B, M, 3, P, P) patches.
        intrinsics: (B, N, 4) fx fy cx cy.
        ix: (M,) source frame of each patch.

    Returns:
        (B, M, P, P, 3) Euclidean world points (inverse depths must be > 0).
    """
    points = iproj(patches, intrinsics[:, ix])
    world = se3_act4(se3_inverse(poses[:, ix])[:, :, None, None, :], points)
    return world[..., :3] / world[..., 3:]
