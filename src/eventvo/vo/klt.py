"""A front-end without learned weights: Lucas-Kanade feature tracks chained through event images.

:class:`KLTSource` is an :class:`~eventvo.vo.sources.UpdateSource` that needs no network. Every
voxel grid becomes an *event image*: the sum over its temporal bins of the absolute voxel values
(so that an edge looks alike whichever way it moves and whatever its polarity) of the newest grid
and up to ``accumulate - 1`` before it, Gaussian blurred and scaled to 8 bits. How many grids it
sums follows the tracks' motion: fewer while they move fast, so that an edge's smear over the
summed grids, and the lag of its features behind the newest grid, stay within ``smear`` of the
image width. Features are corners of that image (Shi-Tomasi, spread by a minimum distance) and
are tracked grid to grid with pyramidal Lucas-Kanade (OpenCV), starting from the
track's last displacement, and kept only while the forward-backward check holds. Consecutive grids
look alike, so a chain of short steps holds where one alignment across many grids would not.
But a chain keeps every error a step makes, so each chained position is then refined by aligning
the track's *anchor* image (a recent grid's, at most ``anchor_span`` grids old) straight into the
new grid; the anchor moves up to the previous grid when that alignment fails its
forward-backward check or the anchor grows too old, so errors add up only at those moves.

Every track remembers its position in each grid it lived through (a ring of ``memory`` grids).
A new frame's patches are live tracks, the oldest first within each cell of a grid over the image
so that they cover it; an edge (patch of frame i, target frame j) is answered with the track's
position in j, forwards or backwards in time alike, and weight 0 where the track did not live
in j. The source keeps its own count of the grids it was given, so grids the tracker drops (the
motion probe) or frames it removes (keyframing) still serve as links of the chains.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor

from ..errors import ConfigError, TrackingError
from ..model.encoders import feature_size
from .sources import Edges, UpdateSource, patch_grid

#: No track (a patch that found no feature, or a track row that has been reused).
NO_TRACK = -1

#: Margin of the image span's changes: one grid fewer once the smear exceeds its bound by this
#: factor, one more once the longer span would stay below the bound by it, so that a motion
#: near the bound does not switch the images' span (and the features' lag) back and forth.
SPAN_MARGIN = 1.25


@dataclass
class KLTConfig:
    """Settings of :class:`KLTSource` (pixels at full resolution).

    Attributes:
        accumulate: grids summed into each event image at most (the newest and those before it):
            consecutive images then share most of their events and look alike, so tracks live
            longer; the image's features lag the newest grid by about half of that span.
        smear: the most the live tracks' median motion may add up to over the grids of one event
            image, as a share of the image width (1/60: 4 px at 240 px, so that a sensor of
            another size makes the same choice on the same motion): faster motion gets fewer grids
            per image (down to one), so that an edge's smear, and the lag of its features, stay
            short; 0 always sums ``accumulate``.
        blur_sigma: standard deviation of the Gaussian blur of the event image, px.
        window: side of the Lucas-Kanade window, px (odd).
        levels: pyramid levels above the full-resolution image.
        iterations: Lucas-Kanade iterations per level.
        max_fb_px: a step is kept when tracking it back lands within this of its start, px.
        min_distance: minimum distance between features, px.
        quality: Shi-Tomasi quality level (share of the strongest corner response).
        max_features: live features at most.
        cells: (rows, cols) grid over the image that spreads each frame's patches.
        border: features closer than this to the border are dropped, px.
        memory: grids a track remembers its positions for (must cover the tracker's window).
        anchor_span: grids a track's anchor image is kept for: every step chained from the
            previous grid is refined by aligning the anchor image directly into the new one, so
            that the chain's small per-step errors do not add up; the anchor moves to the
            previous grid when that alignment fails its forward-backward check or grows too old.
        fb_sigma: forward-backward error (px) at which an edge's weight halves.
        robust_px: revision (px at 1/4 resolution) at which an edge's weight halves (Cauchy).
    """

    accumulate: int = 3
    smear: float = 1 / 60
    blur_sigma: float = 1.0
    window: int = 15
    levels: int = 2
    iterations: int = 10
    max_fb_px: float = 0.5
    min_distance: float = 7.0
    quality: float = 0.01
    max_features: int = 200
    cells: tuple[int, int] = (4, 4)
    border: float = 4.0
    memory: int = 96
    anchor_span: int = 16
    fb_sigma: float = 0.25
    robust_px: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 5 or self.window % 2 == 0:
            raise ConfigError(f"window must be an odd integer >= 5, got {self.window!r}")
        for name in ("accumulate", "levels", "iterations", "max_features", "memory", "anchor_span"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < (0 if name == "levels" else 1):
                raise ConfigError(f"{name} must be a {'non-negative' if name == 'levels' else 'positive'} integer, "
                                  f"got {value!r}")
        for name in ("blur_sigma", "max_fb_px", "min_distance", "fb_sigma", "robust_px"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.smear < 1:
            raise ConfigError(f"smear must lie in [0, 1) (a share of the image width), got {self.smear}")
        if not 0 < self.quality < 1 or self.border < 0:
            raise ConfigError(f"quality must lie in (0, 1) and border be >= 0, got {self.quality} and {self.border}")
        if self.anchor_span > self.memory:
            raise ConfigError(f"anchor_span ({self.anchor_span}) must not exceed memory ({self.memory})")
        if len(self.cells) != 2 or min(self.cells) < 1:
            raise ConfigError(f"cells must be two positive integers, got {self.cells!r}")


def event_image(voxels: list[np.ndarray], blur_sigma: float) -> np.ndarray:
    """8-bit event image of consecutive voxel grids: the square root of the sum of their |bins|,
    blurred, scaled so that its 99th percentile over the pixels with events maps to 255.

    Args:
        voxels: (bins, H, W) voxel grids (any scale), e.g. the newest grid and those before it.
        blur_sigma: Gaussian blur, px.

    Returns:
        (H, W) uint8 image (all zeros for empty grids).
    """
    # the square root keeps a few busy pixels from dominating the image's contrast
    img = np.sqrt(sum(np.abs(v).sum(axis=0, dtype=np.float32) for v in voxels))
    img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    seen = img[img > 0]
    if seen.size == 0:
        return np.zeros(img.shape, np.uint8)
    scale = float(np.percentile(seen, 99))
    return np.clip(img * (255.0 / scale), 0, 255).astype(np.uint8)


def spread_selection(points: np.ndarray, age: np.ndarray, count: int, size: tuple[int, int], cells: tuple[int, int],
                     tiebreak: np.ndarray) -> np.ndarray:
    """Indices of at most ``count`` points, taken round-robin over the cells of a grid, the oldest
    first within each cell (ties broken by ``tiebreak``).

    Args:
        points: (N, 2) x, y, px.
        age: (N,) grids each point has lived.
        count: how many to take.
        size: (height, width) of the image, px.
        cells: (rows, cols) of the grid.
        tiebreak: (N,) random keys.

    Returns:
        (min(count, N),) int64 indices, in the order taken.
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, np.int64)
    rows, cols = cells
    cy = np.clip((points[:, 1] * rows / size[0]).astype(np.int64), 0, rows - 1)
    cx = np.clip((points[:, 0] * cols / size[1]).astype(np.int64), 0, cols - 1)
    cell = cy * cols + cx
    order = np.lexsort((tiebreak, -age, cell))  # by cell, then oldest, then random
    sorted_cell = cell[order]
    first = np.searchsorted(sorted_cell, sorted_cell, side="left")
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n) - first
    pick = np.lexsort((tiebreak, rank))  # round r of every cell before round r + 1
    return pick[:count]


