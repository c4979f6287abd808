"""HDF5 event files: our sequence layout (writer and reader), DSEC / TUM-VIE / VECtor, EDS, MVSEC.

Layouts read (the first that matches, or the group named by ``topic``):

* ``events/{x,y,t,p}`` with optional ``t_offset`` (µs, added to t) and ``ms_to_idx``: DSEC,
  TUM-VIE, VECtor (t u4 since the first event, zstd/blosc through hdf5plugin) and our own files
  (root attr ``format = "eventvo-sequence"``, which add calibration, ground truth, image stamps
  and metadata).
* ``x, y, t, p`` at the root: EDS.
* ``davis/<side>/events``, N x 4 float64 ``x y t[s] p(±1)``: MVSEC (left unless ``topic`` says).
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import hdf5plugin
import numpy as np

from ...errors import ConfigError, InputError
from ...fileio import atomic_path
from ...trajectory import Trajectory
from ..calibration import Calibration
from ..container import EventArray
from ..recording import Recording
from ._common import dumps_metadata, error_text, make_events, seconds_to_us

FORMAT_NAME = "eventvo-sequence"
FORMAT_VERSION = 1

#: Elements per HDF5 chunk of a compressed event column.
_CHUNK = 1 << 18

#: Event files whose first timestamp lies outside [0, _MAX_START) µs store t relative to a
#: ``t_offset``, so that ``ms_to_idx`` does not span the time before the recording (epoch stamps).
_MAX_START = 1 << 32

#: Exceptions h5py raises on unreadable, truncated or oddly structured files.
_H5_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError)


def _filter(compression: str | None) -> dict:
    if compression is None:
        return {}
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    if compression == "blosc":
        return dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    if compression == "zstd":
        return dict(hdf5plugin.Zstd(clevel=3))
    raise ConfigError(f"unknown HDF5 compression {compression!r}; use none, gzip, blosc or zstd")


def write_h5(
    path: str | Path,
    events: EventArray,
    *,
    calibration: Calibration | None = None,
    groundtruth: Trajectory | None = None,
    image_timestamps: np.ndarray | None = None,
    metadata: dict | None = None,
    compression: str | None = None,
) -> None:
    """Write an eventvo sequence file (DSEC-compatible), atomically.

    Layout: ``events/x`` u2, ``events/y`` u2 (f4 for undistorted events), ``events/t`` i8 µs,
    ``events/p`` u1 0/1, group attrs ``height``/``width``; ``ms_to_idx`` u8 at the root (DSEC
    semantics, see :meth:`EventArray.ms_to_idx`); optional ``calibration`` group (attrs),
    ``groundtruth/t`` i8 µs + ``groundtruth/poses`` (N, 7) f8 camera-to-world,
    ``image_timestamps`` i8 µs; root attrs ``format``, ``format_version`` and ``metadata`` (JSON).
    Events whose first timestamp is negative or >= 2**32 µs (e.g. epoch time) are stored as
    ``t - t_offset`` with ``t_offset`` (i8, shape (1,), µs, first stamp rounded down to the ms) at
    the root, as DSEC does; ``ms_to_idx`` then counts from ``t_offset``.

    Args:
        compression: None, ``gzip``, ``blosc`` or ``zstd`` (the last two need hdf5plugin to read).
    """
    opts = _filter(compression)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        g = f.create_group("events")
        g.attrs["height"] = int(events.height)
        g.attrs["width"] = int(events.width)
        t_offset = 0
        if len(events) and not 0 <= events.t_start < _MAX_START:
            t_offset = events.t_start // 1000 * 1000
            events = EventArray(events.x, events.y, events.t - t_offset, events.p, events.height, events.width)
            f.create_dataset("t_offset", data=np.array([t_offset], np.int64))
        columns = {
            "x": events.x,
            "y": events.y,
            "t": events.t,
            "p": (events.p > 0).view(np.uint8),
        }
        for name, data in columns.items():
            if len(data) and opts:
                g.create_dataset(name, data=data, chunks=(min(len(data), _CHUNK),), **opts)
            else:
                g.create_dataset(name, data=data)
        f.create_dataset("ms_to_idx", data=events.ms_to_idx())
        if calibration is not None:
            c = f.create_group("calibration")
            for k in ("width", "height", "fx", "fy", "cx", "cy", "distortion_model"):
                c.attrs[k] = getattr(calibration, k)
            c.attrs["distortion"] = np.asarray(calibration.distortion, np.float64)
        if groundtruth is not None:
            gt = f.create_group("groundtruth")
            gt.create_dataset("t", data=np.asarray(groundtruth.t, np.int64))
            gt.create_dataset("poses", data=np.asarray(groundtruth.poses, np.float64))
        if image_timestamps is not None:
            f.create_dataset("image_timestamps", data=np.asarray(image_timestamps, np.int64))
        if metadata is not None:
            f.attrs["metadata"] = dumps_metadata(metadata)


def _read_column(ds: h5py.Dataset, dtype=None) -> np.ndarray:
    """A whole 1-D dataset in one read (HDF5 converts to ``dtype`` on the fly)."""
    out = np.empty(ds.shape, dtype or ds.dtype)
    if out.size:
        ds.read_direct(out)
    return out


def _scalar(obj) -> int:
    return int(np.asarray(obj[()]).reshape(-1)[0])


def _size_attrs(*objs) -> tuple[int, int] | None:
    for o in objs:
        if o is not None and "width" in o.attrs and "height" in o.attrs:
            return int(o.attrs["width"]), int(o.attrs["height"])
    return None


def _find_events(f: h5py.File, topic: str | None, path: Path):
    """(kind, object) of the events: ``("columns", group)`` or ``("mvsec", dataset)``."""
    if topic is not None:
        obj = f.get(topic.strip("/"))
        if obj is None:
            raise InputError(path, f"no HDF5 group or dataset {topic!r}; top-level keys: {', '.join(f)}")
        if isinstance(obj, h5py.Group) and "events" in obj and not all(k in obj for k in "xytp"):
            obj = obj["events"]
        if isinstance(obj, h5py.Dataset) and obj.ndim == 2 and obj.shape[1] == 4:
            return "mvsec", obj
        if isinstance(obj, h5py.Group) and all(k in obj for k in "xytp"):
            return "columns", obj
        raise InputError(path, f"{topic!r} holds no events (expected x, y, t, p datasets or an N x 4 array)")
    g = f.get("events")
    if isinstance(g, h5py.Group) and all(k in g for k in "xytp"):
        return "columns", g
    if all(k in f and isinstance(f[k], h5py.Dataset) for k in "xytp"):
        return "columns", f
    davis = f.get("davis")
    if isinstance(davis, h5py.Group):
        sides = [s for s in davis if isinstance(davis[s], h5py.Group) and "events" in davis[s]]
        if sides:
            side = "left" if "left" in sides else sides[0]
            return "mvsec", davis[side]["events"]
    raise InputError(
        path,
        "no events found: expected events/{x,y,t,p}, x/y/t/p at the root or davis/<side>/events "
        f"(top-level keys: {', '.join(f) or 'none'})",
    )


def _read_columns(g: h5py.Group, f: h5py.File, meta: dict):
    x, y, p = (_read_column(g[k]) for k in "xyp")
    t = _read_column(g["t"], np.int64)
    for holder in (g, f):
        if "t_offset" in holder:
            off = _scalar(holder["t_offset"])
            meta["t_offset"] = off
            if off:
                t += off
            break
    if x.dtype.kind == "f" and x.dtype != np.float32:
        x, y = x.astype(np.float32), y.astype(np.float32)
    return x, y, t, p


def _read_mvsec(ds: h5py.Dataset, meta: dict):
    a = ds[...]
    meta["hdf5_dataset"] = ds.name
    if a.ndim != 2 or a.shape[1] != 4:
        raise InputError(None, f"{ds.name}: expected N x 4 (x, y, t, p), got shape {a.shape}")
    x, y = a[:, 0], a[:, 1]
    return x, y, seconds_to_us(a[:, 2]), a[:, 3]


def _read_extras(f: h5py.File, path: Path) -> tuple[Calibration | None, Trajectory | None, np.ndarray | None, dict]:
    """Calibration, ground truth, image stamps and metadata of an eventvo sequence file."""
    calib = None
    if "calibration" in f:
        a = f["calibration"].attrs
        try:
            calib = Calibration(
                int(a["width"]),
                int(a["height"]),
                float(a["fx"]),
                float(a["fy"]),
                float(a["cx"]),
                float(a["cy"]),
                distortion_model=str(a["distortion_model"]),
                distortion=tuple(np.asarray(a["distortion"], np.float64).reshape(-1)),
            )
        except ValueError as exc:
            raise InputError(path, f"invalid calibration group: {exc}") from None
    gt = None
    if "groundtruth" in f:
        gt = Trajectory.from_arrays(f["groundtruth/t"][...], f["groundtruth/poses"][...], source=str(path))
    stamps = f["image_timestamps"][...].astype(np.int64) if "image_timestamps" in f else None
    meta = {}
    if "metadata" in f.attrs:
        try:
            meta = json.loads(f.attrs["metadata"])
        except json.JSONDecodeError:
            raise InputError(path, "root attribute 'metadata' is not valid JSON") from None
    return calib, gt, stamps, meta


def _check_version(f: h5py.File, path: Path) -> None:
    if int(f.attrs.get("format_version", 0)) > FORMAT_VERSION:
        version = f.attrs["format_version"]
        raise InputError(path, f"format_version {version} is newer than this eventvo reads ({FORMAT_VERSION})")


def read_h5_header(path: str | Path) -> tuple[Calibration | None, Trajectory | None, np.ndarray | None, dict]:
    """Calibration, ground truth, image stamps and metadata of an eventvo sequence file, without
    reading its events (what a dataset loader needs to describe the sequence)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT_NAME:
                raise InputError(path, f"not an eventvo sequence file (root attribute format != {FORMAT_NAME!r})")
            _check_version(f, path)
            return _read_extras(f, path)
    except _H5_ERRORS as exc:
        raise InputError(path, f"cannot read HDF5 file ({error_text(exc)})") from None


