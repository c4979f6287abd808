"""Our own simulated sequences: eventvo sequence HDF5 files found under a root.

Each file (root attribute ``format = "eventvo-sequence"``, as :func:`eventvo.sim.sequence.write_sequence`
and :func:`eventvo.events.formats.write_h5` write it) is one sequence named by its path below the
root without the suffix. It carries its own calibration and ground truth (camera-to-world, in the
event camera's frame). Windows: the events between consecutive frame times, stamped at the closing
one (as the paper's training voxels); the frame times are the file's image timestamps, else the
times of its depth maps (``depth/t``: the rendered frames of a simulator file, 10 Hz for
TartanAir), else back-to-back windows of :data:`DEFAULT_WINDOW_US`.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ...events.formats.hdf5 import FORMAT_NAME, read_h5_header
from ...sim.sequence import read_depth_index
from ._base import SequenceSpec, TrackerSettings, WindowRule, check_root, gt_span, lookup, scan

NAME = "simulated"
TITLE = "eventvo simulated sequences"
# The config's threshold: the paper prescribes none for these sequences, and the compact
# network's config sets its own (docs/design.md, "VO engine").
SETTINGS = TrackerSettings(keyframe_threshold=None)
PAPER_SEQUENCES: tuple[str, ...] = ()

DEFAULT_WINDOW_US = 50_000


def _is_sequence_file(path: Path) -> bool:
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == FORMAT_NAME
    except OSError:
        return False


def _entries(root: Path) -> dict[str, Path]:
    out = {}
    for p in scan(root):
        if p.suffix in (".h5", ".hdf5") and p.is_file() and _is_sequence_file(p):
            out["/".join(p.relative_to(root).with_suffix("").parts)] = p
    return dict(sorted(out.items()))


def find(root: str | Path) -> list[str]:
    """Simulated sequences present under ``root``."""
    return list(_entries(check_root(root)))


def load(root: str | Path, sequence: str) -> SequenceSpec:
    """The spec of one simulated sequence (its path below ``root`` without ``.h5``)."""
    root, path = lookup(root, NAME, sequence, _entries)
    with h5py.File(path, "r") as f:
        has_depth = "depth" in f
    # Only the description is read here; the events are read when the spec is opened.
    calibration, gt, image_timestamps, simulator = read_h5_header(path)
    depth_t = read_depth_index(path)[0] if has_depth else None
    frames, source = None, ""
    if image_timestamps is not None and len(image_timestamps) >= 2:
        frames, source = image_timestamps, "image_timestamps"
    elif depth_t is not None and len(depth_t) >= 2:
        frames, source = depth_t, "depth/t"
    if frames is not None:
        rule = WindowRule("between", np.asarray(frames, np.int64), valid_us=gt_span(gt),
                          description=f"events between consecutive frame times ({source}), stamped at the closing one")
    else:
        rule = WindowRule("fixed", np.zeros(0, np.int64), DEFAULT_WINDOW_US, valid_us=gt_span(gt),
                          description=f"back-to-back windows of {DEFAULT_WINDOW_US / 1e3:g} ms")
    meta = {"source": str(path), "groundtruth_frame": "event camera (as simulated)", "simulator": simulator}
    return SequenceSpec(NAME, sequence, path, None, calibration, gt, image_timestamps, rule, SETTINGS, meta)
