"""Weights to track with, and what a run writes besides the trajectory (point cloud, plot)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..errors import CheckpointError
from ..fileio import atomic_path
from ..model.checkpoint import load_checkpoint
from ..model.config import PRESETS as MODEL_PRESETS
from ..model.network import DEVONet
from ..trajectory import Trajectory

#: The trained compact network shipped with the package (``eventvo/weights/compact.pt``).
BUNDLED_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "compact.pt"


def load_model(weights: str | Path | None = None, device: str | torch.device = "cpu") -> tuple[DEVONet, dict]:
    """The network to track with: ``weights`` (an eventvo checkpoint or the official DEVO file),
    else the bundled compact network.

    Raises:
        CheckpointError: no file given and no trained weights bundled, or an unusable file.
    """
    if weights is None:
        if not BUNDLED_WEIGHTS.is_file():
            raise CheckpointError(
                f"no trained weights are bundled with this installation (expected {BUNDLED_WEIGHTS}); "
                "pass --weights FILE (an eventvo checkpoint, or the official DEVO checkpoint with --config paper)"
            )
        weights = BUNDLED_WEIGHTS
    return load_checkpoint(weights, device)


def default_config_name(model: DEVONet) -> str:
    """``paper`` for a network of the paper's size, ``cpu-fast`` for any smaller one."""
    cfg, devo = model.config, MODEL_PRESETS["devo"]
    same = (cfg.encoder_dim, cfg.matching_dim, cfg.context_dim) == (devo.encoder_dim, devo.matching_dim, devo.context_dim)
    return "paper" if same else "cpu-fast"


def drop_far_points(points: np.ndarray, ratio: float = 20.0) -> np.ndarray:
    """(K', 3) the points within ``ratio`` times the median distance from their median point.

    A patch whose inverse depth converged to about zero lands hundreds of scene sizes away; one
    such point makes a viewer zoom out until the map is a dot. A median-based radius is unmoved by
    a few of them.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pts) < 2:
        return pts
    dist = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
    radius = ratio * float(np.median(dist))
    return pts[dist <= radius] if radius > 0 else pts


def write_ply(points: np.ndarray, path: str | Path) -> Path:
    """Write (K, 3) points as a binary little-endian PLY point cloud, atomically."""
    pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment eventvo patch map (world frame)\n"
        f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(pts.tobytes())
    return path


def plot_trajectory(traj: Trajectory, path: str | Path, title: str | None = None) -> Path:
    """Top and side views of a trajectory without ground truth (PNG or any matplotlib format).

    The views are the estimate's own principal planes (largest spread first), since a monocular
    estimate's world frame is that of its first camera, not a gravity-aligned one.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = traj.positions
    centred = pos - pos.mean(axis=0)
    axes = np.linalg.eigh(centred.T @ centred)[1][:, ::-1] if len(pos) > 1 else np.eye(3)
    proj = centred @ axes
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.6))
    for a, (u, v), name in ((ax[0], (0, 1), "top"), (ax[1], (0, 2), "side")):
        a.plot(proj[:, u], proj[:, v], "-", color="tab:red", lw=1.0, label="estimate")
        a.plot(proj[:1, u], proj[:1, v], "ko", ms=4, label="start")
        a.set_xlabel(f"principal axis {u + 1}")
        a.set_ylabel(f"principal axis {v + 1}")
        a.set_title(f"{name} view")
        a.set_aspect("equal", adjustable="datalim")
        a.grid(alpha=0.3)
    ax[0].legend(loc="best", fontsize=8)
    fig.suptitle(title or f"{len(traj)} poses, path length {traj.path_length():.3g} (arbitrary scale)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


__all__ = ["BUNDLED_WEIGHTS", "default_config_name", "load_model", "plot_trajectory", "write_ply"]
