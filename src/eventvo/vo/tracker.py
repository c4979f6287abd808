"""The streaming tracker: DEVO's inference loop over a bounded patch graph.

Per voxel grid (:meth:`Tracker.track`):

1. grids with non-finite values are rejected; leading grids with fewer than ``min_nonzero`` non-zero
   voxels are skipped (the paper's 2 % rule), later ones only when practically empty;
2. the grid is normalised and patchified by the update source; the new frame gets the pose of the
   motion model and patch inverse depths that are random before initialisation and the median of
   the last frames' afterwards;
3. before initialisation a frame is kept only if the median flow predicted for the previous
   frame's patches exceeds ``motion_probe_px`` (the motion probe); when the source gives none of
   those patches a positive weight, the frames collected so far are let go and the collection
   starts again from the new frame;
4. forward and backward edges within the patch lifetime are added; once ``init_frames`` frames are
   collected, ``init_updates`` updates run (with ``init_mirror``, a second run from the depths in
   reverse order, and the fit that rotates less is kept); afterwards one update (flow revisions +
   BA over the optimisation window) and the keyframe test per frame, then edges older than the
   removal window are dropped and frames no edge refers to leave the window. A stream that ends
   with fewer than ``init_frames`` frames but at least ``init_min_frames`` (when set) gets its
   first optimisation in :meth:`Tracker.finish`.

Failures are detected, reported (:attr:`Tracker.stats`, :attr:`Tracker.reports`, the
``eventvo.vo`` logger) and recovered from: non-finite flow revisions are ignored edge by edge, a BA
result that is not finite or moves a camera implausibly far is discarded (the frame keeps its
motion-model pose), and after ``max_failures`` failed updates in a row the tracker re-initialises
from the last pose. :meth:`Tracker.finish` returns a pose for every grid it was given.
"""

from __future__ import annotations

import collections
import logging
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from ..ba import OFFICIAL_INFERENCE_RULES, TRAINING_RULES, bundle_adjust
from ..errors import InputError, TrackingError
from ..events.calibration import Calibration
from ..events.container import EventArray
from ..events.undistort import Undistorter, new_pinhole, pinhole_voxel_grid
from ..events.voxel import nonzero_counts, normalize_voxels
from ..events.windows import fixed_duration
from ..geometry.lie import quat_conjugate, quat_multiply, se3_identity, se3_inverse, so3_log
from ..memory import RowBuffer
from ..model.encoders import feature_size
from ..model.network import DEVONet
from ..trajectory import Trajectory
from .config import VOConfig
from .graph import PatchGraph
from .history import PoseHistory
from .motion import predict_pose
from .sources import NetworkSource, UpdateSource

_log = logging.getLogger("eventvo.vo")

#: With ``init_mirror``, the second run of the first optimisation is kept only if its poses rotate
#: less than this share of the first run's rotation: a mirror solution rotates more than the true
#: one by at least the largest translational flow, while two runs into the same basin differ by a
#: few tenths (on the simulated tuning sequences the second run rotated 0.76-1.0 times as much when
#: it rotated less, on the real slider clip 0.20-0.44 times when it was the true solution).
MIRROR_ROTATION = 0.5

#: What happened to a grid: ``initializing`` (kept, before initialisation), ``tracking`` (kept and
#: optimised), ``dropped`` (failed the motion probe), ``skipped`` (too few events), ``invalid``
#: (non-finite values).
STATUSES = ("initializing", "tracking", "dropped", "skipped", "invalid")

#: Reports kept in :attr:`Tracker.reports` (older ones are counted in the stats only).
MAX_REPORTS = 200


class PoseEstimate(NamedTuple):
    """The tracker's answer for one grid.

    Attributes:
        t_us: the time the pose stands for, µs: the grid's timestamp, or earlier where the
            front-end's image sums earlier grids too (:meth:`UpdateSource.frame_time`).
        grid: its index among the grids given to the tracker.
        pose: (7,) current camera-to-world estimate (the grid's own frame, or the newest frame's
            pose when the grid did not become a frame).
        status: one of :data:`STATUSES`.
    """

    t_us: int
    grid: int
    pose: np.ndarray
    status: str


