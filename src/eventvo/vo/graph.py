"""The patch graph: a sliding window of frames, their patches, and the edges between them.

Frames in the window are numbered ``0 .. n-1`` from the oldest; patch ``k`` belongs to frame
``k // M`` (M patches per frame). An edge ``(kk, jj)`` connects patch ``kk`` (from frame
``ii = kk // M``) with frame ``jj`` and carries a hidden state. Poses are world-to-camera SE(3)
``(tx, ty, tz, qx, qy, qz, qw)`` as the BA expects.

Memory is bounded: the window holds at most ``capacity`` frames. Frames leave it through
:meth:`PatchGraph.remove_frame`: from the front once no edge refers to them (the tracker then
keeps their final pose), or from the middle when the keyframe test removes them; either way
their slot (the index of their features in the update source's ring buffer) is freed for a new
frame. Only the geometry (poses,
patches, intrinsics: a few kB per frame) is shifted when a frame leaves; features stay in their
slots.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..geometry.lie import se3_identity
from ..geometry.projective import flow_mag, point_cloud, transform
from .sources import Edges


class PatchGraph:
    """Frames, patches and edges of the tracker's window.

    Args:
        capacity: most frames held at once.
        patches_per_frame: patches M per frame.
        patch_size: side P of the patches.
        hidden_dim: size of each edge's hidden state.
        device: where every tensor lives.

    Attributes:
        n: frames in the window.
        poses: (capacity, 7) world-to-camera poses (rows ``:n`` in use).
        patches: (capacity * M, 3, P, P) patches: x, y (px, 1/4 resolution), inverse depth.
        intrinsics: (capacity, 4) fx fy cx cy at 1/4 resolution.
        grids: (n,) grid index (the tracker's input counter) of every frame.
        slots: (n,) feature slot of every frame.
        ii, jj, kk: (E,) int64 edges; hidden: (E, hidden_dim) their states.
    """

    def __init__(self, capacity: int, patches_per_frame: int, patch_size: int, hidden_dim: int,
                 device: torch.device | str = "cpu"):
        self.capacity = capacity
        self.M = patches_per_frame
        self.P = patch_size
        self.device = torch.device(device)
        self.poses = se3_identity(capacity, device=self.device)
        self.patches = torch.zeros(capacity * patches_per_frame, 3, patch_size, patch_size, device=self.device)
        self.intrinsics = torch.zeros(capacity, 4, device=self.device)
        self.grids: list[int] = []
        self.slots: list[int] = []
        self._free = list(range(capacity - 1, -1, -1))
        empty = torch.zeros(0, dtype=torch.long, device=self.device)
        self.ii, self.jj, self.kk = empty, empty.clone(), empty.clone()
        self.hidden = torch.zeros(0, hidden_dim, device=self.device)

    @property
    def n(self) -> int:
        return len(self.grids)

    @property
    def m(self) -> int:
        """Patches in the window."""
        return self.n * self.M

    @property
    def num_edges(self) -> int:
        return self.ii.numel()

    # -- frames ---------------------------------------------------------------------------------

    def next_slot(self) -> int:
        """The slot the next :meth:`push` will use (the window must not be full)."""
        if not self._free:
            raise RuntimeError("patch graph is full: retire frames before pushing")
        return self._free[-1]

    def push(self, grid: int, pose: Tensor, patches: Tensor, intrinsics: Tensor) -> int:
        """Append a frame (in :meth:`next_slot`); returns its index ``n - 1``."""
        slot = self.next_slot()
        self._free.pop()
        f = self.n
        self.poses[f] = pose
        self.patches[f * self.M : (f + 1) * self.M] = patches
        self.intrinsics[f] = intrinsics
        self.grids.append(grid)
        self.slots.append(slot)
        return f

    def pop(self) -> None:
        """Remove the newest frame and its edges (a frame that failed the motion probe)."""
        self._drop(self.n - 1)

    def remove_frame(self, k: int) -> None:
        """Remove frame ``k`` and every edge touching it; later frames move down by one."""
        self._drop(k)

    def _drop(self, k: int) -> None:
        touching = (self.ii == k) | (self.jj == k)
        self.remove_edges(touching)
        later = self.ii > k
        self.kk = torch.where(later, self.kk - self.M, self.kk)
        self.ii = torch.where(later, self.ii - 1, self.ii)
        self.jj = torch.where(self.jj > k, self.jj - 1, self.jj)
        n, M = self.n, self.M
        if k < n - 1:
            self.poses[k : n - 1] = self.poses[k + 1 : n].clone()
            self.patches[k * M : (n - 1) * M] = self.patches[(k + 1) * M : n * M].clone()
            self.intrinsics[k : n - 1] = self.intrinsics[k + 1 : n].clone()
        self._free.append(self.slots.pop(k))
        self.grids.pop(k)

    def referenced(self, f: int) -> bool:
        """Whether any edge starts or ends in frame ``f``."""
        return bool(((self.ii == f) | (self.jj == f)).any())

    def frame_points(self, f: int) -> Tensor:
        """(M, 3) world coordinates of frame ``f``'s patch centres (rows with inverse depth <= 0 are NaN)."""
        c = self.P // 2
        sl = slice(f * self.M, (f + 1) * self.M)
        pts = point_cloud(self.poses[None, : self.n], self.patches[None, sl, :, c : c + 1, c : c + 1],
                          self.intrinsics[None, : self.n],
                          torch.full((self.M,), f, dtype=torch.long, device=self.device))
        pts = pts[0, :, 0, 0]
        return torch.where(self.patches[sl, 2, c, c, None] > 0, pts, torch.full_like(pts, float("nan")))

    # -- edges ----------------------------------------------------------------------------------

    def add_edges(self, kk: Tensor, jj: Tensor) -> None:
        """Append edges from patches ``kk`` to frames ``jj`` with zero hidden states."""
        self.kk = torch.cat([self.kk, kk])
        self.jj = torch.cat([self.jj, jj])
        self.ii = torch.cat([self.ii, torch.div(kk, self.M, rounding_mode="floor")])
        self.hidden = torch.cat([self.hidden, self.hidden.new_zeros(kk.numel(), self.hidden.shape[1])])

    def remove_edges(self, mask: Tensor) -> None:
        """Drop the edges where ``mask`` (E,) is True."""
        keep = ~mask
        self.ii, self.jj, self.kk, self.hidden = self.ii[keep], self.jj[keep], self.kk[keep], self.hidden[keep]

    def edges_forward(self, lifetime: int) -> tuple[Tensor, Tensor]:
        """(kk, jj): the patches of frames ``n - lifetime .. n - 2`` to the newest frame."""
        n, M = self.n, self.M
        kk = torch.arange(M * max(n - lifetime, 0), M * max(n - 1, 0), device=self.device)
        return kk, torch.full_like(kk, n - 1)

    def edges_backward(self, lifetime: int) -> tuple[Tensor, Tensor]:
        """(kk, jj): the newest frame's patches to frames ``n - lifetime .. n - 1`` (itself included)."""
        n, M = self.n, self.M
        kk = torch.arange(M * (n - 1), M * n, device=self.device)
        jj = torch.arange(max(n - lifetime, 0), n, device=self.device)
        return kk.repeat_interleave(jj.numel()), jj.repeat(kk.numel())

    def edges(self, kk: Tensor | None = None, jj: Tensor | None = None) -> Edges:
        """The graph's edges (or the given ones) with their frames' slots, for an update source."""
        if kk is None:
            kk, jj, ii = self.kk, self.jj, self.ii
        else:
            ii = torch.div(kk, self.M, rounding_mode="floor")
        slots = torch.tensor(self.slots, dtype=torch.long, device=self.device)
        return Edges(ii, jj, kk, slots[ii], slots[jj], kk % self.M)

    # -- geometry -------------------------------------------------------------------------------

    def state(self) -> tuple[Tensor, Tensor, Tensor]:
        """Batched views for the BA: poses (1, n, 7), patches (1, n*M, 3, P, P), intrinsics (1, n, 4)."""
        n = self.n
        return self.poses[None, :n], self.patches[None, : n * self.M], self.intrinsics[None, :n]

    def set_state(self, poses: Tensor, patches: Tensor) -> None:
        """Write back (1, n, 7) poses and (1, n*M, 3, P, P) patches."""
        n = self.n
        self.poses[:n] = poses[0]
        self.patches[: n * self.M] = patches[0]

    def reproject(self, kk: Tensor | None = None, jj: Tensor | None = None) -> Tensor:
        """(E, P, P, 2) reprojection of every pixel of the edges' patches (default: all edges)."""
        if kk is None:
            kk, jj, ii = self.kk, self.jj, self.ii
        else:
            ii = torch.div(kk, self.M, rounding_mode="floor")
        poses, patches, intrinsics = self.state()
        coords, _ = transform(poses, patches, intrinsics, ii, jj, kk)
        return coords[0]

    def motion_magnitude(self, i: int, j: int, beta: float = 0.5) -> float | None:
        """Mean flow (px) between frames ``i`` and ``j`` for the keyframe test: the average of
        the mean flow of ``i``'s patches into ``j`` and of ``j``'s into ``i`` (DEVO's test); one
        direction alone when the other has no edges, None when neither has. The flow is
        ``beta * |full flow| + (1 - beta) * |flow of the translation alone|`` (DEVO: 0.5)."""
        fwd = (self.ii == i) & (self.jj == j)
        bwd = (self.ii == j) & (self.jj == i)
        sel = fwd | bwd
        if not bool(sel.any()):
            return None
        poses, patches, intrinsics = self.state()
        flow = flow_mag(poses, patches, intrinsics, self.ii[sel], self.jj[sel], self.kk[sel], beta=beta)[0]
        forward = fwd[sel]
        means = [flow[m].mean() for m in (forward, ~forward) if bool(m.any())]
        return float(sum(means) / len(means))


__all__ = ["PatchGraph"]
