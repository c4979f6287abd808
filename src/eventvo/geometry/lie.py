"""Batched, differentiable SE(3) and Sim(3) on plain torch tensors.

Memory layout (the paper's code, lietorch):

* SE(3) element ``(..., 7)``: ``tx ty tz qx qy qz qw`` (unit quaternion, Hamilton convention).
* Sim(3) element ``(..., 8)``: ``tx ty tz qx qy qz qw s`` (scale last, ``s > 0``).
* SE(3) tangent ``(..., 6)``: ``(tau, phi)``, translation part first, then rotation.
* Sim(3) tangent ``(..., 7)``: ``(tau, phi, sigma)`` with ``s = exp(sigma)``.

The retraction is left-multiplicative, ``X <- Exp(dx) * X``. All functions broadcast over leading
dimensions, follow the dtype and device of their inputs and are differentiable with autograd;
the small-angle limits use Taylor branches whose other branch is evaluated on a safe dummy value,
so gradients at zero rotation are finite.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..transforms import rotation_entries


def small_angle_sq(dtype: torch.dtype) -> float:
    """Squared angle below which the Taylor branches are used.

    The closed forms of V and V^-1 cancel catastrophically for small angles (float32 loses all
    digits of ``theta - sin(theta)`` near 1e-3); the series, truncated after the theta^4 term,
    are exact to the dtype's resolution below these thresholds.
    """
    return 1e-4 if dtype == torch.float64 else 1e-2


def _cross(a: Tensor, b: Tensor) -> Tensor:
    """Cross product of broadcastable (..., 3) tensors."""
    # One kernel instead of a dozen elementwise ops: tracking calls this ~65 times per grid on
    # small tensors, where the per-op overhead is the cost.
    a, b = torch.broadcast_tensors(a, b)
    return torch.linalg.cross(a, b, dim=-1)


def _dot(a: Tensor, b: Tensor) -> Tensor:
    """Dot product of broadcastable (..., 3) tensors, keeping a trailing dimension of 1."""
    return (a * b).sum(dim=-1, keepdim=True)


def hat(v: Tensor) -> Tensor:
    """Skew-symmetric matrix: (..., 3) -> (..., 3, 3) with ``hat(a) @ b == a x b``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(v.shape[:-1] + (3, 3))


# ---------------------------------------------------------------------------------------------
# Quaternions and SO(3)
# ---------------------------------------------------------------------------------------------


def quat_multiply(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a * b`` of (..., 4) quaternions (x, y, z, w)."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    v = aw * bv + bw * av + _cross(av, bv)
    w = aw * bw - _dot(av, bv)
    return torch.cat([v, w], dim=-1)


def quat_conjugate(q: Tensor) -> Tensor:
    """Conjugate (the inverse of a unit quaternion), (..., 4)."""
    return torch.cat([-q[..., :3], q[..., 3:]], dim=-1)


def quat_rotate(q: Tensor, p: Tensor) -> Tensor:
    """Rotate (..., 3) points by (..., 4) unit quaternions: ``R(q) p``."""
    qv, qw = q[..., :3], q[..., 3:]
    uv = 2.0 * _cross(qv, p)
    return p + qw * uv + _cross(qv, uv)


def quat_to_matrix(q: Tensor) -> Tensor:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices."""
    r = torch.stack(rotation_entries(*q.unbind(-1)), dim=-1)
    return r.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(r: Tensor) -> Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w) with qw >= 0.

    Each matrix takes the branch of its largest of (trace, r00, r11, r22), which keeps the
    divisor away from zero; the square roots of the other branches see clamped arguments so
    that neither the value nor the gradient becomes NaN.
    """
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    tr = m00 + m11 + m22

    def root(a: Tensor) -> Tensor:
        return 2.0 * torch.sqrt(a.clamp(min=1e-12))

    sw = root(1 + tr)
    sx = root(1 + m00 - m11 - m22)
    sy = root(1 - m00 + m11 - m22)
    sz = root(1 - m00 - m11 + m22)
    cands = torch.stack(
        [
            torch.stack([(m21 - m12) / sw, (m02 - m20) / sw, (m10 - m01) / sw, sw / 4], -1),
            torch.stack([sx / 4, (m01 + m10) / sx, (m02 + m20) / sx, (m21 - m12) / sx], -1),
            torch.stack([(m01 + m10) / sy, sy / 4, (m12 + m21) / sy, (m02 - m20) / sy], -1),
            torch.stack([(m02 + m20) / sz, (m12 + m21) / sz, sz / 4, (m10 - m01) / sz], -1),
        ],
        dim=-2,
    )
    case = torch.stack([tr, m00, m11, m22], dim=-1).argmax(dim=-1)
    q = torch.take_along_dim(cands, case[..., None, None].expand(case.shape + (1, 4)), dim=-2)
    q = q.squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., 3:] < 0, -q, q)