@dataclass
class TrackerStats:
    """Counters of one run.

    Attributes:
        grids: grids given to the tracker.
        frames: grids that became frames of the patch graph.
        keyframes_removed: frames removed by the keyframe test.
        skipped: grids skipped for lack of events; invalid: grids with non-finite values.
        dropped: frames dropped by the motion probe before initialisation.
        updates: updates run; failed_updates: updates whose BA result was discarded.
        sanitized_edges: edge revisions ignored because they were not finite.
        reinitializations: times tracking was lost and restarted.
        initialized: whether tracking ever initialised.
    """

    grids: int = 0
    frames: int = 0
    keyframes_removed: int = 0
    skipped: int = 0
    invalid: int = 0
    dropped: int = 0
    updates: int = 0
    failed_updates: int = 0
    sanitized_edges: int = 0
    reinitializations: int = 0
    initialized: bool = False

    @property
    def keyframes(self) -> int:
        """Frames kept as keyframes (frames minus those the keyframe test removed)."""
        return self.frames - self.keyframes_removed

    @property
    def lost(self) -> bool:
        """Tracking was lost at some point (re-initialised) or never started: what the metrics
        count as a failed run (``evaluate(..., lost=)``)."""
        return self.reinitializations > 0 or not self.initialized


@dataclass(frozen=True)
class Report:
    """A detected problem: the grid, its time, a kind (``invalid``, ``skipped``, ``nan``,
    ``ba_failed``, ``reinitialized``) and a message."""

    grid: int
    t_us: int
    kind: str
    message: str


def rectified_camera(calib: Calibration) -> Calibration:
    """The camera the tracker works in: for a distorted one the pinhole camera the paper's
    preprocessing chose (alpha 0), else the camera itself."""
    return new_pinhole(calib, 0.0) if calib.is_distorted else calib


def undistorter_for(calib: Calibration) -> Undistorter | None:
    """Undistortion into :func:`rectified_camera`, or None for an undistorted camera."""
    if not calib.is_distorted:
        return None
    return Undistorter(calib, rectified_camera(calib))


