"""Fuzzing every PTP and PTP/IP parser: only PTPProtocolError may escape.

Random bytes, and valid encodings mutated by bit flips, truncation, insertion and
lying length/count fields. Round trips on generated valid datasets.
"""

from __future__ import annotations

import contextlib
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.ptp import ptpip_packets as P
from drivers.ptp.codec import (
    Container,
    DeviceInfo,
    DevicePropDesc,
    EnumForm,
    ObjectInfo,
    RangeForm,
    StorageInfo,
    unpack_value,
)
from drivers.ptp.constants import DataType
from drivers.ptp.errors import PTPProtocolError

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

ALL_TYPES = [t for t in DataType if t != DataType.UNDEFINED]


def _parsers():
    yield Container.unpack
    yield Container.header
    yield DeviceInfo.unpack
    yield StorageInfo.unpack
    yield ObjectInfo.unpack
    yield DevicePropDesc.unpack
    yield P.unpack_whole
    yield P.read_header
    for ptype in P.PacketType:
        yield lambda b, t=ptype: P.unpack_packet(t, b)
    for dtype in ALL_TYPES:
        yield lambda b, t=dtype: unpack_value(t, b)


PARSERS = list(_parsers())


def _only_protocol_errors(buf: bytes) -> None:
    for parse in PARSERS:
        with contextlib.suppress(PTPProtocolError):
            parse(buf)


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes(buf: bytes) -> None:
    _only_protocol_errors(buf)


# names UTF-16 can carry (lone surrogates are refused: see the test below)
text = st.text(
    st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=40
)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
u64 = st.integers(0, 2**64 - 1)
codes = st.lists(u16, max_size=12).map(tuple)

device_infos = st.builds(
    DeviceInfo,
    standard_version=u16,
    vendor_extension_id=u32,
    vendor_extension_version=u16,
    vendor_extension_desc=text,
    functional_mode=u16,
    operations_supported=codes,
    events_supported=codes,
    device_properties_supported=codes,
    capture_formats=codes,
    image_formats=codes,
    manufacturer=text,
    model=text,
    device_version=text,
    serial_number=text,
)
storage_infos = st.builds(
    StorageInfo,
    storage_type=u16,
    filesystem_type=u16,
    access_capability=u16,
    max_capacity=u64,
    free_space_in_bytes=u64,
    free_space_in_images=u32,
    storage_description=text,
    volume_label=text,
)
object_infos = st.builds(
    ObjectInfo,
    storage_id=u32,
    object_format=u16,
    protection_status=u16,
    object_compressed_size=u32,
    thumb_format=u16,
    thumb_compressed_size=u32,
    thumb_pix_width=u32,
    thumb_pix_height=u32,
    image_pix_width=u32,
    image_pix_height=u32,
    image_bit_depth=u32,
    parent_object=u32,
    association_type=u16,
    association_desc=u32,
    sequence_number=u32,
    filename=text,
    capture_date=text,
    modification_date=text,
    keywords=text,
)


@st.composite
def prop_descs(draw: st.DrawFn) -> DevicePropDesc:
    kind = draw(st.sampled_from(["u8", "i16", "u32", "i64", "u128", "str", "au16"]))
    if kind == "str":
        dt, val = DataType.STR, text
    elif kind == "au16":
        dt, val = DataType.AUINT16, codes
    else:
        dt, lo, hi = {
            "u8": (DataType.UINT8, 0, 255),
            "i16": (DataType.INT16, -(2**15), 2**15 - 1),
            "u32": (DataType.UINT32, 0, 2**32 - 1),
            "i64": (DataType.INT64, -(2**63), 2**63 - 1),
            "u128": (DataType.UINT128, 0, 2**128 - 1),
        }[kind]
        val = st.integers(lo, hi)
    form_kind = draw(st.sampled_from(["none", "range", "enum"]))
    if form_kind == "range" and kind not in ("str", "au16"):
        form = RangeForm(draw(val), draw(val), draw(val))
    elif form_kind == "enum":
        form = EnumForm(tuple(draw(st.lists(val, max_size=6))))
    else:
        form = None
    return DevicePropDesc(draw(u16), dt, draw(st.integers(0, 1)), draw(val), draw(val), form)


