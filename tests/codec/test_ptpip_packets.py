"""Byte-exact tests of PTP/IP packets (CIPA DC-005-2005)."""

from __future__ import annotations

import pytest

from drivers.ptp import ptpip_packets as P
from drivers.ptp.errors import PTPProtocolError

GUID = bytes(range(16))

VECTORS = [
    (
        P.InitCommandRequest(GUID, "hi"),
        "2200000001000000" + GUID.hex() + "680069000000" + "00000100",
    ),
    (
        P.InitCommandAck(1, GUID, "C"),
        "240000000200000001000000" + GUID.hex() + "43000000" + "00000100",
    ),
    (P.InitEventRequest(1), "0c0000000300000001000000"),
    (P.InitEventAck(), "0800000004000000"),
    (P.InitFail(2), "0c0000000500000002000000"),
    (
        P.OperationRequest(1, 0x1002, 0, (1,)),
        "16000000060000000100000002100000000001000000",
    ),
    (P.OperationResponse(0x2001, 3), "0e00000007000000012003000000"),
    (P.Event(0x4002, 0, (7,)), "120000000800000002400000000007000000"),
    (P.StartData(4, 300), "1400000009000000040000002c01000000000000"),
    (P.Data(4, b"\x01\x02"), "0e0000000a000000040000000102"),
    (P.Cancel(4), "0c0000000b00000004000000"),
    (P.EndData(4, b"\x03"), "0d0000000c0000000400000003"),
    (P.ProbeRequest(), "080000000d000000"),
    (P.ProbeResponse(), "080000000e000000"),
]


@pytest.mark.parametrize(("packet", "hexbytes"), VECTORS)
def test_packet_bytes(packet: P.Packet, hexbytes: str) -> None:
    assert packet.pack().hex() == hexbytes
    assert P.pack_packet(packet).hex() == hexbytes
    assert P.unpack_whole(bytes.fromhex(hexbytes)) == packet


def test_gphoto2_short_init_request_is_34_bytes() -> None:
    assert len(P.InitCommandRequest(GUID, "hi").pack()) == 34


def test_init_request_without_version() -> None:
    body = GUID + "hi".encode("utf-16-le") + b"\x00\x00"
    assert P.InitCommandRequest.unpack(body) == P.InitCommandRequest(GUID, "hi", None)


def test_init_request_without_nul() -> None:
    body = GUID + "hi".encode("utf-16-le")
    assert P.InitCommandRequest.unpack(body).friendly_name == "hi"


@pytest.mark.parametrize(
    ("hexbytes", "field"),
    [
        ("0400", "ptpip.header"),
        ("0400000006000000", "ptpip.length"),
        ("0800000063000000", "ptpip.type"),
        ("0000000106000000", "ptpip.length"),  # a 16 MiB operation request
    ],
)
def test_header_lies(hexbytes: str, field: str) -> None:
    with pytest.raises(PTPProtocolError) as info:
        P.read_header(bytes.fromhex(hexbytes))
    assert info.value.field == field


def test_big_data_packet_header_is_allowed() -> None:
    assert P.read_header(bytes.fromhex("000000100a000000")) == (0x10000000, 10)


@pytest.mark.parametrize(
    ("ptype", "body"),
    [
        (P.PacketType.OPERATION_REQUEST, b"\x01\x00"),
        (P.PacketType.OPERATION_RESPONSE, b"\x01\x20\x00\x00\x00\x00\x01"),
        (P.PacketType.START_DATA, b"\x00" * 11),
        (P.PacketType.INIT_COMMAND_REQUEST, b"\x00" * 15),
        (P.PacketType.INIT_COMMAND_REQUEST, b"\x00" * 16 + b"\x41"),
        (P.PacketType.EVENT, b"\x02\x40\x00\x00\x00\x00" + b"\x00" * 24),
    ],
)
def test_short_or_ragged_bodies(ptype: int, body: bytes) -> None:
    with pytest.raises(PTPProtocolError):
        P.unpack_packet(ptype, body)


def test_whole_packet_length_mismatch() -> None:
    with pytest.raises(PTPProtocolError):
        P.unpack_whole(bytes.fromhex("090000000d000000"))