def so3_exp(phi: Tensor) -> Tensor:
    """Exponential map of so(3): (..., 3) rotation vectors -> (..., 4) unit quaternions."""
    theta_sq = _dot(phi, phi)
    small = theta_sq < small_angle_sq(phi.dtype)
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta_sq), theta_sq))
    theta_p4 = theta_sq * theta_sq
    imag = torch.where(
        small, 0.5 - theta_sq / 48.0 + theta_p4 / 3840.0, torch.sin(0.5 * theta) / theta
    )
    real = torch.where(small, 1.0 - theta_sq / 8.0 + theta_p4 / 384.0, torch.cos(0.5 * theta))
    return torch.cat([imag * phi, real], dim=-1)


def so3_log(q: Tensor) -> Tensor:
    """Logarithm of SO(3): (..., 4) unit quaternions -> (..., 3) rotation vectors, angle <= pi."""
    q = torch.where(q[..., 3:] < 0, -q, q)
    v, w = q[..., :3], q[..., 3:]
    n_sq = _dot(v, v)
    small = n_sq < small_angle_sq(q.dtype)
    n = torch.sqrt(torch.where(small, torch.ones_like(n_sq), n_sq))
    # small branch: theta / n = 2 atan(x) / (x w) with x = n / w, expanded in x (w ~ 1 there)
    w_safe = torch.where(small, w, torch.ones_like(w))
    x_sq = n_sq / (w_safe * w_safe)
    series = 1.0 - x_sq * (1.0 / 3.0 - x_sq * (1.0 / 5.0 - x_sq / 7.0))
    factor = torch.where(small, 2.0 * series / w_safe, 2.0 * torch.atan2(n, w) / n)
    return factor * v


# ---------------------------------------------------------------------------------------------
# SE(3)
# ---------------------------------------------------------------------------------------------


def se3_identity(*shape: int, dtype: torch.dtype | None = None,
                 device: torch.device | str | None = None) -> Tensor:
    """Identity poses of shape ``shape + (7,)``."""
    x = torch.zeros(shape + (7,), dtype=dtype, device=device)
    x[..., 6] = 1.0
    return x


def se3_compose(a: Tensor, b: Tensor) -> Tensor:
    """Group product ``a * b`` of (..., 7) poses (apply ``b`` first)."""
    ta, qa = a[..., :3], a[..., 3:]
    tb, qb = b[..., :3], b[..., 3:]
    return torch.cat([quat_rotate(qa, tb) + ta, quat_multiply(qa, qb)], dim=-1)


def se3_inverse(x: Tensor) -> Tensor:
    """Inverse of (..., 7) poses."""
    qi = quat_conjugate(x[..., 3:])
    return torch.cat([-quat_rotate(qi, x[..., :3]), qi], dim=-1)


def se3_act(x: Tensor, p: Tensor) -> Tensor:
    """Apply (..., 7) poses to (..., 3) points: ``R p + t``."""
    return quat_rotate(x[..., 3:], p) + x[..., :3]


