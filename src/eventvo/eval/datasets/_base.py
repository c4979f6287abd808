"""What every dataset loader returns, and the helpers they share.

A :class:`SequenceSpec` describes one benchmark sequence as the paper evaluates it, without
reading its (large) event stream: where the events are and how to open them, the calibration of
the event camera, the ground truth already expressed in the event camera's frame, the image
timestamps and the rule that turns them into voxel-grid windows, and the tracker settings the paper
used on that dataset. All times are µs on the clock of the event file as its reader returns it
(``t_offset`` added).
"""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ...errors import InputError
from ...events.calibration import Calibration
from ...events.container import EventArray
from ...events.recording import Recording
from ...events.windows import Windows, fixed_duration, from_timestamps
from ...trajectory import Trajectory
from ...rigid import matrix_to_pose, pose_to_matrix

#: Window modes: ``after`` [t_i, t_i + dT) at each anchor, ``between`` [t_{i-1}, t_i),
#: ``event_index`` events between consecutive given event indices (MVSEC), ``fixed`` back-to-back
#: windows of dT over the whole stream.
WINDOW_MODES = ("after", "between", "event_index", "fixed")

#: How many folder levels below a dataset root the loaders search.
SCAN_DEPTH = 4


@dataclass(frozen=True, eq=False)
class WindowRule:
    """How the paper cuts a dataset's event stream into voxel-grid windows.

    Attributes:
        mode: one of :data:`WINDOW_MODES`.
        anchors_us: (M,) int64 anchor stamps (image times), µs; empty for ``fixed``.
        duration_us: window length for ``after`` and ``fixed``, µs.
        event_index: (M,) event indices closing each window (``event_index`` mode), aligned with
            ``anchors_us``.
        valid_us: (start, end) µs; only windows stamped inside are kept (the ground-truth span).
        description: the rule in words, e.g. ``"[t_img, t_img + 25 ms) at every image"``.
    """

    mode: str
    anchors_us: np.ndarray
    duration_us: float | None = None
    event_index: np.ndarray | None = None
    valid_us: tuple[int, int] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.mode not in WINDOW_MODES:
            raise ValueError(f"window mode must be one of {', '.join(WINDOW_MODES)}, got {self.mode!r}")
        if self.mode in ("after", "fixed") and not (self.duration_us and self.duration_us > 0):
            raise ValueError(f"mode {self.mode!r} needs a positive duration_us")
        if self.mode == "event_index" and (self.event_index is None or len(self.event_index) != len(self.anchors_us)):
            raise ValueError("mode 'event_index' needs one event index per anchor")

    def windows(self, events: EventArray) -> Windows:
        """The windows over ``events`` (the stream this rule was made for), trimmed to ``valid_us``."""
        if self.mode == "fixed":
            w = fixed_duration(events, int(round(self.duration_us)))
        elif self.mode == "event_index":
            idx = np.clip(np.asarray(self.event_index, np.int64), 0, len(events))
            start, stop = idx[:-1], idx[1:]
            w = Windows(start, stop, _time_at(events, start), _time_at(events, stop),
                        np.asarray(self.anchors_us[1:], np.int64))
        else:
            w = from_timestamps(events, self.anchors_us, self.duration_us if self.mode == "after" else None, self.mode)
        if self.valid_us is None:
            return w
        lo, hi = self.valid_us
        return w.select((w.stamp >= lo) & (w.stamp <= hi))


def _time_at(events: EventArray, idx: np.ndarray) -> np.ndarray:
    """Time of event ``idx`` (one µs past the last event for ``idx == len(events)``), without copying ``t``."""
    n = len(events)
    if n == 0:
        return np.zeros(len(idx), np.int64)
    return np.where(idx < n, events.t[np.minimum(idx, n - 1)], events.t_end + 1)


@dataclass(frozen=True)
class TrackerSettings:
    """The per-dataset settings of the paper (everything else is shared by all datasets).

    Attributes:
        keyframe_threshold: mean optical flow (px, 1/4 resolution) below which a keyframe is
            removed: 5 for RPG, MVSEC and UZH-FPV, 25 for EDS, 15 elsewhere; None keeps the VO
            config's own (simulated sequences, which the paper does not prescribe).
        hot_pixel_sigma: remove voxel-grid pixels above mean + sigma * std (None: no filter).
        camera: which camera of a stereo rig is used (always the left one in the paper).
    """

    keyframe_threshold: float | None = 15.0
    hot_pixel_sigma: float | None = None
    camera: str = "left"


