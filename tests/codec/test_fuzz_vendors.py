"""Fuzzing every vendor parser: only PTPProtocolError may escape.

Random bytes, and valid encodings (made by the simulated bodies, independently of the
parsers) mutated by bit flips, truncation, insertion and lying size / count fields:
the Canon EOS GetEvent record stream, ImageFormat structures and viewfinder records,
Nikon CheckEvent data and live-view images, Sony ExtDeviceInfo, GetAllDevicePropData
and live-view objects.
"""

from __future__ import annotations

import contextlib
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.vendors import canon_eos, nikon, sony
from simulators.clock import Clock
from simulators.ptp import canon_eos as sim_eos
from simulators.ptp.sony import SimulatedSony

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

PARSERS = [
    canon_eos.parse_event_stream,
    canon_eos.unpack_image_format,
    canon_eos.viewfinder_jpeg,
    nikon.parse_check_event,
    nikon.live_view_jpeg,
    sony.parse_ext_device_info,
    sony.parse_all_props,
    sony.live_view_jpeg,
]


def _only_protocol_errors(buf: bytes) -> None:
    for parse in PARSERS:
        with contextlib.suppress(PTPProtocolError):
            parse(buf)


def _eos_stream() -> bytes:
    recs = [
        sim_eos.prop_record(sim_eos.TV, 0x70),
        sim_eos.prop_record(sim_eos.IMAGE_FORMAT, 0x0C03),
        sim_eos.avail_record(sim_eos.TV, (0x60, 0x70, 0x78)),
        sim_eos.avail_record(sim_eos.IMAGE_FORMAT, (0x0300, 0x0C03)),
        sim_eos.object_added_record(7, 0x10001, 0xB103, 1234, parent=3, name="IMG_1.CR2"),
        sim_eos.transfer_record(9, 0x3801, 999, "IMG_1.JPG"),
        sim_eos.status_record(1),
    ]
    return b"".join(recs) + sim_eos.TERMINATOR


def _sony_blobs() -> list[bytes]:
    cam = SimulatedSony(clock=Clock(0.0))
    props = cam.execute(0x1002, 0, (1,))
    assert props.code == 0x2001
    blobs = [cam.execute(0x9202, t, (0x12C,)).data for t in (1,)]
    blobs.append(cam.execute(0x9209, 2).data)
    return [bytes(b) for b in blobs if b is not None]


SEEDS = [
    _eos_stream(),
    sim_eos.pack_image_format(0x0C03),
    struct.pack("<II", 8 + 4, 1) + b"\xff\xd8\xff\xd9",
    struct.pack("<H", 2) + struct.pack("<HI", 0xC101, 0xFFFF0001) * 2,
    bytes(16) + b"\xff\xd8\xff\xe0" + bytes(8) + b"\xff\xd9",
    *_sony_blobs(),
]


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes(buf: bytes) -> None:
    _only_protocol_errors(buf)


@FUZZ
@given(st.sampled_from(SEEDS), st.data())
def test_mutated_valid_encodings(seed: bytes, data: st.DataObject) -> None:
    buf = bytearray(seed)
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(st.sampled_from(["flip", "cut", "insert", "lie"]))
        if not buf:
            break
        pos = data.draw(st.integers(0, len(buf) - 1))
        if kind == "flip":
            buf[pos] ^= 1 << data.draw(st.integers(0, 7))
        elif kind == "cut":
            del buf[pos:]
        elif kind == "insert":
            buf[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
        elif pos + 4 <= len(buf):  # a lying u32 size / count field
            struct.pack_into("<I", buf, pos, data.draw(st.integers(0, 0xFFFFFFFF)))
    _only_protocol_errors(bytes(buf))


def test_seeds_parse_cleanly() -> None:
    """The unmutated seeds are valid: the fuzzing starts from real encodings."""
    recs = canon_eos.parse_event_stream(SEEDS[0])
    assert len(recs) == 7
    assert canon_eos.unpack_image_format(SEEDS[1])[0] == 0x0C03
    assert canon_eos.viewfinder_jpeg(SEEDS[2]) == b"\xff\xd8\xff\xd9"
    assert len(nikon.parse_check_event(SEEDS[3])) == 2
    assert nikon.live_view_jpeg(SEEDS[4]).startswith(b"\xff\xd8")
    version, codes = sony.parse_ext_device_info(SEEDS[5])
    assert version == 0x12C and 0xD20D in codes
    assert 0xD20D in sony.parse_all_props(SEEDS[6])
