"""Trajectory metrics: association, ATE, rotation RMSE, MPE, RPE, coverage and the failure rule.

Definitions (see docs/design.md, "Evaluation"):

* **Association.** The ground truth is interpolated (linear position, SLERP rotation) at every
  estimate stamp that lies inside the ground-truth span and between two ground-truth samples no
  more than ``max_gap_s`` apart (an exact stamp match needs no neighbour). Estimates outside the
  span or inside a ground-truth drop-out are not matched: nothing is ever extrapolated, and no
  nearest-stamp window is used.
* **ATE** RMSE of ``|s R p_est + t - p_gt|`` after the alignment fitted on all matched poses.
* **R_rmse** RMSE of the angle of ``R_gt^T (R_align R_est)``, degrees, with the rotation of the
  positions' alignment. When the matched positions lie on one line (a slider) that rotation is
  free about the line: the ATE is still defined (every choice gives the same aligned positions)
  but this R_rmse is not, and is left out.
* **R_rmse (orientations aligned)** the same with ``R_align`` replaced by the one constant
  rotation fitted to the orientations alone (:func:`orientation_alignment`). On paths of a few cm
  (rotation-dominant recordings) the positions' rotation is poorly determined; this figure says
  how well the orientations were tracked.
* **MPE** mean position error / ground-truth path length (over the matched poses) * 100, %/m.
* **RPE** for pose pairs (i, j) chosen on the ground truth, either ``j = i + k`` matched frames or
  the first j whose ground-truth path length from i is closest to ``d`` metres (within
  ``rpe_tolerance * d``), every i used: ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with P the
  scale-aligned estimate; translation ``|t(E)|`` and rotation angle of ``R(E)``.
* **Coverage** time covered by the estimate (consecutive matched stamps no more than ``hole_s``
  apart) inside the verifiable ground-truth time (consecutive ground-truth samples no more than
  ``max_gap_s`` apart), divided by that verifiable time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..trajectory import Trajectory
from ..transforms import quat_to_matrix
from .align import ALIGN_MODES, Alignment, DegenerateAlignmentError, orientation_alignment


@dataclass(frozen=True)
class EvalConfig:
    """How an estimate is compared with the ground truth.

    Attributes:
        align: ``sim3`` (monocular default), ``se3`` or ``none``.
        max_gap_s: largest ground-truth sample interval bridged by interpolation, s.
        hole_s: consecutive estimate stamps further apart than this leave a tracking hole, s.
        rpe_deltas_m: RPE pair distances along the ground-truth path, m.
        rpe_deltas_frames: RPE pair offsets in matched frames.
        rpe_tolerance: relative tolerance on the path distance of an RPE pair.
        min_coverage: a run covering less of the ground truth than this fails.
        max_ate_m: a run with a larger ATE RMSE fails, m (None: no absolute bound).
        max_ate_path_fraction: a run whose ATE RMSE exceeds this fraction of the ground-truth path
            length fails (None: no relative bound).
    """

    align: str = "sim3"
    max_gap_s: float = 0.2
    hole_s: float = 1.0
    rpe_deltas_m: tuple[float, ...] = (1.0,)
    rpe_deltas_frames: tuple[int, ...] = (1,)
    rpe_tolerance: float = 0.1
    min_coverage: float = 0.9
    max_ate_m: float | None = None
    max_ate_path_fraction: float | None = 0.1

    def __post_init__(self) -> None:
        if self.align not in ALIGN_MODES:
            raise ValueError(f"align must be one of {', '.join(ALIGN_MODES)}, got {self.align!r}")
        if self.max_gap_s <= 0 or self.hole_s <= 0:
            raise ValueError("max_gap_s and hole_s must be positive")
        if any(d <= 0 for d in self.rpe_deltas_m) or any(int(k) != k or k < 1 for k in self.rpe_deltas_frames):
            raise ValueError("RPE deltas must be positive (frames: integers >= 1)")
        if not 0 <= self.min_coverage <= 1:
            raise ValueError(f"min_coverage must lie in [0, 1], got {self.min_coverage}")


@dataclass(frozen=True)
class Association:
    """Estimate poses matched to ground truth interpolated at their stamps.

    Attributes:
        t: (M,) int64 matched stamps, µs.
        est_index: (M,) indices of the matched poses in the estimate.
        est_poses: (M, 7) estimate poses (camera-to-world).
        gt_poses: (M, 7) ground-truth poses interpolated at ``t``.
    """

    t: np.ndarray
    est_index: np.ndarray
    est_poses: np.ndarray
    gt_poses: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def associate(est: Trajectory, gt: Trajectory, max_gap_s: float = EvalConfig.max_gap_s) -> Association:
    """Match estimate stamps to the ground truth (see the module docstring for the rule)."""
    t = est.t
    if len(gt) == 0 or len(t) == 0:
        return Association(np.zeros(0, np.int64), np.zeros(0, np.intp), np.zeros((0, 7)), np.zeros((0, 7)))
    inside = (t >= gt.t[0]) & (t <= gt.t[-1])
    right = np.searchsorted(gt.t, t, side="left")
    exact = inside & (gt.t[np.minimum(right, len(gt) - 1)] == t)
    left = np.clip(right - 1, 0, len(gt) - 1)
    gap = gt.t[np.minimum(right, len(gt) - 1)] - gt.t[left]
    ok = exact | (inside & (gap <= max_gap_s * 1e6))
    idx = np.flatnonzero(ok)
    return Association(t[idx].copy(), idx, est.poses[idx].copy(), gt.interpolate(t[idx]))


def _intervals(t: np.ndarray, max_dt_us: float) -> np.ndarray:
    """(K, 2) maximal runs [start, end] of sorted stamps whose consecutive steps are <= max_dt_us."""
    if len(t) < 2:
        return np.zeros((0, 2), np.int64)
    brk = np.flatnonzero(np.diff(t) > max_dt_us)
    starts = np.r_[0, brk + 1]
    ends = np.r_[brk, len(t) - 1]
    keep = ends > starts
    return np.stack([t[starts[keep]], t[ends[keep]]], axis=1)


def _overlap(a: np.ndarray, b: np.ndarray) -> int:
    """Total length of the intersection of two sorted lists of disjoint intervals (K, 2)."""
    total, i, j = 0, 0, 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i, 0], b[j, 0]), min(a[i, 1], b[j, 1])
        if hi > lo:
            total += int(hi - lo)
        if a[i, 1] < b[j, 1]:
            i += 1
        else:
            j += 1
    return total


def coverage(assoc: Association, gt: Trajectory, max_gap_s: float, hole_s: float) -> float:
    """Fraction of the verifiable ground-truth time that matched estimates cover, in [0, 1]."""
    verifiable = _intervals(gt.t, max_gap_s * 1e6)
    span = int((verifiable[:, 1] - verifiable[:, 0]).sum()) if len(verifiable) else 0
    if span == 0:
        return 0.0
    return _overlap(_intervals(assoc.t, hole_s * 1e6), verifiable) / span


def rotation_angle(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (...,) angles in radians, accurate near 0 and pi."""
    sin = 0.5 * np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    cos = 0.5 * (np.trace(r, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(sin, axis=-1), cos)


def _rigid(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return quat_to_matrix(poses[:, 3:]), poses[:, :3]


def relative_errors(
    gt_poses: np.ndarray, est_poses: np.ndarray, i: np.ndarray, j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (rad) of ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` per pair.

    Args:
        gt_poses, est_poses: (M, 7) camera-to-world poses Q and P (P scale-aligned).
        i, j: (K,) pair indices.
    """
    rq, tq = _rigid(gt_poses)
    rp, tp = _rigid(est_poses)
    # Relative motions A = X_i^-1 X_j: R = R_i^T R_j, t = R_i^T (t_j - t_i).
    rq_ij = np.swapaxes(rq[i], 1, 2) @ rq[j]
    tq_ij = np.einsum("kba,kb->ka", rq[i], tq[j] - tq[i])
    rp_ij = np.swapaxes(rp[i], 1, 2) @ rp[j]
    tp_ij = np.einsum("kba,kb->ka", rp[i], tp[j] - tp[i])
    # E = A_q^-1 A_p: R = R_q^T R_p, t = R_q^T (t_p - t_q).
    r_e = np.swapaxes(rq_ij, 1, 2) @ rp_ij
    t_e = np.einsum("kba,kb->ka", rq_ij, tp_ij - tq_ij)
    return np.linalg.norm(t_e, axis=1), rotation_angle(r_e)


def pairs_by_frames(n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i, i + k) of n poses."""
    i = np.arange(max(n - k, 0))
    return i, i + k


def pairs_by_distance(positions: np.ndarray, delta: float, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """For every i, the first j > i whose path length from i is closest to ``delta``.

    Args:
        positions: (M, 3) ground-truth positions in time order.
        delta: path distance, m.
        tol: accepted absolute deviation from ``delta``, m.
    """
    if len(positions) < 2:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    dist = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))]
    n = len(dist)
    i = np.arange(n - 1)
    target = dist[i] + delta
    above = np.searchsorted(dist, target, side="left")
    below = above - 1
    # The earliest index with the same distance as the one just below the target: ties keep the first.
    below = np.searchsorted(dist, dist[np.clip(below, 0, n - 1)], side="left")
    above_ok = above < n
    below_ok = below > i
    d_above = np.where(above_ok, np.abs(dist[np.minimum(above, n - 1)] - target), np.inf)
    d_below = np.where(below_ok, np.abs(dist[np.clip(below, 0, n - 1)] - target), np.inf)
    j = np.where(d_below <= d_above, below, above)
    err = np.minimum(d_below, d_above)
    keep = err <= tol
    return i[keep], j[keep]


@dataclass(frozen=True)
class RPEStats:
    """Relative pose error for one pair spacing.

    Attributes:
        delta: pair spacing, in ``unit``.
        unit: ``m`` (ground-truth path distance) or ``frames`` (matched poses).
        n_pairs: number of pairs.
        trans_rmse_m, trans_mean_m, trans_median_m: translation error statistics, m.
        rot_rmse_deg, rot_mean_deg: rotation error statistics, degrees.
    """

    delta: float
    unit: str
    n_pairs: int
    trans_rmse_m: float | None
    trans_mean_m: float | None
    trans_median_m: float | None
    rot_rmse_deg: float | None
    rot_mean_deg: float | None

    @property
    def key(self) -> str:
        return f"{self.delta:g}{'m' if self.unit == 'm' else 'f'}"


def _rpe(delta: float, unit: str, trans: np.ndarray, rot_rad: np.ndarray) -> RPEStats:
    if len(trans) == 0:
        return RPEStats(delta, unit, 0, None, None, None, None, None)
    rot = np.degrees(rot_rad)
    return RPEStats(
        delta,
        unit,
        len(trans),
        _rms(trans),
        float(trans.mean()),
        float(np.median(trans)),
        _rms(rot),
        float(rot.mean()),
    )


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


@dataclass(frozen=True)
class Metrics:
    """Summary of one evaluation; every figure comes with the failure verdict.

    Attributes:
        n_est, n_gt, n_matched: poses in the estimate, in the ground truth, and matched.
        align: alignment mode; scale: its scale (None when no alignment could be fitted).
        ate_rmse_m, ate_mean_m, ate_median_m, ate_max_m: position error statistics, m.
        rot_rmse_deg: rotation RMSE after the same alignment, degrees (None when the positions are
            collinear: the alignment's rotation about their line is undetermined).
        mpe_pct_per_m: mean position error / ground-truth path length * 100.
        gt_path_length_m: ground-truth path length over the matched poses, m.
        coverage: tracked fraction of the verifiable ground-truth time, [0, 1].
        rpe: relative pose errors keyed ``"1m"``, ``"1f"``, ...
        lost: the tracker reported losing track.
        failed: the run counts as a failure; failure_reasons: why.
        identity_ate_m: ATE RMSE of the trivial estimate that never moves (the identity pose for
            every grid) at the matched times, m: the RMS distance of the matched ground-truth
            positions to their centroid, which is where any alignment puts a constant position.
        rot_rmse_orient_deg: rotation RMSE after one constant rotation fitted to the orientations
            alone, degrees.
        rotation_undetermined: the matched positions are collinear, so the rotation of the
            positions' alignment is free about their line (the ATE is still defined).
    """

    n_est: int
    n_gt: int
    n_matched: int
    align: str
    scale: float | None
    ate_rmse_m: float | None
    ate_mean_m: float | None
    ate_median_m: float | None
    ate_max_m: float | None
    rot_rmse_deg: float | None
    mpe_pct_per_m: float | None
    gt_path_length_m: float
    coverage: float
    rpe: dict[str, RPEStats] = field(default_factory=dict)
    lost: bool = False
    failed: bool = False
    failure_reasons: tuple[str, ...] = ()
    identity_ate_m: float | None = None
    rot_rmse_orient_deg: float | None = None
    rotation_undetermined: bool = False

    def _path_pct(self, value_m: float | None) -> float | None:
        if value_m is None or not self.gt_path_length_m > 0:
            return None
        return 100.0 * value_m / self.gt_path_length_m

    @property
    def ate_path_pct(self) -> float | None:
        """ATE RMSE as a percentage of the ground-truth path length (None if either is missing)."""
        return self._path_pct(self.ate_rmse_m)

    @property
    def identity_path_pct(self) -> float | None:
        """``identity_ate_m`` as a percentage of the ground-truth path length (None if either is missing)."""
        return self._path_pct(self.identity_ate_m)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (None for figures that could not be computed), with the derived
        ``ate_path_pct`` and ``identity_path_pct``."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "rpe":
                value = {k: {f: getattr(v, f) for f in v.__dataclass_fields__} for k, v in value.items()}
            elif name == "failure_reasons":
                value = list(value)
            elif isinstance(value, float) and not math.isfinite(value):
                value = None
            out[name] = value
        out.update(ate_path_pct=self.ate_path_pct, identity_path_pct=self.identity_path_pct)
        return out


@dataclass(frozen=True)
class Evaluation:
    """Metrics plus the arrays they came from (for plots and further analysis).

    Attributes:
        metrics: the summary.
        association: matched poses.
        alignment: the fitted alignment (identity when none could be fitted).
        aligned: (M,) matched estimate poses after alignment, as a trajectory.
        position_errors_m: (M,) per-pose position errors after alignment, m (NaN when no
            alignment could be fitted).
    """

    metrics: Metrics
    association: Association
    alignment: Alignment
    aligned: Trajectory
    position_errors_m: np.ndarray


def evaluate(est: Trajectory, gt: Trajectory, config: EvalConfig | None = None, *, lost: bool = False) -> Evaluation:
    """Compare an estimated trajectory with the ground truth.

    Args:
        est: estimated camera-to-world poses (any scale when ``config.align == "sim3"``).
        gt: ground-truth camera-to-world poses of the same camera, metres.
        config: evaluation settings (defaults: :class:`EvalConfig`).
        lost: the tracker reported losing track (the run then fails whatever its error).
    """
    cfg = config or EvalConfig()
    assoc = associate(est, gt, cfg.max_gap_s)
    reasons: list[str] = ["tracker reported lost tracking"] if lost else []
    cov = coverage(assoc, gt, cfg.max_gap_s, cfg.hole_s)
    n = len(assoc)
    gt_pos = assoc.gt_poses[:, :3]
    path = float(np.linalg.norm(np.diff(gt_pos, axis=0), axis=1).sum())
    identity = _rms(np.linalg.norm(gt_pos - gt_pos.mean(axis=0), axis=1)) if n else None
    empty = Metrics(len(est), len(gt), n, cfg.align, None, None, None, None, None, None, None, path, cov, lost=lost,
                    identity_ate_m=identity)
    try:
        alignment = Alignment.fit(assoc.est_poses[:, :3], assoc.gt_poses[:, :3], cfg.align)
    except DegenerateAlignmentError as exc:
        if n < 3:
            reasons.append(f"only {n} estimated pose(s) match the ground truth (need 3 to align)")
        else:
            reasons.append(f"alignment impossible: {exc}")
        aligned = Trajectory(assoc.t, assoc.est_poses)
        metrics = _with_verdict(empty, cfg, reasons)
        return Evaluation(metrics, assoc, Alignment.identity(), aligned, np.full(n, np.nan))
    aligned_poses = alignment.apply_poses(assoc.est_poses) if n else assoc.est_poses
    err = np.linalg.norm(aligned_poses[:, :3] - gt_pos, axis=1)
    if n == 0:
        reasons.append("no estimated pose matches the ground truth")
        return Evaluation(_with_verdict(empty, cfg, reasons), assoc, alignment, Trajectory(assoc.t, aligned_poses), err)
    r_gt, r_est = quat_to_matrix(assoc.gt_poses[:, 3:]), quat_to_matrix(assoc.est_poses[:, 3:])
    rot = np.degrees(rotation_angle(r_gt.swapaxes(1, 2) @ quat_to_matrix(aligned_poses[:, 3:])))
    rot_orient = np.degrees(rotation_angle(r_gt.swapaxes(1, 2) @ orientation_alignment(r_est, r_gt) @ r_est))
    rpe: dict[str, RPEStats] = {}
    for k in cfg.rpe_deltas_frames:
        i, j = pairs_by_frames(n, int(k))
        s = _rpe(float(k), "frames", *relative_errors(assoc.gt_poses, aligned_poses, i, j))
        rpe[s.key] = s
    for d in cfg.rpe_deltas_m:
        i, j = pairs_by_distance(gt_pos, d, cfg.rpe_tolerance * d)
        s = _rpe(float(d), "m", *relative_errors(assoc.gt_poses, aligned_poses, i, j))
        rpe[s.key] = s
    metrics = Metrics(
        n_est=len(est),
        n_gt=len(gt),
        n_matched=n,
        align=cfg.align,
        scale=alignment.s,
        ate_rmse_m=_rms(err),
        ate_mean_m=float(err.mean()),
        ate_median_m=float(np.median(err)),
        ate_max_m=float(err.max()),
        rot_rmse_deg=None if alignment.collinear else _rms(rot),
        mpe_pct_per_m=float(err.mean() / path * 100) if path > 0 else None,
        gt_path_length_m=path,
        coverage=cov,
        rpe=rpe,
        lost=lost,
        identity_ate_m=identity,
        rot_rmse_orient_deg=_rms(rot_orient),
        rotation_undetermined=alignment.collinear,
    )
    return Evaluation(_with_verdict(metrics, cfg, reasons), assoc, alignment, Trajectory(assoc.t, aligned_poses), err)


def _with_verdict(m: Metrics, cfg: EvalConfig, reasons: list[str]) -> Metrics:
    """``m`` with the failure rule applied: lost, too little coverage, or ATE beyond a bound."""
    reasons = list(reasons)
    if m.coverage < cfg.min_coverage:
        reasons.append(f"coverage {m.coverage:.1%} is below {cfg.min_coverage:.0%} of the ground truth")
    if m.ate_rmse_m is not None:
        if cfg.max_ate_m is not None and m.ate_rmse_m > cfg.max_ate_m:
            reasons.append(f"ATE {m.ate_rmse_m:.3f} m exceeds the bound {cfg.max_ate_m:g} m")
        bound = None if cfg.max_ate_path_fraction is None else cfg.max_ate_path_fraction * m.gt_path_length_m
        if bound is not None and m.ate_rmse_m > bound:
            reasons.append(
                f"ATE {m.ate_rmse_m:.3f} m exceeds {cfg.max_ate_path_fraction:.0%} of the "
                f"{m.gt_path_length_m:.2f} m ground-truth path"
            )
    return dataclasses.replace(m, failed=bool(reasons), failure_reasons=tuple(reasons))


def format_metrics(m: Metrics) -> str:
    """A readable multi-line summary of ``m`` (positions in cm, angles in degrees)."""

    def cm(v: float | None) -> str:
        return "n/a" if v is None else f"{v * 100:.3f} cm"

    rows = [
        ("matched", f"{m.n_matched} of {m.n_est} estimated poses ({m.n_gt} ground-truth poses)"),
        ("coverage", f"{m.coverage:.1%} of the ground-truth time"),
        ("alignment", m.align + ("" if m.scale is None or m.align != "sim3" else f", scale {m.scale:.6g}")
         + (": positions collinear, its rotation about their line is undetermined" if m.rotation_undetermined
            else "")),
        ("ATE", "n/a" if m.ate_rmse_m is None else f"{cm(m.ate_rmse_m)} RMSE" + (
            "" if m.ate_rmse_m is None
            else f" (mean {cm(m.ate_mean_m)}, median {cm(m.ate_median_m)}, max {cm(m.ate_max_m)})")),
        ("R_rmse", ("n/a (rotation undetermined)" if m.rotation_undetermined else "n/a") if m.rot_rmse_deg is None
         else f"{m.rot_rmse_deg:.3f} deg (after the positions' {m.align} alignment)"),
        ("R_orient", "n/a" if m.rot_rmse_orient_deg is None
         else f"{m.rot_rmse_orient_deg:.3f} deg RMSE (after one rotation fitted to the orientations alone)"),
        ("MPE", "n/a" if m.mpe_pct_per_m is None else f"{m.mpe_pct_per_m:.3f} %/m "
         f"(ground-truth path {m.gt_path_length_m:.2f} m)"),
    ]
    if m.ate_path_pct is not None:
        rows.insert(4, ("ATE/path", f"{m.ate_path_pct:.2f} % of the ground-truth path"))
    if m.identity_ate_m is not None:
        rows.append(("baseline", f"the identity pose for every grid has ATE {cm(m.identity_ate_m)}"))
    for key, r in m.rpe.items():
        value = "no pairs" if r.n_pairs == 0 else (
            f"{cm(r.trans_rmse_m)} / {r.rot_rmse_deg:.3f} deg RMSE over {r.n_pairs} pairs")
        rows.append((f"RPE {key}", value))
    rows.append(("result", "FAILED: " + "; ".join(m.failure_reasons) if m.failed else "ok"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