class Tracker:
    """Monocular event-based VO on a stream of voxel grids.

    Args:
        model: the network (:class:`~eventvo.model.DEVONet`, used through
            :class:`~eventvo.vo.sources.NetworkSource`) or any :class:`UpdateSource`.
        calib: the camera. Without distortion, the intrinsics of the voxel grids (their size is
            the calibration's). With distortion, the tracker works in the pinhole camera that
            :func:`rectified_camera` gives (``tracker.camera``), as the file pipeline does:
            :meth:`track_events` undistorts raw events into it, and grids given to :meth:`track`
            must have been undistorted into it.
        config: tracker settings (default: the paper's).
        device: where to run (default: the network's device, else CPU).
        seed: seed of the patch sampling and the initial depths: the same seed and input give
            the same trajectory.
    """

    def __init__(self, model: DEVONet | UpdateSource, calib: Calibration, config: VOConfig | None = None,
                 device: str | torch.device | None = None, seed: int = 0):
        self.config = cfg = config if config is not None else VOConfig()
        if isinstance(model, DEVONet):
            if device is None:
                device = next(model.parameters()).device
            model = model.to(device)
            source: UpdateSource = NetworkSource(model, sampling=cfg.sampling, mixed_precision=cfg.mixed_precision)
        else:
            source = model
        self.device = torch.device("cpu" if device is None else device)
        self.source = source
        self.calib = calib
        # Not undistorter_for(calib).pinhole: its rectification map costs a full-sensor
        # undistortion, and only track_events needs it (built there on first use).
        self.camera = cam = rectified_camera(calib)
        self._crop = 1 if (cfg.crop_346 and cam.width == 346) else 0
        self.image_size = (cam.height, cam.width - 2 * self._crop)
        self.intrinsics = torch.tensor(
            [cam.fx, cam.fy, cam.cx - self._crop, cam.cy], dtype=torch.float32, device=self.device
        ) / 4.0
        self.bounds = feature_size(*self.image_size)
        self._ba_rules = OFFICIAL_INFERENCE_RULES if cfg.ba_rules == "official" else TRAINING_RULES
        self.history = PoseHistory(neighbours=cfg.removed_pose == "neighbours")
        self.stats = TrackerStats()
        self.reports: collections.deque[Report] = collections.deque(maxlen=MAX_REPORTS)
        self._generator = torch.Generator(device=self.device).manual_seed(int(seed))
        self._start_pose = se3_identity(device=self.device)
        self._points = RowBuffer(3, np.float32)  # the patch centres of the frames that left the window
        self._stream: _EventWindows | None = None
        self._finished = False
        self._reset_graph()

    # -- public API -----------------------------------------------------------------------------

    @property
    def initialized(self) -> bool:
        return self._initialized

    def track(self, t_us: int, voxel: Tensor | np.ndarray) -> PoseEstimate:
        """Track one voxel grid.

        Args:
            t_us: its timestamp, µs, later than the previous grid's.
            voxel: (bins, H, W) voxel grid, not normalised (the tracker normalises), of the
                calibration's size.

        Returns:
            The current pose estimate of this grid (camera-to-world) and what happened to it.
        """
        if self._finished:
            raise TrackingError("the tracker has finished; start a new Tracker for a new sequence")
        voxel = self._prepare(voxel)
        try:
            grid = self.history.add_grid(int(t_us))
        except ValueError as exc:
            raise TrackingError(str(exc)) from None
        self.stats.grids += 1
        status = self._track(grid, int(t_us), voxel)
        return PoseEstimate(self.history.t[grid], grid, self._current_pose(grid), status)

    def track_events(self, events: EventArray) -> list[PoseEstimate]:
        """Track a chunk of raw (or undistorted) events, cut into back-to-back windows of
        ``config.window_ms``; call repeatedly with consecutive chunks, then :meth:`finish`.

        Windows are stamped at their midpoint; the last, partial window is tracked by
        :meth:`finish`. Raw events of a distorted camera are undistorted first.
        """
        if self._stream is None:
            self._stream = _EventWindows(self.calib, undistorter_for(self.calib), int(round(self.config.window_ms * 1000)),
                                         self.source.bins)
        return [self.track(t, v) for t, v in self._stream.push(events)]

    def finish(self) -> Trajectory:
        """End the stream: track the last partial window of :meth:`track_events`, run
        ``config.final_updates`` updates (after the first optimisation, when the stream ended with
        fewer than ``init_frames`` frames but at least ``init_min_frames``), and return the
        camera-to-world pose of every grid (keyframes optimised, the others through their stored
        relative poses or interpolated in time). Later calls return the same trajectory;
        :meth:`track` is refused afterwards.

        Raises:
            TrackingError: no grid was usable (all skipped or invalid).
        """
        if not self._finished:
            if self._stream is not None:
                for t, v in self._stream.flush():
                    self.track(t, v)
            last = len(self.history) - 1
            least = self.config.init_min_frames
            if not self._initialized and least and self.graph.n >= least:
                # a clip that ends before init_frames frames moved enough: track what it holds
                # rather than nothing
                self._initialized = self.stats.initialized = True
                self._initialise(last, self.history.t[last])
            if self._initialized:
                for _ in range(self.config.final_updates):
                    if not self._update(last, self.history.t[last]):
                        break
            self._finished = True
        traj = self.history.trajectory(self._live_poses())
        if traj is None:
            raise TrackingError(
                f"no usable voxel grid among {self.stats.grids}: {self.stats.skipped} had too few events "
                f"(< {100 * self.config.min_nonzero:g} % non-zero voxels) and {self.stats.invalid} non-finite values"
            )
        if not np.isfinite(traj.poses).all():
            raise TrackingError("the trajectory has non-finite poses (a bug: please report it with the input)")
        return traj

    def points(self) -> np.ndarray:
        """(K, 3) world coordinates of the keyframes' patch centres (the map), finite only."""
        g = self.graph
        live = [g.frame_points(f).detach().cpu().numpy() for f in range(g.n)]
        pts = np.concatenate([self._points.array(), *live])
        return pts[np.isfinite(pts).all(axis=1)]

    # -- the loop -------------------------------------------------------------------------------

    def _reset_graph(self) -> None:
        cfg = self.config
        self.graph = PatchGraph(cfg.capacity, cfg.patches_per_frame, self.source.patch_size,
                                self.source.hidden_dim, self.device)
        self.source.reset(cfg.capacity, cfg.patches_per_frame, self.intrinsics, self.image_size)
        self._initialized = False
        self._failures = 0

    def _prepare(self, voxel: Tensor | np.ndarray) -> Tensor:
        voxel = torch.as_tensor(voxel)
        want = (self.source.bins, self.camera.height, self.camera.width)
        if tuple(voxel.shape) != want:
            raise InputError(None, f"expected a voxel grid of shape {want} (bins, H, W), got {tuple(voxel.shape)}")
        voxel = voxel.to(self.device, torch.float32)
        if self._crop:
            voxel = voxel[..., self._crop : -self._crop]
        return voxel

    def _report(self, grid: int, t_us: int, kind: str, message: str, level: int = logging.WARNING) -> None:
        self.reports.append(Report(grid, t_us, kind, message))
        _log.log(level, "grid %d (%.6f s): %s", grid, t_us / 1e6, message)

    def _track(self, grid: int, t_us: int, voxel: Tensor) -> str:
        cfg, graph = self.config, self.graph
        # one reduction: NaN and inf propagate into the sum
        if not bool(torch.isfinite(voxel.sum())):
            self.stats.invalid += 1
            self._report(grid, t_us, "invalid", "voxel grid has non-finite values: skipped")
            return "invalid"
        nonzero = int(nonzero_counts(voxel)) / voxel.numel()
        if nonzero < (cfg.min_nonzero if graph.n == 0 else cfg.empty_nonzero):
            self.stats.skipped += 1
            if graph.n:
                self._report(grid, t_us, "skipped", f"only {nonzero:.3%} non-zero voxels: skipped", logging.INFO)
            return "skipped"
        voxel = normalize_voxels(voxel, cfg.normalization)
        if graph.n >= graph.capacity:
            self._retire(force=True)
        patches = self.source.extract(voxel, t_us, graph.next_slot(), self._generator).clone()
        self.history.retime(grid, self.source.frame_time(t_us))
        patches[:, 2] = self._initial_depths(patches.shape[0])
        graph.push(grid, self._predict(), patches, self.intrinsics)
        if graph.n > 1 and not self._initialized:
            flow = self._probe()
            if flow is None:
                # the source lost every patch of the previous frames: start the collection anew here
                while graph.n > 1:
                    self._finalize(0)
                    graph.remove_frame(0)
            elif flow < cfg.motion_probe_px:
                graph.pop()
                self.stats.dropped += 1
                return "dropped"
        self.stats.frames += 1
        graph.add_edges(*graph.edges_forward(cfg.patch_lifetime))
        graph.add_edges(*graph.edges_backward(cfg.patch_lifetime))
        if not self._initialized:
            if graph.n < cfg.init_frames:
                return "initializing"
            self._initialized = self.stats.initialized = True
            self._initialise(grid, t_us)
        else:
            if self._update(grid, t_us):
                self._keyframe()
        self._retire()
        return "tracking" if self._initialized else "initializing"

    def _initialise(self, grid: int, t_us: int) -> None:
        """The first optimisation of the collected frames: ``init_updates`` updates from the
        motion model's poses and random depths; with ``init_mirror``, a second run from the first
        one's depths in reverse order (the poses back at their start), kept when its poses rotate
        less than :data:`MIRROR_ROTATION` times as much and its mean weighted squared revision is
        no larger.

        Why: over a short start with a narrow field of view, a translation and a rotation
        explain the flow about equally well. A patch's flow is about ``a + b * d`` (``a`` from
        the rotation, ``b * d`` from the translation and the inverse depth ``d``), and so is
        ``a' - b' * d'`` with ``d' = (a' - a - b * d) / b'``: the camera moving the other way, the
        depths' order reversed, and a rotation ``a' >= a + b * max(d)`` larger than the truth's
        by at least the largest translational flow. Random depths start BA in either basin;
        depths in reverse order start it in the other one, and only the second-order effects
        of the field of view tell the two apart, too weakly over a few pixels of flow. Of two
        fits about as good, the one that rotates much less is the true one."""
        cfg, g = self.config, self.graph
        start = (g.poses[: g.n].clone(), g.hidden.clone()) if cfg.init_mirror else None
        if not self._init_updates(grid, t_us) or start is None:
            return
        first = (g.poses[: g.n].clone(), g.patches[: g.m].clone(), g.hidden.clone())
        cost, turn = self._revision_cost(), self._rotation_sum()
        depth = g.patches[: g.m, 2]
        g.poses[: g.n], g.hidden = start
        g.patches[: g.m, 2] = depth.min() + depth.max() - depth
        if not self._init_updates(grid, t_us):
            return
        if not (self._rotation_sum() < MIRROR_ROTATION * turn and self._revision_cost() <= cost):
            g.poses[: g.n], g.patches[: g.m], g.hidden = first

    def _init_updates(self, grid: int, t_us: int) -> bool:
        """``init_updates`` updates over every frame but the first; False if tracking was
        re-initialised on the way."""
        for _ in range(self.config.init_updates):
            if not self._update(grid, t_us, everything=True):
                return False
        return True

    def _revision_cost(self) -> float:
        """Mean weighted squared flow revision (px², 1/4 resolution) of the window's edges."""
        g = self.graph
        _, delta, weight = self.source.update(g.hidden, g.reproject(), g.edges())
        return float((weight * delta.square()).sum() / weight.sum().clamp(min=1e-12))

    def _rotation_sum(self) -> float:
        """Summed rotation angle (rad) of the window's frames relative to its first."""
        g = self.graph
        q = g.poses[: g.n, 3:]
        relative = quat_multiply(q, quat_conjugate(q[:1]).expand_as(q))
        return float(so3_log(relative).norm(dim=-1).sum())

    def _initial_depths(self, count: int) -> Tensor:
        """(count, 1, 1) inverse depths of a new frame's patches: uniform in [0, 1) before
        initialisation, the median of the last frames' afterwards.

        The uniforms are drawn for every frame, as the official tracker does, so that the
        generator, and with it every later patch sampling, stays in step with it."""
        g, cfg = self.graph, self.config
        uniform = torch.rand(count, 1, 1, generator=self._generator, device=self.device)
        if self._initialized:
            first = max(g.n - cfg.depth_init_frames, 0)
            return torch.median(g.patches[first * g.M : g.n * g.M, 2]).expand(count, 1, 1)
        return uniform

    def _predict(self) -> Tensor:
        g, cfg = self.graph, self.config
        if g.n == 0:
            return self._start_pose
        before = g.poses[g.n - 2] if g.n > 1 else None
        return predict_pose(g.poses[g.n - 1], before, cfg.motion_model, cfg.motion_damping)

    def _probe(self) -> float | None:
        """Median predicted flow (px) of the previous frame's patches into the newest frame, over
        the edges the source gives a positive weight (an edge of weight 0 carries no flow); None
        when there is none."""
        g = self.graph
        kk = torch.arange((g.n - 2) * g.M, (g.n - 1) * g.M, device=self.device)
        jj = torch.full_like(kk, g.n - 1)
        hidden = torch.zeros(kk.numel(), self.source.hidden_dim, device=self.device)
        _, delta, weight = self.source.update(hidden, g.reproject(kk, jj), g.edges(kk, jj))
        mags = delta.norm(dim=-1)
        mags = mags[torch.isfinite(mags) & (weight.sum(dim=-1) > 0)]
        return float(torch.quantile(mags, 0.5)) if mags.numel() else None

    def _update(self, grid: int, t_us: int, everything: bool = False) -> bool:
        """One update: flow revisions of every edge, then BA over the optimisation window (all
        frames but the first with ``everything``, as the initialisation needs whatever the
        window's size). False if tracking was re-initialised."""
        g, cfg = self.graph, self.config
        if g.num_edges == 0:
            return True
        poses, patches, intrinsics = g.state()
        coords = g.reproject()
        hidden, delta, weight = self.source.update(g.hidden, coords, g.edges())
        bad = 0
        # one reduction in the usual case (NaN and inf propagate into the sum), the masks otherwise
        if not bool(torch.isfinite(delta.sum() + weight.sum() + hidden.sum())):
            ok = torch.isfinite(delta).all(dim=-1) & torch.isfinite(weight).all(dim=-1)
            if hidden.numel():
                ok &= torch.isfinite(hidden).all(dim=-1)
            bad = int((~ok).sum())
            if bad:
                self.stats.sanitized_edges += bad
                self._report(grid, t_us, "nan", f"{bad} of {ok.numel()} flow revisions not finite: ignored")
                delta = torch.where(ok[:, None], delta, torch.zeros_like(delta))
                weight = torch.where(ok[:, None], weight, torch.zeros_like(weight))
                hidden = torch.where(ok[:, None], hidden, torch.zeros_like(hidden)) if hidden.numel() else hidden
        g.hidden = hidden
        self.stats.updates += 1
        c = g.P // 2
        target = coords[:, c, c] + delta
        t0 = 1 if everything else max(g.n - cfg.optimization_window, 1)
        new_poses, new_patches = bundle_adjust(
            poses, patches, intrinsics, target[None], weight[None], cfg.ba_lambda, g.ii, g.jj, g.kk,
            t0, g.n, self.bounds, iterations=cfg.ba_iterations, rules=self._ba_rules,
        )
        problem = "all flow revisions were invalid" if bad == delta.shape[0] else self._diverged(new_poses, new_patches, t0)
        if problem is None:
            g.set_state(new_poses, new_patches)
            self._failures = 0
            return True
        self.stats.failed_updates += 1
        self._failures += 1
        self._report(grid, t_us, "ba_failed", f"update discarded: {problem}")
        if self._failures >= cfg.max_failures:
            self._reinitialize(grid, t_us)
            return False
        return True

    def _diverged(self, poses: Tensor, patches: Tensor, t0: int) -> str | None:
        """Why a BA result is unusable (None: it is fine)."""
        if not (bool(torch.isfinite(poses).all()) and bool(torch.isfinite(patches).all())):
            return "BA produced non-finite values"
        g = self.graph
        c = g.P // 2
        disp = patches[0, t0 * g.M : g.n * g.M, 2, c, c]
        depth = 1.0 / float(torch.median(disp).clamp(min=1e-6))
        # |translation of T_k T_(k-1)^-1| is the distance between the two camera centres
        centres = se3_inverse(poses[0, t0 - 1 : g.n])[:, :3]
        steps = (centres[1:] - centres[:-1]).norm(dim=-1)
        largest = float(steps.max())
        if largest > self.config.max_step * depth:
            return f"BA moved a camera by {largest:.3g}, {largest / depth:.1f} times the median scene depth"
        return None

    def _keyframe(self) -> None:
        """The keyframe test, then the removal window."""
        g, cfg = self.graph, self.config
        ki = cfg.keyframe_index
        i, j = g.n - ki - 1, g.n - ki + 1
        if i >= 0:
            flow = g.motion_magnitude(i, j, cfg.keyframe_beta)
            if flow is not None and flow < cfg.keyframe_threshold:
                k = g.n - ki
                self.history.set_removed(g.grids[k], g.poses[k], g.grids[k - 1], g.poses[k - 1],
                                         g.grids[k + 1], g.poses[k + 1])
                g.remove_frame(k)
                self.stats.keyframes_removed += 1
        g.remove_edges(g.ii < g.n - cfg.removal_window)

    def _retire(self, force: bool = False) -> None:
        """Move front frames that no edge refers to out of the window (one regardless if ``force``)."""
        g = self.graph
        while g.n > self.config.recent_frames and (force or not g.referenced(0)):
            self._finalize(0)
            g.remove_frame(0)
            force = False

    def _finalize(self, f: int) -> None:
        g = self.graph
        self.history.set_absolute(g.grids[f], g.poses[f])
        if self._initialized:
            self._points.append(g.frame_points(f).detach().cpu().numpy())

    def _reinitialize(self, grid: int, t_us: int) -> None:
        g = self.graph
        for f in range(g.n):
            self._finalize(f)
        self._start_pose = g.poses[g.n - 1].clone()
        self.stats.reinitializations += 1
        self._report(grid, t_us, "reinitialized",
                     f"tracking lost after {self.config.max_failures} failed updates: re-initialising from the last pose")
        self._reset_graph()

    def _live_poses(self) -> dict[int, Tensor]:
        g = self.graph
        return {grid: g.poses[f] for f, grid in enumerate(g.grids)}

    def _current_pose(self, grid: int) -> np.ndarray:
        g = self.graph
        if grid in g.grids:
            pose = g.poses[g.grids.index(grid)]
        elif g.n:
            pose = g.poses[g.n - 1]
        else:
            pose = self._start_pose
        return se3_inverse(pose.double()).cpu().numpy()


