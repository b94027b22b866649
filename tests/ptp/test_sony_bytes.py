"""Byte-exact Sony sequences on a scripted USB wire: connect, set, capture, download.

The expected bytes follow libgphoto2 ``camlibs/ptp2`` (not our driver or simulator):
SDIO_Connect 0x9201 phases 1 and 2, GetSDIOGetExtDeviceInfo 0x9202, phase 3 and
PriorityMode 0xD25A = 1 by SetControlDeviceA 0x9205 (``library.c``
``fixup_cached_deviceinfo``); GetAllDevicePropData 0x9209 with its 8-byte header and
Sony DevicePropDescs (``ptp.c`` ``ptp_sony_getalldevicepropdesc``, ``ptp-pack.c``
``ptp_unpack_Sony_DPD``); ShutterSpeed 0xD20D as ``num << 16 | den``; the half / full
press and release of AutoFocus 0xD2C1 and Capture 0xD2C2 by SetControlDeviceB 0x9207
with u16 2 / 1, ObjectInMemory 0xD215 >= 0x8000, GetObjectInfo / GetObject of
0xFFFFC001 (``library.c`` ``camera_sony_capture``).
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
from drivers.ptp.vendors.sony import SonyVendor, live_view_jpeg, parse_all_props
from simulators.ptp.sony import SimulatedSony
from tests.ptp.scripted_usb import ScriptedUsb, data, response
from tests.ptp.test_canon_eos_bytes import cmd, out

T = Timeouts(open=2.0, operation=2.0, capture=2.0, busy=2.0)
OK = 0x2001
FMT = {2: "B", 4: "H", 6: "I", 3: "h"}  # PTP datatype -> struct code


def dpd(code: int, dtype: int, value: int, enum: tuple[int, ...] = ()) -> bytes:
    """ptp-pack.c Sony DPD: code, type, get/set, is-enabled, default, current, form."""
    f = "<" + FMT[dtype]
    out = struct.pack("<HHBB", code, dtype, 1, 1) + struct.pack(f, value) * 2
    if not enum:
        return out + b"\x00"
    return out + b"\x02" + struct.pack("<H", len(enum)) + b"".join(struct.pack(f, v) for v in enum)


def all_props(memory: int = 0, shutter: int = (1 << 16) | 125) -> bytes:
    t125, t250 = (1 << 16) | 125, (1 << 16) | 250
    props = [
        dpd(0xD20D, 6, shutter, (t125, t250)),
        dpd(0x5007, 4, 800, (560, 800)),
        dpd(0xD21E, 6, 100, (100, 400)),
        dpd(0x5004, 2, 0x03, (0x03, 0x10, 0x13)),
        dpd(0x500A, 4, 1, (1, 2)),
        dpd(0xD215, 4, memory),
    ]
    return struct.pack("<II", len(props), 0) + b"".join(props)


def ext_info() -> bytes:
    codes = [0xD20D, 0x5007, 0xD21E, 0x5004, 0x500A, 0xD215, 0xC201, 0xC203]
    arr = struct.pack("<I", len(codes)) + b"".join(struct.pack("<H", c) for c in codes)
    ctl = struct.pack("<IHH", 2, 0xD2C1, 0xD2C2)
    return struct.pack("<H", 0x12C) + arr + ctl


def test_connect_set_capture_download_is_byte_exact(tmp_path: Path) -> None:
    wire = ScriptedUsb()
    info = SimulatedSony().device_info().pack()
    t250 = (1 << 16) | 250
    jpeg = bytes(range(256)) * 30
    oi = ObjectInfo(storage_id=0, object_format=0x3801, object_compressed_size=len(jpeg),
                    filename="DSC00001.JPG").pack()  # fmt: skip
    h = 0xFFFFC001
    r = wire.reads
    r += [response(OK, 0), data(0x1001, 1, info), response(OK, 1)]
    r += [data(0x9201, 2, bytes(8)), response(OK, 2), data(0x9201, 3, bytes(8)), response(OK, 3)]
    r += [data(0x9202, 4, ext_info()), response(OK, 4)]
    r += [data(0x9201, 5, bytes(8)), response(OK, 5)]
    r.append(response(OK, 6))  # PriorityMode
    r += [data(0x9209, 7, all_props()), response(OK, 7)]
    r += [data(0x9209, 8, all_props()), response(OK, 8)]  # read_desc
    r.append(response(OK, 9))  # SetControlDeviceA ShutterSpeed
    r += [data(0x9209, 10, all_props(shutter=t250)), response(OK, 10)]  # applied
    r += [data(0x9209, 11, all_props(shutter=t250)), response(OK, 11)]  # before release
    r += [response(OK, t) for t in (12, 13, 14, 15)]  # press, press, release, release
    r += [data(0x9209, 16, all_props(0x8001, t250)), response(OK, 16)]
    r += [data(0x1008, 17, oi), response(OK, 17), data(0x1009, 18, jpeg), response(OK, 18)]

    session = Session(UsbTransport.open("", backend=wire), timeouts=T, events=False)
    session.open()
    cam = Camera(session)
    assert isinstance(cam.vendor, SonyVendor) and cam.vendor.version == 0x12C
    result = cam.set("exposure_time", "1/250")
    assert result.applied == Fraction(1, 250)
    files = cam.capture(tmp_path)

    assert wire.writes == [
        cmd(0x1002, 0, 1),
        cmd(0x1001, 1),
        cmd(0x9201, 2, 1, 0, 0),
        cmd(0x9201, 3, 2, 0, 0),
        cmd(0x9202, 4, 0x12C),
        cmd(0x9201, 5, 3, 0, 0),
        cmd(0x9205, 6, 0xD25A),
        out(0x9205, 6, b"\x01"),
        cmd(0x9209, 7),
        cmd(0x9209, 8),
        cmd(0x9205, 9, 0xD20D),
        out(0x9205, 9, struct.pack("<I", t250)),
        cmd(0x9209, 10),
        cmd(0x9209, 11),
        cmd(0x9207, 12, 0xD2C1),
        out(0x9207, 12, b"\x02\x00"),
        cmd(0x9207, 13, 0xD2C2),
        out(0x9207, 13, b"\x02\x00"),
        cmd(0x9207, 14, 0xD2C2),
        out(0x9207, 14, b"\x01\x00"),
        cmd(0x9207, 15, 0xD2C1),
        out(0x9207, 15, b"\x01\x00"),
        cmd(0x9209, 16),
        cmd(0x1008, 17, h),
        cmd(0x1009, 18, h),
    ]
    assert not wire.reads
    assert files[0].sha256 == hashlib.sha256(jpeg).hexdigest()


def test_all_prop_data_layout_and_secondary_list() -> None:
    blob = all_props()
    props = parse_all_props(blob)
    assert props[0xD20D].desc.allowed == ((1 << 16) | 125, (1 << 16) | 250)
    assert props[0xD215].desc.form is None
    # a second enumeration (count < 0x200) holds the values that can be set
    second = dpd(0x5007, 4, 800, (560, 800, 1100)) + struct.pack("<HH", 1, 800)
    got = parse_all_props(struct.pack("<II", 1, 0) + second)
    assert got[0x5007].desc.allowed == (800,)
    with pytest.raises(PTPProtocolError):
        parse_all_props(struct.pack("<II", 1, 0) + dpd(0x5007, 4, 800, (560,))[:-1])
    jpeg = b"\xff\xd8\xff\xdb" + bytes(10) + b"\xff\xd9"
    assert live_view_jpeg(struct.pack("<I", 16) + bytes(12) + jpeg) == jpeg
