"""jAER / cAER AEDAT 2.0 and AEDAT 3.1 files (``.aedat``), polarity events only.

AEDAT 2.0 (jAER): ``#!AER-DAT2.0\\r\\n`` and more ``#`` comment lines (one of them usually
``# AEChip: <java class>`` naming the sensor), then big-endian 8-byte events: a 32-bit address and
a 32-bit timestamp (µs, wraps every 2**32 µs). The address layout depends on the sensor:

* DVS128 (16-bit address): polarity in bit 0 (0 is ON), x in bits 1-7, y in bits 8-14.
* DAVIS (32-bit address): bit 31 set marks an APS/IMU sample, bit 10 set an external trigger;
  polarity in bit 11 (1 is ON), x in bits 12-21, y in bits 22-30.

jAER stores both sensors' x mirrored and y with the origin at the bottom; the events returned here
use the image convention of the other readers (origin top-left): x = W - 1 - x_raw,
y = H - 1 - y_raw. The mirroring needs the sensor size, which the chip name gives (DVS128,
DAVIS128/208/240/346/640, SBret10); for another chip pass ``resolution``.

AEDAT 3.1 (cAER, libcaer): ``#!AER-DAT3.1\\r\\n``, ``#`` header lines up to ``#!END-HEADER\\r\\n``
(the sensor size as ``dvsSizeX``/``dvsSizeY`` attributes of the source's XML or a
``#Source K: DAVIS240C`` chip name), then packets: a 28-byte little-endian header (int16 type,
int16 source, int32 event size, int32 timestamp offset, int32 timestamp overflow, int32 capacity,
int32 number, int32 valid) and capacity x size bytes of events. A polarity event (type 1) is a
uint32 (bit 0 valid, bit 1 polarity, y in bits 2-16, x in bits 17-31; origin top-left) and an
int32 timestamp (µs, 31 bits; the packet's overflow counter gives the bits above).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...errors import InputError
from ..recording import Recording
from ._common import fixed_records, make_events, unwrap_u32

MAGIC2 = b"#!AER-DAT2.0\r\n"
MAGIC3 = b"#!AER-DAT3.1\r\n"
_END3 = b"#!END-HEADER\r\n"
#: Header bytes scanned at most (real headers, with cAER's XML configuration, are well under 1 MiB).
_MAX_HEADER = 1 << 20

#: Sensor (width, height) by a chip name's model token.
_CHIPS = {
    "DVS128": (128, 128),
    "DAVIS128": (128, 128),
    "DAVIS208": (208, 192),
    "DAVIS240": (240, 180),
    "SBRET10": (240, 180),  # the DAVIS240's name in early jAER files
    "DAVIS346": (346, 260),
    "DAVIS640": (640, 480),
    "DVXPLORER": (640, 480),
}

_EVENT2 = np.dtype([("a", ">u4"), ("t", ">u4")])
_PACKET = np.dtype(
    [("type", "<i2"), ("source", "<i2"), ("size", "<i4"), ("ts_offset", "<i4"), ("ts_overflow", "<i4"),
     ("capacity", "<i4"), ("number", "<i4"), ("valid", "<i4")]
)  # fmt: skip
_POLARITY3 = np.dtype([("d", "<u4"), ("t", "<i4")])
_POLARITY_TYPE = 1


def _chip_size(name: str) -> tuple[int, int] | None:
    """(width, height) of a chip named in a header (``eu.seebetter.ini.chips.davis.DAVIS240C``), or None."""
    model = name.upper().rsplit(".", 1)[-1]
    for key, size in _CHIPS.items():
        if model.startswith(key):
            return size
    return None


#: Bytes a header line may hold: printable Latin-1 text, tabs and the ``\r`` of ``\r\n``.
_TEXT = bytes(range(0x20, 0x100)) + b"\t\r"


def _header_lines(path: Path, head: bytes, end_marker: bytes | None) -> tuple[list[str], int]:
    """(``#`` header lines without the ``#``, offset of the binary data).

    AEDAT 2.0 (``end_marker`` None) marks no end of its header: it ends at the first line that does
    not start with ``#``. A data word may start with the byte ``#`` too (0x23: a DAVIS address with
    raw y 140-143), so a ``#`` followed by non-text bytes before its line's end is data, not header.
    """
    lines, pos = [], 0
    while pos < len(head) and head[pos : pos + 1] == b"#":
        end = head.find(b"\n", pos)
        if end_marker is None and head[pos : end if end >= 0 else len(head)].translate(None, _TEXT):
            break
        if end < 0:
            raise InputError(path, "header line without end: truncated file")
        line = head[pos:end].rstrip(b"\r")
        pos = end + 1
        if end_marker is not None and line + b"\r\n" == end_marker:
            return lines, pos
        lines.append(line[1:].decode("latin-1").strip())
    if end_marker is not None:
        raise InputError(path, f"no {end_marker.strip().decode()} line after the header: truncated or not AEDAT 3.1")
    return lines, pos


def _read_head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(_MAX_HEADER)
    except OSError as exc:
        raise InputError(path, f"cannot open ({exc.strerror})") from None


def read_aedat2(
    path: str | Path,
    *,
    sort: bool = False,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """Polarity events of a jAER AEDAT 2.0 file (DVS128 or DAVIS address layout).

    Args:
        resolution: (width, height), px; default: the size of the chip the header names.
    """
    path = Path(path)
    head = _read_head(path)
    if not head.startswith(MAGIC2):
        raise InputError(path, "does not start with #!AER-DAT2.0: not an AEDAT 2.0 file")
    lines, offset = _header_lines(path, head, None)
    chip = next((ln.split(":", 1)[1].strip() for ln in lines if ln.lower().startswith("aechip:")), None)
    raw = fixed_records(path, _EVENT2, offset)
    a = raw["a"]
    stored = _chip_size(chip) if chip else None
    dvs128 = "DVS128" in chip.upper() if chip else bool(a.max() < (1 << 15)) and resolution in (None, (128, 128))
    if dvs128:
        stored = (128, 128)
        keep = a < (1 << 15)
        x_raw, y_raw = (a >> 1) & 0x7F, (a >> 8) & 0x7F
        on = (a & 1) == 0
    else:
        keep = (a & 0x80000400) == 0  # neither an APS/IMU sample nor an external trigger
        x_raw, y_raw = (a >> 12) & 0x3FF, (a >> 22) & 0x1FF
        on = (a & 0x800) != 0
    w, h = resolution if resolution is not None else (stored if stored is not None else (None, None))
    if w is None:
        raise InputError(
            path, f"the chip {chip or '(no # AEChip line)'} has an unknown sensor size, needed to orient the "
                  "events: pass --resolution WxH"
        )  # fmt: skip
    x_raw, y_raw = x_raw[keep].astype(np.int64), y_raw[keep].astype(np.int64)
    if len(x_raw) and (x_raw.max() >= w or y_raw.max() >= h):
        i = int(np.flatnonzero((x_raw >= w) | (y_raw >= h))[0])
        raise InputError(path, f"polarity event {i} at raw address ({x_raw[i]}, {y_raw[i]}) is outside the "
                               f"{w}x{h} sensor: wrong --resolution or corrupt file")  # fmt: skip
    if not len(x_raw):
        raise InputError(path, "contains no polarity events")
    meta = {"aedat_version": "2.0", "layout": "DVS128" if dvs128 else "DAVIS"}
    if chip:
        meta["chip"] = chip
    events = make_events(
        w - 1 - x_raw, h - 1 - y_raw, unwrap_u32(raw["t"][keep]), on[keep],
        source=path, resolution=resolution, stored=stored, metadata=meta, sort=sort,
    )  # fmt: skip
    return Recording(events, path, "aedat2", metadata=meta)


def _header_size3(lines: list[str]) -> tuple[int, int] | None:
    text = "\n".join(lines)
    sx = re.search(r'key="dvsSizeX"[^>]*>\s*(\d+)\s*<', text)
    sy = re.search(r'key="dvsSizeY"[^>]*>\s*(\d+)\s*<', text)
    if sx and sy:
        return int(sx[1]), int(sy[1])
    for line in lines:
        m = re.match(r"Source\s+\d+\s*:\s*(\S+)", line)
        if m and _chip_size(m[1]):
            return _chip_size(m[1])
    return None


def read_aedat3(
    path: str | Path,
    *,
    sort: bool = False,
    resolution: tuple[int, int] | None = None,
) -> Recording:
    """Polarity events (valid ones, of the first source that has any) of a cAER AEDAT 3.1 file.

    Args:
        resolution: (width, height), px; default: the header's ``dvsSizeX``/``dvsSizeY`` or chip name,
            else max coordinate + 1.
    """
    path = Path(path)
    head = _read_head(path)
    if head.startswith(b"#!AER-DAT3.0"):
        raise InputError(path, "AEDAT 3.0 is not supported (3.1 and 2.0 are): convert it with the DV software")
    if not head.startswith(MAGIC3):
        raise InputError(path, "does not start with #!AER-DAT3.1: not an AEDAT 3.1 file")
    lines, offset = _header_lines(path, head, _END3)
    total = path.stat().st_size
    data = np.memmap(path, np.uint8, "r") if total > offset else np.zeros(0, np.uint8)
    parts_d, parts_t, source, pos = [], [], None, offset
    while pos < total:
        if total - pos < _PACKET.itemsize:
            raise InputError(path, f"packet header at byte {pos} is cut off: truncated file")
        hdr = np.frombuffer(data[pos : pos + _PACKET.itemsize].tobytes(), _PACKET)[0]
        ev_size, capacity, number = int(hdr["size"]), int(hdr["capacity"]), int(hdr["number"])
        if not (0 <= int(hdr["type"]) < 1 << 14 and 0 < ev_size <= 1 << 20 and 0 <= number <= capacity
                and int(hdr["ts_overflow"]) >= 0):
            raise InputError(path, f"packet at byte {pos} has an invalid header (type {int(hdr['type'])}, event size "
                                   f"{ev_size}, {number} of {capacity} events): corrupt file")  # fmt: skip
        start, pos = pos + _PACKET.itemsize, pos + _PACKET.itemsize + capacity * ev_size
        if pos > total:
            raise InputError(path, f"packet at byte {start - _PACKET.itemsize} holds {capacity} events of {ev_size} "
                                   f"bytes but the file ends first: truncated file")  # fmt: skip
        if int(hdr["type"]) != _POLARITY_TYPE or number == 0:
            continue
        if ev_size != _POLARITY3.itemsize:
            raise InputError(path, f"polarity packet at byte {start - _PACKET.itemsize} has {ev_size}-byte events, "
                                   f"expected {_POLARITY3.itemsize}: corrupt file")  # fmt: skip
        if source is None:
            source = int(hdr["source"])
        elif int(hdr["source"]) != source:
            continue
        ev = np.frombuffer(data[start : start + number * ev_size].tobytes(), _POLARITY3)
        valid = (ev["d"] & 1) == 1
        parts_d.append(ev["d"][valid])
        t = ev["t"][valid]
        if len(t) and t.min() < 0:
            raise InputError(path, f"polarity packet at byte {start - _PACKET.itemsize} has a negative timestamp: "
                                   "corrupt file")  # fmt: skip
        parts_t.append(t.astype(np.int64) | (np.int64(int(hdr["ts_overflow"])) << 31))
    d = np.concatenate(parts_d) if parts_d else np.zeros(0, np.uint32)
    if not len(d):
        raise InputError(path, "contains no polarity events")
    meta = {"aedat_version": "3.1", "source": source}
    events = make_events(
        (d >> 17) & 0x7FFF, (d >> 2) & 0x7FFF, np.concatenate(parts_t), (d >> 1) & 1,
        source=path, resolution=resolution, stored=_header_size3(lines), metadata=meta, sort=sort,
    )  # fmt: skip
    return Recording(events, path, "aedat3", metadata=meta)