datasets = st.one_of(device_infos, storage_infos, object_infos, prop_descs())


@FUZZ
@given(datasets)
def test_dataset_round_trip(ds) -> None:
    assert type(ds).unpack(ds.pack()) == ds


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    ds = draw(datasets)
    wire = bytearray(ds.pack())
    op = draw(st.sampled_from(["flip", "truncate", "insert", "lie"]))
    if op == "flip" and wire:
        i = draw(st.integers(0, len(wire) - 1))
        wire[i] ^= 1 << draw(st.integers(0, 7))
    elif op == "truncate":
        wire = wire[: draw(st.integers(0, len(wire)))]
    elif op == "insert":
        i = draw(st.integers(0, len(wire)))
        wire[i:i] = draw(st.binary(min_size=1, max_size=8))
    elif len(wire) >= 4:
        i = draw(st.integers(0, len(wire) - 4))
        wire[i : i + 4] = struct.pack("<I", draw(st.sampled_from([0xFFFFFFFF, 0x7FFFFFFF, 255])))
    return bytes(wire)


@FUZZ
@given(mutated())
def test_mutated_datasets(buf: bytes) -> None:
    _only_protocol_errors(buf)


containers = st.builds(
    Container,
    type=st.sampled_from([1, 3, 4]),
    code=u16,
    transaction_id=u32,
    params=st.lists(u32, max_size=5).map(tuple),
) | st.builds(
    Container, type=st.just(2), code=u16, transaction_id=u32, payload=st.binary(max_size=64)
)


@FUZZ
@given(containers, st.integers(0, 40), st.binary(max_size=4))
def test_container_round_trip_and_mutation(c: Container, cut: int, junk: bytes) -> None:
    wire = c.pack()
    assert Container.unpack(wire) == c
    _only_protocol_errors(wire[:cut] + junk)
    lied = struct.pack("<I", len(wire) + len(junk) + 1) + wire[4:] + junk
    _only_protocol_errors(lied)


packets = st.one_of(
    st.builds(P.InitCommandRequest, st.binary(min_size=16, max_size=16), text),
    st.builds(P.InitCommandAck, u32, st.binary(min_size=16, max_size=16), text),
    st.builds(P.InitEventRequest, u32),
    st.builds(
        P.OperationRequest, st.integers(0, 2), u16, u32, st.lists(u32, max_size=5).map(tuple)
    ),
    st.builds(P.OperationResponse, u16, u32, st.lists(u32, max_size=5).map(tuple)),
    st.builds(P.Event, u16, u32, st.lists(u32, max_size=3).map(tuple)),
    st.builds(P.StartData, u32, u64),
    st.builds(P.Data, u32, st.binary(max_size=64)),
    st.builds(P.EndData, u32, st.binary(max_size=64)),
    st.builds(P.Cancel, u32),
)


@FUZZ
@given(packets, st.integers(0, 80), st.binary(max_size=6))
def test_ptpip_round_trip_and_mutation(p: P.Packet, cut: int, junk: bytes) -> None:
    wire = p.pack()
    assert P.unpack_whole(wire) == p
    _only_protocol_errors(wire[:cut] + junk)


@pytest.mark.parametrize("name", ["\ud800", "cam\udfffera"])
def test_a_name_utf16_cannot_carry_is_refused_by_field(name):
    """A lone surrogate (from a mis-decoded file name, say) gets a PTPProtocolError."""
    with pytest.raises(PTPProtocolError, match="lone surrogate") as e:
        P.InitCommandRequest(b"\x00" * 16, name).pack()
    assert e.value.field == "friendly_name"


def test_a_ptp_string_utf16_cannot_carry_is_refused_by_field():
    from drivers.ptp.codec import pack_string

    with pytest.raises(PTPProtocolError, match="lone surrogate") as e:
        pack_string("IMG_\udc80.JPG", field="ObjectInfo.filename")
    assert e.value.field == "ObjectInfo.filename"
