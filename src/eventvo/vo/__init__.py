"""The VO engine: DEVO's patch graph, keyframing and streaming tracker.

- :class:`Tracker`: ``track(timestamp_us, voxel) -> PoseEstimate``, ``track_events(events)``,
  ``finish() -> Trajectory`` (camera-to-world, one pose per grid).
- :class:`VOConfig` / :data:`PRESETS` / :func:`load_vo_config`: settings (``paper``, per dataset,
  ``cpu-fast``).
- :class:`UpdateSource`: where patches and flow revisions come from; :class:`NetworkSource` (the
  network), :class:`KLTSource` (feature tracks on event images, no trained weights: the default
  of ``eventvo run``, :func:`default_source`) and :class:`OracleSource` (ground-truth flow, for
  checking the back-end).
- :func:`track_file`: a whole recording (calibration, undistortion, windows, voxel grids).
- :class:`PatchGraph`, :class:`PoseHistory`: the bookkeeping behind the tracker.
"""

from .pipeline import (
    RunResult,
    camera_of,
    check_camera_options,
    check_window_options,
    make_windows,
    track_file,
    track_windows,
    voxel_stream,
)
from .config import MOTION_MODELS, PRESETS, REMOVED_POSES, VOConfig, load_vo_config
from .output import drop_far_points, plot_trajectory, write_ply
from .weights import BUNDLED_WEIGHTS, default_config_name, load_model
from .graph import PatchGraph
from .history import PoseHistory
from .klt import KLTConfig, KLTSource, default_source
from .motion import predict_pose, relative_pose
from .sources import Edges, NetworkSource, OracleSource, UpdateSource
from .tracker import STATUSES, PoseEstimate, Report, Tracker, TrackerStats, rectified_camera, undistorter_for

__all__ = [
    "BUNDLED_WEIGHTS",
    "Edges",
    "KLTConfig",
    "KLTSource",
    "MOTION_MODELS",
    "NetworkSource",
    "OracleSource",
    "PRESETS",
    "REMOVED_POSES",
    "PatchGraph",
    "PoseEstimate",
    "PoseHistory",
    "Report",
    "RunResult",
    "STATUSES",
    "Tracker",
    "TrackerStats",
    "UpdateSource",
    "VOConfig",
    "camera_of",
    "check_camera_options",
    "check_window_options",
    "default_config_name",
    "default_source",
    "load_model",
    "load_vo_config",
    "make_windows",
    "plot_trajectory",
    "predict_pose",
    "relative_pose",
    "track_file",
    "track_windows",
    "rectified_camera",
    "undistorter_for",
    "voxel_stream",
    "write_ply",
]