class KLTSource(UpdateSource):
    """Chained Lucas-Kanade tracks on event images (see the module docstring); no weights needed.

    Args:
        bins: temporal bins of the voxel grids.
        patch_size: side P of the patches.
        config: tracking settings (default :class:`KLTConfig`).
    """

    hidden_dim = 0

    def __init__(self, bins: int = 5, patch_size: int = 3, config: KLTConfig | None = None):
        self.bins = bins
        self.patch_size = patch_size
        self.config = config if config is not None else KLTConfig()

    def reset(self, capacity: int, patches_per_frame: int, intrinsics: Tensor, image_size: tuple[int, int]) -> None:
        cfg = self.config
        height, width = image_size
        smallest = max(cfg.window, 4 * self.patch_size, int(2 * cfg.border) + 1)
        if height < smallest or width < smallest:
            raise TrackingError(
                f"the sensor ({width}x{height}) is smaller than the feature tracker's {smallest}x{smallest} px "
                f"window: it needs at least {smallest} px each way"
            )
        if cfg.memory <= capacity:
            raise ConfigError(f"memory ({cfg.memory}) must exceed the tracker's capacity ({capacity} frames)")
        self._size = (height, width)
        self._bounds = feature_size(height, width)
        self._per_frame = patches_per_frame
        self._rows = 64 * cfg.max_features  # track rows; a row is reused after this many new tracks
        self._pos = np.full((self._rows, cfg.memory, 2), np.nan, np.float32)
        self._cum = np.zeros((self._rows, cfg.memory), np.float64)  # summed squared fb errors since birth
        self._id = np.full(self._rows, NO_TRACK, np.int64)
        self._born = np.zeros(self._rows, np.int64)
        self._anchor = np.zeros(self._rows, np.int64)  # grid of each track's anchor image
        self._images: list[np.ndarray | None] = [None] * cfg.anchor_span  # by grid % anchor_span
        self._next_id = 0
        self._live = np.zeros(0, np.int64)  # ids of the live tracks
        self._step = np.zeros((0, 2), np.float32)  # their last displacement, px
        self._grid = -1  # grids extracted since the reset
        # the last grids: (stamp µs, sum of |bins|, (bins, H, W) grid)
        self._recent: collections.deque[tuple[int, float, np.ndarray]] = collections.deque(maxlen=cfg.accumulate)
        self._span = cfg.accumulate  # grids in the current event image
        self._motion = 0.0  # median displacement of the tracks at the last grid, px
        self._slot_grid = np.full(capacity, -1, np.int64)
        self._slot_tracks = np.full((capacity, patches_per_frame), NO_TRACK, np.int64)

    # -- tracking ------------------------------------------------------------------------------

    def _lk(self, prev: np.ndarray, nxt: np.ndarray, pts: np.ndarray, guess: np.ndarray, levels: int | None = None):
        cfg = self.config
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.iterations, 0.01)
        out, status, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, pts.reshape(-1, 1, 2), guess.reshape(-1, 1, 2).copy(),
                                                  winSize=(cfg.window, cfg.window),
                                                  maxLevel=cfg.levels if levels is None else levels,
                                                  criteria=criteria, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        return out.reshape(-1, 2), status.reshape(-1).astype(bool)

    def _there_and_back(self, prev: np.ndarray, nxt: np.ndarray, pts: np.ndarray, guess: np.ndarray,
                        levels: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Track ``pts`` (N, 2) of ``prev`` into ``nxt`` from ``guess`` and back again.

        Returns:
            (N, 2) positions in ``nxt``, (N,) forward-backward error (px) and (N,) bool: both
            directions converged, the error is below ``max_fb_px`` and the position is inside.
        """
        out, ok_f = self._lk(prev, nxt, pts, guess, levels)
        back, ok_b = self._lk(nxt, prev, out, pts, levels)
        fb = np.linalg.norm(back - pts, axis=1)
        good = ok_f & ok_b & np.isfinite(fb) & (fb < self.config.max_fb_px) & self._inside(out)
        return out, fb, good

    def _inside(self, pts: np.ndarray) -> np.ndarray:
        b = self.config.border
        h, w = self._size
        return (pts[:, 0] >= b) & (pts[:, 1] >= b) & (pts[:, 0] <= w - 1 - b) & (pts[:, 1] <= h - 1 - b)

    def _advance(self, image: np.ndarray) -> None:
        """Track the live features from the previous grid into this one (column ``self._grid``),
        given this grid's event image."""
        previous = self._images[(self._grid - 1) % self.config.anchor_span]
        if previous is None or self._live.size == 0:
            self._live, self._step = self._live[:0], self._step[:0]
            return
        col_prev, col = (self._grid - 1) % self.config.memory, self._grid % self.config.memory
        rows = self._live % self._rows
        start = self._pos[rows, col_prev]
        fwd, fb, keep = self._there_and_back(previous, image, start, start + self._step)
        rows, fwd, start = rows[keep], fwd[keep], start[keep]
        cum = self._cum[rows, col_prev] + fb[keep].astype(np.float64) ** 2
        self._refine(image, rows, fwd, cum)
        self._pos[rows, col] = fwd
        self._cum[rows, col] = cum
        self._step = fwd - start
        self._live = self._live[keep]
        if len(fwd):
            self._motion = float(np.median(np.linalg.norm(self._step, axis=1)))

    def _update_span(self) -> None:
        """Grids in the next event image: fewer while the tracks' motion over the span would exceed
        ``smear`` of the image width, more again once it would not (by :data:`SPAN_MARGIN`)."""
        cfg = self.config
        bound = cfg.smear * self._size[1]  # px
        if bound <= 0:
            return
        if self._span > 1 and self._span * self._motion > bound * SPAN_MARGIN:
            self._span -= 1
        elif self._span < cfg.accumulate and (self._span + 1) * self._motion * SPAN_MARGIN < bound:
            self._span += 1

    def _refine(self, image: np.ndarray, rows: np.ndarray, pts: np.ndarray, cum: np.ndarray) -> None:
        """Align each track's anchor image into this grid's ``image`` from the chained positions ``pts``
        (updated in place, as is ``cum``, the summed squared fb errors since birth); tracks whose
        alignment fails, or whose anchor is too old, are re-anchored at the previous grid."""
        cfg = self.config
        grid, mem = self._grid, cfg.memory
        anchor = self._anchor[rows]
        stale = (grid - anchor > cfg.anchor_span - 1) | (anchor >= grid - 1)
        for a in np.unique(anchor[~stale]):
            sel = np.flatnonzero((anchor == a) & ~stale)
            ref = self._images[a % cfg.anchor_span]
            base = self._pos[rows[sel], a % mem]
            # the chained position is within a fraction of a pixel: no pyramid is needed
            out, fb, good = self._there_and_back(ref, image, base, pts[sel], levels=0)
            # an answer far from the chain's is another match, not a correction of its drift
            good &= np.linalg.norm(out - pts[sel], axis=1) < cfg.max_fb_px * 4
            pts[sel[good]] = out[good]
            cum[sel[good]] = self._cum[rows[sel[good]], a % mem] + fb[good].astype(np.float64) ** 2
            stale[sel[~good]] = True
        self._anchor[rows[stale & (anchor < grid - 1)]] = grid - 1

    def _detect(self, image: np.ndarray) -> None:
        """New features where the image has corners and no live feature is near."""
        cfg = self.config
        room = cfg.max_features - self._live.size
        if room <= 0:
            return
        mask = np.full(image.shape, 255, np.uint8)
        col = self._grid % cfg.memory
        r = int(np.ceil(cfg.min_distance))
        for x, y in np.rint(self._pos[self._live % self._rows, col]).astype(np.int64):
            cv2.circle(mask, (int(x), int(y)), r, 0, -1)
        b = int(np.ceil(cfg.border))
        mask[:b], mask[-b - 1 :], mask[:, :b], mask[:, -b - 1 :] = 0, 0, 0, 0
        found = cv2.goodFeaturesToTrack(image, room, cfg.quality, cfg.min_distance, mask=mask, blockSize=5)
        if found is None:
            return
        pts = found.reshape(-1, 2).astype(np.float32)
        ids = np.arange(self._next_id, self._next_id + len(pts), dtype=np.int64)
        self._next_id += len(pts)
        rows = ids % self._rows
        self._pos[rows] = np.nan
        self._cum[rows] = 0.0
        self._id[rows] = ids
        self._born[rows] = self._grid
        self._anchor[rows] = self._grid
        self._pos[rows, col] = pts
        self._live = np.concatenate([self._live, ids])
        self._step = np.concatenate([self._step, np.zeros((len(pts), 2), np.float32)])

    def extract(self, voxel: Tensor, t_us: int, slot: int, generator: torch.Generator) -> Tensor:
        cfg = self.config
        grid = voxel.detach().float().cpu().numpy()
        self._recent.append((int(t_us), float(np.abs(grid).sum(dtype=np.float64)), grid))
        self._update_span()
        image = event_image([g for _, _, g in self._summed()], cfg.blur_sigma)
        self._grid += 1
        self._pos[:, self._grid % cfg.memory] = np.nan  # the column of the grid `memory` ago
        self._advance(image)
        self._detect(image)
        self._images[self._grid % cfg.anchor_span] = image
        m = self._per_frame
        col = self._grid % cfg.memory
        rows = self._live % self._rows
        pts = self._pos[rows, col]
        tiebreak = torch.rand(len(pts), generator=generator, device=generator.device).cpu().numpy()
        pick = spread_selection(pts, self._grid - self._born[rows], m, self._size, cfg.cells, tiebreak)
        tracks = np.full(m, NO_TRACK, np.int64)
        tracks[: len(pick)] = self._live[pick]
        centres = np.empty((m, 2), np.float64)
        centres[: len(pick)] = pts[pick] / 4.0
        # patches without a feature sit at the centre of the image; their edges get weight 0
        centres[len(pick) :] = [(self._bounds[1] - 1) / 2.0, (self._bounds[0] - 1) / 2.0]
        self._slot_grid[slot] = self._grid
        self._slot_tracks[slot] = tracks
        return patch_grid(centres, self.patch_size, voxel.device)

    def frame_time(self, t_us: int) -> int:
        """The mean timestamp of the grids summed into the newest event image, weighted by what
        each adds to it (the sum of its |bins|): an image of three grids shows an edge about one
        grid behind the newest, and the chained positions, hence the frame's pose, stand for that
        time (``t_us`` if :meth:`extract` has not seen a grid)."""
        summed = self._summed()
        mass = sum(m for _, m, _ in summed)
        if not mass > 0:
            return t_us
        return int(round(sum(t * m for t, m, _ in summed) / mass))

    def _summed(self) -> list[tuple[int, float, np.ndarray]]:
        """The grids of the newest event image: the last ``_span`` of :attr:`_recent`."""
        return list(self._recent)[-self._span :]

    def update(self, hidden: Tensor, coords: Tensor, edges: Edges) -> tuple[Tensor, Tensor, Tensor]:
        cfg = self.config
        src = edges.src_slot.cpu().numpy()
        src_grid = self._slot_grid[src]
        dst_grid = self._slot_grid[edges.dst_slot.cpu().numpy()]
        track = self._slot_tracks[src, edges.patch.cpu().numpy()]
        rows = np.where(track >= 0, track, 0) % self._rows
        # both grids must still be in the ring (their columns not yet reused)
        recent = (np.minimum(src_grid, dst_grid) >= 0) & (self._grid - np.minimum(src_grid, dst_grid) < cfg.memory)
        known = (track >= 0) & (self._id[rows] == track) & recent
        col = np.where(known, dst_grid, 0) % cfg.memory
        target = self._pos[rows, col].astype(np.float64) / 4.0
        valid = known & np.isfinite(target).all(axis=1)
        c = self.patch_size // 2
        current = coords[:, c, c].double().cpu().numpy()
        delta = np.where(valid[:, None], target - current, 0.0)
        # the forward-backward error accumulated along the chain between the two grids
        fb = self._chain_error(rows, src_grid, dst_grid, valid)
        weight = np.where(valid, 1.0 / (1.0 + (fb / cfg.fb_sigma) ** 2), 0.0)
        # Cauchy weights on the revision: called before every BA step, this is iteratively
        # reweighted least squares, so a drifted track stops pulling once the others agree
        weight = weight / (1.0 + (np.linalg.norm(delta, axis=1) / cfg.robust_px) ** 2)
        weight = np.repeat(weight[:, None], 2, axis=1)
        dev = coords.device
        return hidden, torch.from_numpy(delta).float().to(dev), torch.from_numpy(weight).float().to(dev)

    def _chain_error(self, rows: np.ndarray, src_grid: np.ndarray, dst_grid: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(E,) root sum of squares of the forward-backward errors of the steps between the grids
        of each edge's source and target frames (0 for invalid edges)."""
        mem = self.config.memory
        a = self._cum[rows, np.where(valid, src_grid, 0) % mem]
        b = self._cum[rows, np.where(valid, dst_grid, 0) % mem]
        return np.where(valid, np.sqrt(np.abs(a.astype(np.float64) - b)), 0.0)


#: The VO preset that goes with :class:`KLTSource` (see :data:`eventvo.vo.config.PRESETS`).
PRESET = "classical"


def default_source() -> tuple[KLTSource, str]:
    """The front-end used when no trained weights are given, and the name of its VO preset."""
    return KLTSource(), PRESET


__all__ = ["KLTConfig", "PRESET", "default_source", "KLTSource", "event_image", "spread_selection"]