def se3_act4(x: Tensor, p: Tensor) -> Tensor:
    """Apply (..., 7) poses to (..., 4) homogeneous points (X, Y, Z, W): ``(R X + t W, W)``."""
    w = p[..., 3:]
    return torch.cat([quat_rotate(x[..., 3:], p[..., :3]) + x[..., :3] * w, w], dim=-1)


def _se3_v_coeffs(theta_sq: Tensor) -> tuple[Tensor, Tensor]:
    """Coefficients (a, b) of ``V = I + a K + b K^2`` (left Jacobian of SO(3)), K = hat(phi)."""
    small = theta_sq < small_angle_sq(theta_sq.dtype)
    safe_sq = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    theta = torch.sqrt(safe_sq)
    theta_p4 = theta_sq * theta_sq
    half_sin = torch.sin(0.5 * theta)
    # (1 - cos t) / t^2 written as 2 sin^2(t/2) / t^2: no cancellation
    a = torch.where(small, 0.5 - theta_sq / 24.0 + theta_p4 / 720.0,
                    2.0 * half_sin * half_sin / safe_sq)
    b = torch.where(small, 1.0 / 6.0 - theta_sq / 120.0 + theta_p4 / 5040.0,
                    (theta - torch.sin(theta)) / (safe_sq * theta))
    return a, b


def se3_exp(xi: Tensor) -> Tensor:
    """Exponential map: (..., 6) tangent (tau, phi) -> (..., 7) poses."""
    tau, phi = xi[..., :3], xi[..., 3:]
    a, b = _se3_v_coeffs(_dot(phi, phi))
    phi_tau = _cross(phi, tau)
    t = tau + a * phi_tau + b * _cross(phi, phi_tau)
    return torch.cat([t, so3_exp(phi)], dim=-1)


def se3_log(x: Tensor) -> Tensor:
    """Logarithm: (..., 7) poses -> (..., 6) tangent (tau, phi), rotation angle <= pi."""
    t = x[..., :3]
    phi = so3_log(x[..., 3:])
    theta_sq = _dot(phi, phi)
    small = theta_sq < small_angle_sq(theta_sq.dtype)
    safe_sq = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    half = 0.5 * torch.sqrt(safe_sq)
    # V^-1 = I - K/2 + c K^2 with c = (1 - (t/2) cot(t/2)) / t^2 (no 1 - cos(t) to cancel)
    c = torch.where(
        small,
        1.0 / 12.0 + theta_sq / 720.0 + theta_sq * theta_sq / 30240.0,
        (1.0 - half * torch.cos(half) / torch.sin(half)) / safe_sq,
    )
    phi_t = _cross(phi, t)
    tau = t - 0.5 * phi_t + c * _cross(phi, phi_t)
    return torch.cat([tau, phi], dim=-1)


def se3_adjoint(x: Tensor) -> Tensor:
    """Adjoint matrices (..., 6, 6) with ``Exp(Ad_X v) * X == X * Exp(v)``."""
    r = quat_to_matrix(x[..., 3:])
    tr = hat(x[..., :3]) @ r
    top = torch.cat([r, tr], dim=-1)
    bottom = torch.cat([torch.zeros_like(r), r], dim=-1)
    return torch.cat([top, bottom], dim=-2)


def se3_adj(x: Tensor, v: Tensor) -> Tensor:
    """``Ad_X v`` for (..., 7) poses and (..., 6) tangent vectors, without forming matrices."""
    q, t = x[..., 3:], x[..., :3]
    rw = quat_rotate(q, v[..., 3:])
    return torch.cat([quat_rotate(q, v[..., :3]) + _cross(t, rw), rw], dim=-1)


def se3_adjT(x: Tensor, a: Tensor) -> Tensor:
    """``Ad_X^T a`` for (..., 7) poses and (..., 6) co-vectors.

    Applied to the rows of a Jacobian ``J`` (..., k, 6) (pass ``x[..., None, :]``) it gives
    ``J @ Ad_X``: the chain rule through ``X * Exp(v) = Exp(Ad_X v) * X``.
    """
    qi = quat_conjugate(x[..., 3:])
    at, aw = a[..., :3], a[..., 3:]
    return torch.cat([quat_rotate(qi, at), quat_rotate(qi, aw + _cross(at, x[..., :3]))], dim=-1)


