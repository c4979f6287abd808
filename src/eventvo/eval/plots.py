"""Figures of an evaluation: trajectories against the ground truth, errors over time, summaries.

Every figure is drawn with matplotlib's Agg backend (no display needed) and written through
:func:`eventvo.fileio.atomic_path`, so a failed plot never leaves a partial image.

The "top" and "side" views project onto the principal axes of the ground-truth positions
(largest spread first): world frames differ between datasets (z up, y down, NED), and the plane of
largest motion is the informative one whatever the convention.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ..fileio import atomic_path  # noqa: E402
from .metrics import Evaluation, Metrics  # noqa: E402

#: (first, second) principal axes shown by each view.
VIEWS = {"top": (0, 1), "side": (0, 2)}


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (3,) and (3, 3) principal directions (rows, largest spread first) of (N, 3) points."""
    mean = points.mean(axis=0)
    if len(points) < 2:
        return mean, np.eye(3)
    x = points - mean
    values, vectors = np.linalg.eigh(x.T @ x)  # 3 x 3: cheap for any number of points
    return mean, vectors[:, ::-1].T


def draw_trajectory(ax: Axes, ev: Evaluation, view: str = "top") -> None:
    """Ground truth and aligned estimate projected on the ``top`` or ``side`` principal plane."""
    gt = ev.association.gt_poses[:, :3]
    est = ev.aligned.positions
    a, b = VIEWS[view]
    mean, axes = principal_axes(gt) if len(gt) else (np.zeros(3), np.eye(3))
    g, e = (gt - mean) @ axes.T, (est - mean) @ axes.T
    ax.plot(g[:, a], g[:, b], "k-", lw=1.2, label="ground truth")
    label = "estimate" if ev.alignment.mode == "none" else f"estimate ({ev.alignment.mode}-aligned)"
    ax.plot(e[:, a], e[:, b], "-", color="tab:red", lw=1.0, label=label)
    if len(g):
        ax.plot(g[0, a], g[0, b], "ko", ms=4)
    ax.set_xlabel(f"principal axis {a + 1} [m]")
    ax.set_ylabel(f"principal axis {b + 1} [m]")
    ax.set_title(f"{view} view")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def draw_position_error(ax: Axes, ev: Evaluation) -> None:
    """Position error after alignment over time (s from the first matched pose), cm."""
    t = ev.association.t
    if len(t):
        ax.plot((t - t[0]) / 1e6, ev.position_errors_m * 100, "-", color="tab:blue", lw=1.0)
    m = ev.metrics
    if m.ate_rmse_m is not None:
        ax.axhline(m.ate_rmse_m * 100, color="tab:blue", ls="--", lw=0.8, label=f"RMSE {m.ate_rmse_m * 100:.2f} cm")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [cm]")
    ax.set_title("position error")
    ax.grid(alpha=0.3)


def evaluation_figure(ev: Evaluation, title: str | None = None) -> Figure:
    """Top view, side view and position error of one evaluation, side by side."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    draw_trajectory(axes[0], ev, "top")
    draw_trajectory(axes[1], ev, "side")
    draw_position_error(axes[2], ev)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title or _summary_line(ev.metrics), fontsize=10)
    fig.tight_layout()
    return fig


def plot_evaluation(ev: Evaluation, path: str | Path, title: str | None = None, dpi: int = 110) -> Path:
    """Write :func:`evaluation_figure` to ``path`` (format from the suffix, e.g. ``.png``)."""
    return save_figure(evaluation_figure(ev, title), path, dpi)


def summary_figure(
    results: Mapping[str, Metrics | None],
    reference: Mapping[str, float | None] | None = None,
    reference_label: str = "paper",
    title: str | None = None,
) -> Figure:
    """ATE (cm) per sequence as bars; failures (or missing runs) drawn as red crosses.

    Args:
        results: sequence name -> metrics of our run (None: not run).
        reference: sequence name -> reference ATE in cm (None: a reported failure).
        reference_label: legend name of the reference bars.
    """
    names: Sequence[str] = list(results)
    x = np.arange(len(names))
    width = 0.4 if reference is not None else 0.7
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(names) + 2), 4.2))
    ours = [_ate_cm(results[n]) for n in names]
    ax.bar(x - (width / 2 if reference is not None else 0), [v or 0 for v in ours], width, label="eventvo")
    crosses = [i for i, v in enumerate(ours) if v is None]
    if reference is not None:
        ref = [reference.get(n) for n in names]
        ax.bar(x + width / 2, [v or 0 for v in ref], width, color="tab:gray", label=reference_label)
        ref_fail = [i for i, n in enumerate(names) if n in reference and reference[n] is None]
        if ref_fail:
            ax.plot(x[ref_fail] + width / 2, np.zeros(len(ref_fail)), "x", color="black", ms=9, mew=2,
                    label=f"{reference_label} failure")
    if crosses:
        offset = width / 2 if reference is not None else 0
        ax.plot(x[crosses] - offset, np.zeros(len(crosses)), "x", color="tab:red", ms=9, mew=2,
                label="failed / not run")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("ATE [cm]")
    ax.set_title(title or "ATE per sequence")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_summary(
    results: Mapping[str, Metrics | None],
    path: str | Path,
    reference: Mapping[str, float | None] | None = None,
    reference_label: str = "paper",
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Write :func:`summary_figure` to ``path``."""
    return save_figure(summary_figure(results, reference, reference_label, title), path, dpi)


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Save and close ``fig`` atomically; returns ``path``."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def _ate_cm(m: Metrics | None) -> float | None:
    if m is None or m.failed or m.ate_rmse_m is None:
        return None
    return m.ate_rmse_m * 100


def _summary_line(m: Metrics) -> str:
    if m.ate_rmse_m is None:
        return f"evaluation failed: {'; '.join(m.failure_reasons)}"
    verdict = "FAILED" if m.failed else "ok"
    return (
        f"ATE {m.ate_rmse_m * 100:.2f} cm, "
        + ("" if m.rot_rmse_deg is None else f"R_rmse {m.rot_rmse_deg:.2f} deg, ")
        + f"coverage {m.coverage:.0%}, {m.n_matched} poses ({m.align}) - {verdict}"
    )
