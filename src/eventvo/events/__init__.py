"""Events: containers, readers and writers, calibration, windows and voxel grids.

The names below are loaded on first use (PEP 562): reading a recording needs numpy and the
readers, not the torch behind the voxel grids, filters and undistortion.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

#: Public name -> the module that defines it (relative to this package).
_LAZY = {
    "Calibration": ".calibration",
    "load_calibration": ".calibration",
    "parse_intrinsics": ".calibration",
    "save_calibration": ".calibration",
    "EventArray": ".container",
    "hot_pixel_mask": ".filters",
    "refractory_filter": ".filters",
    "remove_hot_pixels": ".filters",
    "remove_hot_voxels": ".filters",
    "open_recording": ".formats",
    "read_events": ".formats",
    "write_ecd": ".formats",
    "write_h5": ".formats",
    "write_txt": ".formats",
    "Recording": ".recording",
    "Undistorter": ".undistort",
    "pinhole_voxel_grid": ".undistort",
    "normalize_rescale": ".voxel",
    "normalize_std": ".voxel",
    "normalize_voxels": ".voxel",
    "voxel_grid": ".voxel",
    "voxel_grid_events": ".voxel",
    "Windows": ".windows",
    "fixed_count": ".windows",
    "fixed_duration": ".windows",
    "from_timestamps": ".windows",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())

if TYPE_CHECKING:  # for type checkers and IDEs, which do not run __getattr__
    from .calibration import Calibration, load_calibration, parse_intrinsics, save_calibration
    from .container import EventArray
    from .filters import hot_pixel_mask, refractory_filter, remove_hot_pixels, remove_hot_voxels
    from .formats import open_recording, read_events, write_ecd, write_h5, write_txt
    from .recording import Recording
    from .undistort import Undistorter, pinhole_voxel_grid
    from .voxel import normalize_rescale, normalize_std, normalize_voxels, voxel_grid, voxel_grid_events
    from .windows import Windows, fixed_count, fixed_duration, from_timestamps
