"""Byte-exact tests of the PTP datasets and containers (ISO 15740 5.5, USB SIC 7)."""

from __future__ import annotations

import pytest

from drivers.ptp.codec import (
    Container,
    DeviceInfo,
    DevicePropDesc,
    EnumForm,
    ObjectInfo,
    RangeForm,
    StorageInfo,
)
from drivers.ptp.constants import ContainerType, DataType, name_of
from drivers.ptp.errors import PTPProtocolError


def s(text: str) -> str:
    """Hex of a PTP string, written out by hand for the vectors below."""
    if not text:
        return "00"
    return f"{len(text) + 1:02x}" + "".join(f"{ord(c):02x}00" for c in text) + "0000"


DEVICE_INFO = DeviceInfo(
    standard_version=100,
    vendor_extension_id=6,
    vendor_extension_version=100,
    vendor_extension_desc="",
    functional_mode=0,
    operations_supported=(0x1001, 0x1002),
    events_supported=(0x4002,),
    device_properties_supported=(0x500D,),
    capture_formats=(0x3801,),
    image_formats=(0x3801, 0x3811),
    manufacturer="hd",
    model="S",
    device_version="1",
    serial_number="",
)
DEVICE_INFO_HEX = (
    "6400"  # StandardVersion 100
    "06000000"  # VendorExtensionID
    "6400"  # VendorExtensionVersion
    + s("")
    + "0000"  # FunctionalMode
    + "02000000"
    + "0110"
    + "0210"
    + "01000000"
    + "0240"
    + "01000000"
    + "0d50"
    + "01000000"
    + "0138"
    + "02000000"
    + "0138"
    + "1138"
    + s("hd")
    + s("S")
    + s("1")
    + s("")
)


def test_device_info_bytes() -> None:
    assert DEVICE_INFO.pack().hex() == DEVICE_INFO_HEX
    assert DeviceInfo.unpack(bytes.fromhex(DEVICE_INFO_HEX)) == DEVICE_INFO


def test_device_info_ignores_vendor_padding() -> None:
    assert DeviceInfo.unpack(bytes.fromhex(DEVICE_INFO_HEX + "0000")) == DEVICE_INFO


STORAGE_INFO = StorageInfo(
    storage_type=3,
    filesystem_type=2,
    access_capability=0,
    max_capacity=0x0000000100000000,
    free_space_in_bytes=0x80000000,
    free_space_in_images=0xFFFFFFFF,
    storage_description="SD",
    volume_label="",
)
STORAGE_INFO_HEX = "03000200000000000000010000000000008000000000ffffffff" + s("SD") + s("")


def test_storage_info_bytes() -> None:
    assert STORAGE_INFO.pack().hex() == STORAGE_INFO_HEX
    assert StorageInfo.unpack(bytes.fromhex(STORAGE_INFO_HEX)) == STORAGE_INFO


OBJECT_INFO = ObjectInfo(
    storage_id=0x00010001,
    object_format=0x3801,
    protection_status=0,
    object_compressed_size=123456,
    thumb_format=0x3808,
    thumb_compressed_size=1000,
    thumb_pix_width=160,
    thumb_pix_height=120,
    image_pix_width=6000,
    image_pix_height=4000,
    image_bit_depth=24,
    parent_object=0,
    association_type=0,
    association_desc=0,
    sequence_number=7,
    filename="A.JPG",
    capture_date="20261213T051500",
    modification_date="",
    keywords="",
)
OBJECT_INFO_HEX = (
    "01000100"
    "0138"
    "0000"
    "40e20100"
    "0838"
    "e8030000"
    "a0000000"
    "78000000"
    "70170000"
    "a00f0000"
    "18000000"
    "00000000"
    "0000"
    "00000000"
    "07000000" + s("A.JPG") + s("20261213T051500") + s("") + s("")
)


def test_object_info_bytes() -> None:
    assert OBJECT_INFO.pack().hex() == OBJECT_INFO_HEX
    assert ObjectInfo.unpack(bytes.fromhex(OBJECT_INFO_HEX)) == OBJECT_INFO


