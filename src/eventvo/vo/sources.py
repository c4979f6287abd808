"""Update sources: where the tracker's patches and flow revisions come from.

The tracker's bookkeeping (patch graph, keyframes, BA, motion model, trajectory) does not depend
on how patches are chosen and how their flow is predicted. An :class:`UpdateSource` supplies both:

* :meth:`~UpdateSource.extract` chooses the patches of a new voxel grid and keeps whatever it
  needs about that frame in a *slot* (the tracker hands out slot numbers ``0 .. capacity-1`` and
  reuses them once a frame has left its window, so the source's memory is a ring buffer of
  ``capacity`` frames);
* :meth:`~UpdateSource.update` predicts, for a batch of edges, a revision of each patch centre's
  reprojection in the edge's target frame and a confidence, and carries a per-edge hidden state.

:class:`NetworkSource` is DEVO: the network's patchify and its recurrent update operator.
:class:`OracleSource` is built from ground-truth depth and poses (a simulated sequence) and
returns the exact reprojection with weight 1, so that the back-end can be checked without
learning.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from ..errors import TrackingError
from ..model.encoders import feature_size
from ..model.network import DEVONet
from ..rigid import quat_to_matrix


class Edges(NamedTuple):
    """Edges of the patch graph as an update source sees them.

    Attributes:
        ii: (E,) int64 source frame of each edge's patch (index in the tracker's window).
        jj: (E,) int64 target frame (index in the window).
        kk: (E,) int64 patch (index in the window: ``frame * patches_per_frame + p``).
        src_slot: (E,) int64 slot of frame ``ii``.
        dst_slot: (E,) int64 slot of frame ``jj``.
        patch: (E,) int64 index of the patch within its frame (``kk % patches_per_frame``).
    """

    ii: Tensor
    jj: Tensor
    kk: Tensor
    src_slot: Tensor
    dst_slot: Tensor
    patch: Tensor


def patch_grid(centres: np.ndarray, patch_size: int, device: torch.device | str) -> Tensor:
    """Patches of side P around given centres, as :meth:`UpdateSource.extract` returns them.

    Args:
        centres: (M, 2) patch centres x, y at feature resolution (1/4), px.
        patch_size: side P of the patches.
        device: where the patches go.

    Returns:
        (M, 3, P, P) float32: x, y of every patch pixel and inverse depth 1.
    """
    r = patch_size // 2
    steps = np.arange(-r, r + 1, dtype=np.float64)
    centres = np.asarray(centres, np.float64)
    px = np.broadcast_to(centres[:, 0, None, None] + steps[None, None, :], (len(centres), 2 * r + 1, 2 * r + 1))
    py = np.broadcast_to(centres[:, 1, None, None] + steps[None, :, None], px.shape)
    patches = np.stack([px, py, np.ones_like(px)], axis=1).astype(np.float32)
    return torch.from_numpy(patches).to(device)


class UpdateSource(ABC):
    """Patches and flow revisions for the tracker (see the module docstring).

    Attributes:
        hidden_dim: size D of the per-edge hidden state (0: stateless).
        patch_size: side P of the patches.
        bins: temporal bins of the voxel grids it reads.
    """

    hidden_dim: int
    patch_size: int
    bins: int

    @abstractmethod
    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        """Prepare for a new sequence.

        Args:
            capacity: number of slots.
            patches_per_frame: patches M per frame.
            intrinsics: (4,) fx fy cx cy at feature resolution (1/4), on the tracker's device.
            image_size: (height, width) of the voxel grids, px.
        """

    @abstractmethod
    def extract(self, voxel: Tensor, t_us: int, slot: int, generator: torch.Generator) -> Tensor:
        """Choose the patches of a new frame and remember the frame in ``slot``.

        Args:
            voxel: (bins, H, W) normalised voxel grid on the tracker's device.
            t_us: its timestamp, µs.
            slot: where to keep what the source needs about this frame (overwrites the slot).
            generator: source of randomness (seeded by the tracker).

        Returns:
            (M, 3, P, P) patches: x, y at feature resolution (1/4) and inverse depth 1 (the tracker
            sets the depths).
        """

    def frame_time(self, t_us: int) -> int:
        """The time (µs) that the frame just extracted shows, given its grid's timestamp: the
        grid's own for a source that sees only that grid (the default); a source whose image sums
        earlier grids too returns the time its features stand for, which the tracker gives the
        frame's pose."""
        return t_us

    @abstractmethod
    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        """Flow revisions of a batch of edges.

        Args:
            hidden: (E, D) hidden states (zeros for new edges).
            coords: (E, P, P, 2) current reprojection of every patch pixel in the target frame.
            edges: the edges.

        Returns:
            ``hidden`` (E, D), ``delta`` (E, 2): revision of the patch centre's reprojection
            (px, feature resolution; the BA target is ``coords[:, P//2, P//2] + delta``) and
            ``weight`` (E, 2) >= 0, the confidence of each coordinate.
        """


