"""Byte-exact Canon EOS sequences on a scripted USB wire: open, set, capture, download.

The expected bytes are written here from libgphoto2 ``camlibs/ptp2`` (not from our
driver or simulator): operation codes from ``ptp.h``; the SetRemoteMode /
SetEventMode / GetEvent start-up of ``config.c`` ``camera_prepare_canon_eos_capture``;
SetDevicePropValueEx's ``u32 size, u32 property, value`` from ``ptp.c``
``ptp_canon_eos_setdevicepropvalue``; GetEvent record offsets from ``ptp-pack.c``
``ptp_unpack_CANON_changes``; RemoteReleaseOn (1, 0), (2, 0), RemoteReleaseOff (2),
(1) from ``library.c`` ``camera_trigger_canon_eos_capture``; GetPartialObject in 1 MiB
blocks then TransferComplete from ``library.c`` ``camera_canon_eos_capture``.
"""

from __future__ import annotations

import hashlib
import struct
from fractions import Fraction
from pathlib import Path

import pytest

from drivers.ptp.camera import Camera
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.session import Session, Timeouts
from drivers.ptp.usb import UsbTransport
from drivers.ptp.vendors.canon_eos import CanonEosVendor, parse_event_stream
from simulators.ptp.canon_eos import SimulatedCanonEOS
from tests.ptp.scripted_usb import ScriptedUsb, data, response

T = Timeouts(open=2.0, operation=2.0, capture=2.0, busy=2.0)
OK = 0x2001
MIB = 1 << 20


def cmd(code: int, tid: int, *params: int) -> bytes:
    body = b"".join(struct.pack("<I", p) for p in params)
    return struct.pack("<IHHI", 12 + len(body), 1, code, tid) + body


def out(code: int, tid: int, payload: bytes) -> bytes:
    return struct.pack("<IHHI", 12 + len(payload), 2, code, tid) + payload


def chunks(blob: bytes) -> list[bytes]:
    return [blob[i : i + MIB] for i in range(0, len(blob), MIB)]


# ptp-pack.c ptp_unpack_CANON_changes record layouts, packed independently here
def rec(rtype: int, body: bytes) -> bytes:
    return struct.pack("<II", 8 + len(body), rtype) + body


def prop(code: int, value: int) -> bytes:
    return rec(0xC189, struct.pack("<II", code, value))


def avail(code: int, values: list[int]) -> bytes:
    return rec(0xC18A, struct.pack("<III", code, 3, len(values)) + b"".join(
        struct.pack("<I", v) for v in values
    ))  # fmt: skip


def image_format_jpeg() -> bytes:  # ptp_unpack_EOS_ImageFormat: 1 entry, JPEG L fine
    return rec(0xC189, struct.pack("<I", 0xD120) + struct.pack("<IIIII", 1, 0x10, 1, 0, 3))


def transfer(handle: int, fmt: int, size: int, name: str) -> bytes:
    body = bytearray(0x1C - 8)
    struct.pack_into("<II", body, 0, handle, fmt)  # @8 handle, @0x0C format
    struct.pack_into("<I", body, 0x14 - 8, size)  # @0x14 size
    return rec(0xC186, bytes(body) + name.encode() + b"\0")  # @0x1C name


END = struct.pack("<II", 8, 0)


def eos_device_info() -> bytes:
    return SimulatedCanonEOS().device_info().pack()


