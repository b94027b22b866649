"""Byte-exact Nikon sequences on a scripted USB wire: open, set, capture to SDRAM, download.

The expected bytes follow libgphoto2 ``camlibs/ptp2`` (not our driver or simulator):
GetVendorPropCodes 0x90CA after GetDeviceInfo (``library.c``
``fixup_cached_deviceinfo``); ExposureTime 0xD100 as ``numerator << 16 | denominator``
(``config.c`` ``_put_Nikon_ShutterSpeed``); InitiateCaptureRecInSdram 0x90C0 with
0xFFFFFFFF, then CheckEvent 0x90C7 and DeviceReady 0x90C8 until ObjectAddedInSDRAM
0xC101 and OK, then GetObjectInfo / GetObject / DeleteObject of 0xFFFF0001
(``library.c`` ``camera_nikon_capture``); CheckEvent data ``u16 count, {u16 code,
u32 param}`` (``ptp.c`` ``ptp_unpack_Nikon_EC``).
"""

from __future__ import annotations

import hashlib
import struct
from fractions import Fraction
from pathlib import Path

import pytest

from drivers.ptp.camera import Camera
from drivers.ptp.codec import ObjectInfo
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.session import Session, Timeouts
from drivers.ptp.usb import UsbTransport
from drivers.ptp.vendors.nikon import NikonVendor, live_view_jpeg, parse_check_event
from simulators.ptp.nikon import SimulatedNikon
from tests.ptp.scripted_usb import ScriptedUsb, data, response
from tests.ptp.test_canon_eos_bytes import cmd, out

T = Timeouts(open=2.0, operation=2.0, capture=2.0, busy=2.0)
OK, BUSY = 0x2001, 0x2019


def u16_array(values: list[int]) -> bytes:
    return struct.pack("<I", len(values)) + b"".join(struct.pack("<H", v) for v in values)


def check_event(*events: tuple[int, int]) -> bytes:
    return struct.pack("<H", len(events)) + b"".join(struct.pack("<HI", c, p) for c, p in events)


def prop_desc_d100(current: int, values: list[int]) -> bytes:
    # ISO 15740 DevicePropDesc: code, type u32 (6), get/set, default, current, enum form
    head = struct.pack("<HHB", 0xD100, 6, 1) + struct.pack("<II", current, current)
    return head + b"\x02" + struct.pack("<H", len(values)) + b"".join(
        struct.pack("<I", v) for v in values
    )  # fmt: skip


def test_open_set_capture_download_is_byte_exact(tmp_path: Path) -> None:
    wire = ScriptedUsb()
    info = SimulatedNikon().device_info().pack()
    t125, t250 = (1 << 16) | 125, (1 << 16) | 250
    jpeg = bytes(range(256)) * 40
    oi = ObjectInfo(
        storage_id=0, object_format=0x3801, object_compressed_size=len(jpeg),
        filename="DSC_0001.JPG",
    ).pack()  # fmt: skip
    h = 0xFFFF0001
    r = wire.reads
    r.append(response(OK, 0))
    r += [data(0x1001, 1, info), response(OK, 1)]
    r += [data(0x90CA, 2, u16_array([0xD100, 0xD10B, 0xD1A2, 0xD1A4])), response(OK, 2)]
    r += [data(0x1014, 3, prop_desc_d100(t125, [t125, t250])), response(OK, 3)]
    r.append(response(OK, 4))  # SetDevicePropValue 0xD100
    r += [data(0x1015, 5, struct.pack("<I", t250)), response(OK, 5)]
    r += [data(0x1015, 6, b"\x02"), response(OK, 6)]  # CompressionSetting: JPEG Fine
    r += [data(0x90C7, 7, check_event()), response(OK, 7)]  # nothing stale
    r.append(response(OK, 8))  # InitiateCaptureRecInSdram
    r += [data(0x90C7, 9, check_event((0xC101, h))), response(OK, 9)]
    r += [response(BUSY, 10), response(OK, 11)]  # DeviceReady: busy, then ready
    r += [data(0x1008, 12, oi), response(OK, 12)]
    r += [data(0x1009, 13, jpeg), response(OK, 13)]
    r.append(response(OK, 14))  # DeleteObject

    session = Session(UsbTransport.open("", backend=wire), timeouts=T, events=False)
    session.open()
    cam = Camera(session)
    assert isinstance(cam.vendor, NikonVendor)
    result = cam.set("exposure_time", "1/250")
    assert result.applied == Fraction(1, 250) and result.raw == t250
    files = cam.capture(tmp_path)

    assert wire.writes == [
        cmd(0x1002, 0, 1),
        cmd(0x1001, 1),
        cmd(0x90CA, 2),
        cmd(0x1014, 3, 0xD100),
        cmd(0x1016, 4, 0xD100),
        out(0x1016, 4, struct.pack("<I", t250)),
        cmd(0x1015, 5, 0xD100),
        cmd(0x1015, 6, 0x5004),
        cmd(0x90C7, 7),
        cmd(0x90C0, 8, 0xFFFFFFFF),
        cmd(0x90C7, 9),
        cmd(0x90C8, 10),
        cmd(0x90C8, 11),
        cmd(0x1008, 12, h),
        cmd(0x1009, 13, h),
        cmd(0x100B, 14, h, 0),
    ]
    assert not wire.reads
    assert files[0].camera_filename == "DSC_0001.JPG"
    assert files[0].sha256 == hashlib.sha256(jpeg).hexdigest()


def test_check_event_and_live_view_layouts() -> None:
    evs = parse_check_event(check_event((0xC101, 0xFFFF0002), (0x4006, 0x5007)))
    assert [(e.code, e.params) for e in evs] == [(0xC101, (0xFFFF0002,)), (0x4006, (0x5007,))]
    assert parse_check_event(b"") == []
    with pytest.raises(PTPProtocolError, match="3 events need 18 bytes"):
        parse_check_event(struct.pack("<H", 3) + bytes(6))
    jpeg = b"\xff\xd8\xff\xe0" + bytes(50) + b"\xff\xd9"
    assert live_view_jpeg(bytes(384) + jpeg) == jpeg
    with pytest.raises(PTPProtocolError, match="start marker"):
        live_view_jpeg(bytes(400))
