"""SE(3) / Sim(3): group identities, exp/log, adjoints, matrices, gradients at singular limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo import rigid as npt
from eventvo.geometry import lie as L

DTYPES = [torch.float64, torch.float32]
TOL = {torch.float64: 1e-10, torch.float32: 2e-5}


def _rand_se3(n: int, dtype: torch.dtype, seed: int = 0, rot: float = 1.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(n, 6, generator=g, dtype=torch.float64)
    xi[:, 3:] *= rot
    return L.se3_exp(xi).to(dtype)


def _rand_sim3(n: int, dtype: torch.dtype, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(n, 7, generator=g, dtype=torch.float64)
    xi[:, 6] *= 0.5
    return L.sim3_exp(xi).to(dtype)


def _algebra_matrix(xi: torch.Tensor) -> torch.Tensor:
    """4 x 4 Lie-algebra matrix of an se(3) (6) or sim(3) (7) tangent vector."""
    top = L.hat(xi[..., 3:6])
    if xi.shape[-1] == 7:
        top = top + xi[..., 6, None, None] * torch.eye(3, dtype=xi.dtype)
    top = torch.cat([top, xi[..., :3, None]], dim=-1)
    return torch.cat([top, torch.zeros_like(top[..., :1, :])], dim=-2)


def _same_rotation(qa: torch.Tensor, qb: torch.Tensor, tol: float) -> None:
    """q and -q are the same rotation."""
    d = torch.minimum((qa - qb).abs().amax(-1), (qa + qb).abs().amax(-1))
    assert d.max() < tol


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("scale", [1.0, 1e-2, 1e-4, 1e-7, 0.0])
def test_se3_exp_matches_matrix_exponential(dtype, scale):
    xi = (torch.randn(200, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
          * scale).to(dtype)
    ref = torch.linalg.matrix_exp(_algebra_matrix(xi.double()))
    torch.testing.assert_close(L.se3_to_matrix(L.se3_exp(xi)).double(), ref,
                               atol=TOL[dtype] * 10, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("scale", [1.0, 1e-2, 1e-5, 0.0])
def test_sim3_exp_matches_matrix_exponential(dtype, scale):
    xi = (torch.randn(200, 7, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
          * scale).to(dtype)
    ref = torch.linalg.matrix_exp(_algebra_matrix(xi.double()))
    torch.testing.assert_close(L.sim3_to_matrix(L.sim3_exp(xi)).double(), ref,
                               atol=TOL[dtype] * 10, rtol=TOL[dtype] * 10)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("scale", [1.0, 1e-2, 1e-4, 1e-7, 0.0])
def test_exp_log_round_trips(dtype, scale):
    g = torch.Generator().manual_seed(3)
    xi = torch.randn(300, 7, generator=g, dtype=torch.float64) * scale
    xi[:, 3:6] = xi[:, 3:6].clamp(-1.5, 1.5)  # rotation angle < pi: log is the inverse of exp
    xi = xi.to(dtype)
    tol = TOL[dtype] * max(1.0, 10 * scale)
    torch.testing.assert_close(L.se3_log(L.se3_exp(xi[:, :6])), xi[:, :6], atol=tol, rtol=0)
    torch.testing.assert_close(L.sim3_log(L.sim3_exp(xi)), xi, atol=tol, rtol=0)
    torch.testing.assert_close(L.so3_log(L.so3_exp(xi[:, 3:6])), xi[:, 3:6], atol=tol, rtol=0)
    x = _rand_se3(300, dtype, seed=4)
    back = L.se3_exp(L.se3_log(x))
    torch.testing.assert_close(back[:, :3], x[:, :3], atol=TOL[dtype] * 10, rtol=0)
    _same_rotation(back[:, 3:], x[:, 3:], TOL[dtype] * 10)


def test_log_near_pi_and_negative_w():
    axis = torch.tensor([[0.0, 0.6, 0.8]], dtype=torch.float64)
    for angle in (math.pi - 1e-6, math.pi, 3.0):
        q = L.so3_exp(angle * axis)
        for qq in (q, -q):
            phi = L.so3_log(qq)
            assert phi.norm() <= math.pi + 1e-9
            _same_rotation(L.so3_exp(phi), q, 1e-9)


@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
       st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6))
@settings(max_examples=60, deadline=None)
def test_compose_inverse_identities(a, b):
    x = L.se3_exp(torch.tensor(a, dtype=torch.float64))
    y = L.se3_exp(torch.tensor(b, dtype=torch.float64))
    ident = L.se3_identity(dtype=torch.float64)
    e = L.se3_compose(x, L.se3_inverse(x))
    torch.testing.assert_close(e[:3], ident[:3], atol=1e-12, rtol=0)
    _same_rotation(e[3:], ident[3:], 1e-12)
    lhs = L.se3_inverse(L.se3_compose(x, y))
    rhs = L.se3_compose(L.se3_inverse(y), L.se3_inverse(x))
    torch.testing.assert_close(lhs, rhs, atol=1e-12, rtol=0)
    torch.testing.assert_close(L.se3_to_matrix(L.se3_compose(x, y)),
                               L.se3_to_matrix(x) @ L.se3_to_matrix(y), atol=1e-12, rtol=0)


def test_sim3_compose_inverse_and_matrices():
    x, y = _rand_sim3(50, torch.float64, 5), _rand_sim3(50, torch.float64, 6)
    torch.testing.assert_close(L.sim3_to_matrix(L.sim3_compose(x, y)),
                               L.sim3_to_matrix(x) @ L.sim3_to_matrix(y), atol=1e-12, rtol=1e-12)
    torch.testing.assert_close(L.sim3_to_matrix(L.sim3_inverse(x)),
                               torch.linalg.inv(L.sim3_to_matrix(x)), atol=1e-10, rtol=1e-10)
    back = L.sim3_from_matrix(L.sim3_to_matrix(x))
    torch.testing.assert_close(back[:, [0, 1, 2, 7]], x[:, [0, 1, 2, 7]], atol=1e-12, rtol=1e-12)
    _same_rotation(back[:, 3:7], x[:, 3:7], 1e-12)
    torch.testing.assert_close(L.sim3_identity(3, dtype=torch.float64),
                               L.sim3_exp(torch.zeros(3, 7, dtype=torch.float64)))


def test_actions_match_matrices():
    x, s = _rand_se3(40, torch.float64, 7), _rand_sim3(40, torch.float64, 8)
    p = torch.randn(40, 3, dtype=torch.float64)
    ph = torch.cat([p, torch.rand(40, 1, dtype=torch.float64) + 0.1], dim=-1)
    for act, act4, to_matrix, g in ((L.se3_act, L.se3_act4, L.se3_to_matrix, x),
                                    (L.sim3_act, L.sim3_act4, L.sim3_to_matrix, s)):
        m = to_matrix(g)
        ref = (m[:, :3, :3] @ p[..., None])[..., 0] + m[:, :3, 3]
        torch.testing.assert_close(act(g, p), ref, atol=1e-12, rtol=1e-12)
        torch.testing.assert_close(act4(g, ph), (m @ ph[..., None])[..., 0], atol=1e-12, rtol=1e-12)


def test_matrix_round_trip_against_numpy_rigid_helpers():
    x = _rand_se3(500, torch.float64, 9, rot=2.0)
    m = L.se3_to_matrix(x)
    np.testing.assert_allclose(m.numpy(), npt.pose_to_matrix(x.numpy()), atol=1e-12)
    back = L.se3_from_matrix(m)
    np.testing.assert_allclose(back.numpy(), npt.matrix_to_pose(m.numpy()), atol=1e-12)
    assert (back[:, 6] >= 0).all()
    # rotations by ~pi about each axis exercise every branch of matrix_to_quat
    for axis in torch.eye(3, dtype=torch.float64):
        q = L.so3_exp((math.pi - 1e-3) * axis)
        _same_rotation(L.matrix_to_quat(L.quat_to_matrix(q)), q, 1e-12)


@pytest.mark.parametrize("group", ["se3", "sim3"])
def test_adjoint_property(group):
    if group == "se3":
        x, dim = _rand_se3(60, torch.float64, 10), 6
        exp, compose, adjoint, adj, adjT = (L.se3_exp, L.se3_compose, L.se3_adjoint, L.se3_adj,
                                            L.se3_adjT)
    else:
        x, dim = _rand_sim3(60, torch.float64, 11), 7
        exp, compose, adjoint, adj, adjT = (L.sim3_exp, L.sim3_compose, L.sim3_adjoint, L.sim3_adj,
                                            L.sim3_adjT)
    v = 0.7 * torch.randn(60, dim, dtype=torch.float64)
    lhs = compose(exp(adj(x, v)), x)
    rhs = compose(x, exp(v))
    torch.testing.assert_close(lhs[:, :3], rhs[:, :3], atol=1e-10, rtol=1e-10)
    _same_rotation(lhs[:, 3:7], rhs[:, 3:7], 1e-10)
    if group == "sim3":
        torch.testing.assert_close(lhs[:, 7], rhs[:, 7], atol=1e-10, rtol=1e-10)
    ad = adjoint(x)
    torch.testing.assert_close(adj(x, v), (ad @ v[..., None])[..., 0], atol=1e-12, rtol=1e-12)
    torch.testing.assert_close(adjT(x, v), (ad.transpose(-1, -2) @ v[..., None])[..., 0],
                               atol=1e-12, rtol=1e-12)


@pytest.mark.parametrize("dtype", DTYPES)
def test_retraction_is_left_multiplicative_and_keeps_dtype(dtype):
    x = _rand_se3(20, dtype, 12)
    dx = 0.1 * torch.randn(20, 6, dtype=dtype)
    y = L.se3_retr(x, dx)
    assert y.dtype == dtype and y.device == x.device
    torch.testing.assert_close(y, L.se3_compose(L.se3_exp(dx), x), atol=TOL[dtype] * 10, rtol=0)
    torch.testing.assert_close(y[:, 3:].norm(dim=-1), torch.ones(20, dtype=dtype))
    s = _rand_sim3(20, dtype, 13)
    ds = 0.1 * torch.randn(20, 7, dtype=dtype)
    torch.testing.assert_close(L.sim3_retr(s, ds), L.sim3_compose(L.sim3_exp(ds), s),
                               atol=TOL[dtype] * 10, rtol=TOL[dtype] * 10)


def test_identity_and_broadcasting():
    ident = L.se3_identity(2, 3, dtype=torch.float32)
    assert ident.shape == (2, 3, 7) and ident.dtype == torch.float32
    x = _rand_se3(3, torch.float32, 14)
    torch.testing.assert_close(L.se3_compose(ident, x[None]), x[None].expand(2, 3, 7))
    p = torch.randn(4, 1, 3)
    assert L.se3_act(x[None], p).shape == (4, 3, 3)


@pytest.mark.parametrize("fn,dim", [(L.se3_exp, 6), (L.sim3_exp, 7), (L.so3_exp, 3)])
def test_exp_gradients_finite_at_zero_and_match_finite_differences(fn, dim):
    zero = torch.zeros(2, dim, dtype=torch.float64, requires_grad=True)
    fn(zero).sum().backward()
    assert torch.isfinite(zero.grad).all()
    for scale in (0.0, 1e-6, 1e-3, 0.5):
        xi = (scale * torch.randn(3, dim, dtype=torch.float64)).requires_grad_(True)
        assert torch.autograd.gradcheck(fn, (xi,), eps=1e-7, atol=1e-6)


@pytest.mark.parametrize("group", ["se3", "sim3"])
def test_log_gradients_finite_at_identity_and_match_finite_differences(group):
    if group == "se3":
        log, exp, dim = L.se3_log, L.se3_exp, 6
    else:
        log, exp, dim = L.sim3_log, L.sim3_exp, 7
    ident = exp(torch.zeros(2, dim, dtype=torch.float64)).requires_grad_(True)
    log(ident).sum().backward()
    assert torch.isfinite(ident.grad).all()
    for scale in (1e-6, 1e-3, 0.5):
        x = exp(scale * torch.randn(3, dim, dtype=torch.float64)).requires_grad_(True)
        assert torch.autograd.gradcheck(log, (x,), eps=1e-7, atol=1e-6)


def test_matrix_to_quat_gradient_is_finite():
    m = L.quat_to_matrix(_rand_se3(10, torch.float64, 15, rot=2.0)[:, 3:]).requires_grad_(True)
    L.matrix_to_quat(m).sum().backward()
    assert torch.isfinite(m.grad).all()