@dataclass(frozen=True, eq=False)
class SequenceSpec:
    """One benchmark sequence as the paper evaluates it.

    Attributes:
        dataset: dataset key (``uzh_fpv``, ``vector``, ...).
        name: canonical sequence name (see :mod:`eventvo.eval.paper_results`).
        events_path: file or folder to open with :func:`eventvo.events.formats.open_recording`
            (None: no event stream yet, e.g. a TartanAir trajectory not simulated).
        events_topic: topic / HDF5 group of the event stream (bags, multi-camera HDF5), else None.
        calibration: intrinsics and distortion model of the event camera (None: unknown).
        groundtruth: camera-to-world poses of the event camera, metres (None: no ground truth).
        image_timestamps: (M,) int64 image times that anchor the windows, µs (None: no images).
        window_rule: how the event stream is cut into voxel grids.
        settings: the paper's tracker settings for this dataset.
        metadata: where each piece came from, frames and conventions, tolerated variants.
    """

    dataset: str
    name: str
    events_path: Path | None
    events_topic: str | None
    calibration: Calibration | None
    groundtruth: Trajectory | None
    image_timestamps: np.ndarray | None
    window_rule: WindowRule
    settings: TrackerSettings
    metadata: dict = field(default_factory=dict)

    def open(self, sort: bool = False) -> Recording:
        """Read the event stream; the recording carries this spec's calibration, ground truth and stamps."""
        from ...events.formats import open_recording

        if self.events_path is None:
            raise InputError(
                None, f"{self.dataset} sequence {self.name} has no event stream ({self.metadata.get('events', '')})"
            )
        return self.adopt(open_recording(self.events_path, sort=sort, topic=self.events_topic))

    def adopt(self, rec: Recording) -> Recording:
        """``rec``, this spec's event stream read elsewhere, with this spec's calibration, ground
        truth and stamps (what :meth:`open` returns, without reading the file again)."""
        return dataclasses.replace(
            rec,
            calibration=self.calibration or rec.calibration,
            groundtruth=self.groundtruth,
            image_timestamps=self.image_timestamps,
            metadata={**rec.metadata, "dataset": self.dataset, "sequence": self.name},
        )

    def windows(self, events: EventArray) -> Windows:
        """The paper's voxel-grid windows over ``events`` (see :attr:`window_rule`)."""
        return self.window_rule.windows(events)


def mean_interval_us(stamps: np.ndarray, source: Path | str | None = None) -> float:
    """Mean spacing of (M,) increasing stamps, µs."""
    stamps = np.asarray(stamps)
    if len(stamps) < 2:
        raise InputError(source, f"need at least two image timestamps, got {len(stamps)}")
    return float(np.diff(stamps).mean())


def gt_span(gt: Trajectory | None) -> tuple[int, int] | None:
    """(first, last) stamp of the ground truth, µs, or None."""
    return None if gt is None or len(gt) == 0 else (int(gt.t[0]), int(gt.t[-1]))


def after_rule(stamps: np.ndarray, duration_us: float, gt: Trajectory | None, description: str) -> WindowRule:
    """Windows [t_i, t_i + dT) at each image, kept where stamped inside the ground-truth span."""
    return WindowRule("after", np.asarray(stamps, np.int64), float(duration_us), valid_us=gt_span(gt),
                      description=description)


