"""numba kernels of the SE(3) and projective operations, for CPU arrays without gradient.

The tracker calls these operations a few times per voxel grid on a handful of poses and a few
thousand patch pixels, where the torch versions' per-op overhead (dozens of small ops each) is
the whole cost. Every kernel computes what its torch counterpart in :mod:`eventvo.geometry.lie`
or :mod:`eventvo.geometry.projective` computes, with the same formulas, thresholds and series,
and is tested against it. Poses are world-to-camera ``(tx, ty, tz, qx, qy, qz, qw)``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..transforms import rotation_entries


@numba.njit(cache=True, nogil=True, inline="always")
def cross3(ax, ay, az, bx, by, bz):  # pragma: no cover - compiled
    """The cross product (a x b) of two 3-vectors given by their components, as a tuple."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


_rotation_entries = numba.njit(cache=True, nogil=True, inline="always")(rotation_entries)


@numba.njit(cache=True, nogil=True, inline="always")
def quat_matrix(q, r):  # pragma: no cover - compiled
    """Rotation matrix r (3, 3) of the unit quaternion q (x, y, z, w), as
    :func:`eventvo.geometry.lie.quat_to_matrix` (the same formula, :func:`eventvo.transforms.rotation_entries`)."""
    e = _rotation_entries(q[0], q[1], q[2], q[3])
    r[0, 0], r[0, 1], r[0, 2] = e[0], e[1], e[2]
    r[1, 0], r[1, 1], r[1, 2] = e[3], e[4], e[5]
    r[2, 0], r[2, 1], r[2, 2] = e[6], e[7], e[8]


@numba.njit(cache=True, nogil=True)
def pair_motions(poses, pi, pj, rot, trans):  # pragma: no cover - compiled
    """rot (P, 3, 3), trans (P, 3) of ``G_ij = T_j T_i^-1`` for world-to-camera poses (N, 7)
    and frame pairs pi, pj (P,), as :func:`eventvo.geometry.projective.relative_poses`."""
    ri = np.empty((3, 3), dtype=rot.dtype)
    rj = np.empty((3, 3), dtype=rot.dtype)
    for p in range(pi.shape[0]):
        quat_matrix(poses[pi[p], 3:], ri)
        quat_matrix(poses[pj[p], 3:], rj)
        ti, tj = poses[pi[p], :3], poses[pj[p], :3]
        for a in range(3):
            for b in range(3):
                rot[p, a, b] = rj[a, 0] * ri[b, 0] + rj[a, 1] * ri[b, 1] + rj[a, 2] * ri[b, 2]
        for a in range(3):
            trans[p, a] = tj[a] - (rot[p, a, 0] * ti[0] + rot[p, a, 1] * ti[1] + rot[p, a, 2] * ti[2])


@numba.njit(cache=True, nogil=True)
def se3_retract(poses, dx, small_angle_sq):  # pragma: no cover - compiled
    """``poses[f] = Exp(dx[f]) * poses[f]`` in place, quaternion renormalised, for (n, 7) poses
    and (n, 6) increments (tau, phi), as :func:`eventvo.geometry.lie.se3_retr` computes it (the
    same series below ``small_angle_sq``, :func:`eventvo.geometry.lie.small_angle_sq`)."""
    for f in range(poses.shape[0]):
        tau, phi = dx[f, :3], dx[f, 3:]
        theta_sq = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
        if theta_sq < small_angle_sq:
            t4 = theta_sq * theta_sq
            ca = 0.5 - theta_sq / 24.0 + t4 / 720.0
            cb = 1.0 / 6.0 - theta_sq / 120.0 + t4 / 5040.0
            imag = 0.5 - theta_sq / 48.0 + t4 / 3840.0
            real = 1.0 - theta_sq / 8.0 + t4 / 384.0
        else:
            theta = math.sqrt(theta_sq)
            half_sin = math.sin(0.5 * theta)
            ca = 2.0 * half_sin * half_sin / theta_sq
            cb = (theta - math.sin(theta)) / (theta_sq * theta)
            imag = half_sin / theta
            real = math.cos(0.5 * theta)
        pt = cross3(phi[0], phi[1], phi[2], tau[0], tau[1], tau[2])
        ppt = cross3(phi[0], phi[1], phi[2], pt[0], pt[1], pt[2])
        ta = (tau[0] + ca * pt[0] + cb * ppt[0], tau[1] + ca * pt[1] + cb * ppt[1],
              tau[2] + ca * pt[2] + cb * ppt[2])
        ax, ay, az, aw = imag * phi[0], imag * phi[1], imag * phi[2], real
        tx, ty, tz = poses[f, 0], poses[f, 1], poses[f, 2]
        bx, by, bz, bw = poses[f, 3], poses[f, 4], poses[f, 5], poses[f, 6]
        # R(qa) tb + ta with R(q) p = p + w uv + qv x uv, uv = 2 qv x p
        uv = cross3(ax, ay, az, tx, ty, tz)
        uv = (2.0 * uv[0], 2.0 * uv[1], 2.0 * uv[2])
        quv = cross3(ax, ay, az, uv[0], uv[1], uv[2])
        poses[f, 0] = tx + aw * uv[0] + quv[0] + ta[0]
        poses[f, 1] = ty + aw * uv[1] + quv[1] + ta[1]
        poses[f, 2] = tz + aw * uv[2] + quv[2] + ta[2]
        # qa * qb, then renormalised
        cr = cross3(ax, ay, az, bx, by, bz)
        qx = aw * bx + bw * ax + cr[0]
        qy = aw * by + bw * ay + cr[1]
        qz = aw * bz + bw * az + cr[2]
        qw = aw * bw - (ax * bx + ay * by + az * bz)
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        poses[f, 3], poses[f, 4], poses[f, 5], poses[f, 6] = qx / norm, qy / norm, qz / norm, qw / norm


