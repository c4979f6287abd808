"""Bundle adjustment: convergence, equality with the dense normal equations, gradients, gating."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch

from eventvo.ba import bundle_adjust
from eventvo.geometry import se3_exp, se3_inverse, se3_log, se3_compose, se3_retr, transform

HEIGHT, WIDTH = 60, 80
BOUNDS = (HEIGHT, WIDTH)


@dataclass
class Problem:
    poses: torch.Tensor  # (1, N, 7) true world-to-camera poses
    patches: torch.Tensor  # (1, M, 3, 3, 3) true patches
    intrinsics: torch.Tensor  # (1, N, 4)
    ii: torch.Tensor
    jj: torch.Tensor
    kk: torch.Tensor
    target: torch.Tensor  # (1, E, 2) noise-free: true reprojected centres


def make_problem(
    frames: int = 7, per_frame: int = 36, reach: int = 3, seed: int = 0,
    dtype: torch.dtype = torch.float64,
) -> Problem:
    """A camera sliding sideways past points 1.5-4 m away; each patch is seen from the frames
    within ``reach`` of its own (its own frame included, as in DEVO's patch graph)."""
    g = torch.Generator().manual_seed(seed)
    cam_to_world = torch.zeros(frames, 6, dtype=dtype)
    cam_to_world[:, 0] = 0.08 * torch.arange(frames, dtype=dtype)
    cam_to_world[:, 1] = 0.02 * torch.sin(torch.arange(frames, dtype=dtype))
    cam_to_world[:, 3:] = 0.03 * torch.randn(frames, 3, generator=g, dtype=dtype)
    cam_to_world[0] = 0.0
    poses = se3_inverse(se3_exp(cam_to_world))[None]
    intrinsics = torch.tensor([60.0, 60.0, 40.0, 30.0], dtype=dtype).expand(1, frames, 4).clone()

    m = frames * per_frame
    cx = 8 + (WIDTH - 16) * torch.rand(m, generator=g, dtype=dtype)
    cy = 8 + (HEIGHT - 16) * torch.rand(m, generator=g, dtype=dtype)
    disp = 1.0 / (1.5 + 2.5 * torch.rand(m, generator=g, dtype=dtype))
    off = torch.arange(-1, 2, dtype=dtype)
    x = (cx[:, None, None] + off[None, None, :]).expand(m, 3, 3)
    y = (cy[:, None, None] + off[None, :, None]).expand(m, 3, 3)
    d = disp[:, None, None].expand(m, 3, 3)
    patches = torch.stack([x, y, d], dim=1)[None].contiguous()

    ii, jj, kk = [], [], []
    for k in range(m):
        f = k // per_frame
        for j in range(max(0, f - reach), min(frames, f + reach + 1)):
            ii.append(f)
            jj.append(j)
            kk.append(k)
    ii, jj, kk = (torch.tensor(a, dtype=torch.long) for a in (ii, jj, kk))
    coords, valid = transform(poses, patches, intrinsics, ii, jj, kk)
    assert valid.all()
    return Problem(poses, patches, intrinsics, ii, jj, kk, coords[:, :, 1, 1].clone())


def perturb(problem: Problem, t0: int, t1: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Noisy starting values: poses in [t0, t1) off by ~2 cm / ~1 deg, depths off by up to 20 %."""
    g = torch.Generator().manual_seed(seed)
    dt = problem.poses.dtype
    poses = problem.poses.clone()
    n = t1 - t0
    noise = torch.cat([0.02 * torch.randn(1, n, 3, generator=g, dtype=dt),
                       0.015 * torch.randn(1, n, 3, generator=g, dtype=dt)], dim=-1)
    poses[:, t0:t1] = se3_retr(poses[:, t0:t1], noise)
    patches = problem.patches.clone()
    m = patches.shape[1]
    scale = 1 + 0.2 * (2 * torch.rand(1, m, 1, 1, generator=g, dtype=dt) - 1)
    patches[:, :, 2] = patches[:, :, 2] * scale
    return poses, patches


def pose_error(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return se3_log(se3_compose(a, se3_inverse(b))).abs().max()


def run(problem, poses, patches, weight=None, t0=2, t1=None, **kwargs):
    e = problem.ii.shape[0]
    if weight is None:
        weight = torch.ones(1, e, 2, dtype=poses.dtype)
    t1 = poses.shape[1] if t1 is None else t1
    return bundle_adjust(poses, patches, problem.intrinsics, problem.target, weight, 1e-4,
                         problem.ii, problem.jj, problem.kk, t0, t1, BOUNDS, **kwargs)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-8), (torch.float32, 2e-4)])
@pytest.mark.parametrize("t0,t1", [(2, 7), (1, 5)])
def test_converges_to_truth(dtype, tol, t0, t1):
    problem = make_problem(dtype=dtype)
    assert problem.ii.shape[0] >= 1000
    poses0, patches0 = perturb(problem, t0, t1)
    assert pose_error(poses0, problem.poses) > 1e-2
    poses, patches = run(problem, poses0, patches0, t0=t0, t1=t1, iterations=12)
    # the fixed frames (gauge) are untouched, bit for bit
    assert torch.equal(poses[:, :t0], poses0[:, :t0])
    assert torch.equal(poses[:, t1:], poses0[:, t1:])
    assert pose_error(poses, problem.poses) < tol
    rel = (patches[:, :, 2] / problem.patches[:, :, 2] - 1).abs().max()
    assert rel < 10 * tol
    # x, y of the patches are not variables
    assert torch.equal(patches[:, :, :2], patches0[:, :, :2])


def test_two_iterations_reduce_error_a_lot():
    problem = make_problem()
    poses0, patches0 = perturb(problem, 2, 7)
    poses, _ = run(problem, poses0, patches0)
    assert pose_error(poses, problem.poses) < 0.05 * pose_error(poses0, problem.poses)


@pytest.fixture(scope="module")
def dense_system():
    """A small problem and its Gauss-Newton system built from the full residual vector and its
    autograd Jacobian (independent of the index_add assembly in eventvo.ba).

    Unknowns: the left increments of poses [1, 4) and the increments of all patch depths."""
    problem = make_problem(frames=5, per_frame=10, reach=2)
    t0, t1 = 1, 4
    poses, patches = perturb(problem, t0, 5)
    e = problem.ii.shape[0]
    g = torch.Generator().manual_seed(3)
    weight = 0.1 + torch.rand(1, e, 2, generator=g, dtype=torch.float64)
    n, m = t1 - t0, patches.shape[1]
    assert torch.equal(torch.unique(problem.kk), torch.arange(m))

    def residual(x: torch.Tensor) -> torch.Tensor:
        p = torch.cat([poses[:, :t0], se3_retr(poses[:, t0:t1], x[: 6 * n].reshape(1, n, 6)),
                       poses[:, t1:]], dim=1)
        d = patches[:, :, 2] + x[6 * n:].reshape(1, m, 1, 1)
        pt = torch.cat([patches[:, :, :2], d[:, :, None]], dim=2)
        coords, _ = transform(p, pt, problem.intrinsics, problem.ii, problem.jj, problem.kk)
        return (problem.target - coords[:, :, 1, 1]).reshape(-1)

    x0 = torch.zeros(6 * n + m, dtype=torch.float64)
    r0 = residual(x0)
    jac = torch.autograd.functional.jacobian(residual, x0, vectorize=True)
    w = weight.reshape(-1)
    h = jac.T @ (w[:, None] * jac)
    grad = -jac.T @ (w * r0)
    return problem, poses, patches, weight, (t0, t1), h, grad


@pytest.mark.parametrize("pose_damping,pose_lm", [(0.0, 0.0), (10.0, 0.0), (1.0, 1e-4), (0.5, 0.1)])
def test_one_step_equals_dense_normal_equations(dense_system, pose_damping, pose_lm):
    problem, poses0, patches0, weight, (t0, t1), h, grad = dense_system
    lmbda = 1e-4
    n, m = t1 - t0, patches0.shape[1]
    hpp, hpz, hzz = h[: 6 * n, : 6 * n], h[: 6 * n, 6 * n:], h[6 * n:, 6 * n:]
    hzz = hzz + lmbda * torch.eye(m, dtype=h.dtype)
    gp, gz = grad[: 6 * n], grad[6 * n:]
    s = hpp - hpz @ torch.linalg.solve(hzz, hpz.T)
    s = s + torch.diag(pose_damping + pose_lm * torch.diagonal(s))
    dx = torch.linalg.solve(s, gp - hpz @ torch.linalg.solve(hzz, gz))
    dz = torch.linalg.solve(hzz, gz - hpz.T @ dx)
    ref_poses = torch.cat([poses0[:, :t0], se3_retr(poses0[:, t0:t1], dx.reshape(1, n, 6)),
                           poses0[:, t1:]], dim=1)
    ref_d = patches0[:, :, 2] + dz.reshape(1, m, 1, 1)

    poses, patches = run(problem, poses0, patches0, weight=weight, t0=t0, t1=t1, iterations=1,
                         pose_damping=pose_damping, pose_lm=pose_lm)
    torch.testing.assert_close(poses, ref_poses, atol=1e-10, rtol=1e-9)
    torch.testing.assert_close(patches[:, :, 2], ref_d, atol=1e-10, rtol=1e-9)


@pytest.mark.slow
def test_gradients_match_finite_differences():
    problem = make_problem(frames=3, per_frame=3, reach=1)
    poses0, patches0 = perturb(problem, 1, 3)
    e = problem.ii.shape[0]
    g = torch.Generator().manual_seed(5)
    target = (problem.target + 0.5 * torch.randn(1, e, 2, generator=g, dtype=torch.float64))
    weight = 0.2 + torch.rand(1, e, 2, generator=g, dtype=torch.float64)
    lmbda = torch.full((1, patches0.shape[1]), 1e-2, dtype=torch.float64)

    def f(target, weight, lmbda):
        poses, patches = bundle_adjust(poses0, patches0, problem.intrinsics, target, weight, lmbda,
                                       problem.ii, problem.jj, problem.kk, 1, 3, BOUNDS)
        return poses[:, 1:], patches[:, :, 2, 1, 1]

    inputs = tuple(t.clone().requires_grad_(True) for t in (target, weight, lmbda))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_gradient_reaches_initial_poses_and_patches():
    problem = make_problem(frames=4, per_frame=3, reach=2)
    poses0, patches0 = perturb(problem, 1, 4)
    poses0.requires_grad_(True)
    patches0.requires_grad_(True)
    poses, patches = run(problem, poses0, patches0, t0=1)
    (poses.sum() + patches.sum()).backward()
    assert torch.isfinite(poses0.grad).all() and poses0.grad[:, 0].abs().sum() > 0
    assert torch.isfinite(patches0.grad).all() and patches0.grad[:, :, 2].abs().sum() > 0


@pytest.mark.parametrize("grad", [True, False], ids=["torch", "numba"])
@pytest.mark.parametrize("structure_only", [False, True])
def test_failed_cholesky_gives_no_update(structure_only, grad):
    problem = make_problem(frames=4, per_frame=4, reach=2)
    poses0, patches0 = perturb(problem, 1, 4)
    poses0.requires_grad_(grad)
    weight = torch.zeros(1, problem.ii.shape[0], 2, dtype=torch.float64, requires_grad=grad)
    # all weights zero and no pose damping: the Schur complement is exactly 0
    poses, patches = bundle_adjust(
        poses0, patches0, problem.intrinsics, problem.target, weight, 0.0, problem.ii, problem.jj,
        problem.kk, 1, 4, BOUNDS, pose_damping=0.0, pose_lm=0.0, structure_only=structure_only,
    )
    assert torch.equal(poses, poses0) and torch.equal(patches, patches0)
    if not grad:
        return
    (poses.square().sum() + patches.square().sum()).backward()
    assert torch.isfinite(poses0.grad).all() and torch.isfinite(weight.grad).all()


def test_non_finite_system_leaves_only_that_batch_element_unchanged():
    problem = make_problem(frames=4, per_frame=4, reach=2)
    poses0, patches0 = perturb(problem, 1, 4)
    e = problem.ii.shape[0]
    poses2, patches2 = poses0.repeat(2, 1, 1), patches0.repeat(2, 1, 1, 1, 1)
    weight = torch.ones(2, e, 2, dtype=torch.float64)
    weight[0, 3, 0] = float("nan")
    poses, patches = bundle_adjust(
        poses2, patches2, problem.intrinsics.repeat(2, 1, 1), problem.target.repeat(2, 1, 1),
        weight, 1e-4, problem.ii, problem.jj, problem.kk, 1, 4, BOUNDS,
    )
    assert torch.equal(poses[0], poses0[0]) and torch.equal(patches[0], patches0[0])
    ref_poses, ref_patches = run(problem, poses0, patches0, t0=1)
    torch.testing.assert_close(poses[1:], ref_poses, rtol=0, atol=1e-12)
    torch.testing.assert_close(patches[1:], ref_patches, rtol=0, atol=1e-12)


def test_batch_elements_are_independent():
    problem = make_problem(frames=5, per_frame=8, reach=2)
    pa, da = perturb(problem, 1, 5, seed=1)
    pb, db = perturb(problem, 1, 5, seed=2)
    e = problem.ii.shape[0]
    w = torch.rand(2, e, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    poses, patches = bundle_adjust(
        torch.cat([pa, pb]), torch.cat([da, db]), problem.intrinsics.repeat(2, 1, 1),
        problem.target.repeat(2, 1, 1), w, 1e-4, problem.ii, problem.jj, problem.kk, 1, 5, BOUNDS,
    )
    for b, (p0, d0) in enumerate([(pa, da), (pb, db)]):
        ref_p, ref_d = run(problem, p0, d0, weight=w[b:b + 1], t0=1)
        torch.testing.assert_close(poses[b:b + 1], ref_p, rtol=0, atol=1e-12)
        torch.testing.assert_close(patches[b:b + 1], ref_d, rtol=0, atol=1e-12)


def test_gated_edges_are_ignored():
    problem = make_problem(frames=6, per_frame=12, reach=2)
    poses0, patches0 = perturb(problem, 2, 6)
    m = patches0.shape[1]
    # extra patches far left of the image in frame 3: their reprojections are > 64 px outside
    outside = patches0[:, :4].clone()
    outside[:, :, 0] -= 150.0
    patches = torch.cat([patches0, outside], dim=1)
    # an extra frame (fixed: after t1) 10 m behind the camera: points have negative depth there
    poses = torch.cat([poses0, poses0[:, :1].clone()], dim=1)
    poses[:, -1, 2] = -10.0
    intrinsics = torch.cat([problem.intrinsics, problem.intrinsics[:, :1]], dim=1)

    keep_ii, keep_jj, keep_kk = problem.ii, problem.jj, problem.kk
    extra_ii = torch.tensor([3, 3, 3, 3, 3, 3, 2, 4], dtype=torch.long)
    extra_jj = torch.tensor([2, 3, 4, 5, 4, 3, 6, 6], dtype=torch.long)
    extra_kk = torch.tensor([m, m + 1, m + 2, m + 3, m, m + 1, 30, 50], dtype=torch.long)
    ii = torch.cat([keep_ii, extra_ii, keep_ii[:5]])
    jj = torch.cat([keep_jj, extra_jj, keep_jj[:5]])
    kk = torch.cat([keep_kk, extra_kk, keep_kk[:5]])
    far = problem.target[:, :5] + torch.tensor([300.0, 0.0], dtype=torch.float64)
    target = torch.cat([problem.target, torch.zeros(1, 8, 2, dtype=torch.float64), far], dim=1)
    coords, valid = transform(poses, patches, intrinsics, extra_ii, extra_jj, extra_kk)
    assert not valid[:, 6:, 1, 1].any()  # the edges into the frame behind
    assert (coords[:, :6, 1, 1, 0] < -64).all()  # the edges of the outside patches

    e = ii.shape[0]
    weight = torch.ones(1, e, 2, dtype=torch.float64)
    out = bundle_adjust(poses, patches, intrinsics, target, weight, 1e-4, ii, jj, kk, 2, 6, BOUNDS)
    ref = bundle_adjust(poses, patches, intrinsics, problem.target,
                        torch.ones(1, keep_ii.shape[0], 2, dtype=torch.float64), 1e-4,
                        keep_ii, keep_jj, keep_kk, 2, 6, BOUNDS)
    torch.testing.assert_close(out[0], ref[0], rtol=0, atol=1e-12)
    torch.testing.assert_close(out[1], ref[1], rtol=0, atol=1e-12)

    # and the gates are real: a larger max_residual / margin lets those edges in
    looser = bundle_adjust(poses, patches, intrinsics, target, weight, 1e-4, ii, jj, kk, 2, 6,
                           BOUNDS, max_residual=1e4, margin=1e3)
    assert not torch.allclose(looser[0], ref[0])


def test_structure_only_fixes_poses_and_recovers_depths():
    problem = make_problem()
    _, patches0 = perturb(problem, 1, 7)
    poses, patches = run(problem, problem.poses, patches0, t0=0, t1=7, structure_only=True,
                         iterations=8)
    assert torch.equal(poses, problem.poses)
    torch.testing.assert_close(patches, problem.patches, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("sign,bound", [(1.0, 1e-3), (-1.0, 10.0)])
def test_inverse_depths_are_clamped(sign, bound):
    problem = make_problem(frames=4, per_frame=4, reach=2)
    patches0 = problem.patches.clone()
    target = problem.target.clone()
    # the camera moves along +x, so flow along +x (-x) pulls the inverse depth down (up)
    sel = problem.kk == 0
    target[:, sel, 0] += sign * 200 * (problem.jj[sel] - problem.ii[sel]).to(target.dtype)
    weight = torch.ones(1, problem.ii.shape[0], 2, dtype=torch.float64)
    _, patches = bundle_adjust(
        problem.poses, patches0, problem.intrinsics, target, weight, 1e-4, problem.ii, problem.jj,
        problem.kk, 1, 4, BOUNDS, structure_only=True, iterations=1, max_residual=1e4,
    )
    assert patches[0, 0, 2].eq(bound).all()
    assert (patches[..., 2, :, :] >= 1e-3).all() and (patches[..., 2, :, :] <= 10).all()


def test_empty_graph_is_a_no_op():
    problem = make_problem(frames=4, per_frame=2, reach=1)
    none = torch.zeros(0, dtype=torch.long)
    nothing = torch.zeros(1, 0, 2, dtype=torch.float64)
    poses, patches = bundle_adjust(problem.poses, problem.patches, problem.intrinsics, nothing,
                                   nothing, 1e-4, none, none, none, 1, 4, BOUNDS)
    assert torch.equal(poses, problem.poses) and torch.equal(patches, problem.patches)


@pytest.mark.parametrize(
    "kwargs",
    [dict(t0=0, t1=3), dict(t0=3, t1=2), dict(t0=1, t1=9)],
)
def test_bad_window_raises(kwargs):
    problem = make_problem(frames=4, per_frame=2, reach=1)
    with pytest.raises(ValueError):
        run(problem, problem.poses, problem.patches, **kwargs)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 2e-4)])
@pytest.mark.parametrize("t0,t1,structure_only", [(2, 7, False), (1, 4, False), (0, 0, True)])
@pytest.mark.parametrize("per_patch_lmbda", [False, True])
def test_numba_step_matches_the_torch_path(dtype, tol, t0, t1, structure_only, per_patch_lmbda):
    """The CPU kernels (inputs without gradient) against the torch ops (inputs with gradient),
    with noisy weights, a per-patch or scalar depth damping, a second batch element, and edges
    every gate must drop."""
    problem = make_problem(seed=3, dtype=dtype)
    poses, patches = perturb(problem, 1, 7, seed=5)
    poses = torch.cat([poses, se3_retr(poses, 0.01 * torch.ones(1, 7, 6, dtype=dtype))])
    patches = torch.cat([patches, patches * 1.1])
    g = torch.Generator().manual_seed(2)
    e = problem.ii.shape[0]
    weight = torch.rand(2, e, 2, generator=g, dtype=dtype)
    target = problem.target.expand(2, -1, -1).clone()
    target[:, :7] += 400.0  # residual gate
    patches[:, :3, 0] -= 200.0  # margin gate
    patches[1, 5:9, 2] = -1.0  # behind the target cameras: validity gate
    lmbda = torch.rand(2, patches.shape[1], generator=g, dtype=dtype) * 1e-2 if per_patch_lmbda else 1e-4
    args = (problem.intrinsics.expand(2, -1, -1), target, weight, lmbda, problem.ii, problem.jj, problem.kk,
            t0, t1, BOUNDS)
    fast = bundle_adjust(poses, patches, *args, structure_only=structure_only)
    slow = bundle_adjust(poses.clone().requires_grad_(), patches, *args, structure_only=structure_only)
    torch.testing.assert_close(fast[0], slow[0].detach(), rtol=tol, atol=tol)
    torch.testing.assert_close(fast[1], slow[1].detach(), rtol=tol, atol=tol)
    moved = (fast[1] - patches).abs().amax() if structure_only else (fast[0] - poses).abs().amax()
    assert moved > 1e-4  # the systems were not empty