def read_h5(
    path: str | Path,
    *,
    sort: bool = False,
    topic: str | None = None,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """Read any of the HDF5 layouts in the module docstring.

    Args:
        topic: HDF5 path of the events (e.g. ``davis/right`` for MVSEC's right camera).
        resolution: (width, height), px; default: ``height``/``width`` attrs, the calibration, or
            max coordinate + 1.
    """
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            ours = f.attrs.get("format") == FORMAT_NAME
            if ours:
                _check_version(f, path)
            calib, gt, stamps, meta = _read_extras(f, path) if ours else (None, None, None, {})
            kind, obj = _find_events(f, topic, path)
            if kind == "mvsec":
                x, y, t, p = _read_mvsec(obj, meta)
                stored = None
            else:
                x, y, t, p = _read_columns(obj, f, meta)
                stored = _size_attrs(obj, f, f.get("calibration"))
    except InputError as exc:
        if exc.path is None:
            raise InputError(path, exc.problem) from None
        raise
    except _H5_ERRORS as exc:
        raise InputError(path, f"cannot read HDF5 file ({error_text(exc)})") from None
    events = make_events(x, y, t, p, source=path, resolution=resolution, stored=stored, metadata=meta, sort=sort)
    return Recording(events, path, "h5", calib, gt, stamps, meta)
