"""Byte-exact tests of every PTP datatype (ISO 15740 5.3)."""

from __future__ import annotations

import pytest

from drivers.ptp.codec import pack_string, pack_value, unpack_string, unpack_value
from drivers.ptp.constants import DataType as T
from drivers.ptp.errors import PTPProtocolError

SCALARS = [
    (T.INT8, -2, "fe"),
    (T.UINT8, 0xAB, "ab"),
    (T.INT16, -2, "feff"),
    (T.UINT16, 0x1234, "3412"),
    (T.INT32, -2, "feffffff"),
    (T.UINT32, 0x12345678, "78563412"),
    (T.INT64, -2, "feffffffffffffff"),
    (T.UINT64, 0x0102030405060708, "0807060504030201"),
    (T.INT128, -1, "ff" * 16),
    (T.UINT128, 1 << 120, "00" * 15 + "01"),
]


@pytest.mark.parametrize(("dtype", "value", "hexbytes"), SCALARS)
def test_scalar_bytes(dtype: int, value: int, hexbytes: str) -> None:
    assert pack_value(dtype, value).hex() == hexbytes
    assert unpack_value(dtype, bytes.fromhex(hexbytes)) == (value, len(hexbytes) // 2)


@pytest.mark.parametrize(("dtype", "value", "hexbytes"), SCALARS)
def test_array_bytes(dtype: int, value: int, hexbytes: str) -> None:
    adtype = dtype | 0x4000
    wire = "02000000" + hexbytes + hexbytes
    assert pack_value(adtype, (value, value)).hex() == wire
    assert unpack_value(adtype, bytes.fromhex(wire)) == ((value, value), len(wire) // 2)


def test_empty_array_is_a_zero_count() -> None:
    assert pack_value(T.AUINT16, ()) == b"\x00\x00\x00\x00"
    assert unpack_value(T.AUINT16, b"\x00\x00\x00\x00") == ((), 4)


def test_uint8_array_from_bytes() -> None:
    assert pack_value(T.AUINT8, b"\x01\x02") == bytes.fromhex("020000000102")


def test_string_bytes() -> None:
    # "Hi": 3 units including the NUL, UCS-2LE.
    assert pack_string("Hi").hex() == "03" + "4800" + "6900" + "0000"
    assert unpack_string(bytes.fromhex("03480069000000")) == ("Hi", 7)


def test_empty_string_is_one_zero_byte() -> None:
    assert pack_string("") == b"\x00"
    assert unpack_string(b"\x00") == ("", 1)
    assert pack_value(T.STR, "") == b"\x00"


def test_non_ascii_string_round_trip() -> None:
    s = "Ünïcødé 日本 \U0001f4f7"  # the camera emoji needs a surrogate pair
    assert unpack_string(pack_string(s))[0] == s


def test_string_without_nul_is_accepted() -> None:
    assert unpack_string(bytes.fromhex("0248006900")) == ("Hi", 5)


def test_longest_string_and_one_more() -> None:
    assert unpack_string(pack_string("x" * 254))[0] == "x" * 254
    with pytest.raises(PTPProtocolError):
        pack_string("x" * 255)


def test_offsets_chain() -> None:
    buf = pack_value(T.UINT16, 7) + pack_string("ab") + pack_value(T.AUINT32, (1, 2))
    v1, off = unpack_value(T.UINT16, buf)
    v2, off = unpack_value(T.STR, buf, off)
    v3, off = unpack_value(T.AUINT32, buf, off)
    assert (v1, v2, v3, off) == (7, "ab", (1, 2), len(buf))


@pytest.mark.parametrize(
    ("dtype", "value"),
    [(T.UINT8, 256), (T.INT8, -129), (T.UINT16, -1), (T.UINT128, -1), (T.UINT32, 1.5)],
)
def test_out_of_range_values_refused(dtype: int, value: object) -> None:
    with pytest.raises(PTPProtocolError):
        pack_value(dtype, value)


@pytest.mark.parametrize(
    ("dtype", "hexbytes", "field"),
    [
        (T.UINT32, "0102", "value"),
        (T.AUINT16, "05000000" + "0100", "value.count"),
        (T.STR, "05" + "4100", "value"),
        (T.STR, "", "value.length"),
        (T.AUINT32, "ffffffff", "value.count"),
    ],
)
def test_truncation_names_the_field(dtype: int, hexbytes: str, field: str) -> None:
    with pytest.raises(PTPProtocolError) as info:
        unpack_value(dtype, bytes.fromhex(hexbytes))
    assert info.value.field == field


def test_unknown_datatype_refused() -> None:
    with pytest.raises(PTPProtocolError):
        unpack_value(0x0042, b"\x00" * 8)
    with pytest.raises(PTPProtocolError):
        pack_value(0x0000, 1)


def test_nul_inside_a_string_refused() -> None:
    with pytest.raises(PTPProtocolError):
        pack_string("a\x00b")
