"""Differentiable bundle adjustment of camera poses and patch inverse depths (DPVO / DEVO).

One call runs a few Gauss-Newton iterations on the reprojection residuals of the patch graph,

    r_e = target_e - pi(T_jj * T_ii^-1 * X(patch_kk))   (centre pixel of each patch),

weighted per edge and per coordinate. Unknowns are the left-retraction increments (translation,
rotation) of the poses of frames ``[t0, t1)`` and one inverse-depth increment per patch touched by
an edge; every other pose is fixed (it sets the gauge). The normal equations

    [[B, E], [E^T, C]] [dx; dz] = [v; u]

are accumulated with ``index_add`` over edges, the depth block C is diagonal, so the poses are
solved from the dense Schur complement ``S = B - E C^-1 E^T`` by Cholesky and the depths follow
by back-substitution. Everything stays on the autograd graph: gradients reach ``target``,
``weight``, ``lmbda`` and the initial poses and patches (training back-propagates through it).
The rules that differ between DEVO's training BA and its inference kernel (residual gate,
image bounds, depth range, damping) are one explicit parameter, :class:`BARules`.
When no gradient is needed (the tracker) on a CPU, numba kernels run the whole iteration instead:
one pass over the edges for the normal equations, the Schur solve and the retraction (the same
values up to rounding, tested against the torch path), because at the tracker's sizes the cost
of the torch path was its per-op overhead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from .geometry.lie import se3_adjoint, se3_retr, small_angle_sq
from .geometry.projective import MIN_DEPTH, PROJ_MIN_DEPTH, relative_poses, transform
from .kernels import index_array, numba_applies
from .kernels.ba import linearise_kernel, pose_block_kernel, solve_kernel
from .kernels.geometry import pair_motions, se3_retract


@dataclass(frozen=True)
class BARules:
    """The rules of one bundle adjustment: which edges count, how the pose system is damped and
    how the updated inverse depths are kept in range.

    Attributes:
        max_residual: edges whose residual norm (px) is not below this are ignored.
        margin: edges whose reprojected centre lies more than this (px) outside the image are
            ignored; so are edges whose centre is not valid in frame ``jj`` (its depth there not
            above 0.2 times its depth in frame ``ii``, see :mod:`eventvo.geometry.projective`).
        principal_point_bounds: the image extends to twice the principal point of the first
            frame (``2 cx`` by ``2 cy``, as the official inference kernel assumes) instead of the
            ``bounds`` given to :func:`bundle_adjust`.
        pose_damping: constant added to the diagonal of the Schur complement (the paper's
            inference BA uses 1.0, its training BA 10.0).
        pose_lm: multiplicative (Levenberg-Marquardt) damping of that diagonal.
        reset_disp: an updated inverse depth above this is reset to 1.0 (before the clamp).
        min_disp, max_disp: updated inverse depths are then clamped to this range.
    """

    max_residual: float = 250.0
    margin: float = 64.0
    principal_point_bounds: bool = False
    pose_damping: float = 1.0
    pose_lm: float = 1e-4
    reset_disp: float = math.inf
    min_disp: float = 1e-3
    max_disp: float = 10.0


#: The rules of the paper's training BA (DEVO's Python ``BA``): residual gate 250 px, image bounds
#: from the feature map's size, inverse depths clamped to [1e-3, 10] (pass ``pose_damping`` 10 as
#: training does; 1.0 is the inference value).
TRAINING_RULES = BARules()

#: The rules of the official tracker's BA (DEVO's CUDA ``fastba``, which the tracker calls): an
#: edge counts only if its residual is below 128 px and its centre within 64 px of the
#: ``2 cx`` x ``2 cy`` image; inverse depths above 20 are reset to 1.0 and all kept >= 1e-4.
OFFICIAL_INFERENCE_RULES = BARules(max_residual=128.0, principal_point_bounds=True, reset_disp=20.0,
                                   min_disp=1e-4, max_disp=math.inf)


def _new_disps(disp: Tensor, rules: BARules) -> Tensor:
    """Updated inverse depths after ``rules``: reset above ``reset_disp``, then clamped."""
    disp = torch.where(disp > rules.reset_disp, torch.ones_like(disp), disp)
    return disp.clamp(rules.min_disp, rules.max_disp)


def bundle_adjust(
    poses: Tensor,
    patches: Tensor,
    intrinsics: Tensor,
    target: Tensor,
    weight: Tensor,
    lmbda: float | Tensor,
    ii: Tensor,
    jj: Tensor,
    kk: Tensor,
    t0: int,
    t1: int,
    bounds: tuple[float, float] | None,
    *,
    iterations: int = 2,
    structure_only: bool = False,
    rules: BARules = TRAINING_RULES,
) -> tuple[Tensor, Tensor]:
    """Gauss-Newton bundle adjustment over poses in ``[t0, t1)`` and the touched patch depths.

    Args:
        poses: (B, N, 7) world-to-camera poses ``tx ty tz qx qy qz qw``.
        patches: (B, M, 3, P, P) patches (x, y, inverse depth) at feature resolution.
        intrinsics: (B, N, 4) fx fy cx cy at feature resolution.
        target: (B, E, 2) target position (px) of each edge's patch centre in frame ``jj``.
        weight: (B, E, 2) non-negative confidence of each target coordinate.
        lmbda: damping added to the depth block: a float or a tensor broadcastable to (B, M)
            (one value per patch, gathered at the touched patches).
        ii, jj, kk: (E,) int64 source frame, target frame and patch of each edge.
        t0, t1: the poses of frames ``t0 <= f < t1`` are optimised, all others fixed;
            ``t0 >= 1`` unless no pose is optimised (the first frame anchors the gauge).
        bounds: (height, width) of the image at feature resolution, px; unused (may be None)
            when ``rules.principal_point_bounds``.
        iterations: Gauss-Newton iterations (2 per network update in DEVO).
        structure_only: optimise the inverse depths only, all poses fixed.
        rules: which edges count, the damping of the pose system and the range of the inverse
            depths: :data:`TRAINING_RULES` (the training BA's), or :data:`OFFICIAL_INFERENCE_RULES`
            (the official tracker's, which the paper's weights were evaluated with).

    Returns:
        ``(poses, patches)``: new tensors of the input shapes (the inputs are not modified, so
        pass only the live part of a tracker's buffers). Poses outside ``[t0, t1)`` and patches
        not touched by an edge are unchanged; a touched patch gets one increment on all its
        P x P inverse depths. A batch element whose system is not positive definite or not
        finite in an iteration (for example all weights zero without damping) keeps its values
        of that iteration: no update, no NaN.

    All tensors share one device; the computation follows it and the dtype of ``poses``
    (float32 or float64). The edges are shared by all batch elements.
    """
    _check_inputs(poses, patches, intrinsics, target, weight, ii, jj, kk, t0, t1, structure_only)
    graph = _Graph.build(ii, jj, kk, poses.shape[1])
    if isinstance(lmbda, Tensor):
        lmbda = torch.broadcast_to(lmbda, (patches.shape[0], patches.shape[1]))[:, graph.kx]
    if rules.principal_point_bounds:
        # the official kernel reads the first frame's intrinsics for every edge
        cx, cy = (float(v) for v in intrinsics[0, 0, 2:4])
        bounds = (2.0 * cy, 2.0 * cx)
    elif bounds is None:
        raise ValueError("bounds (height, width) are required unless rules.principal_point_bounds")
    opts = _Options(t0, 0 if structure_only else t1 - t0, bounds, rules)
    tensors = (poses, patches, intrinsics, target, weight) + ((lmbda,) if isinstance(lmbda, Tensor) else ())
    if numba_applies(*tensors, dtypes=(torch.float32, torch.float64)):
        index = _NumbaIndex.build(graph, opts)
        for _ in range(iterations):
            poses, patches = _step_numba(poses, patches, intrinsics, target, weight, lmbda, index, opts)
        return poses, patches
    for _ in range(iterations):
        poses, patches = _step(poses, patches, intrinsics, target, weight, lmbda, graph, opts)
    return poses, patches


class _Graph(NamedTuple):
    """The edges and the index maps that do not change between iterations."""

    ii: Tensor  # (E,) source frames
    jj: Tensor  # (E,) target frames
    kk: Tensor  # (E,) patches
    kx: Tensor  # (m,) the distinct patches (sorted)
    ku: Tensor  # (E,) index of each edge's patch in kx
    pi: Tensor  # (P,) source frame of each distinct frame pair
    pj: Tensor  # (P,) target frame of each distinct frame pair
    pu: Tensor  # (E,) index of each edge's pair

    @staticmethod
    def build(ii: Tensor, jj: Tensor, kk: Tensor, n_frames: int) -> _Graph:
        kx, ku = torch.unique(kk, sorted=True, return_inverse=True)
        pairs, pu = torch.unique(ii * n_frames + jj, sorted=True, return_inverse=True)
        return _Graph(ii, jj, kk, kx, ku, pairs // n_frames, pairs % n_frames, pu)


class _NumbaIndex(NamedTuple):
    """The graph's indices as the numba kernels take them (int64 numpy), built once per call."""

    ii: np.ndarray
    jj: np.ndarray
    kk: np.ndarray
    ku: np.ndarray
    pu: np.ndarray
    kx: np.ndarray
    pi: np.ndarray
    pj: np.ndarray
    il: np.ndarray  # window index of ii (n: fixed), and of jj, pi, pj below
    jl: np.ndarray
    pil: np.ndarray
    pjl: np.ndarray

    @staticmethod
    def build(graph: _Graph, opts: _Options) -> _NumbaIndex:
        a = [index_array(t) for t in (graph.ii, graph.jj, graph.kk, graph.ku, graph.pu, graph.kx, graph.pi, graph.pj)]
        window = [index_array(_window_index(t, opts.t0, opts.n)) for t in (graph.ii, graph.jj, graph.pi, graph.pj)]
        return _NumbaIndex(*a, *window)


class _Options(NamedTuple):
    t0: int  # first optimised frame
    n: int  # number of optimised frames (0: depths only)
    bounds: tuple[float, float]  # (height, width), px
    rules: BARules


def _check_inputs(
    poses: Tensor, patches: Tensor, intrinsics: Tensor, target: Tensor, weight: Tensor,
    ii: Tensor, jj: Tensor, kk: Tensor, t0: int, t1: int, structure_only: bool,
) -> None:
    if poses.ndim != 3 or poses.shape[-1] != 7:
        raise ValueError(f"poses must be (B, N, 7), got {tuple(poses.shape)}")
    b, n_frames = poses.shape[:2]
    num_edges = ii.shape[0]
    if patches.ndim != 5 or patches.shape[0] != b or patches.shape[2] != 3:
        raise ValueError(f"patches must be (B, M, 3, P, P) with B={b}, got {tuple(patches.shape)}")
    if intrinsics.shape != (b, n_frames, 4):
        raise ValueError(f"intrinsics must be {(b, n_frames, 4)}, got {tuple(intrinsics.shape)}")
    if jj.shape != (num_edges,) or kk.shape != (num_edges,) or ii.ndim != 1:
        raise ValueError("ii, jj and kk must be 1-D and of equal length")
    for name, t in (("target", target), ("weight", weight)):
        if t.shape != (b, num_edges, 2):
            raise ValueError(f"{name} must be {(b, num_edges, 2)}, got {tuple(t.shape)}")
    if not 0 <= t0 <= t1 <= n_frames:
        raise ValueError(f"need 0 <= t0 <= t1 <= N={n_frames}, got t0={t0}, t1={t1}")
    if t0 < 1 and t1 > t0 and not structure_only:
        raise ValueError("t0 must be >= 1: at least the first frame stays fixed (gauge)")


def _edge_mask(centre: Tensor, residual: Tensor, valid: Tensor, opts: _Options) -> Tensor:
    """(B, E) bool: the edges that enter the normal equations (valid, near the image, small
    residual)."""
    height, width = opts.bounds
    margin = opts.rules.margin
    x, y = centre.detach().unbind(dim=-1)
    inside = (x > -margin) & (y > -margin) & (x < width + margin) & (y < height + margin)
    return valid & inside & (residual.detach().norm(dim=-1) < opts.rules.max_residual)


def _window_index(frames: Tensor, t0: int, n: int) -> Tensor:
    """Window-relative frame numbers; frames outside ``[t0, t0 + n)`` (fixed) become ``n``."""
    return torch.where((frames >= t0) & (frames < t0 + n), frames - t0, n)


def _scatter_sum(src: Tensor, index: Tensor, size: int) -> Tensor:
    """Sum (B, K, ...) along K into (B, size, ...); entries with ``index == size`` are dropped."""
    out = src.new_zeros((src.shape[0], size + 1) + src.shape[2:])
    return out.index_add(1, index, src)[:, :size]


def _pair_blocks(poses: Tensor, jjac: Tensor, w: Tensor, graph: _Graph) -> Tensor:
    """``J^T W J`` w.r.t. (pose i, pose j), summed over the edges of each frame pair.

    Every edge of a pair (i, j) has ``Ji = -Jj Ad(G_ij)`` with the same ``G_ij = T_j T_i^-1``,
    so only the 6 x 6 ``Jj^T W Jj`` is summed per edge and the other blocks follow per pair:
    ``H_ij = -Ad^T H_jj``, ``H_ii = Ad^T H_jj Ad`` (four times less per-edge work than 12 x 12).

    Args:
        poses: (B, N, 7); jjac: (B, E, 2, 6) Jacobians w.r.t. pose jj; w: (B, E, 2, 1) weights.
        graph: the distinct frame pairs (pi, pj) and each edge's pair pu.

    Returns:
        (B, P, 12, 12) ``[[H_ii, H_ij], [H_ji, H_jj]]``.
    """
    wj = w * jjac
    per_edge = (wj[..., 0, :, None] * jjac[..., 0, None, :]
                + wj[..., 1, :, None] * jjac[..., 1, None, :])
    hjj = per_edge.new_zeros((poses.shape[0], graph.pi.shape[0], 6, 6))
    hjj = hjj.index_add(1, graph.pu, per_edge)
    ad = se3_adjoint(relative_poses(poses, graph.pi, graph.pj))
    hij = -ad.transpose(-1, -2) @ hjj
    hii = -hij @ ad
    return torch.cat([torch.cat([hii, hij], dim=-1),
                      torch.cat([hij.transpose(-1, -2), hjj], dim=-1)], dim=-2)


def _pose_block(h: Tensor, graph: _Graph, opts: _Options) -> Tensor:
    """Pose block (B, 6n, 6n) of the normal equations from the frame-pair blocks.

    Args:
        h: (B, P, 12, 12) blocks of the pairs (graph.pi, graph.pj), see :func:`_pair_blocks`.
        graph, opts: the pairs and the window ``[t0, t0 + n)`` of optimised frames.

    Returns:
        (B, 6n, 6n) with ``[i, i] += h_ii``, ``[j, j] += h_jj``, ``[i, j] += h_ij`` and
        ``[j, i] += h_ji``; fixed frames share slot n, which is dropped, so the cost does not
        grow with the size of the pose buffer.
    """
    n = opts.n
    b, k = h.shape[0], n + 1
    at = _window_index(graph.pi, opts.t0, n) * k + _window_index(graph.pj, opts.t0, n)
    hp = h.new_zeros((b, k * k, 12, 12)).index_add(1, at, h).reshape(b, k, k, 12, 12)
    diag = hp[:, :n, :, :6, :6].sum(dim=2) + hp[:, :, :n, 6:, 6:].sum(dim=1)  # (B, n, 6, 6)
    full = hp[:, :n, :n, :6, 6:] + hp[:, :n, :n, 6:, :6].transpose(1, 2)
    eye = torch.eye(n, dtype=h.dtype, device=h.device)[:, :, None, None]
    full = full + eye * diag[:, :, None]
    return full.transpose(2, 3).reshape(b, 6 * n, 6 * n)


def _pose_depth_block(e: Tensor, il: Tensor, jl: Tensor, ku: Tensor, n: int, m: int) -> Tensor:
    """Off-diagonal block (B, 6n, m) from per-edge ``J_pose^T W J_depth`` e (B, E, 12)."""
    b = e.shape[0]
    at_i = torch.where(il < n, il * m + ku, n * m)
    at_j = torch.where(jl < n, jl * m + ku, n * m)
    emat = _scatter_sum(e[..., :6], at_i, n * m) + _scatter_sum(e[..., 6:], at_j, n * m)
    return emat.reshape(b, n, m, 6).transpose(2, 3).reshape(b, 6 * n, m)


def _solve_spd(s: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """Solve ``s x = y`` for (B, K, K) symmetric s and (B, K, 1) y by Cholesky.

    Returns ``x`` and a (B,) bool ``ok``; where the factorisation fails or the system is not
    finite, the element is solved against the identity instead and ``ok`` is False, so neither
    the result nor its gradient becomes NaN.
    """
    with torch.no_grad():
        _, info = torch.linalg.cholesky_ex(s)
        ok = (info == 0) & torch.isfinite(s).all(dim=(-2, -1)) & torch.isfinite(y).all(dim=(-2, -1))
    eye = torch.eye(s.shape[-1], dtype=s.dtype, device=s.device).expand_as(s)
    s = torch.where(ok[:, None, None], s, eye)
    y = torch.where(ok[:, None, None], y, torch.zeros_like(y))
    return torch.cholesky_solve(y, torch.linalg.cholesky(s)), ok


def _step(
    poses: Tensor, patches: Tensor, intrinsics: Tensor, target: Tensor, weight: Tensor,
    lmbda: float | Tensor, graph: _Graph, opts: _Options,
) -> tuple[Tensor, Tensor]:
    """One Gauss-Newton iteration: linearise, solve, retract."""
    system = _linearise(poses, patches, intrinsics, target, weight, graph, opts)
    dx, dz, ok = _solve(system, lmbda, opts)
    rows = patches[:, graph.kx]  # (B, m, 3, P, P)
    old = rows[:, :, 2]
    new = old + torch.where(ok[:, None], dz, torch.zeros_like(dz))[..., None, None]
    new = torch.where(ok[:, None, None, None], _new_disps(new, opts.rules), old)
    patches = patches.index_copy(1, graph.kx, torch.cat([rows[:, :, :2], new[:, :, None]], dim=2))
    if dx is not None:
        t0, t1 = opts.t0, opts.t0 + opts.n
        window = poses[:, t0:t1]
        dx = torch.where(ok[:, None, None], dx, torch.zeros_like(dx))
        window = torch.where(ok[:, None, None], se3_retr(window, dx), window)
        poses = torch.cat([poses[:, :t0], window, poses[:, t1:]], dim=1)
    return poses, patches


class _System(NamedTuple):
    """Normal equations ``[[B, E], [E^T, diag(C)]] [dx; dz] = [v; u]`` (B = E = v = None when no
    pose is optimised)."""

    b: Tensor | None  # (B, 6n, 6n)
    e: Tensor | None  # (B, 6n, m)
    v: Tensor | None  # (B, 6n, 1)
    c: Tensor  # (B, m)
    u: Tensor  # (B, m)


def _linearise(
    poses: Tensor, patches: Tensor, intrinsics: Tensor, target: Tensor, weight: Tensor,
    graph: _Graph, opts: _Options,
) -> _System:
    """Residuals, Jacobians and the accumulated normal equations at the current estimate."""
    c = patches.shape[-1] // 2
    # only the centre pixel enters the residual: reproject 1 x 1 patches
    coords, valid, (ji, jjac, jz) = transform(
        poses, patches[..., c:c + 1, c:c + 1], intrinsics, graph.ii, graph.jj, graph.kk,
        jacobian=True,
    )
    centre = coords[:, :, 0, 0]
    residual = target - centre
    mask = _edge_mask(centre, residual, valid[:, :, 0, 0], opts)
    # where, not multiplication: an ignored edge's residual may be huge or NaN
    residual = torch.where(mask[..., None], residual, torch.zeros_like(residual))
    w = torch.where(mask[..., None], weight, torch.zeros_like(weight))[..., None]  # (B, E, 2, 1)

    m = graph.kx.shape[0]
    wjz = w * jz
    c_blk = _scatter_sum((wjz * jz).sum(dim=(-2, -1)), graph.ku, m)
    u = _scatter_sum((wjz[..., 0] * residual).sum(dim=-1), graph.ku, m)
    n = opts.n
    if n == 0:
        return _System(None, None, None, c_blk, u)

    bsz = poses.shape[0]
    il, jl = _window_index(graph.ii, opts.t0, n), _window_index(graph.jj, opts.t0, n)
    wjp = w * torch.cat([ji, jjac], dim=-1)  # (B, E, 2, 12): d(centre) / d(pose i, pose j)
    bmat = _pose_block(_pair_blocks(poses, jjac, w, graph), graph, opts)
    emat = _pose_depth_block((wjp * jz).sum(dim=-2), il, jl, graph.ku, n, m)
    g = (wjp * residual[..., None]).sum(dim=-2)  # (B, E, 12)
    v = (_scatter_sum(g[..., :6], il, n) + _scatter_sum(g[..., 6:], jl, n)).reshape(bsz, 6 * n, 1)
    return _System(bmat, emat, v, c_blk, u)


def _step_numba(
    poses: Tensor, patches: Tensor, intrinsics: Tensor, target: Tensor, weight: Tensor,
    lmbda: float | Tensor, index: _NumbaIndex, opts: _Options,
) -> tuple[Tensor, Tensor]:
    """:func:`_step` by numba kernels (CPU, no gradient): the same iteration without a torch op
    between the edges and the new estimate, whose per-op overhead dominated at the tracker's
    sizes (a few poses, a few hundred patches)."""
    bmat, emat, v, c_blk, u = _normal_equations_numba(poses, patches, intrinsics, target, weight, index, opts)
    b, m, n = poses.shape[0], c_blk.shape[1], opts.n
    dtype = c_blk.dtype
    lam = np.broadcast_to(np.asarray(lmbda.numpy() if isinstance(lmbda, Tensor) else lmbda, dtype), (b, m))
    dx = np.zeros((b, n, 6), dtype)
    dz = np.zeros((b, m), dtype)
    new_poses = poses.numpy().copy()
    new_patches = patches.numpy().copy()
    kx = index.kx
    small = small_angle_sq(poses.dtype)
    for e in range(b):
        if not solve_kernel(bmat[e], emat[e], v[e], c_blk[e], u[e], np.ascontiguousarray(lam[e]),
                             opts.rules.pose_damping, opts.rules.pose_lm, n, dx[e], dz[e]):
            continue
        depth = new_patches[e, kx, 2] + dz[e][:, None, None]
        depth = np.where(depth > opts.rules.reset_disp, np.ones_like(depth), depth)
        new_patches[e, kx, 2] = np.clip(depth, opts.rules.min_disp, opts.rules.max_disp)
        if n:
            se3_retract(new_poses[e, opts.t0 : opts.t0 + n], dx[e], small)
    return torch.from_numpy(new_poses), torch.from_numpy(new_patches)


def _normal_equations_numba(
    poses: Tensor, patches: Tensor, intrinsics: Tensor, target: Tensor, weight: Tensor,
    index: _NumbaIndex, opts: _Options,
) -> tuple[np.ndarray, ...]:
    """The normal equations of :func:`_linearise` by numba kernels: the frame pairs' motions, one
    pass over the edges (projection, mask, Jacobians and every sum), then the pose block from the
    pairs' ``H_jj`` as :func:`_pair_blocks` and :func:`_pose_block` build it.

    Returns:
        numpy arrays ``B`` (b, 6n, 6n), ``E`` (b, n + 1, m, 6) (``E[6 f + a, q]`` of
        :class:`_System` at ``[f, q, a]``; slot n collects the fixed frames), ``v`` (b, n + 1, 6),
        ``C`` (b, m) and ``u`` (b, m).
    """
    c = patches.shape[-1] // 2
    n, m, b, pairs = opts.n, index.kx.shape[0], poses.shape[0], index.pi.shape[0]
    edges = (index.ii, index.jj, index.kk, index.ku, index.pu)
    pose_a = np.ascontiguousarray(poses.numpy())
    centres = np.ascontiguousarray(patches[:, :, :, c, c].numpy())  # (B, M, 3)
    intr = np.ascontiguousarray(intrinsics.numpy())
    tgt, wgt = np.ascontiguousarray(target.numpy()), np.ascontiguousarray(weight.numpy())
    dtype = pose_a.dtype
    rot = np.empty((b, pairs, 3, 3), dtype)
    trans = np.empty((b, pairs, 3), dtype)
    hjj = np.zeros((b, pairs, 6, 6), dtype)
    emat = np.zeros((b, n + 1, m, 6), dtype)
    v = np.zeros((b, n + 1, 6), dtype)
    c_blk = np.zeros((b, m), dtype)
    u = np.zeros((b, m), dtype)
    bmat = np.zeros((b, 6 * n, 6 * n), dtype)
    height, width = opts.bounds
    for e in range(b):
        pair_motions(pose_a[e], index.pi, index.pj, rot[e], trans[e])
        linearise_kernel(centres[e], intr[e], tgt[e], wgt[e], *edges, index.il, index.jl, rot[e], trans[e], n,
                         float(height), float(width), float(opts.rules.margin), float(opts.rules.max_residual),
                         MIN_DEPTH, PROJ_MIN_DEPTH, hjj[e], emat[e], v[e], c_blk[e], u[e])
        if n:
            pose_block_kernel(hjj[e], rot[e], trans[e], index.pil, index.pjl, n, bmat[e])
    return bmat, emat, v, c_blk, u


def _solve(system: _System, lmbda: float | Tensor,
           opts: _Options) -> tuple[Tensor | None, Tensor, Tensor]:
    """Schur-complement solve: ``dx`` (B, n, 6) or None, ``dz`` (B, m) and ``ok`` (B,) bool."""
    den = system.c + lmbda
    pos = den > 0
    q = torch.where(pos, 1.0 / torch.where(pos, den, torch.ones_like(den)), torch.zeros_like(den))
    if system.b is None:
        dz = q * system.u
        return None, dz, torch.isfinite(dz).all(dim=-1)
    eq = system.e * q[:, None, :]
    s = system.b - eq @ system.e.transpose(1, 2)
    y = system.v - eq @ system.u[..., None]
    s = s + torch.diag_embed(opts.rules.pose_damping
                             + opts.rules.pose_lm * torch.diagonal(s, dim1=-2, dim2=-1))
    dx, ok = _solve_spd(s, y)
    dz = q * (system.u - (system.e.transpose(1, 2) @ dx)[..., 0])
    ok = ok & torch.isfinite(dz).all(dim=-1)
    return dx.reshape(dx.shape[0], opts.n, 6), dz, ok
