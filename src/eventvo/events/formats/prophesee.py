"""Prophesee files: ``.raw`` (EVT 2.0, EVT 3.0) and ``.dat`` (CD events).

Both start with ``% `` text header lines (``% evt 3.0``, ``% geometry 1280x720``, ``% Width 640``).

* EVT 3.0 (16-bit words, stateful and vectorised) is decoded by the ``evt3`` package (Rust).
* EVT 2.0 (32-bit words: type in bits 28-31; CD_OFF/CD_ON carry the 6 timestamp LSBs in 22-27,
  x in 11-21, y in 0-10; EVT_TIME_HIGH carries the 28 timestamp MSBs) by a numba kernel over the
  memory-mapped words.
* DAT: after the header, one byte event type and one byte event size (8), then events of a
  32-bit timestamp (µs) and a 32-bit word with x in bits 0-13, y in 14-27, polarity in 28-31.
"""

from __future__ import annotations

import re
from pathlib import Path

import evt3
import numba
import numpy as np

from ...errors import InputError
from ..recording import Recording
from ._common import error_text, fixed_records, make_events, unwrap_u32

#: Header bytes scanned at most (real headers are well under 4 KiB).
_MAX_HEADER = 1 << 16


def read_header(path: Path) -> tuple[dict[str, str], int]:
    """(``% key value`` header lines as a dict with lower-case keys, offset of the binary data)."""
    try:
        with open(path, "rb") as f:
            head = f.read(_MAX_HEADER)
    except OSError as exc:
        raise InputError(path, f"cannot open ({exc.strerror})") from None
    fields: dict[str, str] = {}
    pos = 0
    while pos < len(head) and head[pos : pos + 1] == b"%":
        end = head.find(b"\n", pos)
        if end < 0:
            raise InputError(path, "header line without end: truncated file")
        line = head[pos + 1 : end].decode("latin-1").strip()
        pos = end + 1
        if line.lower() == "end":
            break
        key, _, value = line.partition(" ")
        if key:
            fields[key.lower()] = value.strip()
    return fields, pos


def _header_size(fields: dict[str, str]) -> tuple[int, int] | None:
    """(width, height) from ``geometry WxH``, ``format EVT3;height=..;width=..`` or ``width``/``height``."""
    m = re.fullmatch(r"(\d+)\s*x\s*(\d+)", fields.get("geometry", ""))
    if m:
        return int(m[1]), int(m[2])
    fmt = dict(kv.split("=", 1) for kv in fields.get("format", "").split(";") if "=" in kv)
    for src in (fmt, fields):
        if src.get("width", "").isdigit() and src.get("height", "").isdigit():
            return int(src["width"]), int(src["height"])
    return None


def _evt_version(fields: dict[str, str]) -> str | None:
    if "evt" in fields:
        return fields["evt"]
    fmt = fields.get("format", "").split(";")[0].upper()
    return {"EVT2": "2.0", "EVT21": "2.1", "EVT3": "3.0"}.get(fmt)


@numba.njit(cache=True, nogil=True)
def _evt2_count(words):
    n = 0
    for w in words:
        if (w >> 28) <= 1:
            n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _evt2_decode(words, x, y, t, p):
    """Decode EVT 2.0 words; returns the number of unknown word types seen."""
    high = np.int64(0)
    last = np.int64(-1)
    wraps = np.int64(0)
    k = 0
    unknown = 0
    for w in words:
        typ = w >> 28
        if typ <= 1:
            x[k] = (w >> 11) & 0x7FF
            y[k] = w & 0x7FF
            t[k] = (((wraps << 28) + high) << 6) | ((w >> 22) & 0x3F)
            p[k] = typ
            k += 1
        elif typ == 8:
            high = np.int64(w & 0x0FFFFFFF)
            if high < last:
                wraps += 1  # the 34-bit µs counter rolled over (every ~4.8 h)
            last = high
        elif typ != 10 and typ != 14 and typ != 15:
            unknown += 1
    return unknown


def _read_evt2(path: Path, offset: int):
    size = path.stat().st_size - offset
    if size % 4:
        raise InputError(path, f"EVT 2.0 data is {size} bytes, not a whole number of 32-bit words: truncated file")
    words = np.memmap(path, np.dtype("<u4"), "r", offset=offset) if size else np.zeros(0, np.uint32)
    n = _evt2_count(words)
    x, y = np.empty(n, np.uint16), np.empty(n, np.uint16)
    t, p = np.empty(n, np.int64), np.empty(n, np.uint8)
    unknown = _evt2_decode(words, x, y, t, p)
    if unknown > len(words) // 100:
        raise InputError(path, f"{unknown} of {len(words)} words have reserved EVT 2.0 types: corrupt or not EVT 2.0")
    return x, y, t, p


def _read_evt3(path: Path):
    try:
        ev = evt3.decode_file(str(path))
    except (OSError, ValueError, RuntimeError) as exc:
        raise InputError(path, f"cannot decode EVT 3.0 data ({error_text(exc)})") from None
    t = np.asarray(ev.t)
    if len(t) and t.max() > np.iinfo(np.int64).max:
        raise InputError(path, "EVT 3.0 timestamps overflow")
    return np.asarray(ev.x), np.asarray(ev.y), t.view(np.int64), np.asarray(ev.p)


def read_raw(
    path: str | Path,
    *,
    sort: bool = False,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """A Prophesee ``.raw`` recording in EVT 2.0 or EVT 3.0 (version from the header).

    The sensor size is ``resolution`` (width, height) when given, else the header's geometry,
    else max coordinate + 1.
    """
    path = Path(path)
    fields, offset = read_header(path)
    version = _evt_version(fields)
    if version is None:
        raise InputError(path, "no Prophesee header with the EVT version ('% evt 3.0'): not a .raw recording")
    if version.startswith("2.0"):
        x, y, t, p = _read_evt2(path, offset)
    elif version.startswith("3"):
        x, y, t, p = _read_evt3(path)
    else:
        raise InputError(path, f"EVT {version} is not supported (EVT 2.0 and 3.0 are)")
    meta = {"evt": version}
    events = make_events(
        x, y, t, p, source=path, resolution=resolution, stored=_header_size(fields), metadata=meta, sort=sort
    )
    return Recording(events, path, f"evt{version[0]}", metadata=meta)


_DAT_EVENT = np.dtype([("t", "<u4"), ("d", "<u4")])


def read_dat(
    path: str | Path,
    *,
    sort: bool = False,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """A Prophesee ``.dat`` file of CD events; 32-bit timestamp wrap-arounds are unrolled."""
    path = Path(path)
    fields, offset = read_header(path)
    if offset == 0:
        raise InputError(path, "no '% ' header lines: not a Prophesee .dat file")
    with open(path, "rb") as f:
        f.seek(offset)
        kind = f.read(2)
    if len(kind) < 2:
        raise InputError(path, "contains no events")
    if kind[1] != _DAT_EVENT.itemsize:
        raise InputError(path, f"event size {kind[1]} bytes, expected {_DAT_EVENT.itemsize}: not a CD .dat file")
    raw = fixed_records(path, _DAT_EVENT, offset + 2)
    t = unwrap_u32(raw["t"])
    d = raw["d"]
    x = (d & 0x3FFF).astype(np.uint16)
    y = ((d >> 14) & 0x3FFF).astype(np.uint16)
    p = (d >> 28) & 0xF
    meta = {"dat_event_type": int(kind[0])}
    events = make_events(
        x, y, t, p, source=path, resolution=resolution, stored=_header_size(fields), metadata=meta, sort=sort
    )
    return Recording(events, path, "dat", metadata=meta)