class NetworkSource(UpdateSource):
    """DEVO's network: patchify and the recurrent update operator.

    The matching features of every frame (both correlation pyramid levels), and the matching and
    context features of its patches, live in ring buffers of ``capacity`` slots.

    Args:
        model: the network (its device is used as is).
        sampling: patch-selection method (None: the network's inference default).
        mixed_precision: fp16 autocast on CUDA (the paper's inference); ignored on CPU.
    """

    def __init__(self, model: DEVONet, sampling: str | None = None, mixed_precision: bool = True):
        self.model = model.eval()
        cfg = model.config
        self.hidden_dim = cfg.context_dim
        self.patch_size = cfg.patch_size
        self.bins = cfg.bins
        self.sampling = sampling
        self.mixed_precision = mixed_precision
        self._capacity = 0
        self._per_frame = 0
        self._gmap: Tensor | None = None
        self._imap: Tensor | None = None
        self._levels: list[Tensor] = []

    def _autocast(self, device: torch.device):
        if device.type == "cuda" and self.mixed_precision:
            return torch.autocast("cuda", dtype=torch.float16)
        return contextlib.nullcontext()

    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        self._capacity = capacity
        self._per_frame = patches_per_frame
        self._gmap = self._imap = None
        self._levels = []

    def _allocate(self, gmap: Tensor, imap: Tensor, levels: list[Tensor]) -> None:
        """Ring buffers shaped after the first frame's features."""
        cap, m = self._capacity, self._per_frame
        self._gmap = gmap.new_zeros((cap * m,) + tuple(gmap.shape[1:]))
        self._imap = imap.new_zeros((cap * m, imap.shape[-1]))
        self._levels = [lv.new_zeros((1, cap) + tuple(lv.shape[2:])) for lv in levels]

    @torch.inference_mode()
    def extract(self, voxel: Tensor, t_us: int, slot: int, generator: torch.Generator) -> Tensor:
        m = self._per_frame
        with self._autocast(voxel.device):
            out = self.model.patchify(voxel[None], patches_per_frame=m, method=self.sampling, generator=generator)
            levels = self.model.pyramid(out.fmap[:, None])
        gmap, imap = out.gmap[0], out.imap[0, :, :, 0, 0]
        if self._gmap is None:
            self._allocate(gmap, imap, levels)
        self._gmap[slot * m : (slot + 1) * m] = gmap
        self._imap[slot * m : (slot + 1) * m] = imap
        for ring, level in zip(self._levels, levels):
            ring[0, slot] = level[0, 0]
        return out.patches[0].float()

    @torch.inference_mode()
    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        if self._gmap is None:
            raise TrackingError("update before any frame was extracted")
        phys = edges.src_slot * self._per_frame + edges.patch
        with self._autocast(coords.device):
            corr = self.model.correlation(self._gmap[None], self._levels, coords.permute(0, 3, 1, 2)[None], phys, edges.dst_slot)
            net, delta, weight = self.model.update(
                hidden[None].to(corr.dtype), self._imap[None, phys].to(corr.dtype), corr, edges.ii, edges.jj, edges.kk
            )
        return net[0].float(), delta[0].float(), weight[0].float()


