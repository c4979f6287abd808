"""Shared steps of every reader: polarity and coordinate conversion, sensor size, sort/validate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...errors import InputError
from ..container import EventArray


def sensor_size(
    x: np.ndarray,
    y: np.ndarray,
    resolution: tuple[int, int] | None,
    stored: tuple[int, int] | None,
    metadata: dict,
) -> tuple[int, int]:
    """(width, height), px: the ``resolution`` option, else what the file stores, else max + 1.

    The last case is recorded in ``metadata["resolution_source"]`` because a sensor whose border
    pixels never fired looks smaller than it is.
    """
    if resolution is not None:
        metadata["resolution_source"] = "option"
        return int(resolution[0]), int(resolution[1])
    if stored is not None:
        metadata["resolution_source"] = "file"
        return int(stored[0]), int(stored[1])
    metadata["resolution_source"] = "max coordinate + 1 (pass resolution= / --resolution to set it)"
    return int(np.floor(x.max())) + 1, int(np.floor(y.max())) + 1


def _integer_coords(a: np.ndarray, name: str, source, limit: int = 1 << 16) -> np.ndarray:
    """Coordinates as uint16, rejecting negative, fractional or too large values by index.

    Bounds against the sensor size are checked afterwards by :meth:`EventArray.validate`.
    """
    if a.dtype == np.uint16:
        return a
    bad = a < 0
    if np.issubdtype(a.dtype, np.floating):
        bad |= ~np.isfinite(a) | (a != np.floor(a))
    bad |= a >= limit
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(source, f"event {i} has {name}={a[i]}, not a pixel coordinate in 0..{limit - 1}")
    return a.astype(np.uint16)


def polarity(p: np.ndarray) -> np.ndarray:
    """(N,) int8 in {-1, +1} from 0/1, ±1 or bool polarity of any dtype (> 0 is ON).

    int8 input that already holds negative values is returned as is (no copy, so memory-mapped
    columns stay mapped); :meth:`EventArray.validate` then rejects anything but ±1.
    """
    p = np.asarray(p)
    if p.dtype == np.int8 and len(p) and p.min() < 0:
        return p
    out = (p > 0).view(np.int8)
    out = out * np.int8(2)
    out -= 1
    return out


def make_events(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    *,
    source,
    resolution: tuple[int, int] | None = None,
    stored: tuple[int, int] | None = None,
    metadata: dict | None = None,
    sort: bool = False,
) -> EventArray:
    """Build a checked :class:`EventArray` from raw columns of a file.

    Args:
        x, y: (N,) integer pixel coordinates of any dtype (float32 ones stay float32: undistorted).
        t: (N,) timestamps, µs, any integer dtype.
        p: (N,) polarity, 0/1, ±1 or bool.
        source: file named in errors.
        resolution: (width, height) given by the user; wins over ``stored``.
        stored: (width, height) stored in the file, if any.
        metadata: dict that receives ``resolution_source``.
        sort: sort by time (stable) instead of rejecting backwards timestamps.
    """
    if len(t) == 0:
        raise InputError(source, "contains no events")
    if not (len(x) == len(y) == len(p) == len(t)):
        raise InputError(source, f"event columns differ in length: x {len(x)}, y {len(y)}, t {len(t)}, p {len(p)}")
    meta = {} if metadata is None else metadata
    if x.dtype != np.float32:
        x = _integer_coords(np.asarray(x), "x", source)
        y = _integer_coords(np.asarray(y), "y", source)
    else:
        bad = ~(np.isfinite(x) & np.isfinite(y))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(source, f"event {i} has a non-finite coordinate (x={x[i]}, y={y[i]})")
    w, h = sensor_size(x, y, resolution, stored, meta)
    t = np.asarray(t)
    if not np.issubdtype(t.dtype, np.integer):
        raise InputError(source, f"timestamps must be integers (µs), got {t.dtype}")
    if t.dtype == np.uint64 and len(t) and t.max() > np.iinfo(np.int64).max:
        raise InputError(source, "timestamps overflow int64 µs")
    ev = EventArray(x, np.asarray(y), t.astype(np.int64, copy=False), polarity(p), h, w)
    if sort and not is_sorted(ev.t):
        ev = ev.sorted()
    return ev.validate(None if source is None else str(source))


def fixed_records(path: Path, dtype: np.dtype, offset: int) -> np.ndarray:
    """(N,) memory-mapped records of ``dtype`` from byte ``offset`` to the end of ``path``.

    Raises:
        InputError: the data is not a whole number of records (truncated file), or holds none.
    """
    size = path.stat().st_size - offset
    if size % dtype.itemsize:
        raise InputError(path, f"{size % dtype.itemsize} bytes after the last whole {dtype.itemsize}-byte event: "
                               "truncated file")
    if size <= 0:
        raise InputError(path, "contains no events")
    return np.memmap(path, dtype, "r", offset=offset)


def unwrap_u32(t: np.ndarray) -> np.ndarray:
    """(N,) 32-bit µs counter values -> int64 µs with the 2**32 wrap-arounds unrolled: a step back of
    more than 2**31 is a wrap (so consecutive events must be less than 2**31 µs, ~36 min, apart)."""
    t = np.asarray(t).astype(np.int64)
    wraps = np.zeros(len(t), np.int64)
    wraps[1:] = np.cumsum(np.diff(t) < -(1 << 31))
    return t + (wraps << 32)


def is_sorted(t: np.ndarray, chunk: int = 1 << 24) -> bool:
    """Whether (N,) ``t`` is non-decreasing, checked in chunks (bounded temporaries)."""
    for s in range(0, max(len(t) - 1, 0), chunk):
        a = t[s : s + chunk + 1]
        if (a[1:] < a[:-1]).any():
            return False
    return True


def error_text(exc: BaseException) -> str:
    """First line of a library exception's message (its class name when empty), for InputError."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def seconds_to_us(t_s: np.ndarray) -> np.ndarray:
    """(N,) float seconds → int64 µs, rounded to the nearest µs."""
    return np.rint(np.asarray(t_s, np.float64) * 1e6).astype(np.int64)


def json_default(obj):
    """``json.dumps`` fallback for numpy values and paths in metadata."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON-serialisable")


def dumps_metadata(metadata: dict) -> str:
    return json.dumps(metadata, default=json_default)
