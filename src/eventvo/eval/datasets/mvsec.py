"""MVSEC indoor_flying (stereo DAVIS346, 346 x 260), as downloaded.

Layout under ``root``::

    indoor_flying1_data.hdf5    davis/left/events (N x 4 float64: x, y, t[s], p ±1),
                                davis/left/image_raw_ts [s], davis/left/image_raw_event_inds
    indoor_flying1_gt.hdf5      davis/left/pose (N, 4, 4), davis/left/pose_ts [s]
    indoor_flying_calib/camchain-imucam-indoor_flying.yaml   (Kalibr, equidistant; cam0 = left)

The ground-truth poses are already those of the left camera (camera-to-world). Windows: the events
between consecutive ``image_raw_event_inds`` (the index of the event nearest each image), stamped
with the image that closes them; the events before the first image form no window.
"""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np

from ...errors import InputError
from ...events.calibration import read_kalibr
from ...trajectory import Trajectory
from ...rigid import matrix_to_pose
from .. import paper_results
from ._base import SequenceSpec, TrackerSettings, WindowRule, check_root, find_one, gt_span, lookup, scan

NAME = "mvsec"
TITLE = "MVSEC indoor_flying"
SETTINGS = TrackerSettings(keyframe_threshold=5.0)
PAPER_SEQUENCES = paper_results.sequences(NAME)

_DATA = re.compile(r"^(.+)_data\.hdf5$")
_SIDE = "left"


def _entries(root: Path) -> dict[str, Path]:
    return dict(sorted((m.group(1), p) for p in scan(root) if (m := _DATA.match(p.name)) and p.is_file()))


def find(root: str | Path) -> list[str]:
    """Sequences (``*_data.hdf5`` files) present under ``root``."""
    return list(_entries(check_root(root)))


def _dataset(f: h5py.File, key: str, path: Path) -> np.ndarray:
    if key not in f:
        raise InputError(path, f"no dataset {key}")
    return f[key][...]


def _read_data(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Image stamps (µs) and the index of the event closing each image's window."""
    try:
        with h5py.File(path, "r") as f:
            stamps = _dataset(f, f"davis/{_SIDE}/image_raw_ts", path)
            inds = _dataset(f, f"davis/{_SIDE}/image_raw_event_inds", path)
    except OSError as exc:
        raise InputError(path, f"cannot read HDF5 file ({str(exc).splitlines()[0]})") from None
    if len(stamps) != len(inds) or len(stamps) < 2:
        raise InputError(
            path, f"expected as many image_raw_event_inds as image_raw_ts (>= 2), got {len(inds)} and {len(stamps)}"
        )
    return np.rint(np.asarray(stamps, np.float64) * 1e6).astype(np.int64), np.asarray(inds, np.int64)


def _read_gt(path: Path) -> Trajectory:
    try:
        with h5py.File(path, "r") as f:
            pose = _dataset(f, f"davis/{_SIDE}/pose", path)
            ts = _dataset(f, f"davis/{_SIDE}/pose_ts", path)
    except OSError as exc:
        raise InputError(path, f"cannot read HDF5 file ({str(exc).splitlines()[0]})") from None
    if pose.ndim != 3 or pose.shape[1:] != (4, 4) or len(pose) != len(ts):
        raise InputError(path, f"davis/{_SIDE}/pose must be (N, 4, 4) with N pose_ts, got {pose.shape} and {ts.shape}")
    t = np.rint(np.asarray(ts, np.float64) * 1e6).astype(np.int64)
    return Trajectory.from_arrays(t, matrix_to_pose(pose), source=str(path))


def load(root: str | Path, sequence: str) -> SequenceSpec:
    """The spec of one sequence (canonical name, e.g. ``indoor_flying1``)."""
    root, data = lookup(root, NAME, sequence, _entries)
    stamps, inds = _read_data(data)
    gt_file = data.with_name(f"{sequence}_gt.hdf5")
    gt = _read_gt(gt_file) if gt_file.is_file() else None
    family = re.sub(r"\d+$", "", sequence)
    chain = find_one(root, [f"camchain-imucam-{family}.yaml", "camchain-imucam-*.yaml"], "MVSEC Kalibr camchain")
    calib = read_kalibr(chain, 0)
    rule = WindowRule("event_index", stamps, event_index=inds, valid_us=gt_span(gt),
                      description="events between consecutive image_raw_event_inds, stamped at the closing image")
    meta = {"source": str(data), "calibration_file": str(chain), "groundtruth_file": str(gt_file) if gt else None,
            "groundtruth_frame": "left camera (as distributed)"}
    return SequenceSpec(NAME, sequence, data, f"davis/{_SIDE}", calib, gt, stamps, rule, SETTINGS, meta)
