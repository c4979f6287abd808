"""Patch reprojection: numpy brute force, analytic Jacobians vs autograd, flow, point cloud."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eventvo import rigid as npt
from eventvo.geometry import (
    flow_mag,
    iproj,
    point_cloud,
    proj,
    se3_exp,
    se3_retr,
    transform,
)


def _scene(frames=4, patches=12, p=3, seed=0, dtype=torch.float64):
    """Random poses with moderate motion and patches 1-4 m in front of their source frame."""
    g = torch.Generator().manual_seed(seed)
    xi = torch.cat([0.3 * torch.randn(1, frames, 3, generator=g, dtype=dtype),
                    0.2 * torch.randn(1, frames, 3, generator=g, dtype=dtype)], dim=-1)
    poses = se3_exp(xi)
    intrinsics = torch.stack([
        50 + 20 * torch.rand(frames, generator=g, dtype=dtype),
        50 + 20 * torch.rand(frames, generator=g, dtype=dtype),
        40 + torch.rand(frames, generator=g, dtype=dtype),
        30 + torch.rand(frames, generator=g, dtype=dtype),
    ], dim=-1)[None]
    cx = 20 + 40 * torch.rand(patches, generator=g, dtype=dtype)
    cy = 15 + 30 * torch.rand(patches, generator=g, dtype=dtype)
    d = 0.25 + 0.75 * torch.rand(patches, generator=g, dtype=dtype)
    off = torch.arange(p, dtype=dtype) - p // 2
    x = (cx[:, None, None] + off).expand(patches, p, p)
    y = (cy[:, None, None] + off[:, None]).expand(patches, p, p)
    pt = torch.stack([x, y, d[:, None, None].expand(patches, p, p)], dim=1)[None].contiguous()
    ix = torch.arange(patches) % frames
    kk = torch.arange(patches).repeat(frames)
    ii = ix[kk]
    jj = torch.arange(frames).repeat_interleave(patches)
    return poses, pt, intrinsics, ii, jj, kk, ix


def test_transform_matches_numpy_brute_force():
    poses, patches, intr, ii, jj, kk, _ = _scene(p=3)
    coords, valid = transform(poses, patches, intr, ii, jj, kk)
    assert coords.shape == (1, len(ii), 3, 3, 2) and valid.shape == (1, len(ii), 3, 3)
    mats = npt.pose_to_matrix(poses[0].numpy())
    k = intr[0].numpy()
    pt = patches[0].numpy()
    for e in range(len(ii)):
        i, j, p = int(ii[e]), int(jj[e]), int(kk[e])
        fx, fy, cx, cy = k[i]
        x, y, d = pt[p]
        cam_i = np.stack([(x - cx) / fx / d, (y - cy) / fy / d, 1 / d, np.ones_like(d)], axis=-1)
        cam_j = cam_i @ (mats[j] @ npt.invert_matrix(mats[i])).T
        fx, fy, cx, cy = k[j]
        z = cam_j[..., 2]
        ref = np.stack([fx * cam_j[..., 0] / z + cx, fy * cam_j[..., 1] / z + cy], axis=-1)
        # the "depth" of the thresholds is the homogeneous Z: target depth / source depth
        ratio = z * d
        ok = ratio > 0.1
        np.testing.assert_allclose(coords[0, e].numpy()[ok], ref[ok], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(valid[0, e].numpy(), ratio > 0.2)


def test_self_edges_reproject_onto_the_patch():
    poses, patches, intr, _, _, kk, ix = _scene()
    coords, valid = transform(poses, patches, intr, ix, ix, torch.arange(len(ix)))
    torch.testing.assert_close(coords, patches[:, :, :2].permute(0, 1, 3, 4, 2))
    assert valid.all()


def test_iproj_proj_round_trip_and_depth_clamp():
    _, patches, intr, _, _, _, ix = _scene()
    pts = iproj(patches, intr[:, ix])
    torch.testing.assert_close(proj(pts, intr[:, ix, None, None]),
                               patches[:, :, :2].permute(0, 1, 3, 4, 2))
    behind = torch.tensor([[1.0, 2.0, -3.0, 1.0], [0.5, 0.5, 0.0, 1.0]], dtype=torch.float64)
    k = torch.tensor([10.0, 10.0, 5.0, 5.0], dtype=torch.float64)
    out = proj(behind, k)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out[1], torch.tensor([55.0, 55.0], dtype=torch.float64))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_analytic_jacobians_match_autograd(seed):
    poses, patches, intr, ii, jj, kk, _ = _scene(seed=seed)
    keep = ii != jj
    ii, jj, kk = ii[keep], jj[keep], kk[keep]
    _, valid, (ji, jjac, jz) = transform(poses, patches, intr, ii, jj, kk, jacobian=True)
    assert ji.shape == (1, len(ii), 2, 6) and jz.shape == (1, len(ii), 2, 1)
    checked = 0
    for e in range(len(ii)):
        i, j, k = int(ii[e]), int(jj[e]), int(kk[e])

        def centre(dxi, dxj, dd):
            p = poses.clone()
            p[:, i] = se3_retr(poses[:, i], dxi)
            p[:, j] = se3_retr(poses[:, j], dxj)
            pt = patches.clone()
            pt[:, k, 2] = pt[:, k, 2] + dd
            c, _ = transform(p, pt, intr, ii[e:e + 1], jj[e:e + 1], kk[e:e + 1])
            return c[0, 0, 1, 1]

        zero6 = torch.zeros(6, dtype=torch.float64)
        ai, aj, az = torch.autograd.functional.jacobian(
            centre, (zero6, zero6, torch.zeros((), dtype=torch.float64)))
        if valid[0, e, 1, 1]:
            torch.testing.assert_close(ji[0, e], ai, atol=1e-9, rtol=1e-9)
            torch.testing.assert_close(jjac[0, e], aj, atol=1e-9, rtol=1e-9)
            torch.testing.assert_close(jz[0, e, :, 0], az, atol=1e-9, rtol=1e-9)
            checked += 1
        else:
            assert ji[0, e].eq(0).all() and jjac[0, e].eq(0).all() and jz[0, e].eq(0).all()
    assert checked >= len(ii) // 2


@pytest.mark.parametrize("depth", [1.0, 4.0])
def test_validity_threshold_is_relative_to_the_source_depth(depth):
    intr = torch.tensor([[[50.0, 50.0, 40.0, 30.0]] * 2], dtype=torch.float64)
    # patch at the principal point; frame 1 moved forward by 85 % or 75 % of the point's depth:
    # the target depth is 15 % or 25 % of the source depth (threshold 20 %), whatever the scale
    patches = torch.tensor([40.0, 30.0, 1.0 / depth], dtype=torch.float64).reshape(1, 1, 3, 1, 1)
    for shift, expect in ((0.85, False), (0.75, True)):
        poses = torch.tensor([[[0, 0, 0, 0, 0, 0, 1.0], [0, 0, -shift * depth, 0, 0, 0, 1.0]]],
                             dtype=torch.float64)
        _, valid = transform(poses, patches, intr, torch.tensor([0]), torch.tensor([1]),
                             torch.tensor([0]))
        assert bool(valid) is expect


def test_flow_mag():
    poses, patches, intr, ii, jj, kk, _ = _scene()
    same = poses[:, :1].expand_as(poses).contiguous()
    one_camera = intr[:, :1].expand_as(intr).contiguous()
    torch.testing.assert_close(flow_mag(same, patches, one_camera, ii, jj, kk),
                               torch.zeros(1, len(ii), dtype=torch.float64), atol=1e-9, rtol=0)
    f = flow_mag(poses, patches, intr, ii, jj, kk, beta=0.5)
    assert f.shape == (1, len(ii))
    full = flow_mag(poses, patches, intr, ii, jj, kk, beta=1.0)
    tonly = flow_mag(poses, patches, intr, ii, jj, kk, beta=0.0)
    torch.testing.assert_close(f, 0.5 * full + 0.5 * tonly)
    c1, _ = transform(poses, patches, intr, ii, jj, kk)
    c0, _ = transform(poses, patches, intr, ii, ii, kk)
    torch.testing.assert_close(full, (c1 - c0).norm(dim=-1).mean(dim=(-2, -1)))
    # pure rotation about the optical centre: the translation-only flow is zero
    rot = se3_exp(torch.tensor([[[0, 0, 0, 0, 0, 0.0], [0, 0, 0, 0.1, -0.05, 0.02]]],
                               dtype=torch.float64))
    pt = patches[:, :3]
    e_ii, e_jj, e_kk = torch.tensor([0, 0, 0]), torch.tensor([1, 1, 1]), torch.arange(3)
    tz = flow_mag(rot, pt, one_camera[:, :2], e_ii, e_jj, e_kk, beta=0.0)
    torch.testing.assert_close(tz, torch.zeros_like(tz), atol=1e-9, rtol=0)
    assert (flow_mag(rot, pt, one_camera[:, :2], e_ii, e_jj, e_kk, beta=1.0) > 1).all()
    # pure translation: the translation-only flow is the full flow
    shift = se3_exp(torch.tensor([[[0, 0, 0, 0, 0, 0.0], [0.2, -0.1, 0.05, 0, 0, 0]]],
                                 dtype=torch.float64))
    torch.testing.assert_close(flow_mag(shift, pt, one_camera[:, :2], e_ii, e_jj, e_kk, beta=0.0),
                               flow_mag(shift, pt, one_camera[:, :2], e_ii, e_jj, e_kk, beta=1.0))


def test_point_cloud_reprojects_and_has_the_patch_depth():
    poses, patches, intr, _, _, _, ix = _scene()
    world = point_cloud(poses, patches, intr, ix)
    assert world.shape == patches.shape[:2] + patches.shape[3:] + (3,)
    mats = npt.pose_to_matrix(poses[0].numpy())
    for k in range(patches.shape[1]):
        cam = world[0, k].numpy() @ mats[ix[k]][:3, :3].T + mats[ix[k]][:3, 3]
        np.testing.assert_allclose(cam[..., 2], 1 / patches[0, k, 2].numpy(), rtol=1e-10)
        fx, fy, cx, cy = intr[0, ix[k]].numpy()
        np.testing.assert_allclose(fx * cam[..., 0] / cam[..., 2] + cx, patches[0, k, 0].numpy(),
                                   rtol=1e-10)
        np.testing.assert_allclose(fy * cam[..., 1] / cam[..., 2] + cy, patches[0, k, 1].numpy(),
                                   rtol=1e-10)


def test_float32_follows_input_dtype():
    poses, patches, intr, ii, jj, kk, _ = _scene(dtype=torch.float32)
    coords, valid, jac = transform(poses, patches, intr, ii, jj, kk, jacobian=True)
    assert coords.dtype == torch.float32 and all(j.dtype == torch.float32 for j in jac)
    ref, _ = transform(poses.double(), patches.double(), intr.double(), ii, jj, kk)
    torch.testing.assert_close(coords.double()[valid], ref[valid], atol=1e-3, rtol=1e-4)


def test_pair_table_and_per_edge_motions_agree():
    """With more edges than frame pairs the relative motions come from a table of all pairs;
    the same edges over a pose buffer padded to more pairs than edges take the per-edge path."""
    poses, patches, intr, ii, jj, kk, _ = _scene(frames=4, patches=12)
    assert len(ii) > 4 * 4
    pad = 8  # 12 frames: 144 pairs > 48 edges
    poses_pad = torch.cat([poses, poses[:, :1].expand(-1, pad, -1)], dim=1)
    intr_pad = torch.cat([intr, intr[:, :1].expand(-1, pad, -1)], dim=1)
    results = []
    for p_, k_ in ((poses, intr), (poses_pad, intr_pad)):
        p_ = p_.clone().requires_grad_(True)
        coords, valid, jac = transform(p_, patches, k_, ii, jj, kk, jacobian=True)
        coords.sum().backward()
        results.append((coords, valid, *jac, p_.grad[:, :4]))
    for a, b in zip(*results):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)  # gradients: summed in another order