def _true_reprojection(uv: np.ndarray, inv_depth: np.ndarray, pose_i: np.ndarray, pose_j: np.ndarray,
                      intrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project points seen by camera i into camera j.

    Args:
        uv: (E, 2) pixels in camera i, px at the intrinsics' resolution.
        inv_depth: (E,) their inverse z-depth, 1/m (> 0).
        pose_i, pose_j: (E, 7) camera-to-world poses (t, q xyzw).
        intrinsics: (4,) fx fy cx cy.

    Returns:
        (E, 2) pixels in camera j and (E,) bool: the point lies in front of camera j.
    """
    fx, fy, cx, cy = intrinsics
    cam_i = np.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(len(uv))], axis=-1) / inv_depth[:, None]
    world = np.einsum("eab,eb->ea", quat_to_matrix(pose_i[:, 3:]), cam_i) + pose_i[:, :3]
    cam_j = np.einsum("eba,eb->ea", quat_to_matrix(pose_j[:, 3:]), world - pose_j[:, :3])
    z = cam_j[:, 2]
    valid = z > 1e-6
    zs = np.where(valid, z, 1.0)
    return np.stack([fx * cam_j[:, 0] / zs + cx, fy * cam_j[:, 1] / zs + cy], axis=-1), valid


class OracleSource(UpdateSource):
    """Ground-truth flow: the exact reprojection of every patch centre, with weight 1.

    Patches are drawn uniformly among the feature pixels that see a surface. A patch's true 3D
    point comes from the ground-truth inverse depth at its pixel (full-resolution pixel
    ``(4x, 4y)`` of feature pixel ``(x, y)``, the 1/4 intrinsics' convention) and the true pose of
    its frame; the target of an edge is that point projected with the true pose of the target
    frame, and ``delta`` is the target minus the current reprojection. Edges whose point lies
    behind the target camera, or whose patch sees no surface (patches given to :meth:`observe`),
    get weight 0.

    Voxel grids must be stamped exactly at the times of the depth maps (e.g. windows between
    consecutive depth times, stamped at the closing one), and must not be cropped.

    Args:
        stamps_us: (K,) int64 times of the depth maps, µs.
        inv_depth: (K, H, W) inverse z-depth, 1/m (0: no surface).
        poses: (K, 7) camera-to-world poses at ``stamps_us``.
        bins: temporal bins of the voxel grids the tracker is fed.
        patch_size: side P of the patches.
    """

    hidden_dim = 0

    def __init__(self, stamps_us: np.ndarray, inv_depth: np.ndarray, poses: np.ndarray, bins: int = 5,
                 patch_size: int = 3):
        self._index = {int(t): k for k, t in enumerate(np.asarray(stamps_us, np.int64))}
        self._inv_depth = np.asarray(inv_depth, np.float32)
        self._poses = np.asarray(poses, np.float64)
        if self._inv_depth.ndim != 3 or len(self._inv_depth) != len(self._index) or self._poses.shape != (len(self._index), 7):
            raise ValueError("stamps_us (K,), inv_depth (K, H, W) and poses (K, 7) must describe the same K frames")
        self.bins = bins
        self.patch_size = patch_size

    @property
    def frames_seen(self) -> int:
        """Grids extracted or observed since :meth:`reset`."""
        return self._seen

    @classmethod
    def from_simulation(cls, result, bins: int = 5, patch_size: int = 3, **options) -> OracleSource:
        """From a :class:`eventvo.sim.sequence.SimResult` (its depth maps and their poses);
        ``options`` go to the constructor (a subclass's own)."""
        return cls(result.depth_t, result.inv_depth, result.depth_poses, bins, patch_size, **options)

    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        if tuple(image_size) != self._inv_depth.shape[1:]:
            raise TrackingError(
                f"oracle depth maps are {self._inv_depth.shape[2]}x{self._inv_depth.shape[1]} but the voxel grids "
                f"are {image_size[1]}x{image_size[0]} (the oracle needs uncropped grids)"
            )
        self._device = intrinsics.device
        self._seen = 0
        self._intrinsics = intrinsics.double().cpu().numpy()
        self._per_frame = patches_per_frame
        self._centres = np.zeros((capacity, patches_per_frame, 2))
        self._disp = np.zeros((capacity, patches_per_frame))
        self._pose = np.zeros((capacity, 7))

    def _frame(self, t_us: int) -> int:
        k = self._index.get(int(t_us))
        if k is None:
            raise TrackingError(f"the oracle has no depth map at {t_us} µs: stamp the voxel grids at the depth times")
        return k

    def observe(self, t_us: int, slot: int, centres: np.ndarray, generator: torch.Generator) -> None:
        """Remember the ground truth of patches chosen elsewhere (e.g. by a network) in ``slot``,
        so that :meth:`update` gives their true revisions: the true inverse depth at each centre's
        pixel (0 where no surface is seen: such patches' edges get weight 0) and the frame's pose.

        Args:
            t_us: the frame's timestamp, µs (a depth time).
            slot: the frame's slot.
            centres: (M, 2) patch centres x, y at feature resolution (1/4), px.
            generator: unused by the exact oracle (a subclass may draw from it).
        """
        self._seen += 1
        k = self._frame(t_us)
        depth = self._inv_depth[k]
        px = np.clip(np.rint(4 * np.asarray(centres)).astype(np.int64), 0, [depth.shape[1] - 1, depth.shape[0] - 1])
        self._centres[slot] = centres
        self._disp[slot] = depth[px[:, 1], px[:, 0]]
        self._pose[slot] = self._poses[k]

    def extract(self, voxel: Tensor, t_us: int, slot: int, generator: torch.Generator) -> Tensor:
        k = self._frame(t_us)
        height, width = self._inv_depth.shape[1:]
        h, w = feature_size(height, width)
        r = self.patch_size // 2
        ys, xs = np.mgrid[r : h - r, r : w - r]
        disp = self._inv_depth[k][4 * ys, 4 * xs]
        ok = np.flatnonzero((disp > 0).ravel())
        if len(ok) == 0:
            raise TrackingError(f"the oracle's view at {t_us} µs sees no surface")
        pick = torch.randint(len(ok), (self._per_frame,), generator=generator, device=generator.device).cpu().numpy()
        sel = ok[pick]
        cx, cy = xs.ravel()[sel], ys.ravel()[sel]
        centres = np.stack([cx, cy], axis=-1).astype(np.float64)
        self.observe(t_us, slot, centres, generator)
        return patch_grid(centres, self.patch_size, voxel.device)

    def truth(self, coords: Tensor, edges: Edges) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The exact revision of every edge.

        Args:
            coords: (E, P, P, 2) current reprojections of the edges' patches, px at 1/4 resolution.
            edges: the E edges.

        Returns:
            target (E, 2) float64 true reprojection of the patch centre, current (E, 2) float64
            the centre's current reprojection, valid (E,) bool: the patch sees a surface that lies
            in front of the target camera.
        """
        src = edges.src_slot.cpu().numpy()
        dst = edges.dst_slot.cpu().numpy()
        p = edges.patch.cpu().numpy()
        disp = self._disp[src, p]
        seen = disp > 0
        target, front = _true_reprojection(self._centres[src, p], np.where(seen, disp, 1.0), self._pose[src],
                                           self._pose[dst], self._intrinsics)
        c = self.patch_size // 2
        current = coords[:, c, c].double().cpu().numpy()
        return target, current, seen & front

    @staticmethod
    def revisions(target: np.ndarray, current: np.ndarray, valid: np.ndarray, weight: np.ndarray,
                  device: torch.device) -> tuple[Tensor, Tensor]:
        """(E, 2) float32 revisions ``target - current`` (0 where not ``valid``) and (E, 2) float32
        weights from (E,) ``weight``, on ``device``."""
        delta = np.where(valid[:, None], target - current, 0.0)
        weight = np.repeat(weight[:, None], 2, axis=1)
        return torch.from_numpy(delta).float().to(device), torch.from_numpy(weight).float().to(device)

    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        target, current, valid = self.truth(coords, edges)
        delta, weight = self.revisions(target, current, valid, valid.astype(np.float64), coords.device)
        return hidden, delta, weight


__all__ = ["Edges", "NetworkSource", "OracleSource", "UpdateSource", "patch_grid"]