@numba.njit(cache=True, nogil=True)
def se3_log_relative(a, b, small_angle_sq, out):  # pragma: no cover - compiled
    """``out = Log(a * b^-1)`` (6,) (tau, phi) for (7,) poses a, b, as
    ``se3_log(se3_compose(a, se3_inverse(b)))`` of :mod:`eventvo.geometry.lie` (rotation angle
    <= pi, the same series below ``small_angle_sq``)."""
    # q = qa * conj(qb)
    ax, ay, az, aw = a[3], a[4], a[5], a[6]
    bx, by, bz, bw = -b[3], -b[4], -b[5], b[6]
    cr = cross3(ax, ay, az, bx, by, bz)
    qx = aw * bx + bw * ax + cr[0]
    qy = aw * by + bw * ay + cr[1]
    qz = aw * bz + bw * az + cr[2]
    qw = aw * bw - (ax * bx + ay * by + az * bz)
    # t = ta - R(q) tb
    uv = cross3(qx, qy, qz, b[0], b[1], b[2])
    uv = (2.0 * uv[0], 2.0 * uv[1], 2.0 * uv[2])
    quv = cross3(qx, qy, qz, uv[0], uv[1], uv[2])
    t = (a[0] - (b[0] + qw * uv[0] + quv[0]), a[1] - (b[1] + qw * uv[1] + quv[1]),
         a[2] - (b[2] + qw * uv[2] + quv[2]))
    # so3_log
    if qw < 0:
        qx, qy, qz, qw = -qx, -qy, -qz, -qw
    n_sq = qx * qx + qy * qy + qz * qz
    if n_sq < small_angle_sq:
        x_sq = n_sq / (qw * qw)
        factor = 2.0 * (1.0 - x_sq * (1.0 / 3.0 - x_sq * (1.0 / 5.0 - x_sq / 7.0))) / qw
    else:
        n = math.sqrt(n_sq)
        factor = 2.0 * math.atan2(n, qw) / n
    px, py, pz = factor * qx, factor * qy, factor * qz
    # V^-1 = I - K/2 + c K^2
    theta_sq = px * px + py * py + pz * pz
    if theta_sq < small_angle_sq:
        c = 1.0 / 12.0 + theta_sq / 720.0 + theta_sq * theta_sq / 30240.0
    else:
        half = 0.5 * math.sqrt(theta_sq)
        c = (1.0 - half * math.cos(half) / math.sin(half)) / theta_sq
    pt = cross3(px, py, pz, t[0], t[1], t[2])
    ppt = cross3(px, py, pz, pt[0], pt[1], pt[2])
    out[0] = t[0] - 0.5 * pt[0] + c * ppt[0]
    out[1] = t[1] - 0.5 * pt[1] + c * ppt[1]
    out[2] = t[2] - 0.5 * pt[2] + c * ppt[2]
    out[3], out[4], out[5] = px, py, pz


@numba.njit(cache=True, nogil=True)
def _pair_table(poses, translation_only):  # pragma: no cover - compiled
    """rot (N * N, 3, 3), trans (N * N, 3) of G_ij for every pair, at j * N + i (the identity
    rotation with ``translation_only``): every patch of a frame meets the same few frames."""
    n = poses.shape[0]
    pi = np.empty(n * n, dtype=np.int64)
    pj = np.empty(n * n, dtype=np.int64)
    for j in range(n):
        for i in range(n):
            pi[j * n + i] = i
            pj[j * n + i] = j
    rot = np.empty((n * n, 3, 3), dtype=poses.dtype)
    trans = np.empty((n * n, 3), dtype=poses.dtype)
    pair_motions(poses, pi, pj, rot, trans)
    if translation_only:
        for p in range(n * n):
            for a in range(3):
                for b in range(3):
                    rot[p, a, b] = 1.0 if a == b else 0.0
    return rot, trans