def se3_retr(x: Tensor, dx: Tensor) -> Tensor:
    """Left retraction ``Exp(dx) * x`` for (..., 7) poses and (..., 6) tangent vectors.

    The quaternion is renormalised, so that thousands of updates do not drift off the group.
    """
    y = se3_compose(se3_exp(dx), x)
    q = y[..., 3:]
    return torch.cat([y[..., :3], q / q.norm(dim=-1, keepdim=True)], dim=-1)


def se3_to_matrix(x: Tensor) -> Tensor:
    """(..., 7) poses -> (..., 4, 4) homogeneous matrices."""
    r = quat_to_matrix(x[..., 3:])
    top = torch.cat([r, x[..., :3, None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def se3_from_matrix(m: Tensor) -> Tensor:
    """(..., 4, 4) (or (..., 3, 4)) rigid transforms -> (..., 7) poses with qw >= 0."""
    return torch.cat([m[..., :3, 3], matrix_to_quat(m[..., :3, :3])], dim=-1)


# ---------------------------------------------------------------------------------------------
# Sim(3)
# ---------------------------------------------------------------------------------------------


def sim3_identity(*shape: int, dtype: torch.dtype | None = None,
                  device: torch.device | str | None = None) -> Tensor:
    """Identity similarities of shape ``shape + (8,)``."""
    x = torch.zeros(shape + (8,), dtype=dtype, device=device)
    x[..., 6] = 1.0
    x[..., 7] = 1.0
    return x


def sim3_compose(a: Tensor, b: Tensor) -> Tensor:
    """Group product ``a * b`` of (..., 8) similarities.

    ``(s_a R_a t_b + t_a, q_a q_b, s_a s_b)``.
    """
    ta, qa, sa = a[..., :3], a[..., 3:7], a[..., 7:]
    tb, qb, sb = b[..., :3], b[..., 3:7], b[..., 7:]
    return torch.cat([sa * quat_rotate(qa, tb) + ta, quat_multiply(qa, qb), sa * sb], dim=-1)


def sim3_inverse(x: Tensor) -> Tensor:
    """Inverse of (..., 8) similarities."""
    qi = quat_conjugate(x[..., 3:7])
    si = 1.0 / x[..., 7:]
    return torch.cat([-si * quat_rotate(qi, x[..., :3]), qi, si], dim=-1)


def sim3_act(x: Tensor, p: Tensor) -> Tensor:
    """Apply (..., 8) similarities to (..., 3) points: ``s R p + t``."""
    return x[..., 7:] * quat_rotate(x[..., 3:7], p) + x[..., :3]


def sim3_act4(x: Tensor, p: Tensor) -> Tensor:
    """Apply (..., 8) similarities to (..., 4) homogeneous points: ``(s R X + t W, W)``."""
    w = p[..., 3:]
    xyz = x[..., 7:] * quat_rotate(x[..., 3:7], p[..., :3]) + x[..., :3] * w
    return torch.cat([xyz, w], dim=-1)


def _sim3_w(phi: Tensor, sigma: Tensor) -> Tensor:
    """``W = int_0^1 exp(u (sigma I + hat(phi))) du``, (..., 3, 3), the map tau -> t of Exp.

    It is the upper-right block of the exponential of [[sigma I + hat(phi), I], [0, 0]]; the
    matrix exponential handles every limit (sigma -> 0, phi -> 0, both) without branches.
    """
    a = sigma[..., None] * torch.eye(3, dtype=phi.dtype, device=phi.device) + hat(phi)
    eye = torch.eye(3, dtype=phi.dtype, device=phi.device).expand_as(a)
    top = torch.cat([a, eye], dim=-1)
    block = torch.cat([top, torch.zeros_like(top)], dim=-2)
    return torch.linalg.matrix_exp(block)[..., :3, 3:]


def sim3_exp(xi: Tensor) -> Tensor:
    """Exponential map: (..., 7) tangent (tau, phi, sigma) -> (..., 8) similarities."""
    tau, phi, sigma = xi[..., :3], xi[..., 3:6], xi[..., 6:]
    t = (_sim3_w(phi, sigma) @ tau[..., None])[..., 0]
    return torch.cat([t, so3_exp(phi), torch.exp(sigma)], dim=-1)


def sim3_log(x: Tensor) -> Tensor:
    """Logarithm: (..., 8) similarities -> (..., 7) tangent (tau, phi, sigma)."""
    phi = so3_log(x[..., 3:7])
    sigma = torch.log(x[..., 7:])
    tau = torch.linalg.solve(_sim3_w(phi, sigma), x[..., :3, None])[..., 0]
    return torch.cat([tau, phi, sigma], dim=-1)


def sim3_adjoint(x: Tensor) -> Tensor:
    """Adjoint matrices (..., 7, 7) with ``Exp(Ad_X v) * X == X * Exp(v)``.

    ``[[s R, hat(t) R, -t], [0, R, 0], [0, 0, 1]]`` in the (tau, phi, sigma) order.
    """
    t, s = x[..., :3], x[..., 7:]
    r = quat_to_matrix(x[..., 3:7])
    z3 = torch.zeros_like(r)
    z31 = torch.zeros_like(t[..., None])
    top = torch.cat([s[..., None] * r, hat(t) @ r, -t[..., None]], dim=-1)
    mid = torch.cat([z3, r, z31], dim=-1)
    z13 = z31.transpose(-1, -2)
    bottom = torch.cat([z13, z13, torch.ones_like(s[..., None])], dim=-1)
    return torch.cat([top, mid, bottom], dim=-2)


def sim3_adj(x: Tensor, v: Tensor) -> Tensor:
    """``Ad_X v`` for (..., 8) similarities and (..., 7) tangent vectors."""
    t, q, s = x[..., :3], x[..., 3:7], x[..., 7:]
    rw = quat_rotate(q, v[..., 3:6])
    sigma = v[..., 6:]
    tau = s * quat_rotate(q, v[..., :3]) + _cross(t, rw) - t * sigma
    return torch.cat([tau, rw, sigma], dim=-1)


def sim3_adjT(x: Tensor, a: Tensor) -> Tensor:
    """``Ad_X^T a`` for (..., 8) similarities and (..., 7) co-vectors (see :func:`se3_adjT`)."""
    t, s = x[..., :3], x[..., 7:]
    qi = quat_conjugate(x[..., 3:7])
    at, aw, asig = a[..., :3], a[..., 3:6], a[..., 6:]
    return torch.cat(
        [s * quat_rotate(qi, at), quat_rotate(qi, aw + _cross(at, t)), asig - _dot(t, at)], dim=-1
    )


def sim3_retr(x: Tensor, dx: Tensor) -> Tensor:
    """Left retraction ``Exp(dx) * x`` for (..., 8) similarities and (..., 7) tangent vectors."""
    y = sim3_compose(sim3_exp(dx), x)
    q = y[..., 3:7]
    return torch.cat([y[..., :3], q / q.norm(dim=-1, keepdim=True), y[..., 7:]], dim=-1)


def sim3_to_matrix(x: Tensor) -> Tensor:
    """(..., 8) similarities -> (..., 4, 4) matrices ``[[s R, t], [0, 1]]``."""
    sr = x[..., 7:, None] * quat_to_matrix(x[..., 3:7])
    top = torch.cat([sr, x[..., :3, None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def sim3_from_matrix(m: Tensor) -> Tensor:
    """(..., 4, 4) (or (..., 3, 4)) matrices ``[[s R, t], [0, 1]]`` -> (..., 8) similarities."""
    sr = m[..., :3, :3]
    s = torch.linalg.det(sr).clamp(min=torch.finfo(sr.dtype).tiny) ** (1.0 / 3.0)
    q = matrix_to_quat(sr / s[..., None, None])
    return torch.cat([m[..., :3, 3], q, s[..., None]], dim=-1)
