"""AEDAT 4 files, written here byte by byte (magic, size-prefixed IOHeader flatbuffer, packets)."""

from __future__ import annotations

import struct

import lz4.frame
import numpy as np
import pytest
from backports import zstd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eventvo import InputError
from eventvo.events import EventArray
from eventvo.events.formats import open_recording, read_events

MAGIC = b"#!AER-DAT4.0\r\n"
NONE, LZ4, ZSTD = 0, 1, 3  # IOHeader compression enum


def _flatbuffer_table(
    identifier: bytes, scalars: list[tuple[int, str, int]], offset_slot: int, payload: bytes, align: int
) -> bytes:
    """A size-prefixed flatbuffer of one table: inline ``scalars`` (slot, struct format, value)
    and one offset field ``offset_slot`` pointing at ``payload`` (a string or vector, ``align``-aligned)."""
    nslots = max([s for s, _, _ in scalars] + [offset_slot]) + 1
    buf = bytearray(8) + identifier  # size prefix, root offset, file identifier
    vtable_pos = len(buf)
    fields = sorted(scalars, key=lambda f: -struct.calcsize(f[1])) + [(offset_slot, "I", 0)]
    pos, where = 4, {}
    for slot, fmt, _ in fields:
        size = struct.calcsize(fmt)
        pos = -(-pos // size) * size
        where[slot] = pos
        pos += size
    buf += struct.pack(f"<HH{nslots}H", 4 + 2 * nslots, pos, *(where.get(s, 0) for s in range(nslots)))
    buf += b"\0" * (-len(buf) % 8)
    table = len(buf)
    body = bytearray(pos)
    struct.pack_into("<i", body, 0, table - vtable_pos)
    for slot, fmt, value in fields[:-1]:
        struct.pack_into("<" + fmt, body, where[slot], value)
    buf += body
    buf += b"\0" * (-(len(buf) + 4) % align)  # the element data after the u32 length is aligned
    field = table + where[offset_slot]
    struct.pack_into("<I", buf, field, len(buf) - field)
    buf += payload
    buf += b"\0" * (-len(buf) % 4)
    struct.pack_into("<II", buf, 0, len(buf) - 4, table - 4)
    return bytes(buf)


def _description(streams: dict[int, tuple[str, int, int]]) -> str:
    nodes = "".join(
        f'<node name="{sid}" path="/mainloop/Recorder/outInfo/{sid}/">'
        f'<attr key="compression" type="string">NONE</attr>'
        f'<attr key="originalOutputName" type="string">{kind.lower()}</attr>'
        f'<attr key="typeIdentifier" type="string">{kind}</attr>'
        f'<node name="info" path="/mainloop/Recorder/outInfo/{sid}/info/">'
        f'<attr key="sizeX" type="int">{w}</attr><attr key="sizeY" type="int">{h}</attr></node></node>'
        for sid, (kind, w, h) in streams.items()
    )
    return f'<dv version="2.0"><node name="outInfo" path="/mainloop/Recorder/outInfo/">{nodes}</node></dv>'


def _ioheader(description: str, compression: int) -> bytes:
    text = description.encode()
    payload = struct.pack("<I", len(text)) + text + b"\0"
    return _flatbuffer_table(b"IOHE", [(0, "i", compression), (1, "q", -1)], 2, payload, 4)


def _event_packet(ev: EventArray) -> bytes:
    dt = np.dtype(  # flatbuffers struct Event {t: int64; x: int16; y: int16; on: bool}, aligned to 8
        {"names": ["t", "x", "y", "on"], "formats": ["<i8", "<i2", "<i2", "u1"], "offsets": [0, 8, 10, 12], "itemsize": 16}
    )
    a = np.zeros(len(ev), dt)
    a["t"], a["x"], a["y"], a["on"] = ev.t, ev.x, ev.y, ev.p > 0
    return _flatbuffer_table(b"EVTS", [], 0, struct.pack("<I", len(ev)) + a.tobytes(), 8)


def write_aedat4(path, streams: dict[int, EventArray], *, compression=NONE, per_packet=50):
    """An AEDAT 4 file with one event stream per entry of ``streams`` (id → events)."""
    pack = {NONE: bytes, LZ4: lz4.frame.compress, ZSTD: zstd.compress}[compression]
    desc = _description({sid: ("EVTS", ev.width, ev.height) for sid, ev in streams.items()})
    out = bytearray(MAGIC + _ioheader(desc, compression))
    for sid, ev in streams.items():
        for s in range(0, len(ev), per_packet):
            body = pack(_event_packet(ev.slice_index(s, s + per_packet)))
            out += struct.pack("<iI", sid, len(body)) + body
    path.write_bytes(bytes(out))
    return path


@pytest.mark.parametrize("compression", [NONE, LZ4, ZSTD])
def test_aedat4_roundtrip(tmp_path, make_events, same_events, compression):
    ev = make_events(230, 346, 260, t0=1_700_000_000_000_000)
    rec = open_recording(write_aedat4(tmp_path / "dvSave.aedat4", {0: ev}, compression=compression))
    same_events(rec.events, ev)
    assert rec.format == "aedat4" and rec.metadata["resolution_source"] == "file"


def test_stream_selection(tmp_path, make_events, same_events):
    a, b = make_events(40, 346, 260, seed=1), make_events(30, 640, 480, seed=2)
    path = write_aedat4(tmp_path / "two.aedat4", {0: a, 3: b})
    same_events(read_events(path), a)
    same_events(read_events(path, topic="3"), b)
    with pytest.raises(InputError, match="no event stream '7'; event streams: 0, 3"):
        read_events(path, topic="7")


def test_wrong_magic(tmp_path):
    path = tmp_path / "x.aedat4"
    path.write_bytes(b"#!AER-DAT3.1\r\n" + b"\0" * 100)
    with pytest.raises(InputError, match="#!AER-DAT4.0"):
        read_events(path, format="aedat4")
    with pytest.raises(InputError, match="#!END-HEADER"):  # detected by its content: AEDAT 3.1
        read_events(path)


@pytest.mark.parametrize("cut", [20, 200, -10])
def test_truncated(tmp_path, make_events, cut):
    path = write_aedat4(tmp_path / "t.aedat4", {0: make_events(100)})
    path.write_bytes(path.read_bytes()[:cut])
    with pytest.raises(InputError, match="AEDAT 4") as err:
        read_events(path)
    assert str(err.value).startswith(str(path))


def test_corrupt_bytes_never_escape(tmp_path, make_events):
    """Flipped bytes make the Rust decoder fail (or panic); every case is an InputError."""
    good = write_aedat4(tmp_path / "g.aedat4", {0: make_events(60)}).read_bytes()
    rng = np.random.default_rng(0)
    for i in range(40):
        bad = bytearray(good)
        for j in rng.integers(len(MAGIC), len(bad), 4):
            bad[j] = rng.integers(0, 256)
        path = tmp_path / f"c{i}.aedat4"
        path.write_bytes(bytes(bad))
        try:
            read_events(path)
        except InputError:
            pass


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_roundtrip_property(tmp_path_factory, event_arrays, same_events, data):
    ev = data.draw(event_arrays(max_t=2**62))
    path = write_aedat4(tmp_path_factory.mktemp("ae") / "e.aedat4", {0: ev}, per_packet=7)
    same_events(read_events(path), ev)
