"""Patch selection: score maps and the paper's sampling methods.

A *score map* S (B, hs, ws) rates every candidate patch centre of a voxel grid. Both sources here
are aligned the same way with the 1/4-resolution feature map (h, w): map pixel (x, y) is feature
pixel (x + 1, y + 1), so every map pixel is the centre of a 3x3 patch inside the feature map.

- :class:`Scorer`, the learned patch selection network (``patchify.scorer``): four unpadded 3x3
  convolutions, 4x4 max-pool, sigmoid; (H, W) -> (floor((H - 8) / 4), floor((W - 8) / 4)),
  that is (h - 2, w - 2) for sizes divisible by 4.
- :func:`event_gradient`: gradient magnitude of the bin-summed voxel grid, 4x4 average-pooled and
  cropped to the same alignment (DPVO's "gradient bias", DEVO's ``gradient`` baseline).

Every sampling method returns integer *map* coordinates (x, y), each (B, M), inside the map:

- ``random``: uniform positions (DPVO; the scores are ignored).
- ``3p_random``: 3M uniform candidates, the M best scored are kept (training in the paper).
- ``top_p``: 4x4 max-pool with argmax, the M / G highest pooled cells per grid cell.
- ``multinomial``: M / G distinct pixels per grid cell drawn with probability ~ score.
- ``pooled_multinomial``: 4x4 average pool, M / G distinct pooled cells per grid cell drawn by
  their mean score, then one pixel inside each drawn 4x4 window drawn by its scores (the paper's
  default at inference).

G = grid² cells, ordered top-left, top-right, bottom-left, bottom-right; the returned patches
are interleaved (draw 0 of every cell, then draw 1 of every cell, ...) as in the official code.
All randomness comes from the optional ``generator`` (which must live on the score map's device),
and the random draws are made in the same order as the official code, so the same generator
state gives the same patches.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import ConfigError

#: Side of the pooling window of ``top_p`` and ``pooled_multinomial``.
POOL = 4
#: Added to the sampling weights so that a cell or window of zero scores can still be drawn.
WEIGHT_EPS = 1e-7


class Scorer(nn.Module):
    """Learned score map: voxel grid (B, bins, H, W) -> scores in (0, 1), (B, (H-8)//4, (W-8)//4).

    Args:
        bins: input channels.
        dims: widths of the three hidden convolutions (the paper: 8, 16, 32).
    """

    def __init__(self, bins: int = 5, dims: tuple[int, ...] = (8, 16, 32)):
        super().__init__()
        widths = (bins, *dims)
        layers: list[nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:]):
            layers += [nn.Conv2d(a, b, kernel_size=3), nn.ReLU(inplace=True)]
        layers += [nn.Conv2d(widths[-1], 1, kernel_size=3), nn.MaxPool2d(kernel_size=POOL, stride=POOL)]
        self.scorer = nn.Sequential(*layers)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, voxel: Tensor) -> Tensor:
        return torch.sigmoid(self.scorer(voxel)[:, 0])


def event_gradient(voxel: Tensor) -> Tensor:
    """Event-gradient score map of a voxel grid (B, bins, H, W) -> (B, h - 2, w - 2), h = ceil(H/4).

    Magnitude of the forward differences of the bin-summed grid, 4x4 average-pooled (pooled pixel
    i covers full-resolution pixels 4i..4i+3, like feature pixel i), then cropped by one pooled
    pixel on each side so that map pixel (x, y) is feature pixel (x + 1, y + 1) as for the scorer.
    """
    image = voxel.sum(dim=1)
    dx = image[:, :-1, 1:] - image[:, :-1, :-1]
    dy = image[:, 1:, :-1] - image[:, :-1, :-1]
    g = F.avg_pool2d(torch.sqrt(dx**2 + dy**2)[:, None], POOL, POOL)[:, 0]
    h, w = -(-voxel.shape[-2] // POOL), -(-voxel.shape[-1] // POOL)
    return g[:, 1 : h - 1, 1 : w - 1]


def gather_scores(score_map: Tensor, x: Tensor, y: Tensor) -> Tensor:
    """Scores (B, M) at map coordinates x, y (B, M); differentiable w.r.t. the map."""
    b = torch.arange(score_map.shape[0], device=score_map.device)[:, None]
    return score_map[b, y, x]


def select_patches(
    score_map: Tensor,
    count: int,
    method: str,
    *,
    grid: int = 2,
    shift_quirk: bool = True,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Choose ``count`` patch centres per map with one of the paper's methods.

    Args:
        score_map: (B, hs, ws) non-negative scores.
        count: patches M per map; a multiple of grid² for the grid methods.
        method: one of ``random``, ``3p_random``, ``top_p``, ``multinomial``, ``pooled_multinomial``.
        grid: grid cells per side for the grid methods (1: no grid).
        shift_quirk: see :func:`pooled_multinomial`.
        generator: source of randomness, on the map's device.

    Returns:
        x, y: (B, M) int64 map coordinates, 0 <= x < ws, 0 <= y < hs.
    """
    b, hs, ws = score_map.shape
    if method == "random":
        return random_positions(b, hs, ws, count, device=score_map.device, generator=generator)
    if method == "3p_random":
        return three_p_random(score_map, count, generator=generator)
    if method not in ("top_p", "multinomial", "pooled_multinomial"):
        raise ConfigError(f"unknown sampling method {method!r}")
    if count % (grid * grid):
        raise ConfigError(
            f"{method} on a {grid}x{grid} grid needs patches_per_frame divisible by {grid * grid}, got {count}"
        )
    factor = grid * (POOL if method != "multinomial" else 1)
    pad_h, pad_w = (-hs) % factor, (-ws) % factor
    candidates = (hs + pad_h) * (ws + pad_w) // (factor * factor)
    if count // (grid * grid) > candidates:
        most = candidates * grid * grid
        raise ConfigError(
            f"the sensor is too small for {count} patches per frame: {method} draws {count // (grid * grid)} "
            f"distinct patches in each cell of a {grid}x{grid} grid, which holds only {candidates} candidates on "
            f"this {ws}x{hs} score map (about 1/4 of the sensor); use --set patches_per_frame={most} or fewer"
        )
    top, left = pad_h // 2, pad_w // 2
    padded = F.pad(score_map, (left, pad_w - left, top, pad_h - top))
    if method == "top_p":
        x, y = top_p(padded, count, grid)
    elif method == "multinomial":
        x, y = multinomial(padded, count, grid, generator=generator)
    else:
        x, y = pooled_multinomial(padded, count, grid, shift_quirk=shift_quirk, generator=generator)
    return (x - left).clamp(0, ws - 1), (y - top).clamp(0, hs - 1)


def random_positions(
    batch: int, height: int, width: int, count: int, *, device: torch.device, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """Uniform positions x, y (batch, count) in [0, width) x [0, height)."""
    x = torch.randint(0, width, (batch, count), device=device, generator=generator)
    y = torch.randint(0, height, (batch, count), device=device, generator=generator)
    return x, y


def three_p_random(score_map: Tensor, count: int, *, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """3M uniform candidates per map, keep the M with the highest scores (ascending score order)."""
    b, hs, ws = score_map.shape
    x, y = random_positions(b, hs, ws, 3 * count, device=score_map.device, generator=generator)
    order = torch.sort(gather_scores(score_map, x, y), dim=1, stable=True).indices[:, -count:]
    return x.gather(1, order), y.gather(1, order)


def _cells(values: Tensor, grid: int) -> Tensor:
    """(B, grid*hc, grid*wc) -> (B, grid², hc*wc): grid cells in row-major order, pixels row-major."""
    b, h, w = values.shape
    hc, wc = h // grid, w // grid
    return values.view(b, grid, hc, grid, wc).permute(0, 1, 3, 2, 4).reshape(b, grid * grid, hc * wc)


def _uncell(idx: Tensor, grid: int, height: int, width: int) -> tuple[Tensor, Tensor]:
    """Per-cell indices (B, grid², n) -> interleaved map coordinates x, y (B, n * grid²)."""
    hc, wc = height // grid, width // grid
    cell = torch.arange(grid * grid, device=idx.device)[None, :, None]
    x = (cell % grid) * wc + idx % wc
    y = torch.div(cell, grid, rounding_mode="floor") * hc + torch.div(idx, wc, rounding_mode="floor")
    b = idx.shape[0]
    return x.transpose(1, 2).reshape(b, -1), y.transpose(1, 2).reshape(b, -1)


def _draw_per_cell(weights: Tensor, per_cell: int, generator: torch.Generator | None) -> Tensor:
    """Distinct indices (B, G, per_cell) drawn in every cell of weights (B, G, n) by weight."""
    b, g, n = weights.shape
    idx = torch.multinomial(weights.reshape(b * g, n) + WEIGHT_EPS, per_cell, replacement=False, generator=generator)
    return idx.view(b, g, per_cell)


def multinomial(
    scores: Tensor, count: int, grid: int, *, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """Multinomial sampling without pooling: count / grid² distinct pixels per grid cell.

    Args:
        scores: (B, H, W) with H, W divisible by ``grid``.

    Returns:
        x, y: (B, count) coordinates in ``scores``.
    """
    _, h, w = scores.shape
    idx = _draw_per_cell(_cells(scores, grid), count // (grid * grid), generator)
    return _uncell(idx, grid, h, w)


def top_p(scores: Tensor, count: int, grid: int) -> tuple[Tensor, Tensor]:
    """Pooled top-P: the count / grid² 4x4 windows with the highest maxima per grid cell, each
    giving its argmax pixel.

    Args:
        scores: (B, H, W) with H, W divisible by 4 * grid.

    Returns:
        x, y: (B, count) coordinates in ``scores``, per cell in descending score order.
    """
    b, h, w = scores.shape
    windows = F.unfold(scores[:, None], POOL, stride=POOL)
    best, offset = windows.max(dim=1)
    hp, wp = h // POOL, w // POOL
    cell_idx = _cells(best.view(b, hp, wp), grid).topk(count // (grid * grid), dim=-1).indices
    px, py = _uncell(cell_idx, grid, hp, wp)
    offset = offset.gather(1, py * wp + px)
    return POOL * px + offset % POOL, POOL * py + torch.div(offset, POOL, rounding_mode="floor")


def pooled_multinomial(
    scores: Tensor,
    count: int,
    grid: int,
    *,
    shift_quirk: bool = True,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Pooled multinomial sampling (the paper's default at inference).

    The map is 4x4 average-pooled; in every grid cell count / grid² distinct pooled cells are drawn
    by their mean score; inside each drawn cell's 4x4 window one pixel is drawn by its scores.

    ``shift_quirk`` reproduces the official implementation, whose in-window weights come from
    windows taken with one pixel of zero padding, i.e. from the 4x4 block one pixel up and left of
    the pooled cell, while the drawn offset is added to the cell's own corner. A pixel is then
    drawn with the score of its up-left neighbour. Off, the weights are the cell's own pixels.

    Args:
        scores: (B, H, W) with H, W divisible by 4 * grid.

    Returns:
        x, y: (B, count) coordinates in ``scores``.
    """
    b, h, w = scores.shape
    hp, wp = h // POOL, w // POOL
    pooled = F.avg_pool2d(scores[:, None], POOL, POOL)[:, 0]
    cell_idx = _draw_per_cell(_cells(pooled, grid), count // (grid * grid), generator)
    px, py = _uncell(cell_idx, grid, hp, wp)
    windows = F.unfold(scores[:, None], POOL, stride=POOL, padding=1 if shift_quirk else 0).transpose(1, 2)
    chosen = windows.gather(1, (py * wp + px)[..., None].expand(-1, -1, POOL * POOL))
    offset = torch.multinomial(chosen.reshape(-1, POOL * POOL) + WEIGHT_EPS, 1, generator=generator).view(b, count)
    return POOL * px + offset % POOL, POOL * py + torch.div(offset, POOL, rounding_mode="floor")


__all__ = [
    "POOL",
    "Scorer",
    "event_gradient",
    "gather_scores",
    "multinomial",
    "pooled_multinomial",
    "random_positions",
    "select_patches",
    "three_p_random",
    "top_p",
]
