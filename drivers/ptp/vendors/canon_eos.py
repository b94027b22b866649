"""Canon EOS bodies: remote mode, the GetEvent record stream, Canon's value tables.

Every fact here is from libgphoto2 ``camlibs/ptp2``: codes from ``ptp.h``
(``PTP_OC_CANON_EOS_*``, ``PTP_EC_CANON_EOS_*``, ``PTP_DPC_CANON_EOS_*``), record layouts
from ``ptp-pack.c`` (``ptp_unpack_CANON_changes``, ``ptp_unpack_EOS_ImageFormat``),
sequences from ``library.c`` (``camera_init``, ``camera_trigger_canon_eos_capture``,
``camera_canon_eos_capture``, ``camera_capture_preview``) and ``config.c``
(``camera_prepare_canon_eos_capture``, ``camera_canon_eos_update_capture_target``) and
the value tables from ``config.c`` (``canon_shutterspeed``, ``canon_aperture``,
``canon_isospeed``, ``canon_expcompensation2``, ``canon_eos_image_format``).

Session set-up (:meth:`CanonEosVendor.prepare`): SetRemoteMode 0x9114 (1), SetEventMode
0x9115 (1), then GetEvent 0x9116 until it returns no record (the body answers DeviceBusy
to a release until its initial event backlog is read). The capture destination 0xD11C is
then set to card and PC (see :data:`DEST_BOTH`), and PCHDDCapacity 0x911A tells the body
the host has room, as libgphoto2 does before a capture to the PC.

GetEvent's data phase is a sequence of records, each ``u32 size, u32 type, data``, ended
by a record of size 8 and type 0 (:func:`parse_event_stream`). The records this module
reads:

============  ================================================================
0xC189        PropValueChanged: u32 property, then the value; its width is the
              property's (u8 / u16 / u32 in a 4-byte slot, a C string, or the
              ImageFormat structure), see :data:`PROPERTY_KINDS`
0xC18A        AvailListChanged: u32 property, u32 form type (3 = enumeration),
              u32 count, then count values of 4 bytes (ImageFormat: structures)
0xC181        ObjectAddedEx: handle @8, storage @0x0C, format @0x10 (u16),
              size @0x1C (u32), parent @0x20, name @0x28 (C string)
0xC1A7        ObjectAddedEx64: handle @8, storage @0x0C, format @0x10, size @0x1C
              (u64), parent @0x24, name @0x2C
0xC186        RequestObjectTransfer (a shot held for the PC): handle @8, format
              @0x0C, size @0x14, name @0x1C
0xC18B        CameraStatusChanged: u32 status @8 (1 = busy)
0xC182        ObjectRemoved: u32 handle @8
other         skipped by their size
============  ================================================================

Release: RemoteReleaseOn 0x9128 (1, 0) half press, (2, 0) full press, RemoteReleaseOff
0x9129 (2) then (1) (``camera_trigger_canon_eos_capture``), or RemoteRelease 0x910F on
older bodies (its response parameter 1 means no focus, 3 mirror up, 7 card full, 8
card read-only). Exposures longer than the longest timed Tv (30 s) are made in bulb:
Tv is set to bulb and the host times BulbStart 0x9125 / BulbEnd 0x9126.

A shot held for the PC is read with GetPartialObject 0x101B in 1 MiB blocks and
released with TransferComplete 0x9117 (``camera_canon_eos_capture``: "the EOS R does
not like 5MB, but likes 1MB"); a shot on the card is read with GetObject.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import struct
import threading
from fractions import Fraction
from typing import TYPE_CHECKING, Any

from drivers.ptp.codec import DeviceInfo, DevicePropDesc, EnumForm, ObjectInfo, Reader
from drivers.ptp.constants import DataType, EventCode
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.transport import BytesSink, Event
from drivers.ptp.vendors.generic import (
    AUTO,
    BULB,
    GenericVendor,
    LiveViewUnsupported,
    PropertySpec,
    format_ev,
    format_exposure_time,
    parse_ev,
    parse_exposure_time,
    parse_f_number,
    parse_iso,
)
from rig.errors import ConfigError, DeviceBusy, DeviceError

if TYPE_CHECKING:
    from drivers.ptp.session import Session
    from drivers.ptp.transport import DataSink

log = logging.getLogger("drivers.ptp.vendors.canon_eos")

# --------------------------------------------------------------------------- codes
# libgphoto2 ptp.h PTP_OC_CANON_EOS_*
GET_STORAGE_IDS = 0x9101
GET_STORAGE_INFO = 0x9102
REMOTE_RELEASE = 0x910F
SET_DEVICE_PROP_VALUE_EX = 0x9110
SET_REMOTE_MODE = 0x9114
SET_EVENT_MODE = 0x9115
GET_EVENT = 0x9116
TRANSFER_COMPLETE = 0x9117
PC_HDD_CAPACITY = 0x911A
KEEP_DEVICE_ON = 0x911D
BULB_START = 0x9125
BULB_END = 0x9126
REMOTE_RELEASE_ON = 0x9128
REMOTE_RELEASE_OFF = 0x9129
GET_VIEWFINDER_DATA = 0x9153

#: operation names for messages
NAMES: dict[int, str] = {
    GET_STORAGE_IDS: "EOS GetStorageIDs",
    GET_STORAGE_INFO: "EOS GetStorageInfo",
    REMOTE_RELEASE: "EOS RemoteRelease",
    SET_DEVICE_PROP_VALUE_EX: "EOS SetDevicePropValueEx",
    SET_REMOTE_MODE: "EOS SetRemoteMode",
    SET_EVENT_MODE: "EOS SetEventMode",
    GET_EVENT: "EOS GetEvent",
    TRANSFER_COMPLETE: "EOS TransferComplete",
    PC_HDD_CAPACITY: "EOS PCHDDCapacity",
    KEEP_DEVICE_ON: "EOS KeepDeviceOn",
    BULB_START: "EOS BulbStart",
    BULB_END: "EOS BulbEnd",
    REMOTE_RELEASE_ON: "EOS RemoteReleaseOn",
    REMOTE_RELEASE_OFF: "EOS RemoteReleaseOff",
    GET_VIEWFINDER_DATA: "EOS GetViewFinderData",
}

# libgphoto2 ptp.h PTP_EC_CANON_EOS_*
EC_OBJECT_ADDED_EX = 0xC181
EC_OBJECT_REMOVED = 0xC182
EC_REQUEST_OBJECT_TRANSFER = 0xC186
EC_PROP_VALUE_CHANGED = 0xC189
EC_AVAIL_LIST_CHANGED = 0xC18A
EC_CAMERA_STATUS_CHANGED = 0xC18B
EC_OBJECT_ADDED_EX64 = 0xC1A7
EC_REQUEST_OBJECT_TRANSFER64 = 0xC1A9

# libgphoto2 ptp.h PTP_DPC_CANON_EOS_*
AV = 0xD101
TV = 0xD102
ISO = 0xD103
EXP_COMPENSATION = 0xD104
AUTO_EXPOSURE_MODE = 0xD105
FOCUS_MODE = 0xD108
AVAILABLE_SHOTS = 0xD11B
CAPTURE_DESTINATION = 0xD11C
IMAGE_FORMAT = 0xD120
IMAGE_FORMAT_CF = 0xD121
IMAGE_FORMAT_SD = 0xD122
IMAGE_FORMAT_EXT_HD = 0xD123
EVF_OUTPUT_DEVICE = 0xD1B0
EVF_MODE = 0xD1B1

# libgphoto2 ptp.h PTP_OFC_CANON_*
CR2 = 0xB103  # PTP_OFC_CANON_CRW3
CR3 = 0xB108  # PTP_OFC_CANON_CR3
_CANON_RAW = (CR3, CR2, 0xB101)

#: capture destination 0xD11C: 4 is the PC (libgphoto2 ``PTP_CANON_EOS_CAPTUREDEST_HD``);
#: libgphoto2 takes any other offered value as the card, and its ptp.h trace of
#: SetDevicePropValueEx sets 0xD11C to 1. This module reads the value as a bit mask of
#: card (1) and PC (4), so 5 is "card and PC".
DEST_CARD, DEST_PC = 1, 4
DEST_BOTH = DEST_CARD | DEST_PC
DESTINATIONS: dict[int, str] = {DEST_CARD: "card", DEST_PC: "pc", DEST_BOTH: "both"}

#: GetViewFinderData parameter (libgphoto2 ptp.c ``ptp_canon_eos_get_viewfinder_image``)
VIEWFINDER_PARAM = 0x00100000
#: GetViewFinderData answered while the EVF is not yet running (library.c)
RC_NOT_READY = 0xA102
#: EVF output device flags (config.c ``canon_eos_cameraoutput``): 1 TFT, 2 PC
EVF_PC = 2
#: GetPartialObject block size for shots held for the PC (library.c BLOBSIZE)
BLOCK = 1 << 20
#: status value of CameraStatusChanged meaning busy (library.c ``eos_camerastatus == 1``)
STATUS_BUSY = 1

# --------------------------------------------------------------------------- value tables
# config.c canon_shutterspeed: Tv code -> marked exposure time. Codes step 8 per stop
# (3 and 5 are thirds, 4 halves). libgphoto2 labels 0x14, 0x1D and 0x23 "20.3", "10.3"
# and "6.3"; the bodies mark them 20", 10" and 6".
_TV_LABELS: dict[int, str] = {
    0x10: "30", 0x13: "25", 0x14: "20", 0x15: "20", 0x18: "15", 0x1B: "13", 0x1C: "10",
    0x1D: "10", 0x20: "8", 0x23: "6", 0x24: "6", 0x25: "5", 0x28: "4", 0x2B: "3.2",
    0x2C: "3", 0x2D: "2.5", 0x30: "2", 0x33: "1.6", 0x34: "1.5", 0x35: "1.3", 0x38: "1",
    0x3B: "0.8", 0x3C: "0.7", 0x3D: "0.6", 0x40: "0.5", 0x43: "0.4", 0x44: "0.3",
    0x45: "0.3", 0x48: "1/4", 0x4B: "1/5", 0x4C: "1/6", 0x4D: "1/6", 0x50: "1/8",
    0x53: "1/10", 0x54: "1/10", 0x55: "1/13", 0x58: "1/15", 0x5B: "1/20", 0x5C: "1/20",
    0x5D: "1/25", 0x60: "1/30", 0x63: "1/40", 0x64: "1/45", 0x65: "1/50", 0x68: "1/60",
    0x6B: "1/80", 0x6C: "1/90", 0x6D: "1/100", 0x70: "1/125", 0x73: "1/160",
    0x74: "1/180", 0x75: "1/200", 0x78: "1/250", 0x7B: "1/320", 0x7C: "1/350",
    0x7D: "1/400", 0x80: "1/500", 0x83: "1/640", 0x84: "1/750", 0x85: "1/800",
    0x88: "1/1000", 0x8B: "1/1250", 0x8C: "1/1500", 0x8D: "1/1600", 0x90: "1/2000",
    0x93: "1/2500", 0x94: "1/3000", 0x95: "1/3200", 0x98: "1/4000", 0x9B: "1/5000",
    0x9C: "1/6000", 0x9D: "1/6400", 0xA0: "1/8000",
}  # fmt: skip
TV_SECONDS: dict[int, Fraction] = {code: Fraction(text) for code, text in _TV_LABELS.items()}
#: Tv codes meaning bulb (config.c: 0x04 and 0x0C) and auto (0x00)
TV_BULB = (0x0C, 0x04)
TV_AUTO = 0x00
#: longest timed exposure a body offers (30 s); longer ones are made in bulb
LONGEST_TIMED = Fraction(30)

# config.c canon_aperture: Av code -> f-number (0x00 and 0xFFFF mean auto)
_AV_LABELS: dict[int, str] = {
    0x08: "1", 0x0B: "1.1", 0x0C: "1.2", 0x0D: "1.2", 0x10: "1.4", 0x13: "1.6",
    0x14: "1.8", 0x15: "1.8", 0x18: "2", 0x1B: "2.2", 0x1C: "2.5", 0x1D: "2.5",
    0x20: "2.8", 0x23: "3.2", 0x24: "3.5", 0x25: "3.5", 0x28: "4", 0x2B: "4.5",
    0x2C: "4.5", 0x2D: "5", 0x30: "5.6", 0x33: "6.3", 0x34: "6.7", 0x35: "7.1",
    0x38: "8", 0x3B: "9", 0x3C: "9.5", 0x3D: "10", 0x40: "11", 0x43: "13", 0x44: "13",
    0x45: "14", 0x48: "16", 0x4B: "18", 0x4C: "19", 0x4D: "20", 0x50: "22", 0x53: "25",
    0x54: "27", 0x55: "29", 0x58: "32", 0x5B: "36", 0x5C: "38", 0x5D: "40", 0x60: "45",
    0x63: "51", 0x64: "54", 0x65: "57", 0x68: "64", 0x6B: "72", 0x6C: "76", 0x6D: "81",
    0x70: "91",
}  # fmt: skip
AV_F_NUMBER: dict[int, float] = {code: float(text) for code, text in _AV_LABELS.items()}

# config.c canon_isospeed: ISO code -> speed (0x00 auto)
ISO_SPEED: dict[int, int] = {
    0x28: 6, 0x30: 12, 0x38: 25, 0x40: 50, 0x43: 64, 0x45: 80, 0x48: 100, 0x4B: 125,
    0x4D: 160, 0x50: 200, 0x53: 250, 0x55: 320, 0x58: 400, 0x5B: 500, 0x5D: 640,
    0x60: 800, 0x63: 1000, 0x65: 1250, 0x68: 1600, 0x6B: 2000, 0x6D: 2500, 0x70: 3200,
    0x73: 4000, 0x75: 5000, 0x78: 6400, 0x7B: 8000, 0x7D: 10000, 0x80: 12800,
    0x83: 16000, 0x85: 20000, 0x88: 25600, 0x8B: 32000, 0x8D: 40000, 0x90: 51200,
    0x93: 64000, 0x95: 80000, 0x98: 102400, 0xA0: 204800, 0xA8: 409600, 0xB0: 819200,
}  # fmt: skip
ISO_AUTO = 0x00

# config.c canon_expcompensation2: u8 code -> EV (signed, eighths; 3 and 5 are thirds)
_EV_FRACTION = {0: 0.0, 3: 1 / 3, 4: 0.5, 5: 2 / 3}

# config.c canon_eos_image_format (condensed u16, ptp-pack.c ptp_unpack_EOS_ImageFormat)
IMAGE_FORMATS: dict[int, str] = {
    0x0C00: "RAW",
    0x0B00: "cRAW",
    0x0300: "Large Fine JPEG",
    0x0200: "Large Normal JPEG",
    0x1300: "Medium Fine JPEG",
    0x2300: "Small Fine JPEG",
    0x0C03: "RAW + Large Fine JPEG",
    0x0C02: "RAW + Large Normal JPEG",
    0x0B03: "cRAW + Large Fine JPEG",
}

# ptp-pack.c: the datatype libgphoto2 gives each property in a PropValueChanged record
_U16 = (
    AV, TV, ISO, FOCUS_MODE, 0xD10F, 0xD111, 0xD112, 0xD119, 0xD106, 0xD1D9, 0xD11D,
    0xD1A9, EVF_MODE, EVF_OUTPUT_DEVICE, 0xD114, 0xD1B8, 0xD178, 0xD194, 0xD11A,
)  # fmt: skip
_U32 = (
    0xD113, 0xD17C, 0xD17E, AVAILABLE_SHOTS, CAPTURE_DESTINATION, 0xD10D, 0xD10E, 0xD11E,
    0xD11F, 0xD1AC, 0xD116, 0xD1DD, 0xD1DC, 0xD13C, 0xD1C9, 0xD13A, 0xD199, 0xD10A,
)  # fmt: skip
_U8 = (0xD110, 0xD109, 0xD107, EXP_COMPENSATION)
_STR = (0xD115, 0xD1D0, 0xD1D1, 0xD1AF, 0xD1D8)
_IMAGE = (IMAGE_FORMAT, IMAGE_FORMAT_CF, IMAGE_FORMAT_SD, IMAGE_FORMAT_EXT_HD)
#: property -> value kind: "u8", "u16", "u32", "i32", "str" or "image"
PROPERTY_KINDS: dict[int, str] = {
    **dict.fromkeys(_U16, "u16"),
    **dict.fromkeys(_U32, "u32"),
    **dict.fromkeys(_U8, "u8"),
    **dict.fromkeys(_STR, "str"),
    **dict.fromkeys(_IMAGE, "image"),
    0xD10B: "i32",
    0xD10C: "i32",
}
#: read-only properties (ptp-pack.c sets GetSet = Get for these)
READ_ONLY = frozenset(
    {FOCUS_MODE, 0xD111, 0xD112, 0xD116, 0xD119, 0xD11A, AVAILABLE_SHOTS, 0xD11E, 0xD11F,
     0xD1AC, 0xD1AF, 0xD1D8, 0xD1DD}
)  # fmt: skip
_DATATYPES = {"u8": DataType.UINT8, "u16": DataType.UINT16, "u32": DataType.UINT32,
              "i32": DataType.INT32, "str": DataType.STR, "image": DataType.UINT16}  # fmt: skip


# --------------------------------------------------------------------------- values


def decode_tv(code: int) -> Fraction | str:
    """Tv code -> exact marked seconds, ``"bulb"`` or ``"auto"``."""
    code = int(code)
    if code in TV_BULB:
        return BULB
    if code == TV_AUTO:
        return AUTO
    t = TV_SECONDS.get(code)
    if t is None:  # a code outside libgphoto2's table: the APEX value, 8 codes a stop
        return Fraction(2) ** Fraction(0x38 - code, 8) if 0 < code < 0xC0 else f"0x{code:02X}"
    return t


def encode_tv(seconds: Any) -> int:
    """Nearest Tv code of a duration (in stops)."""
    t = float(seconds)
    return min(TV_SECONDS, key=lambda c: abs(_log2(float(TV_SECONDS[c]) / t)))


def decode_av(code: int) -> float | str:
    """Av code -> f-number, or ``"auto"``."""
    code = int(code)
    if code in (0x00, 0xFFFF, 0xB0):
        return AUTO
    return AV_F_NUMBER.get(code, f"0x{code:02X}")  # type: ignore[return-value]


def encode_av(f_number: Any) -> int:
    """Nearest Av code of an f-number."""
    f = float(f_number)
    return min(AV_F_NUMBER, key=lambda c: abs(_log2(AV_F_NUMBER[c] / f)))


def decode_iso(code: int) -> int | str:
    """ISO code -> speed, or ``"auto"``."""
    code = int(code)
    if code == ISO_AUTO:
        return AUTO
    return ISO_SPEED.get(code, f"0x{code:02X}")  # type: ignore[return-value]


def encode_iso(iso: Any) -> int:
    """Nearest ISO code of a speed."""
    v = float(iso)
    return min(ISO_SPEED, key=lambda c: abs(_log2(ISO_SPEED[c] / v)))


def decode_ev(code: int) -> float:
    """Exposure compensation u8 code (signed eighths, thirds at 3 and 5) -> EV."""
    s = int(code) & 0xFF
    s = s - 256 if s >= 128 else s
    whole, rest = divmod(abs(s), 8)
    ev = whole + _EV_FRACTION.get(rest, rest / 8)
    return round(-ev if s < 0 else ev, 3)


def encode_ev(ev: Any) -> int:
    """Exposure compensation in EV -> u8 code (nearest third or half)."""
    value = float(ev)
    whole = int(abs(value))
    frac = abs(value) - whole
    rest = min(_EV_FRACTION, key=lambda r: abs(_EV_FRACTION[r] - frac))
    if frac > 5 / 6:
        whole, rest = whole + 1, 0
    code = whole * 8 + rest
    return (-code) & 0xFF if value < 0 else code


def decode_destination(code: int) -> str:
    """Capture destination value -> ``"card"``, ``"pc"`` or ``"both"``."""
    code = int(code)
    if code in DESTINATIONS:
        return DESTINATIONS[code]
    return "pc" if code == DEST_PC else ("both" if code & DEST_PC else "card")


def parse_destination(value: Any) -> str:
    """``card``, ``pc`` (host) or ``both``."""
    text = str(value).strip().lower()
    text = {"host": "pc", "computer": "pc", "sdram": "pc", "card+pc": "both"}.get(text, text)
    if text not in ("card", "pc", "both"):
        raise ConfigError(f"capture destination {value!r}: choose card, pc or both")
    return text


def parse_image_format(value: Any) -> str:
    """An image format name (``RAW``, ``Large Fine JPEG``, ``RAW + Large Fine JPEG``)."""
    text = " ".join(str(value).replace("+", " + ").split()).lower()
    aliases = {"raw+jpeg": "raw + large fine jpeg", "jpeg": "large fine jpeg"}
    text = aliases.get(text.replace(" ", ""), text)
    for name in IMAGE_FORMATS.values():
        if name.lower() == text:
            return name
    raise ConfigError(f"image format {value!r}: choose one of {', '.join(IMAGE_FORMATS.values())}")


def _log2(x: float) -> float:
    import math

    return math.log2(x) if x > 0 else float("inf")


def _stops(a: Any, b: Any) -> float:
    return abs(_log2(float(a) / float(b)))


def _named(a: Any, b: Any) -> float:
    return 0.0 if a == b else float("inf")


EOS_PROPERTIES: dict[str, PropertySpec] = {
    "exposure_time": PropertySpec(
        "exposure_time", TV, "Exposure time", decode_tv, parse_exposure_time,
        format_exposure_time, _stops, encode_tv,
    ),
    "f_number": PropertySpec(
        "f_number", AV, "F-number", decode_av, parse_f_number,
        lambda f: f"f/{f:g}" if isinstance(f, float | int) else str(f),
        lambda a, b: 2 * _stops(a, b), encode_av,
    ),
    "iso": PropertySpec(
        "iso", ISO, "ISO", decode_iso, parse_iso,
        lambda iso: f"ISO {iso}" if isinstance(iso, int) else str(iso), _stops, encode_iso,
    ),
    "exposure_compensation": PropertySpec(
        "exposure_compensation", EXP_COMPENSATION, "Exposure compensation", decode_ev,
        parse_ev, format_ev, lambda a, b: abs(float(a) - float(b)), encode_ev,
    ),
    "image_format": PropertySpec(
        "image_format", IMAGE_FORMAT, "Image format",
        lambda c: IMAGE_FORMATS.get(int(c), f"0x{int(c):04X}"), parse_image_format, str,
        _named, lambda name: _code_of(IMAGE_FORMATS, name),
    ),
    "capture_destination": PropertySpec(
        "capture_destination", CAPTURE_DESTINATION, "Capture destination",
        decode_destination, parse_destination, str, _named,
        lambda name: {"card": DEST_CARD, "pc": DEST_PC, "both": DEST_BOTH}[name],
    ),
}  # fmt: skip


def _code_of(table: dict[int, str], name: str) -> int:
    for code, text in table.items():
        if text == name:
            return code
    raise ConfigError(f"{name!r} has no code")


# --------------------------------------------------------------------------- image format


def unpack_image_format(buf: bytes | memoryview, offset: int = 0) -> tuple[int, int]:
    """Decode an ImageFormat structure at ``offset``; return (condensed u16, next offset).

    ptp-pack.c ``ptp_unpack_EOS_ImageFormat``: u32 entry count (1 or 2), then per entry
    u32 size (0x10), u32 type (1 JPEG, 6 RAW), u32 size code, u32 compression; the
    condensed value holds per entry a nibble of size and one of compression | 8 for RAW.
    """
    r = Reader(buf, what="EOS ImageFormat")
    r.offset = offset
    n = r.u32("count")
    if n not in (1, 2):
        raise PTPProtocolError(
            f"EOS ImageFormat: {n} entries; a format has 1 or 2", field="ImageFormat.count"
        )
    nibbles = []
    for k in range(n):
        size = r.u32(f"entry[{k}].size")
        if size != 0x10:
            raise PTPProtocolError(
                f"EOS ImageFormat entry {k} is {size} bytes, not 16", field="ImageFormat.size"
            )
        kind = r.u32(f"entry[{k}].type")
        s = r.u32(f"entry[{k}].image_size")
        c = r.u32(f"entry[{k}].compression")
        if s >= 0xE:
            s -= 1
        c |= 8 if kind == 6 else 0
        nibbles.append(((s & 0xF) << 4) | (c & 0xF))
    value = nibbles[0] << 8 | (nibbles[1] if n == 2 else 0)
    return value, r.offset


def pack_image_format(value: int) -> bytes:
    """Encode a condensed ImageFormat value as the structure SetDevicePropValueEx sends.

    ptp-pack.c ``ptp_pack_EOS_ImageFormat``: two entries when the low byte is set.
    """
    entries = [(value >> 8) & 0xFF] + ([value & 0xFF] if value & 0xFF else [])
    out = [struct.pack("<I", len(entries))]
    for e in entries:
        size, comp = e >> 4, e & 0xF
        size = size + 1 if size >= 0xD else size
        out.append(struct.pack("<IIII", 0x10, 6 if comp & 8 else 1, size, comp & ~8))
    return b"".join(out)


# --------------------------------------------------------------------------- event stream


@dataclasses.dataclass(frozen=True)
class PropValue:
    """PropValueChanged 0xC189."""

    code: int
    value: Any


@dataclasses.dataclass(frozen=True)
class AvailList:
    """AvailListChanged 0xC18A: the allowed values of a property."""

    code: int
    values: tuple[Any, ...]


@dataclasses.dataclass(frozen=True)
class ObjectRecord:
    """ObjectAddedEx 0xC181 / 0xC1A7 (on the card) or RequestObjectTransfer 0xC186.

    ``transfer`` is True for a shot the body holds for the PC.
    """

    handle: int
    storage_id: int
    parent: int
    object_format: int
    size: int
    filename: str
    transfer: bool


@dataclasses.dataclass(frozen=True)
class CameraStatus:
    """CameraStatusChanged 0xC18B (1 = busy)."""

    status: int


@dataclasses.dataclass(frozen=True)
class ObjectRemoved:
    """ObjectRemoved 0xC182."""

    handle: int


@dataclasses.dataclass(frozen=True)
class OtherRecord:
    """A record this module does not read, kept for logging."""

    type: int
    size: int


EosRecord = PropValue | AvailList | ObjectRecord | CameraStatus | ObjectRemoved | OtherRecord


def _cstring(r: Reader, offset: int, end: int, field: str) -> str:
    if offset > end:
        raise PTPProtocolError(f"EOS event: {field} starts past its record", field=field)
    raw = bytes(r.buf[offset:end])
    return raw.split(b"\0", 1)[0].decode("ascii", errors="replace")


def _value(r: Reader, code: int, start: int, end: int) -> Any:
    kind = PROPERTY_KINDS.get(code)
    width = end - start
    if kind == "image":
        value, _ = unpack_image_format(r.buf[:end], start)
        return value
    if kind == "str":
        return _cstring(r, start, end, f"0x{code:04X}.value")
    need = {"u8": 1, "u16": 2, "u32": 4, "i32": 4}.get(kind or "", min(4, width))
    if width < need:
        raise PTPProtocolError(
            f"EOS PropValueChanged 0x{code:04X}: {width} value bytes, needs {need}",
            field="PropValueChanged.value",
        )
    raw = bytes(r.buf[start : start + need])
    return int.from_bytes(raw, "little", signed=kind == "i32")


def parse_event_stream(data: bytes | memoryview) -> list[EosRecord]:
    """Decode GetEvent's data phase into records (see the module doc for the layouts).

    Strict where the layout is fixed (a record shorter than 8 bytes or running past the
    data, a field past its record raise :class:`PTPProtocolError` naming it), lenient
    where bodies differ: a missing terminator after the last record is accepted and
    unknown record types are skipped by their size.
    """
    r = Reader(data, what="EOS event")
    out: list[EosRecord] = []
    total = len(r.buf)
    while r.remaining() >= 8:
        start = r.offset
        size = r.u32("record.size")
        rtype = r.u32("record.type")
        if size == 8 and rtype == 0:
            break
        if size < 8 or start + size > total:
            raise PTPProtocolError(
                f"EOS event record at offset {start} claims {size} bytes; {total - start} remain",
                field="record.size",
            )
        end = start + size
        body = Reader(r.buf[:end], what=f"EOS event 0x{rtype:04X}")
        body.offset = start + 8
        if rtype == EC_PROP_VALUE_CHANGED:
            code = body.u32("property")
            out.append(PropValue(code & 0xFFFF, _value(body, code & 0xFFFF, body.offset, end)))
        elif rtype == EC_AVAIL_LIST_CHANGED:
            out.append(_avail(body, end))
        elif rtype in (EC_OBJECT_ADDED_EX, EC_OBJECT_ADDED_EX64):
            wide = rtype == EC_OBJECT_ADDED_EX64
            handle = body.u32("handle")
            storage = body.u32("storage_id")
            fmt = body.u16("object_format")
            body.offset = start + 0x1C
            size_ = body.u64("size") if wide else body.u32("size")
            body.offset = start + (0x24 if wide else 0x20)
            parent = body.u32("parent")
            name = _cstring(body, start + (0x2C if wide else 0x28), end, "name")
            out.append(ObjectRecord(handle, storage, parent, fmt, size_, name, False))
        elif rtype in (EC_REQUEST_OBJECT_TRANSFER, EC_REQUEST_OBJECT_TRANSFER64):
            handle = body.u32("handle")
            fmt = body.u16("object_format")
            body.offset = start + 0x14
            size_ = body.u32("size")
            name = _cstring(body, start + 0x1C, end, "name")
            out.append(ObjectRecord(handle, 0, 0, fmt, size_, name, True))
        elif rtype == EC_CAMERA_STATUS_CHANGED:
            out.append(CameraStatus(body.u32("status")))
        elif rtype == EC_OBJECT_REMOVED:
            out.append(ObjectRemoved(body.u32("handle")))
        else:
            out.append(OtherRecord(rtype, size))
        r.offset = end
    return out


def _avail(body: Reader, end: int) -> AvailList:
    code = body.u32("property") & 0xFFFF
    form = body.u32("form_type")
    count = body.u32("count")
    if form != 3:  # libgphoto2 reads only enumerations (type 3)
        return AvailList(code, ())
    kind = PROPERTY_KINDS.get(code)
    if kind == "image":
        values = []
        off = body.offset
        for _ in range(count):
            v, off = unpack_image_format(body.buf[:end], off)
            values.append(v)
        return AvailList(code, tuple(values))
    if count * 4 > end - body.offset:
        raise PTPProtocolError(
            f"EOS AvailListChanged 0x{code:04X}: {count} values need {count * 4} bytes, "
            f"{end - body.offset} remain",
            field="AvailListChanged.count",
        )
    mask = {"u8": 0xFF, "u16": 0xFFFF}.get(kind or "", 0xFFFFFFFF)
    return AvailList(code, tuple(body.u32(f"value[{i}]") & mask for i in range(count)))


# --------------------------------------------------------------------------- the vendor


@dataclasses.dataclass
class _Prop:
    value: Any
    allowed: tuple[Any, ...] = ()


def matches(info: DeviceInfo) -> bool:
    """A Canon body with GetEvent and a release operation (EOS remote capture)."""
    ops = set(info.operations_supported)
    return GET_EVENT in ops and bool({REMOTE_RELEASE_ON, REMOTE_RELEASE} & ops)


def make(info: DeviceInfo) -> CanonEosVendor:
    """The EOS module for ``info``."""
    return CanonEosVendor(info)


class CanonEosVendor(GenericVendor):
    """Canon EOS remote capture (see the module doc for every operation and record)."""

    name = "Canon EOS"
    key = "canon-eos"
    polls_handles = False
    event_poll_interval = 0.02
    names = NAMES
    #: seconds between GetEvent polls while the body reports busy
    busy_poll = 0.02
    #: seconds to wait for the body to echo a property write in GetEvent
    echo_timeout = 1.0

    def __init__(self, info: DeviceInfo) -> None:
        super().__init__(info, maker="Canon")
        self.properties = dict(EOS_PROPERTIES)
        self.reports_capture_complete = False
        self.cache: dict[int, _Prop] = {}
        self.status = 0
        self.objects: dict[int, ObjectRecord] = {}
        #: PC transfers already released by TransferComplete (their card twin is kept)
        self._released: dict[int, ObjectRecord] = {}
        self._pending: list[Event] = []
        self._echoed: set[int] = set()
        self._bulb: Fraction | None = None
        self._evf_before: int | None = None

    # ------------------------------------------------------------------ events
    def _apply(self, records: list[EosRecord]) -> None:
        for rec in records:
            if isinstance(rec, PropValue):
                prop = self.cache.get(rec.code)
                if prop is None:
                    self.cache[rec.code] = _Prop(rec.value)
                else:
                    prop.value = rec.value
                self._echoed.add(rec.code)
            elif isinstance(rec, AvailList):
                self.cache.setdefault(rec.code, _Prop(rec.values[0] if rec.values else 0))
                self.cache[rec.code].allowed = rec.values
            elif isinstance(rec, CameraStatus):
                self.status = rec.status
            elif isinstance(rec, ObjectRecord):
                self.objects[rec.handle] = rec
                to_pc = self._to_pc()
                if to_pc is None or rec.transfer == to_pc:
                    self._pending.append(Event(EventCode.OBJECT_ADDED, 0, (rec.handle,)))
                else:
                    log.debug("EOS object 0x%08X (%s) left on the card", rec.handle, rec.filename)
            elif isinstance(rec, ObjectRemoved):
                self.objects.pop(rec.handle, None)
            else:
                log.debug("EOS record 0x%04X (%d bytes) skipped", rec.type, rec.size)

    def get_event(self, session: Session) -> list[EosRecord]:
        """One GetEvent 0x9116; the records are applied to the cache and returned."""
        _, data = session.request(GET_EVENT)
        records = parse_event_stream(data)
        self._apply(records)
        return records

    def drain(self, session: Session, *, limit: int = 64) -> None:
        """GetEvent until the body returns no record (libgphoto2 ptp_check_eos_events)."""
        for _ in range(limit):
            if not self.get_event(session):
                return

    def _to_pc(self) -> bool | None:
        """Whether shots are read from the body's RAM (None: the body never said).

        With the destination unknown every announced object is reported: a body that
        does not report 0xD11C writes either to its card or to the PC, not both.
        """
        dest = self.cache.get(CAPTURE_DESTINATION)
        return None if dest is None else bool(int(dest.value) & DEST_PC)

    def wait_ready(self, session: Session) -> None:
        """Poll GetEvent until the body no longer reports busy (CameraStatusChanged 0).

        A body writing to its card reports status 1 and answers DeviceBusy to releases
        and property writes; polling the status lets the next write go out as soon as
        it ends instead of after a growing back-off.
        """
        clock = session.clock
        deadline = clock.now() + session.timeouts.busy
        while self.status == STATUS_BUSY:
            if clock.now() > deadline:
                raise DeviceBusy(
                    f"camera {session.device} stayed busy for {session.timeouts.busy:g} s "
                    "(writing to its card?); wait for it to finish and retry"
                )
            clock.sleep(self.busy_poll)
            self.get_event(session)

    # ------------------------------------------------------------------ session
    def prepare(self, session: Session) -> None:
        """SetRemoteMode 1, SetEventMode 1, read the event backlog, destination both."""
        session.busy_backoff_max = 0.05
        session.transact(SET_REMOTE_MODE, (1,))
        session.transact(SET_EVENT_MODE, (1,))
        self.drain(session)
        reported = {k: spec for k, spec in EOS_PROPERTIES.items() if spec.code in self.cache}
        if reported:  # offer what the body reported (a body that said nothing keeps all)
            self.properties = reported
        dest = self.cache.get(CAPTURE_DESTINATION)
        if dest is not None and int(dest.value) != DEST_BOTH:
            wanted = DEST_BOTH if (not dest.allowed or DEST_BOTH in dest.allowed) else None
            if wanted is None and DEST_CARD in dest.allowed:
                wanted = DEST_CARD
            if wanted is not None:
                self._write(session, CAPTURE_DESTINATION, wanted)
                self._await_echo(session, CAPTURE_DESTINATION)
        if self._to_pc() is True and self.supports(PC_HDD_CAPACITY):
            # library.c: tell the body the host has room before capturing to the PC
            session.transact(PC_HDD_CAPACITY, (0x0FFFFFFF, 0x1000, 1))
            self.drain(session)

    # ------------------------------------------------------------------ properties
    def read_desc(self, session: Session, spec: PropertySpec) -> DevicePropDesc:
        """The property as the body last reported it in GetEvent."""
        prop = self.cache.get(spec.code)
        if prop is None:
            self.drain(session)
            prop = self.cache.get(spec.code)
        if prop is None:
            from drivers.ptp.session import PTPPropertyNotSupported

            raise PTPPropertyNotSupported(
                f"camera {session.device} has not reported {spec.label.lower()} "
                f"(0x{spec.code:04X}) in its events; turn the mode dial to M and retry",
                code=0x200A,
                operation=GET_EVENT,
            )
        kind = PROPERTY_KINDS.get(spec.code, "u32")
        dtype = _DATATYPES[kind]
        form = EnumForm(tuple(prop.allowed)) if prop.allowed else None
        get_set = 0 if spec.code in READ_ONLY else 1
        return DevicePropDesc(spec.code, dtype, get_set, prop.value, prop.value, form)

    def _write(self, session: Session, code: int, raw: Any) -> None:
        kind = PROPERTY_KINDS.get(code, "u32")
        if kind == "image":
            body = pack_image_format(int(raw))
        elif kind == "str":
            body = str(raw).encode("ascii", errors="replace") + b"\0"
        else:
            width = {"u8": 1, "u16": 2}.get(kind, 4)
            body = int(raw).to_bytes(width, "little", signed=kind == "i32").ljust(4, b"\0")
        payload = struct.pack("<II", 8 + len(body), code) + body
        self.wait_ready(session)
        self._echoed.discard(code)
        session.transact(SET_DEVICE_PROP_VALUE_EX, data=payload)

    def write_value(
        self, session: Session, spec: PropertySpec, desc: DevicePropDesc, raw: Any
    ) -> None:
        """SetDevicePropValueEx 0x9110: u32 size, u32 property, value (ptp.c layout)."""
        self._write(session, spec.code, raw)

    def _await_echo(self, session: Session, code: int) -> None:
        clock = session.clock
        deadline = clock.now() + self.echo_timeout
        while code not in self._echoed and clock.now() < deadline:
            if not self.get_event(session):
                clock.sleep(self.busy_poll)

    def read_value(self, session: Session, spec: PropertySpec, desc: DevicePropDesc) -> Any:
        """The value the body echoes in GetEvent after a write (the cache if it does not)."""
        self._await_echo(session, spec.code)
        return self.cache[spec.code].value

    def long_exposure(
        self, session: Session, spec: PropertySpec, desc: DevicePropDesc, requested: Any
    ) -> Any:
        """Plan a bulb exposure for a time longer than 30 s; None to set Tv normally."""
        from drivers.ptp.camera import SetResult

        if not isinstance(requested, Fraction) or requested <= LONGEST_TIMED:
            self._bulb = None
            return None
        bulb = next((c for c in TV_BULB if c in (desc.allowed or ())), None)
        if bulb is None or not (self.supports(BULB_START) and self.supports(BULB_END)):
            self._bulb = None
            return None
        if int(desc.current_value) != bulb:
            self.write_value(session, spec, desc, bulb)
            self.read_value(session, spec, desc)
        self._bulb = requested
        return SetResult(spec.name, requested, requested, bulb, 0.0)

    # ------------------------------------------------------------------ capture
    def files_per_shot(self) -> int | None:
        """2 for RAW + JPEG, else 1 (from the ImageFormat property)."""
        fmt = self.cache.get(IMAGE_FORMAT)
        if fmt is None:
            return None
        return 2 if int(fmt.value) & 0xFF else 1

    def trigger(self, session: Session, object_format: int = 0) -> None:
        """Release: RemoteReleaseOn/Off (half, full) or RemoteRelease; bulb when planned."""
        self.wait_ready(session)
        self.drain(session)
        self._pending.clear()
        if self._bulb is not None:
            self._release_bulb(session, self._bulb)
        elif self.supports(REMOTE_RELEASE_ON):
            session.transact(REMOTE_RELEASE_ON, (1, 0), idempotent=False)
            session.transact(REMOTE_RELEASE_ON, (2, 0), idempotent=False)
            session.transact(REMOTE_RELEASE_OFF, (2,), idempotent=False)
            session.transact(REMOTE_RELEASE_OFF, (1,), idempotent=False)
        else:
            response = session.transact(REMOTE_RELEASE, idempotent=False)
            result = response.params[0] if response.params else 0
            if result:
                why = {1: "no focus (set the lens to MF)", 3: "mirror up", 7: "card full",
                       8: "card read-only"}.get(result, f"code {result}")  # fmt: skip
                raise DeviceError(f"camera {session.device} did not release: {why}")

    def _release_bulb(self, session: Session, seconds: Fraction) -> None:
        session.transact(BULB_START, idempotent=False)
        try:
            session.clock.sleep(float(seconds))
        finally:
            session.transact(BULB_END, idempotent=False)

    def poll_events(self, session: Session, pushed: list[Event]) -> list[Event]:
        """GetEvent; shots become ObjectAdded events (PC transfers when the PC is a target).

        An ObjectAdded pushed on the standard channel is ignored (the shot is taken
        from its GetEvent record, which says whether it is on the card or held for the
        PC); other pushed events (StoreFull) pass through.
        """
        self.get_event(session)
        out, self._pending = self._pending, []
        return [e for e in pushed if e.code != EventCode.OBJECT_ADDED] + out

    def object_info(self, session: Session, handle: int) -> ObjectInfo:
        """ObjectInfo built from the shot's event record (GetObjectInfo for others)."""
        rec = self.objects.get(handle)
        if rec is None:
            return session.get_object_info(handle)
        return ObjectInfo(
            storage_id=rec.storage_id,
            object_format=rec.object_format,
            object_compressed_size=min(rec.size, 0xFFFFFFFF),
            parent_object=rec.parent,
            filename=rec.filename,
        )

    def download(self, session: Session, handle: int, sink: DataSink, size: int) -> None:
        """GetPartialObject in 1 MiB blocks for a PC transfer, GetObject for the card."""
        rec = self.objects.get(handle)
        if rec is None or not rec.transfer:
            session.get_object(handle, sink, size=size)
            return
        sink.start(rec.size)
        # each block is read whole (a block retried after a link recovery is read again,
        # not appended twice) and handed to a writer thread, so hashing and writing the
        # block overlap with reading the next one
        blocks: queue.Queue[bytes | None] = queue.Queue(maxsize=2)
        failed: list[BaseException] = []

        def writer() -> None:
            while (block := blocks.get()) is not None:
                if not failed:
                    try:
                        sink.write(memoryview(block))
                    except BaseException as exc:  # re-raised in the reading thread
                        failed.append(exc)

        thread = threading.Thread(target=writer, name="eos-block-writer", daemon=True)
        thread.start()
        try:
            offset = 0
            while offset < rec.size and not failed:
                n = min(BLOCK, rec.size - offset)
                chunk = session.get_partial_object(handle, offset, n)
                if not chunk:
                    raise PTPProtocolError(
                        f"camera {session.device}: GetPartialObject returned nothing at "
                        f"offset {offset} of {rec.size}",
                        field="GetPartialObject.data",
                    )
                blocks.put(chunk)
                offset += len(chunk)
        finally:
            blocks.put(None)
            thread.join()
        if failed:
            raise failed[0]

    def finish_download(self, session: Session, handle: int) -> None:
        """TransferComplete 0x9117 for a shot the body held for the PC."""
        rec = self.objects.get(handle)
        if rec is not None and rec.transfer:
            session.transact(TRANSFER_COMPLETE, (handle,))
            self._released[handle] = self.objects.pop(handle)

    def delete(self, session: Session, handle: int) -> None:
        """Delete a shot from the card; for a shot read from RAM, its card copy if any.

        A PC transfer is gone from the body once TransferComplete is sent; with the
        destination "both" the same shot was also written to the card and announced by
        ObjectAddedEx under the same name, and that copy is deleted.
        """
        rec = self.objects.get(handle) or self._released.get(handle)
        if rec is None or not rec.transfer:
            session.delete_object(handle)
            self.objects.pop(handle, None)
            return
        twin = next(
            (
                h
                for h, r in self.objects.items()
                if not r.transfer and r.filename == rec.filename and r.size == rec.size
            ),
            None,
        )
        self._released.pop(handle, None)
        if twin is not None:
            session.delete_object(twin)
            self.objects.pop(twin, None)

    def raw_format(self, info: DeviceInfo) -> int:
        """CR3 0xB108 when the body lists it, else CR2 0xB103."""
        listed = {int(f) for f in (*info.capture_formats, *info.image_formats)}
        for fmt in _CANON_RAW:
            if fmt in listed:
                return fmt
        return CR2

    def capabilities(self) -> dict[str, Any]:
        """Exposure by Tv/Av/ISO, release by RemoteReleaseOn, CR2/CR3, EVF live view."""
        return {
            "exposure": sorted(self.properties),
            "capture": True,
            "raw": "CR3 (0xB108)" if self.raw_format(self.info) == CR3 else "CR2 (0xB103)",
            "liveview": self.supports(GET_VIEWFINDER_DATA),
            "bulb": self.supports(BULB_START) and self.supports(BULB_END),
        }

    # ------------------------------------------------------------------ live view
    def liveview_start(self, session: Session) -> None:
        """EVF output to the PC (0xD1B0 |= 2, EVF mode 0xD1B1 = 1), as library.c does."""
        if not self.supports(GET_VIEWFINDER_DATA):
            raise LiveViewUnsupported(
                f"camera {session.device} does not offer GetViewFinderData (0x9153)"
            )
        self.drain(session)
        mode = self.cache.get(EVF_MODE)
        if mode is not None and int(mode.value) != 1:
            self._write(session, EVF_MODE, 1)
        out = self.cache.get(EVF_OUTPUT_DEVICE)
        if out is not None and not int(out.value) & EVF_PC:
            self._evf_before = int(out.value)
            self._write(session, EVF_OUTPUT_DEVICE, int(out.value) | EVF_PC)
        self.drain(session)

    def liveview_frame(self, session: Session) -> bytes:
        """GetViewFinderData 0x9153: the JPEG blob (type 1, 9 or 11) of its records."""
        from drivers.ptp.session import PTPBusy

        clock = session.clock
        deadline = clock.now() + 3.0
        while True:
            sink = BytesSink()
            response = session.transact(
                GET_VIEWFINDER_DATA, (VIEWFINDER_PARAM,), sink=sink, check=False
            )
            if response.code == 0x2001:
                return viewfinder_jpeg(sink.data)
            if response.code not in (RC_NOT_READY, 0x2019) or clock.now() > deadline:
                if response.code == 0x2019:
                    raise PTPBusy(
                        f"camera {session.device}: live view stayed busy",
                        code=0x2019,
                        operation=GET_VIEWFINDER_DATA,
                    )
                raise session.error(response, GET_VIEWFINDER_DATA)
            clock.sleep(0.02)
            self.get_event(session)

    def liveview_stop(self, session: Session) -> None:
        """EVF output back to what it was."""
        if self._evf_before is not None:
            before, self._evf_before = self._evf_before, None
            self._write(session, EVF_OUTPUT_DEVICE, before)