def test_prop_desc_enumeration_bytes() -> None:
    desc = DevicePropDesc(0x500D, DataType.UINT32, 1, 40, 80, EnumForm((40, 80, 160)))
    wire = "0d5006000128000000500000000203002800000050000000a0000000"
    assert desc.pack().hex() == wire
    assert DevicePropDesc.unpack(bytes.fromhex(wire)) == desc
    assert desc.allowed == (40, 80, 160)


def test_prop_desc_range_bytes() -> None:
    desc = DevicePropDesc(0x5010, DataType.INT16, 1, 0, -333, RangeForm(-3000, 3000, 333))
    wire = "10500300010000b3fe0148f4b80b4d01"
    assert desc.pack().hex() == wire
    assert DevicePropDesc.unpack(bytes.fromhex(wire)) == desc


def test_prop_desc_no_form_and_string_type() -> None:
    desc = DevicePropDesc(0x501E, DataType.STR, 1, "", "me", None)
    wire = "1e50ffff01" + s("") + s("me") + "00"
    assert desc.pack().hex() == wire
    assert DevicePropDesc.unpack(bytes.fromhex(wire)) == desc
    # a device that omits the form flag entirely
    assert DevicePropDesc.unpack(bytes.fromhex(wire[:-2])) == desc


def test_prop_desc_bad_form_flag() -> None:
    wire = bytes.fromhex("0d50060001280000005000000007")
    with pytest.raises(PTPProtocolError) as info:
        DevicePropDesc.unpack(wire)
    assert info.value.field == "form_flag"


def test_prop_desc_enum_count_lies() -> None:
    wire = bytes.fromhex("0d50060001280000005000000002ff0028000000")
    with pytest.raises(PTPProtocolError) as info:
        DevicePropDesc.unpack(wire)
    assert info.value.field.startswith("enum[")


@pytest.mark.parametrize(
    ("container", "hexbytes"),
    [
        (Container(ContainerType.COMMAND, 0x1002, 0, (1,)), "10000000010002100000000001000000"),
        (Container(ContainerType.RESPONSE, 0x2001, 5), "0c0000000300012005000000"),
        (Container(ContainerType.DATA, 0x1009, 9, (), b"\xaa\xbb"), "0e0000000200091009000000aabb"),
        (
            Container(ContainerType.EVENT, 0x4002, 0xFFFFFFFF, (0x11,)),
            "1000000004000240ffffffff11000000",
        ),
        (
            Container(ContainerType.COMMAND, 0x101B, 3, (1, 2, 3, 4, 5)),
            "2000000001001b10030000000100000002000000030000000400000005000000",
        ),
    ],
)
def test_container_bytes(container: Container, hexbytes: str) -> None:
    assert container.pack().hex() == hexbytes
    assert Container.unpack(bytes.fromhex(hexbytes)) == container


@pytest.mark.parametrize(
    ("hexbytes", "field"),
    [
        ("0c0000000100", "container.header"),
        ("0d0000000100021000000000", "container.length"),  # says 13, is 12
        ("0c0000000900021000000000", "container.type"),
        ("080000000100021000000000", "container.length"),
        ("0e00000001000210000000000100", "container.params"),
        ("240000000100021000000000" + "01000000" * 6, "container.params"),
    ],
)
def test_container_lies_are_refused(hexbytes: str, field: str) -> None:
    with pytest.raises(PTPProtocolError) as info:
        Container.unpack(bytes.fromhex(hexbytes))
    assert info.value.field == field


def test_container_header_for_streaming() -> None:
    big = Container(ContainerType.DATA, 0x1009, 4, (), b"\x00" * 100).pack()
    assert Container.header(big[:12]) == (112, 2, 0x1009, 4)


def test_too_many_params_refused() -> None:
    with pytest.raises(PTPProtocolError):
        Container(ContainerType.COMMAND, 0x1001, 1, (0,) * 6)


def test_names() -> None:
    assert name_of(0x2019) == "DeviceBusy (0x2019)"
    assert name_of(0x9201) == "0x9201"
