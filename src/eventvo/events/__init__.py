"""Events: containers, readers and writers, calibration, windows and voxel grids."""

from .calibration import Calibration, load_calibration, parse_intrinsics, save_calibration
from .container import EventArray
from .filters import hot_pixel_mask, refractory_filter, remove_hot_pixels, remove_hot_voxels
from .formats import open_recording, read_events, write_ecd, write_h5, write_txt
from .recording import Recording
from .undistort import Undistorter, pinhole_voxel_grid
from .voxel import normalize_rescale, normalize_std, normalize_voxels, voxel_grid, voxel_grid_events
from .windows import Windows, fixed_count, fixed_duration, from_timestamps

__all__ = [
    "Calibration",
    "EventArray",
    "Recording",
    "Undistorter",
    "Windows",
    "fixed_count",
    "fixed_duration",
    "from_timestamps",
    "hot_pixel_mask",
    "load_calibration",
    "normalize_rescale",
    "normalize_std",
    "normalize_voxels",
    "parse_intrinsics",
    "pinhole_voxel_grid",
    "refractory_filter",
    "remove_hot_pixels",
    "remove_hot_voxels",
    "save_calibration",
    "voxel_grid",
    "voxel_grid_events",
    "open_recording",
    "read_events",
    "write_ecd",
    "write_h5",
    "write_txt",
]