def viewfinder_jpeg(data: bytes | memoryview) -> bytes:
    """The JPEG of GetViewFinderData's records (u32 length, u32 type, payload).

    library.c ``camera_capture_preview``: types 1 and 11 are JPEG (9 in movie mode);
    other records are skipped by their length.
    """
    r = Reader(data, what="EOS viewfinder data")
    while r.remaining() >= 8:
        start = r.offset
        length = r.u32("record.length")
        kind = r.u32("record.type")
        if length < 8 or length > r.remaining() + 8:
            raise PTPProtocolError(
                f"EOS viewfinder record at {start} claims {length} bytes",
                field="viewfinder.length",
            )
        payload = bytes(r.take(length - 8, "record.payload"))
        if kind in (1, 9, 11):
            return payload
    raise PTPProtocolError("EOS viewfinder data holds no JPEG record", field="viewfinder.type")


__all__ = [
    "CR2",
    "CR3",
    "DESTINATIONS",
    "DEST_BOTH",
    "EOS_PROPERTIES",
    "NAMES",
    "AvailList",
    "CameraStatus",
    "CanonEosVendor",
    "ObjectRecord",
    "ObjectRemoved",
    "OtherRecord",
    "PropValue",
    "decode_av",
    "decode_ev",
    "decode_iso",
    "decode_tv",
    "make",
    "matches",
    "pack_image_format",
    "parse_event_stream",
    "unpack_image_format",
    "viewfinder_jpeg",
]