@dataclass
class _EventWindows:
    """Cuts a stream of event chunks into back-to-back windows and voxelises them.

    The windows are :func:`~eventvo.events.windows.fixed_duration`'s over the events received so
    far, from the first event on; a window is given out once an event at or after its end has
    arrived, and its events are then let go.
    """

    calib: Calibration
    undistorter: Undistorter | None
    window_us: int
    bins: int
    _pending: list[EventArray] = field(default_factory=list)
    _t0: int | None = None
    _last_t: int | None = None

    def _voxel(self, events: EventArray) -> Tensor:
        return pinhole_voxel_grid(events, self.bins, self.undistorter)

    def push(self, events: EventArray) -> list[tuple[int, Tensor]]:
        if (events.width, events.height) != (self.calib.width, self.calib.height):
            raise InputError(None, f"events are {events.width}x{events.height} but the calibration is "
                                   f"{self.calib.width}x{self.calib.height}")
        if len(events) == 0:
            return []
        if self._last_t is not None and events.t_start < self._last_t:
            raise InputError(None, f"event chunks must follow in time: {events.t_start} µs after {self._last_t} µs")
        self._last_t = events.t_end
        if self._t0 is None:
            self._t0 = events.t_start
        self._pending.append(events)
        if self._last_t < self._t0 + self.window_us:
            return []
        pending = _concat(self._pending)
        windows = fixed_duration(pending, self.window_us, t_start_us=self._t0)
        done = windows.select(windows.t_end <= self._last_t)
        out = [(int(done.stamp[k]), self._voxel(done.events(pending, k))) for k in range(len(done))]
        self._pending = [pending.slice_index(int(done.stop[-1]), len(pending))]
        self._t0 = int(done.t_end[-1])
        return out

    def flush(self) -> list[tuple[int, Tensor]]:
        pending = _concat(self._pending) if self._pending else None
        self._pending = []
        if pending is None or len(pending) == 0:
            return []
        t0, self._t0 = self._t0, None
        return [(t0 + self.window_us // 2, self._voxel(pending))]


def _concat(chunks: list[EventArray]) -> EventArray:
    if len(chunks) == 1:
        return chunks[0]
    first = chunks[0]
    return EventArray(
        np.concatenate([c.x for c in chunks]), np.concatenate([c.y for c in chunks]),
        np.concatenate([c.t for c in chunks]), np.concatenate([c.p for c in chunks]), first.height, first.width,
    )


__all__ = ["MAX_REPORTS", "PoseEstimate", "Report", "STATUSES", "Tracker", "TrackerStats", "rectified_camera",
           "undistorter_for"]
