"""jAER AEDAT 2.0 and cAER AEDAT 3.1 files, encoded here from the format descriptions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eventvo import InputError
from eventvo.events import EventArray
from eventvo.events.formats import detect_format, open_recording, read_events

DAVIS240 = "eu.seebetter.ini.chips.davis.DAVIS240C"
DVS128 = "ch.unizh.ini.jaer.chip.retina.DVS128"


def write_aedat2(path, ev: EventArray, chip: str | None = DAVIS240, extra: list[tuple[int, int]] = ()):
    """jAER AEDAT 2.0: '#' header lines, then big-endian (address, timestamp) pairs.

    jAER mirrors x and puts the origin at the bottom, so the raw address holds W-1-x and H-1-y.
    ``extra`` adds raw (address, timestamp) words that are not polarity events (APS, IMU, triggers).
    """
    header = "#!AER-DAT2.0\r\n# This is a raw AE data file - do not edit\r\n"
    if chip is not None:
        header += f"# AEChip: {chip}\r\n"
    header += "# created Mon Jan 01 00:00:00 CET 2018\r\n"
    xr = (ev.width - 1 - ev.x.astype(np.uint32))
    yr = (ev.height - 1 - ev.y.astype(np.uint32))
    if chip is not None and "DVS128" in chip:
        addr = (yr << 8) | (xr << 1) | (ev.p < 0).astype(np.uint32)
    else:
        addr = (yr << 22) | (xr << 12) | ((ev.p > 0).astype(np.uint32) << 11)
    words = np.zeros(len(ev) + len(extra), [("a", ">u4"), ("t", ">u4")])
    words["a"][: len(ev)], words["t"][: len(ev)] = addr, ev.t & 0xFFFFFFFF
    for k, (a, t) in enumerate(extra):
        words[len(ev) + k] = (a, t)
    path.write_bytes(header.encode() + words.tobytes())
    return path


def _packet(kind: int, source: int, size: int, overflow: int, payload: bytes, number: int, capacity: int | None = None):
    capacity = number if capacity is None else capacity
    head = np.array([(kind, source, size, 4, overflow, capacity, number, number)],
                    [("type", "<i2"), ("source", "<i2"), ("size", "<i4"), ("off", "<i4"), ("ovf", "<i4"),
                     ("cap", "<i4"), ("num", "<i4"), ("valid", "<i4")])  # fmt: skip
    return head.tobytes() + payload


def write_aedat3(path, ev: EventArray, per_packet: int = 7, size_in_header: str = "xml", invalid: int = 0):
    """cAER AEDAT 3.1: header up to #!END-HEADER, then packets (a 28-byte header and 8-byte polarity
    events, with the timestamp's bit 31 and above in the packet's overflow counter). A special-event
    packet of another source is put first; ``invalid`` events with the valid bit cleared are added."""
    header = "#!AER-DAT3.1\r\n#Format: RAW\r\n"
    if size_in_header == "xml":
        header += (f'#-Source 1: <node name="sourceInfo"><attr key="dvsSizeX" type="short">{ev.width}</attr>'
                   f'<attr key="dvsSizeY" type="short">{ev.height}</attr></node>\r\n')  # fmt: skip
    elif size_in_header == "chip":
        header += "#Source 1: DAVIS240C\r\n"
    header += "#Start-Time: 2018-01-01 00:00:00 (TZ+0100)\r\n#!END-HEADER\r\n"
    out = bytearray(header.encode())
    out += _packet(0, 2, 8, 0, np.zeros(2, [("d", "<u4"), ("t", "<i4")]).tobytes(), 2)
    d = (ev.x.astype(np.uint32) << 17) | (ev.y.astype(np.uint32) << 2) | ((ev.p > 0).astype(np.uint32) << 1) | 1
    t = ev.t
    for s in range(0, len(ev), per_packet):
        # a packet never spans an overflow of the 31-bit counter
        ts, ds = t[s : s + per_packet], d[s : s + per_packet]
        for ovf in np.unique(ts >> 31):
            m = (ts >> 31) == ovf
            a = np.zeros(int(m.sum()) + invalid, [("d", "<u4"), ("t", "<i4")])
            a["d"][: m.sum()], a["t"][: m.sum()] = ds[m], ts[m] & 0x7FFFFFFF
            a["d"][m.sum():], a["t"][m.sum():] = (5 << 17) | 2, ts[m][-1] & 0x7FFFFFFF
            out += _packet(1, 1, 8, int(ovf), a.tobytes(), len(a))
    path.write_bytes(bytes(out))
    return path


def test_aedat2_davis(tmp_path, make_events, same_events):
    ev = make_events(300, 240, 180, t0=7_000)
    aps_imu_trigger = [(0x80000000 | (5 << 12), 7_500), (0x80000C00, 7_600), ((3 << 12) | 0x400, 7_700)]
    path = write_aedat2(tmp_path / "rec.aedat", ev, extra=aps_imu_trigger)
    rec = open_recording(path)
    same_events(rec.events, ev)
    assert rec.format == "aedat2" and rec.metadata["resolution_source"] == "file"
    assert rec.metadata["chip"] == DAVIS240


def test_aedat2_dvs128_and_without_chip_line(tmp_path, make_events, same_events):
    ev = make_events(200, 128, 128)
    same_events(read_events(write_aedat2(tmp_path / "a.aedat", ev, chip=DVS128)), ev)
    # no chip line: 15-bit addresses are read as a DVS128's
    path = write_aedat2(tmp_path / "b.aedat", ev, chip=DVS128)
    data = path.read_bytes()
    path.write_bytes(data.replace(f"# AEChip: {DVS128}\r\n".encode(), b""))
    same_events(read_events(path), ev)


def test_aedat2_unknown_chip_needs_resolution(tmp_path, make_events, same_events):
    ev = make_events(100, 300, 200)
    path = write_aedat2(tmp_path / "rec.aedat", ev, chip="some.lab.Prototype")
    with pytest.raises(InputError, match="--resolution"):
        read_events(path)
    same_events(read_events(path, resolution=(300, 200)), ev)


def test_aedat2_timestamp_wrap(tmp_path, same_events):
    t = np.arange(9) * 2**30 + np.array([5, 0, 0, 0, 10, 0, 0, 0, 3])  # gaps < 2**31 µs: unambiguous
    ev = EventArray.from_arrays(np.arange(9), np.arange(9), t, np.arange(9) % 2, 180, 240)
    same_events(read_events(write_aedat2(tmp_path / "w.aedat", ev)), ev)


def test_aedat2_data_that_starts_with_a_hash_byte(tmp_path, same_events):
    # the first event's address 0x23...... (raw y 140 on a DAVIS240: y = 39) starts with the byte
    # '#', as a header line does; AEDAT 2.0 marks no end of its header, so the text decides
    ev = EventArray(x=np.array([5, 7], np.uint16), y=np.array([39, 2], np.uint16), t=np.array([10, 20]),
                    p=np.array([1, -1], np.int8), width=240, height=180)
    path = write_aedat2(tmp_path / "rec.aedat", ev)
    assert path.read_bytes().split(b"2018\r\n", 1)[1][:1] == b"#"
    same_events(read_events(path), ev)


def test_aedat2_truncated_empty_and_outside(tmp_path, make_events):
    path = write_aedat2(tmp_path / "rec.aedat", make_events(50, 240, 180))
    data = path.read_bytes()
    path.write_bytes(data[:-3])
    with pytest.raises(InputError, match="truncated"):
        read_events(path)
    path.write_bytes(data[: data.index(b"# created")])
    with pytest.raises(InputError, match="header line without end|no events"):
        read_events(path)
    path.write_bytes(data[: len(data) - 50 * 8])
    with pytest.raises(InputError, match="contains no events"):
        read_events(path)
    path.write_bytes(data[: len(data) - 50 * 8] + np.array([(0x7FC00000, 5)], [("a", ">u4"), ("t", ">u4")]).tobytes())
    with pytest.raises(InputError, match="outside the 240x180 sensor"):
        read_events(path)


@pytest.mark.parametrize("size_in_header", ["xml", "chip", "none"])
def test_aedat3(tmp_path, make_events, same_events, size_in_header):
    ev = make_events(300, 240, 180, t0=3_000)
    rec = open_recording(write_aedat3(tmp_path / "rec.aedat", ev, size_in_header=size_in_header, invalid=2))
    if size_in_header == "none":
        assert "max coordinate" in rec.metadata["resolution_source"]
    else:
        same_events(rec.events, ev)
        assert rec.metadata["resolution_source"] == "file"
    np.testing.assert_array_equal(rec.events.t, ev.t)
    assert rec.format == "aedat3" and rec.metadata["source"] == 1


def test_aedat3_timestamp_overflow(tmp_path, same_events):
    t = np.array([5, 2**31 - 1, 2**31, 2**32 + 7])
    ev = EventArray.from_arrays(np.arange(4), np.arange(4), t, np.arange(4) % 2, 180, 240)
    same_events(read_events(write_aedat3(tmp_path / "o.aedat", ev)), ev)


def test_aedat3_truncated_and_corrupt(tmp_path, make_events):
    path = write_aedat3(tmp_path / "rec.aedat", make_events(50, 240, 180))
    data = path.read_bytes()
    end = data.index(b"#!END-HEADER\r\n") + len(b"#!END-HEADER\r\n")
    for cut, match in ((len(data) - 3, "truncated"), (end + 10, "cut off: truncated"), (end, "no polarity events"),
                       (end - 5, "truncated"), (end - 14, "no #!END-HEADER")):  # fmt: skip
        path.write_bytes(data[:cut])
        with pytest.raises(InputError, match=match):
            read_events(path)
    garbage = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    path.write_bytes(data[:end] + garbage)
    with pytest.raises(InputError, match="corrupt|truncated"):
        read_events(path)


def test_detection_of_versions(tmp_path, make_events):
    ev = make_events(20, 240, 180)
    assert detect_format(write_aedat2(tmp_path / "a.aedat", ev)) == "aedat2"
    assert detect_format(write_aedat3(tmp_path / "b.aedat", ev)) == "aedat3"
    path = tmp_path / "c.aedat"
    path.write_bytes(b"#!AER-DAT1.0\r\n" + bytes(60))
    with pytest.raises(InputError, match="AEDAT 1.0 is not supported"):
        read_events(path)
    path.write_bytes(b"#!AER-DAT3.0\r\n#!END-HEADER\r\n")
    with pytest.raises(InputError, match="AEDAT 3.0 is not supported"):
        read_events(path)
    path.write_bytes(bytes(range(256)))
    with pytest.raises(InputError, match="must start with an #!AER-DAT2.0 or #!AER-DAT3.1 header"):
        read_events(path)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), version=st.sampled_from(["2", "3"]))
def test_roundtrip_property(tmp_path_factory, event_arrays, same_events, data, version):
    # AEDAT 2.0 DAVIS addresses have 10-bit x and 9-bit y; a 32-bit µs counter; AEDAT 3.1 15-bit coordinates
    if version == "2":
        ev = data.draw(event_arrays(max_width=1024, max_height=512, max_t=2**32 - 1))
        path = write_aedat2(tmp_path_factory.mktemp("a2") / "e.aedat", ev, chip="some.lab.Prototype")
        same_events(read_events(path, resolution=(ev.width, ev.height)), ev)
    else:
        ev = data.draw(event_arrays(max_width=4096, max_height=4096, max_t=2**40))
        path = write_aedat3(tmp_path_factory.mktemp("a3") / "e.aedat", ev, per_packet=data.draw(st.integers(1, 9)))
        same_events(read_events(path), ev)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(junk=st.binary(min_size=0, max_size=300), version=st.sampled_from([b"#!AER-DAT2.0\r\n", b"#!AER-DAT3.1\r\n"]))
def test_garbage_after_the_magic_is_an_input_error(tmp_path_factory, junk, version):
    path = tmp_path_factory.mktemp("g") / "g.aedat"
    path.write_bytes(version + (b"#!END-HEADER\r\n" if b"3.1" in version else b"") + junk)
    try:
        read_events(path, resolution=(1024, 512))
    except InputError:
        pass