@numba.njit(cache=True, nogil=True, inline="always")
def move_point(r, t, xn, yn, d):  # pragma: no cover - compiled
    """(X, Y, Z) of the homogeneous point (xn, yn, 1, d) moved by rotation r (3, 3) and
    translation t (3,), as :func:`eventvo.geometry.projective.transform` moves patch pixels
    (Z is the relative depth its thresholds test)."""
    x = r[0, 0] * xn + r[0, 1] * yn + r[0, 2] + t[0] * d
    y = r[1, 0] * xn + r[1, 1] * yn + r[1, 2] + t[1] * d
    z = r[2, 0] * xn + r[2, 1] * yn + r[2, 2] + t[2] * d
    return x, y, z


@numba.njit(cache=True, nogil=True, inline="always")
def pixel(x, y, z, fx, fy, cx, cy, proj_min_depth):  # pragma: no cover - compiled
    """Pixel (u, v) of (X, Y, Z), dividing by ``max(Z, proj_min_depth)`` as
    :func:`eventvo.geometry.projective.proj` does."""
    inv_z = 1.0 / max(z, proj_min_depth)
    return fx * x * inv_z + cx, fy * y * inv_z + cy


@numba.njit(cache=True, nogil=True)
def reproject(poses, patches, intrinsics, ii, jj, kk, translation_only, min_depth, proj_min_depth, coords,
              valid):  # pragma: no cover - compiled
    """:func:`eventvo.geometry.projective.transform` without Jacobians for one batch element.

    poses (N, 7), patches (M, 3, P, P), intrinsics (N, 4), ii, jj, kk (E,) int64; writes coords
    (E, P, P, 2) and valid (E, P, P) bool. ``translation_only`` replaces the relative rotation by
    the identity; ``min_depth`` and ``proj_min_depth`` are the module's thresholds
    (``MIN_DEPTH``, ``PROJ_MIN_DEPTH``), passed in because that module dispatches here.
    """
    n = poses.shape[0]
    size = patches.shape[-1]
    rot, trans = _pair_table(poses, translation_only)
    for e in range(ii.shape[0]):
        i, j, k = ii[e], jj[e], kk[e]
        r, t = rot[j * n + i], trans[j * n + i]
        for a in range(size):
            for b in range(size):
                xn = (patches[k, 0, a, b] - intrinsics[i, 2]) / intrinsics[i, 0]
                yn = (patches[k, 1, a, b] - intrinsics[i, 3]) / intrinsics[i, 1]
                x, y, z = move_point(r, t, xn, yn, patches[k, 2, a, b])
                u, v = pixel(x, y, z, intrinsics[j, 0], intrinsics[j, 1], intrinsics[j, 2], intrinsics[j, 3],
                             proj_min_depth)
                coords[e, a, b, 0] = u
                coords[e, a, b, 1] = v
                valid[e, a, b] = z > min_depth


@numba.njit(cache=True, nogil=True)
def flow_magnitude(poses, patches, intrinsics, ii, jj, kk, beta, proj_min_depth, out):  # pragma: no cover - compiled
    """:func:`eventvo.geometry.projective.flow_mag` for one batch element: out (E,) the mean
    over each patch's pixels of ``beta * |full flow| + (1 - beta) * |translation-only flow|``."""
    n = poses.shape[0]
    size = patches.shape[-1]
    rot, trans = _pair_table(poses, False)
    eye = np.eye(3, dtype=poses.dtype)
    for e in range(ii.shape[0]):
        i, j, k = ii[e], jj[e], kk[e]
        r, t = rot[j * n + i], trans[j * n + i]
        fx, fy, cx, cy = intrinsics[j, 0], intrinsics[j, 1], intrinsics[j, 2], intrinsics[j, 3]
        acc = 0.0
        for a in range(size):
            for b in range(size):
                x0, y0, d = patches[k, 0, a, b], patches[k, 1, a, b], patches[k, 2, a, b]
                xn = (x0 - intrinsics[i, 2]) / intrinsics[i, 0]
                yn = (y0 - intrinsics[i, 3]) / intrinsics[i, 1]
                x, y, z = move_point(r, t, xn, yn, d)
                u1, v1 = pixel(x, y, z, fx, fy, cx, cy, proj_min_depth)
                x, y, z = move_point(eye, t, xn, yn, d)
                u2, v2 = pixel(x, y, z, fx, fy, cx, cy, proj_min_depth)
                full = math.sqrt((u1 - x0) ** 2 + (v1 - y0) ** 2)
                tonly = math.sqrt((u2 - x0) ** 2 + (v2 - y0) ** 2)
                acc += beta * full + (1.0 - beta) * tonly
        out[e] = acc / (size * size)


__all__ = ["cross3", "flow_magnitude", "move_point", "pair_motions", "pixel", "quat_matrix", "reproject",
           "se3_log_relative", "se3_retract"]