def nearest_rigid(m: np.ndarray) -> np.ndarray:
    """(4, 4) ``m`` with its rotation block replaced by the nearest rotation (SVD projection).

    Published extrinsics are printed to a limited precision, so their rotation block is orthonormal
    only to ~1e-6; projecting keeps ``inv(T)`` (a transpose) an exact inverse.
    """
    m = np.array(m, np.float64)
    u, _, vt = np.linalg.svd(m[:3, :3])
    m[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return m


def transform_trajectory(traj: Trajectory, left: np.ndarray | None = None, right: np.ndarray | None = None,
                         shift_us: int = 0) -> Trajectory:
    """Poses ``left @ T @ right`` (4x4 each, None: identity), stamps shifted by ``shift_us``.

    This is how a ground truth of one frame (body, IMU, marker) becomes the event camera's: for
    T_world_body, ``right = T_body_cam`` gives T_world_cam.
    """
    m = traj.matrices()
    if left is not None:
        m = np.asarray(left, np.float64) @ m
    if right is not None:
        m = m @ np.asarray(right, np.float64)
    return Trajectory.from_arrays(traj.t + int(shift_us), matrix_to_pose(m))


def rigid(m: np.ndarray, source: Path | str, what: str) -> np.ndarray:
    """``m`` as a (4, 4) rigid transform (rotation re-orthonormalised), or an :class:`InputError` naming ``what``."""
    try:
        m = np.asarray(m, np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise InputError(source, f"{what} must be 16 numbers (a 4 x 4 matrix)") from None
    if not np.allclose(m[3], [0, 0, 0, 1]) or not np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-4):
        raise InputError(source, f"{what} is not a rigid transform")
    return nearest_rigid(m)


def read_yaml(path: Path) -> dict:
    """A YAML mapping (OpenCV's ``%YAML:1.0`` first line tolerated)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    if text.startswith("%YAML:"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(path, f"invalid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a YAML mapping")
    return data


def yaml_transform(path: Path, *keys: str) -> np.ndarray:
    """The 4 x 4 transform at ``data[keys[0]][keys[1]]...`` of a YAML file.

    Accepts a nested list, 16 flat numbers, or an OpenCV-style ``{rows, cols, data}`` mapping.
    """
    node = read_yaml(path)
    where = ".".join(keys)
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            raise InputError(path, f"missing {where}")
        node = node[k]
    if isinstance(node, dict) and "data" in node:
        node = node["data"]
    return rigid(node, path, where)


def pose7_transform(entry: dict, source: Path, what: str) -> np.ndarray:
    """(4, 4) transform from a ``{px, py, pz, qx, qy, qz, qw}`` mapping (Basalt JSON)."""
    try:
        pose = np.array([float(entry[k]) for k in ("px", "py", "pz", "qx", "qy", "qz", "qw")])
    except (KeyError, TypeError, ValueError):
        raise InputError(source, f"{what} must have numeric px py pz qx qy qz qw") from None
    if not np.isclose(np.linalg.norm(pose[3:]), 1.0, atol=1e-3):
        raise InputError(source, f"{what}: quaternion is not unit length")
    return pose_to_matrix(pose)


def read_stamps(path: Path, scale_to_us: float, column: int = -1) -> np.ndarray:
    """(M,) int64 µs from a text file of one stamp per line (``#`` comments and header words skipped).

    Args:
        scale_to_us: factor from the file's unit to µs (1 for µs, 1e6 for seconds).
        column: which whitespace/comma separated column holds the stamp.
    """
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    values = []
    for n, line in enumerate(lines, 1):
        words = line.replace(",", " ").split()
        if not words or words[0].startswith("#") or words[0][0].isalpha():
            continue
        try:
            values.append(float(words[column]))
        except (ValueError, IndexError):
            raise InputError(path, f"line {n}: no timestamp in column {column} of {line[:60]!r}") from None
    if not values:
        raise InputError(path, "no timestamps found")
    stamps = np.rint(np.asarray(values) * scale_to_us).astype(np.int64)
    if (np.diff(stamps) <= 0).any():
        i = int(np.flatnonzero(np.diff(stamps) <= 0)[0]) + 1
        raise InputError(path, f"timestamps must increase; entry {i} ({values[i]}) does not")
    return stamps


def scan(root: Path, depth: int = SCAN_DEPTH) -> list[Path]:
    """Every path under ``root`` down to ``depth`` levels, sorted; hidden names are skipped.

    Depth-limited because a dataset root holds image folders of tens of thousands of files that
    no loader needs to list. Hidden names include the partial files of an unfinished atomic write.
    """
    out: list[Path] = []
    level = [root]
    for _ in range(depth):
        nxt = []
        for folder in level:
            try:
                children = sorted(c for c in folder.iterdir() if not c.name.startswith("."))
            except OSError:
                continue
            out.extend(children)
            nxt.extend(c for c in children if c.is_dir())
        level = nxt
    return sorted(out)


def find_optional(root: Path, patterns: Iterable[str], depth: int = SCAN_DEPTH) -> Path | None:
    """The first path under ``root`` whose name matches the first pattern that matches anything."""
    paths = scan(root, depth)
    for pattern in patterns:
        hits = [p for p in paths if fnmatch.fnmatch(p.name, pattern)]
        if hits:
            return hits[0]
    return None


def find_one(root: Path, patterns: Iterable[str], what: str, depth: int = SCAN_DEPTH) -> Path:
    """Like :func:`find_optional`, but an :class:`InputError` naming ``what`` when nothing matches."""
    patterns = list(patterns)
    hit = find_optional(root, patterns, depth)
    if hit is None:
        raise InputError(root, f"no {what} found (looked for {', '.join(patterns)} up to {depth} folders deep)")
    return hit


def check_root(root: str | Path) -> Path:
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "dataset root is not a folder")
    return root


def lookup(
    root: str | Path, dataset: str, sequence: str, entries: Callable[[Path], dict[str, Path]]
) -> tuple[Path, Path]:
    """``(root, path of sequence)`` from a dataset module's ``entries(root)`` listing, or an InputError."""
    root = check_root(root)
    found = entries(root)
    if sequence not in found:
        raise unknown_sequence(root, dataset, sequence, sorted(found))
    return root, found[sequence]


def unknown_sequence(root: Path, dataset: str, sequence: str, present: list[str]) -> InputError:
    found = ", ".join(present) if present else "none"
    return InputError(root, f"{dataset} sequence {sequence!r} not found (sequences found here: {found})")

