"""Text event files: bare ``.txt``/``.csv`` event lists, the Event Camera Dataset folder, writers.

Parsing runs a numba kernel over the raw bytes, one block of :data:`_BLOCK` bytes at a time, writing
straight into the final columns (13 bytes per event, allocated from the file size and grown only
for unusually short lines), so a file needs less RAM than its own size plus one block.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...errors import ConfigError, InputError
from ...fileio import atomic_path
from ...kernels.events import ERR_COLUMNS, ERR_INTEGER, ERR_NUMBER, FULL, format_text_block, parse_text_block
from ...trajectory import read_tum, write_tum
from ..calibration import read_ecd_calib
from ..container import EventArray
from ..recording import Recording
from ._common import make_events

#: Bytes parsed per kernel call.
_BLOCK = 1 << 25

#: Units accepted by ``time_unit``, in the kernel's mode order.
TIME_UNITS = ("s", "ms", "us", "ns")

#: Header words recognised as column names (lower case).
_HEADER_NAMES = {
    "t": "t", "ts": "t", "time": "t", "timestamp": "t", "timestamps": "t", "t_s": "t", "t_us": "t",
    "x": "x", "y": "y",
    "p": "p", "pol": "p", "polarity": "p", "on": "p",
}  # fmt: skip

_SEPARATOR = re.compile(r"[,\s]+")


def column_roles(columns: str) -> np.ndarray:
    """Column roles for ``columns`` such as ``txyp`` or ``xytp`` (``_`` skips a column)."""
    named = sorted(c for c in str(columns) if c != "_")
    if not isinstance(columns, str) or named != sorted("txyp"):
        raise ConfigError(
            f"columns must name t, x, y and p once each (and '_' for ignored columns), e.g. txyp; got {columns!r}"
        )
    return np.array(["txyp".find(c) for c in columns], np.int64)


def _first_line(head: bytes) -> tuple[int, str]:
    """(byte offset just after it, text) of the first non-blank, non-comment line of ``head``."""
    pos = 0
    while pos < len(head):
        end = head.find(b"\n", pos)
        end = len(head) if end < 0 else end
        text = head[pos:end].decode("utf-8", errors="replace").strip()
        if text and not text.startswith("#"):
            return end + 1, text
        pos = end + 1
    return len(head), ""


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def _header_columns(words: list[str]) -> str | None:
    """Column order from header words (``timestamp,x,y,polarity`` → ``txyp``), else None."""
    cols = "".join(_HEADER_NAMES.get(w.strip("\"' ").lower(), "_") for w in words)
    return cols if sorted(c for c in cols if c != "_") == sorted("txyp") else None


def _line_number(path: Path, offset: int) -> int:
    """1-based line number of byte ``offset`` of the file (counted in blocks, for huge files)."""
    count = 1
    with open(path, "rb") as f:
        done = 0
        while done < offset:
            block = f.read(min(_BLOCK, offset - done))
            if not block:
                break
            count += block.count(b"\n")
            done += len(block)
    return count


def _after_last_newline(block: np.ndarray, n: int) -> int:
    """Index just after the last ``\\n`` in ``block[:n]`` (0 if none), searching from the end."""
    hi = n
    while hi > 0:
        lo = max(0, hi - (1 << 16))
        nl = np.flatnonzero(block[lo:hi] == 10)
        if len(nl):
            return lo + int(nl[-1]) + 1
        hi = lo
    return 0


def _grow(cols: list[np.ndarray]) -> list[np.ndarray]:
    """The columns copied into arrays 1.5 times as long."""
    cap = len(cols[0])
    new = cap + cap // 2 + 1
    out = []
    for a in cols:
        b = np.empty(new, a.dtype)
        b[:cap] = a
        out.append(b)
    return out


def parse_events_text(
    path: str | Path,
    *,
    columns: str | None = None,
    time_unit: str | None = None,
    metadata: dict | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Parse an event list into raw columns.

    Args:
        columns: order of the columns, e.g. ``txyp`` (default, the ECD order) or ``xytp``; a header
            line naming the columns (``t,x,y,p``, ``timestamp x y polarity``) sets it when not given.
        time_unit: ``s``, ``ms``, ``us`` or ``ns``; default: ``s`` if the first timestamp has a
            decimal point or exponent, else ``us``.
        metadata: dict that receives the ``columns`` and ``time_unit`` used.

    Returns:
        x (N,) uint16, y (N,) uint16, t (N,) int64 µs, p (N,) int8 ±1, in file order.
    """
    path = Path(path)
    if time_unit is not None and time_unit not in TIME_UNITS:
        raise ConfigError(f"unknown time unit {time_unit!r}; use one of {', '.join(TIME_UNITS)}")
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise InputError(path, f"cannot open ({exc.strerror})") from None
    with f:
        head = f.read(1 << 16)
        start = 3 if head.startswith(b"\xef\xbb\xbf") else 0
        head = head[start:]
        after, first = _first_line(head)
        if not first:
            raise InputError(path, "contains no events")
        words = [w for w in _SEPARATOR.split(first) if w]
        skip = start
        if not all(_is_number(w) for w in words):
            if any(_is_number(w) for w in words) and _header_columns(words) is None:
                raise InputError(path, f"line 1: not a number in {first[:60]!r}")
            columns = columns or _header_columns(words)
            skip = start + after
            nxt = _first_line(head[after:])[1]
            words = [w for w in _SEPARATOR.split(nxt) if w]
        columns = columns or "txyp"
        roles = column_roles(columns)
        if time_unit is None:
            tword = words[columns.index("t")] if len(words) > columns.index("t") else ""
            time_unit = "s" if ("." in tword or "e" in tword.lower()) else "us"
        mode = TIME_UNITS.index(time_unit)
        if metadata is not None:
            metadata.update(columns=columns, time_unit=time_unit)
        f.seek(skip)
        size = path.stat().st_size
        cap = max(1024, (size - skip) // 16)
        cols = [np.empty(cap, np.uint16), np.empty(cap, np.uint16), np.empty(cap, np.int64), np.empty(cap, np.int8)]
        block = np.empty(_BLOCK, np.uint8)
        carry = 0
        row = 0
        offset = skip
        while True:
            got = f.readinto(memoryview(block)[carry:_BLOCK])
            n = carry + got
            if n == 0:
                break
            end = n if got == 0 else _after_last_newline(block, n)
            if end == 0 and n >= _BLOCK:
                raise InputError(path, f"line longer than {_BLOCK} bytes: not an event list")
            pos = 0
            while pos < end:
                row, err, bad, nfield = parse_text_block(block[pos:end], end - pos, roles, mode, *cols, row)
                if err == FULL:
                    cols = _grow(cols)
                    pos += bad
                    continue
                if err:
                    _raise_parse_error(path, offset + pos + bad, err, nfield, len(roles), columns)
                break
            offset += end
            carry = n - end
            block[:carry] = block[end:n]
            if got == 0:
                break
    if row == 0:
        raise InputError(path, "contains no events")
    for a in cols:
        a.resize(row, refcheck=False)
    return cols[0], cols[1], cols[2], cols[3]


def _raise_parse_error(path: Path, offset: int, err: int, nfield: int, ncols: int, columns: str):
    line = _line_number(path, offset)
    with open(path, "rb") as f:
        f.seek(offset)
        text = f.readline(200).decode("utf-8", errors="replace").strip()
    if err == ERR_COLUMNS:
        problem = f"expected {ncols} columns ({columns}), got {nfield}"
    elif err == ERR_NUMBER:
        problem = f"column {nfield + 1} is not a number"
    elif err == ERR_INTEGER:
        problem = f"column {nfield + 1} ({columns[nfield]}) must be an integer"
    else:
        problem = f"column {nfield + 1} ({columns[nfield]}) is outside 0..65535"
    raise InputError(path, f"line {line}: {problem} in {text[:60]!r}")


def read_text(
    path: str | Path,
    *,
    sort: bool = False,
    columns: str | None = None,
    time_unit: str | None = None,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """A bare event list (``.txt``/``.csv``); see :func:`parse_events_text` for the options.

    The sensor size is ``resolution`` (width, height) when given, else max coordinate + 1.
    """
    path = Path(path)
    meta: dict = {}
    x, y, t, p = parse_events_text(path, columns=columns, time_unit=time_unit, metadata=meta)
    events = make_events(x, y, t, p, source=path, resolution=resolution, metadata=meta, sort=sort)
    return Recording(events, path, "txt", metadata=meta)


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR chunk (reads 24 bytes), or None if not a readable PNG."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def read_image_list(path: Path) -> tuple[np.ndarray, list[str]]:
    """``images.txt``: ``t[s] path`` lines (ECD) or ``id t[s] path`` (UZH-FPV).

    Returns (M,) int64 µs timestamps and the image paths as written.
    """
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    stamps, names = [], []
    for n, line in enumerate(lines, 1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if len(words) not in (2, 3):
            raise InputError(path, f"line {n}: expected 't path' or 'id t path', got {line[:60]!r}")
        try:
            stamps.append(float(words[-2]))
        except ValueError:
            raise InputError(path, f"line {n}: timestamp {words[-2]!r} is not a number") from None
        names.append(words[-1])
    return np.rint(np.asarray(stamps, np.float64) * 1e6).astype(np.int64), names


def read_ecd(
    folder: str | Path,
    *,
    sort: bool = False,
    time_unit: str | None = None,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """An Event Camera Dataset / RPG folder: ``events.txt`` (``t[s] x y p``) plus the optional
    ``calib.txt``, ``groundtruth.txt`` and ``images.txt`` (ECD or UZH-FPV layout).

    The sensor size is ``resolution`` (width, height) when given, else the size of the first image
    of ``images.txt`` (PNG header), else max coordinate + 1 (noted in the metadata). A folder without
    ``calib.txt`` gives ``calibration=None``.
    """
    folder = Path(folder)
    events_path = folder / "events.txt"
    if not events_path.is_file():
        raise InputError(folder, "no events.txt in this folder")
    meta: dict = {}
    stamps = None
    stored = None
    if (folder / "images.txt").is_file():
        stamps, names = read_image_list(folder / "images.txt")
        if names:
            stored = png_size(folder / names[0])
            if stored is not None:
                meta["resolution_image"] = names[0]
    x, y, t, p = parse_events_text(events_path, columns="txyp", time_unit=time_unit or "s")
    events = make_events(x, y, t, p, source=events_path, resolution=resolution, stored=stored, metadata=meta, sort=sort)
    calib_path = folder / "calib.txt"
    calib = _decoded(read_ecd_calib, calib_path, events.width, events.height) if calib_path.is_file() else None
    gt_path = folder / "groundtruth.txt"
    gt = _decoded(read_tum, gt_path) if gt_path.is_file() else None
    return Recording(events, folder, "ecd", calib, gt, stamps, meta)


def _decoded(reader, path: Path, *args):
    """``reader(path, *args)`` with a binary (non-UTF-8) file reported as an InputError."""
    try:
        return reader(path, *args)
    except UnicodeDecodeError:
        raise InputError(path, "not a text file (cannot decode it as UTF-8)") from None


#: Events formatted per writer block (at most 48 bytes each).
_WRITE_BLOCK = 1 << 20


def write_txt(path: str | Path, events: EventArray, time_unit: str = "s") -> None:
    """Write ECD ``events.txt`` lines ``t x y p`` (p 0/1), atomically.

    Args:
        time_unit: ``s`` (six decimals, exact for µs stamps) or ``us`` (integers).
    """
    if time_unit not in ("s", "us"):
        raise ConfigError(f"write_txt time_unit must be 's' or 'us', got {time_unit!r}")
    if events.is_undistorted:
        raise ConfigError("write_txt writes integer pixel coordinates; these events are undistorted (float)")
    buf = np.empty(_WRITE_BLOCK * 48, np.uint8)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        for s in range(0, len(events), _WRITE_BLOCK):
            e = events.slice_index(s, s + _WRITE_BLOCK)
            n = format_text_block(e.x, e.y, e.t, e.p, time_unit == "s", buf)
            f.write(memoryview(buf)[:n])


def write_ecd(folder: str | Path, recording: Recording, *, image_paths: list[str] | None = None) -> None:
    """Write a recording as an Event Camera Dataset folder.

    Writes ``events.txt``; ``calib.txt`` (``fx fy cx cy k1 k2 p1 p2 k3``) when the recording has a
    calibration; ``groundtruth.txt`` when it has ground truth; and ``images.txt`` (``t[s] path``)
    only when ``image_paths`` names the image files (relative to ``folder``, one per image
    timestamp, already written there), since the format has no image-less frame list.
    The ECD layout stores no sensor size: a reader gets it back from the first PNG image, or needs
    ``resolution=`` when there are none.
    """
    folder = Path(folder)
    calib = recording.calibration
    if calib is not None and calib.distortion_model == "equidistant":
        raise ConfigError("ECD calib.txt stores radtan distortion only; this calibration is equidistant")
    if calib is not None and len(calib.distortion) > 5:
        raise ConfigError("ECD calib.txt stores at most 5 radtan coefficients (k1 k2 p1 p2 k3)")
    if image_paths is not None:
        stamps = recording.image_timestamps
        if stamps is None or len(stamps) != len(image_paths):
            n = 0 if stamps is None else len(stamps)
            raise ConfigError(f"image_paths lists {len(image_paths)} images for {n} image timestamps")
        missing = [p for p in image_paths if not (folder / p).is_file()]
        if missing:
            raise ConfigError(f"{folder}: image {missing[0]} does not exist; write the images before images.txt")
    folder.mkdir(parents=True, exist_ok=True)
    write_txt(folder / "events.txt", recording.events)
    if calib is not None:
        dist = list(calib.distortion) + [0.0] * (5 - len(calib.distortion))
        with atomic_path(folder / "calib.txt") as tmp:
            tmp.write_text(" ".join(repr(float(v)) for v in [calib.fx, calib.fy, calib.cx, calib.cy, *dist]) + "\n")
    if recording.groundtruth is not None:
        write_tum(recording.groundtruth, folder / "groundtruth.txt")
    if image_paths is not None:
        with atomic_path(folder / "images.txt") as tmp:
            tmp.write_text("".join(f"{t / 1e6:.6f} {p}\n" for t, p in zip(recording.image_timestamps, image_paths)))