def test_open_set_capture_download_is_byte_exact(tmp_path: Path) -> None:
    wire = ScriptedUsb()
    info = eos_device_info()
    backlog = b"".join([
        prop(0xD102, 0x70), prop(0xD101, 0x38), prop(0xD103, 0x48), image_format_jpeg(),
        prop(0xD11C, 1), avail(0xD102, [0x60, 0x70, 0x78, 0x80]), avail(0xD11C, [1, 4, 5]),
        rec(0xC18B, struct.pack("<I", 0)),
    ]) + END  # fmt: skip
    jpeg = bytes(range(256)) * (5 * MIB // 512)  # 2.5 MiB: three 1 MiB blocks
    handle = 0x92740000
    r = wire.reads
    r.append(response(OK, 0))  # OpenSession
    r += [data(0x1001, 1, info), response(OK, 1)]  # GetDeviceInfo
    r += [response(OK, 2), response(OK, 3)]  # SetRemoteMode, SetEventMode
    r += [data(0x9116, 4, backlog), response(OK, 4)]  # GetEvent: the backlog
    r += [data(0x9116, 5, END), response(OK, 5)]  # GetEvent: nothing more
    r.append(response(OK, 6))  # SetDevicePropValueEx destination
    r += [data(0x9116, 7, prop(0xD11C, 5) + END), response(OK, 7)]  # the echo
    r.append(response(OK, 8))  # PCHDDCapacity
    r += [data(0x9116, 9, END), response(OK, 9)]
    r.append(response(OK, 10))  # SetDevicePropValueEx Tv
    r += [data(0x9116, 11, prop(0xD102, 0x78) + END), response(OK, 11)]
    r += [data(0x9116, 12, END), response(OK, 12)]  # drain before the release
    r += [response(OK, t) for t in (13, 14, 15, 16)]  # release on/on/off/off
    shot = rec(0xC18B, struct.pack("<I", 1)) + transfer(handle, 0x3801, len(jpeg), "IMG_0001.JPG")
    r += [data(0x9116, 17, shot + END), response(OK, 17)]
    for k, tid in enumerate((18, 19, 20)):
        block = jpeg[k * MIB : (k + 1) * MIB]
        r += chunks(data(0x101B, tid, block))
        r.append(response(OK, tid, len(block)))
    r.append(response(OK, 21))  # TransferComplete

    session = Session(UsbTransport.open("", backend=wire), timeouts=T, events=False)
    session.open()
    cam = Camera(session)
    assert isinstance(cam.vendor, CanonEosVendor)
    result = cam.set("exposure_time", "1/250")
    assert result.applied == Fraction(1, 250) and result.raw == 0x78
    files = cam.capture(tmp_path)

    expected = [
        cmd(0x1002, 0, 1),
        cmd(0x1001, 1),
        cmd(0x9114, 2, 1),
        cmd(0x9115, 3, 1),
        cmd(0x9116, 4),
        cmd(0x9116, 5),
        cmd(0x9110, 6),
        out(0x9110, 6, struct.pack("<III", 12, 0xD11C, 5)),
        cmd(0x9116, 7),
        cmd(0x911A, 8, 0x0FFFFFFF, 0x1000, 1),
        cmd(0x9116, 9),
        cmd(0x9110, 10),
        out(0x9110, 10, struct.pack("<III", 12, 0xD102, 0x78)),
        cmd(0x9116, 11),
        cmd(0x9116, 12),
        cmd(0x9128, 13, 1, 0),
        cmd(0x9128, 14, 2, 0),
        cmd(0x9129, 15, 2),
        cmd(0x9129, 16, 1),
        cmd(0x9116, 17),
        cmd(0x101B, 18, handle, 0, MIB),
        cmd(0x101B, 19, handle, MIB, MIB),
        cmd(0x101B, 20, handle, 2 * MIB, len(jpeg) - 2 * MIB),
        cmd(0x9117, 21, handle),
    ]
    assert wire.writes == expected
    assert not wire.reads  # every scripted answer was asked for
    assert [f.camera_filename for f in files] == ["IMG_0001.JPG"]
    assert files[0].sha256 == hashlib.sha256(jpeg).hexdigest()
    assert files[0].path.read_bytes() == jpeg


def test_remote_release_result_codes_are_one_line_errors(tmp_path: Path) -> None:
    """Older bodies: RemoteRelease 0x910F; response parameter 1 = could not focus."""
    from rig.errors import DeviceError

    sim = SimulatedCanonEOS()
    dev = sim.device_info()
    ops = tuple(o for o in dev.operations_supported if o not in (0x9128, 0x9129))
    info = type(dev)(**{**dev.__dict__, "operations_supported": ops}).pack()
    wire = ScriptedUsb()
    r = wire.reads
    r += [response(OK, 0), data(0x1001, 1, info), response(OK, 1)]
    r += [response(OK, 2), response(OK, 3), data(0x9116, 4, END), response(OK, 4)]
    r += [data(0x9116, 5, END), response(OK, 5), response(OK, 6, 1)]
    session = Session(UsbTransport.open("", backend=wire), timeouts=T, events=False)
    session.open()
    cam = Camera(session)
    with pytest.raises(DeviceError, match="no focus"):
        cam.vendor.trigger(session)
    assert wire.writes[-1] == cmd(0x910F, 6)


def test_event_records_decode_at_the_ptp_pack_offsets() -> None:
    obj = bytearray(0x28 - 8)
    struct.pack_into("<III", obj, 0, 0x11, 0x00010001, 0xB103)
    struct.pack_into("<I", obj, 0x1C - 8, 123456)
    struct.pack_into("<I", obj, 0x20 - 8, 0x22)
    stream = (
        prop(0xD103, 0x58)
        + rec(0xC181, bytes(obj) + b"IMG_0002.CR2\0")
        + rec(0xC1FF, b"\1\2\3\4")  # an unknown record is skipped by its size
        + transfer(0x33, 0x3801, 999, "IMG_0002.JPG")
        + END
        + prop(0xD101, 0x30)  # after the terminator: not read
    )
    recs = parse_event_stream(stream)
    assert [type(x).__name__ for x in recs] == [
        "PropValue", "ObjectRecord", "OtherRecord", "ObjectRecord"
    ]  # fmt: skip
    assert recs[0].code == 0xD103 and recs[0].value == 0x58
    card = recs[1]
    assert (card.handle, card.storage_id, card.object_format, card.size, card.parent) == (
        0x11, 0x00010001, 0xB103, 123456, 0x22
    )  # fmt: skip
    assert card.filename == "IMG_0002.CR2" and not card.transfer
    assert recs[3].transfer and recs[3].size == 999 and recs[3].filename == "IMG_0002.JPG"


@pytest.mark.parametrize(
    "bad",
    [
        struct.pack("<II", 4, 0xC189),  # a record shorter than its header
        struct.pack("<II", 64, 0xC189) + bytes(8),  # longer than the data
        rec(0xC189, struct.pack("<I", 0xD102)),  # PropValueChanged without a value
        rec(0xC18A, struct.pack("<III", 0xD102, 3, 1000)),  # 1000 values in 0 bytes
    ],
)
def test_lying_records_are_protocol_errors(bad: bytes) -> None:
    with pytest.raises(PTPProtocolError):
        parse_event_stream(bad + END)
