"""eventvo: Deep Event Visual Odometry (DEVO) in PyTorch, with numba kernels for the CPU.

The user API is importable from here (``eventvo.Tracker``, ``eventvo.open_recording``, ...). It is
loaded on first use (PEP 562), so that ``import eventvo`` and the command line's ``--help``,
``--version`` and ``info`` do not pay for loading torch and numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .errors import CheckpointError, ConfigError, EventvoError, InputError, TrackingError
from .lazy import lazy_exports

__version__ = "0.1.0"

#: Public name -> the module that defines it (relative to this package).
_LAZY = {
    "Calibration": ".events.calibration",
    "load_calibration": ".events.calibration",
    "EventArray": ".events.container",
    "Recording": ".events.recording",
    "open_recording": ".events.formats",
    "read_events": ".events.formats",
    "write_ecd": ".events.formats",
    "write_h5": ".events.formats",
    "write_txt": ".events.formats",
    "Undistorter": ".events.undistort",
    "voxel_grid": ".events.voxel",
    "voxel_grid_events": ".events.voxel",
    "Trajectory": ".trajectory",
    "read_tum": ".trajectory",
    "write_tum": ".trajectory",
    "Tracker": ".vo",
    "VOConfig": ".vo",
    "track_file": ".vo",
    "load_model": ".vo",
}

__all__ = [
    "CheckpointError",
    "ConfigError",
    "EventvoError",
    "InputError",
    "TrackingError",
    *_LAZY,
    "__version__",
]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())

if TYPE_CHECKING:  # for type checkers and IDEs, which do not run __getattr__
    from .events.calibration import Calibration, load_calibration
    from .events.container import EventArray
    from .events.formats import open_recording, read_events, write_ecd, write_h5, write_txt
    from .events.recording import Recording
    from .events.undistort import Undistorter
    from .events.voxel import voxel_grid, voxel_grid_events
    from .trajectory import Trajectory, read_tum, write_tum
    from .vo import Tracker, VOConfig, load_model, track_file
