"""Patch graph bookkeeping against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from eventvo.geometry import flow_mag, se3_exp
from eventvo.vo import PatchGraph

M, P = 3, 3


def frame_patches(f: int) -> torch.Tensor:
    """Patches whose x coordinate encodes the frame (to check where rows end up)."""
    p = torch.zeros(M, 3, P, P)
    p[:, 0] = float(f)
    p[:, 1] = torch.arange(M, dtype=torch.float32)[:, None, None]
    p[:, 2] = 1.0
    return p


def grow(graph: PatchGraph, lifetime: int, frames: int) -> None:
    for f in range(frames):
        graph.push(f, se3_exp(torch.full((6,), 0.01 * f)), frame_patches(f), torch.tensor([10.0, 10.0, 5.0, 5.0]))
        graph.add_edges(*graph.edges_forward(lifetime))
        graph.add_edges(*graph.edges_backward(lifetime))


def expected_edges(frames: int, lifetime: int) -> set[tuple[int, int]]:
    """DEVO's edges after ``frames`` frames: (patch, frame) pairs, brute force."""
    edges = set()
    for n in range(1, frames + 1):  # n frames after adding frame n - 1
        for f in range(max(n - lifetime, 0), n - 1):  # forward: older patches -> newest frame
            edges |= {(f * M + p, n - 1) for p in range(M)}
        for j in range(max(n - lifetime, 0), n):  # backward: newest patches -> recent frames
            edges |= {((n - 1) * M + p, j) for p in range(M)}
    return edges


@pytest.mark.parametrize("lifetime", [1, 2, 4])
def test_edges_are_devos(lifetime):
    g = PatchGraph(capacity=12, patches_per_frame=M, patch_size=P, hidden_dim=2)
    grow(g, lifetime, 9)
    got = list(zip(g.kk.tolist(), g.jj.tolist()))
    assert len(got) == len(set(got))
    assert set(got) == expected_edges(9, lifetime)
    assert torch.equal(g.ii, torch.div(g.kk, M, rounding_mode="floor"))
    assert g.hidden.shape == (len(got), 2) and not g.hidden.any()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 7), min_size=1, max_size=5))
def test_removing_frames_keeps_every_edge_consistent(removals):
    g = PatchGraph(capacity=10, patches_per_frame=M, patch_size=P, hidden_dim=1)
    grow(g, 4, 8)
    g.hidden = torch.arange(g.num_edges, dtype=torch.float32)[:, None]
    frames = list(range(8))  # which original frame sits at each window index
    edges = {int(h): (int(k) // M, int(k) % M, int(j)) for h, k, j in zip(g.hidden[:, 0], g.kk, g.jj)}
    free_before = len(g._free)
    for r in removals:
        if r >= g.n:
            continue
        gone = frames.pop(r)
        g.remove_frame(r)
        edges = {h: e for h, e in edges.items() if gone not in (e[0], e[2])}
    assert g.n == len(frames) and g.grids == frames and len(g._free) == free_before + 8 - len(frames)
    # every surviving edge points at the same original frames and patch as before
    got = {int(h): (frames[int(i)], int(k) % M, frames[int(j)]) for h, i, k, j in zip(g.hidden[:, 0], g.ii, g.kk, g.jj)}
    assert got == edges
    # geometry moved with the frames
    for idx, f in enumerate(frames):
        assert torch.all(g.patches[idx * M : (idx + 1) * M, 0] == f)
        torch.testing.assert_close(g.poses[idx], se3_exp(torch.full((6,), 0.01 * f)))


def test_slots_are_reused_and_bounded():
    g = PatchGraph(capacity=4, patches_per_frame=M, patch_size=P, hidden_dim=0)
    seen = set()
    for f in range(20):
        if g.n == 4:
            g.remove_frame(0)
        seen.add(g.next_slot())
        g.push(f, se3_exp(torch.zeros(6)), frame_patches(f), torch.ones(4))
        assert len(set(g.slots)) == g.n
    assert seen == {0, 1, 2, 3}
    with pytest.raises(RuntimeError, match="full"):
        g.push(99, se3_exp(torch.zeros(6)), frame_patches(0), torch.ones(4))
        g.push(100, se3_exp(torch.zeros(6)), frame_patches(0), torch.ones(4))


def test_edges_view_maps_frames_to_slots():
    g = PatchGraph(capacity=6, patches_per_frame=M, patch_size=P, hidden_dim=0)
    grow(g, 3, 4)
    g.remove_frame(1)
    e = g.edges()
    slots = np.array(g.slots)
    np.testing.assert_array_equal(e.src_slot.numpy(), slots[e.ii.numpy()])
    np.testing.assert_array_equal(e.dst_slot.numpy(), slots[e.jj.numpy()])
    np.testing.assert_array_equal(e.patch.numpy(), e.kk.numpy() % M)


def test_motion_magnitude_averages_both_directions():
    g = PatchGraph(capacity=6, patches_per_frame=M, patch_size=P, hidden_dim=0)
    grow(g, 3, 4)
    poses, patches, intr = g.state()

    def mean_flow(i, j):
        sel = (g.ii == i) & (g.jj == j)
        return float(flow_mag(poses, patches, intr, g.ii[sel], g.jj[sel], g.kk[sel]).mean())

    assert g.motion_magnitude(1, 3) == pytest.approx((mean_flow(1, 3) + mean_flow(3, 1)) / 2)
    g.remove_edges((g.ii == 3) & (g.jj == 1))
    assert g.motion_magnitude(1, 3) == pytest.approx(mean_flow(1, 3))
    assert g.motion_magnitude(0, 3) is None  # beyond the lifetime


def test_motion_magnitude_mixes_full_and_translation_flow_by_beta():
    g = PatchGraph(capacity=6, patches_per_frame=M, patch_size=P, hidden_dim=0)
    grow(g, 3, 4)
    poses, patches, intr = g.state()
    sel = (g.ii == 1) & (g.jj == 3) | (g.ii == 3) & (g.jj == 1)
    args = (poses, patches, intr, g.ii[sel], g.jj[sel], g.kk[sel])
    full, tonly = flow_mag(*args, beta=1.0), flow_mag(*args, beta=0.0)
    assert not torch.allclose(full, tonly)  # the poses rotate: the two flows differ
    for beta in (0.0, 0.3, 1.0):
        expected = g.motion_magnitude(1, 3, 1.0) * beta + g.motion_magnitude(1, 3, 0.0) * (1 - beta)
        assert g.motion_magnitude(1, 3, beta) == pytest.approx(expected, rel=1e-5)
    assert g.motion_magnitude(1, 3) == g.motion_magnitude(1, 3, 0.5)
