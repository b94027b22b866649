"""A simulated Canon EOS body: remote mode, the GetEvent record stream, Canon codes.

It follows the public record of EOS bodies in libgphoto2 ``camlibs/ptp2`` and nothing
of hdrig's driver (it packs its own records):

- DeviceInfo as Canon bodies report it in MTP mode: VendorExtensionID 6 (Microsoft)
  with Manufacturer "Canon Inc." (``library.c`` ``fixup_cached_deviceinfo`` maps it to
  Canon), no InitiateCapture, the EOS operations of ``ptp.h`` and, as standard
  properties, only BatteryLevel 0x5001 and the MTP 0xD402/0xD406/0xD407 of the
  ``cameras/canon-eos5dmark4.txt`` summary;
- SetRemoteMode 0x9114 and SetEventMode 0x9115; after SetEventMode 1 the next GetEvent
  0x9116 returns every property (PropValueChanged 0xC189, then AvailListChanged
  0xC18A with the allowed values) and CameraStatusChanged 0xC18B; later calls return
  what changed, and a call with nothing to report returns only the terminator
  record (size 8, type 0) - ``ptp.c`` ``ptp_check_eos_events`` calls it until then;
- record layouts of ``ptp-pack.c`` ``ptp_unpack_CANON_changes``: values in a 4-byte
  slot (u8 / u16 / u32 by property), ImageFormat as its structure
  (``ptp_unpack_EOS_ImageFormat``), ObjectAddedEx 0xC181 with the handle at 8, storage
  at 0x0C, format at 0x10, size at 0x1C, parent at 0x20 and the name at 0x28, and
  RequestObjectTransfer 0xC186 with the handle at 8, format at 0x0C, size at 0x14 and
  the name at 0x1C;
- SetDevicePropValueEx 0x9110 takes ``u32 size, u32 property, value`` (``ptp.c``
  ``ptp_canon_eos_setdevicepropvalue``: 12 bytes for numbers, the ImageFormat
  structure after 8 bytes) and the new value is echoed in the next GetEvent;
- the value tables of ``config.c`` (``canon_shutterspeed``, ``canon_aperture``,
  ``canon_isospeed``, ``canon_eos_image_format``);
- the capture destination 0xD11C: 1 the card, 4 the PC
  (``PTP_CANON_EOS_CAPTUREDEST_HD``), and 5 both (this simulator's reading of the value
  as a bit mask; libgphoto2 names only 4 and takes any other offered value as the card).
  A shot for the card is announced by ObjectAddedEx; a shot for the PC stays in camera
  RAM, is announced by RequestObjectTransfer, read with GetPartialObject and released
  with TransferComplete 0x9117;
- release by RemoteReleaseOn 0x9128 (1 half, 2 full; 3 half and full) and
  RemoteReleaseOff 0x9129, or RemoteRelease 0x910F (response parameter 0 = released);
  in bulb (Tv 0x0C) the shutter stays open from BulbStart 0x9125 to BulbEnd 0x9126;
- while a shot is exposed and written, and for ``faults.busy_after_shot_s`` afterwards,
  the body reports CameraStatusChanged 1 and answers DeviceBusy to releases and
  property writes; status 0 follows when it is free (``library.c`` refuses to release
  while ``eos_camerastatus == 1``);
- live view: GetViewFinderData 0x9153 answers 0xA102 (not ready) until the EVF output
  device 0xD1B0 includes the PC (2), then a record ``u32 length, u32 type 1, JPEG``
  (``library.c`` ``camera_capture_preview``);
- EOS GetStorageIDs 0x9101 and GetStorageInfo 0x9102, which libgphoto2's EOS capture
  preparation calls unconditionally (``config.c`` ``camera_prepare_canon_eos_capture``).
"""

from __future__ import annotations

import dataclasses
import struct
from fractions import Fraction
from typing import Any

from drivers.ptp import codec
from drivers.ptp.codec import DeviceInfo, EnumForm
from drivers.ptp.constants import DataType, ObjectFormat, PropertyCode
from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.constants import ResponseCode as Resp
from simulators.frames import ExposureSettings, SimFile
from simulators.ptp.responder import Reply, SimulatedCamera, _Prop
from simulators.ptp.storage import STORAGE_ID

# ptp.h PTP_OC_CANON_EOS_*
EOS_GET_STORAGE_IDS = 0x9101
EOS_GET_STORAGE_INFO = 0x9102
REMOTE_RELEASE = 0x910F
SET_PROP_EX = 0x9110
SET_REMOTE_MODE = 0x9114
SET_EVENT_MODE = 0x9115
GET_EVENT = 0x9116
TRANSFER_COMPLETE = 0x9117
PC_HDD_CAPACITY = 0x911A
SET_UI_LOCK = 0x911B
RESET_UI_LOCK = 0x911C
KEEP_DEVICE_ON = 0x911D
BULB_START = 0x9125
BULB_END = 0x9126
RELEASE_ON = 0x9128
RELEASE_OFF = 0x9129
INITIATE_VIEWFINDER = 0x9151
TERMINATE_VIEWFINDER = 0x9152
GET_VIEWFINDER_DATA = 0x9153

# ptp.h PTP_EC_CANON_EOS_*
OBJECT_ADDED_EX = 0xC181
REQUEST_OBJECT_TRANSFER = 0xC186
PROP_VALUE_CHANGED = 0xC189
AVAIL_LIST_CHANGED = 0xC18A
CAMERA_STATUS_CHANGED = 0xC18B

# ptp.h PTP_DPC_CANON_EOS_*
AV, TV, ISO, EXP_COMP = 0xD101, 0xD102, 0xD103, 0xD104
AE_MODE, FOCUS_MODE = 0xD105, 0xD108
BATTERY_POWER = 0xD111
MODEL_ID = 0xD116
AVAILABLE_SHOTS = 0xD11B
CAPTURE_DEST = 0xD11C
IMAGE_FORMAT = 0xD120
EVF_OUTPUT = 0xD1B0
EVF_MODE = 0xD1B1

CR2 = 0xB103  # PTP_OFC_CANON_CRW3
#: 0xA102 PTP_RC_CANON_NOT_READY
NOT_READY = 0xA102
DEST_CARD, DEST_PC, DEST_BOTH = 1, 4, 5

# config.c tables, the 1/3-stop codes the simulated body offers
#: Tv codes 30 s ... 1/8000 s in thirds (codes step 8 per stop, thirds at +3 and +5)
TV_CODES: tuple[int, ...] = tuple(c for c in range(0x10, 0xA1) if c % 8 in (0, 3, 5))
TV_MARKED: dict[int, str] = {
    0x10: "30", 0x13: "25", 0x15: "20", 0x18: "15", 0x1B: "13", 0x1D: "10", 0x20: "8",
    0x23: "6", 0x25: "5", 0x28: "4", 0x2B: "3.2", 0x2D: "2.5", 0x30: "2", 0x33: "1.6",
    0x35: "1.3", 0x38: "1", 0x3B: "0.8", 0x3D: "0.6", 0x40: "0.5", 0x43: "0.4",
    0x45: "0.3", 0x48: "1/4", 0x4B: "1/5", 0x4D: "1/6", 0x50: "1/8", 0x53: "1/10",
    0x55: "1/13", 0x58: "1/15", 0x5B: "1/20", 0x5D: "1/25", 0x60: "1/30", 0x63: "1/40",
    0x65: "1/50", 0x68: "1/60", 0x6B: "1/80", 0x6D: "1/100", 0x70: "1/125",
    0x73: "1/160", 0x75: "1/200", 0x78: "1/250", 0x7B: "1/320", 0x7D: "1/400",
    0x80: "1/500", 0x83: "1/640", 0x85: "1/800", 0x88: "1/1000", 0x8B: "1/1250",
    0x8D: "1/1600", 0x90: "1/2000", 0x93: "1/2500", 0x95: "1/3200", 0x98: "1/4000",
    0x9B: "1/5000", 0x9D: "1/6400", 0xA0: "1/8000",
}  # fmt: skip
TV_BULB = 0x0C
AV_MARKED: dict[int, float] = {
    0x15: 1.8, 0x18: 2.0, 0x1B: 2.2, 0x1D: 2.5, 0x20: 2.8, 0x23: 3.2, 0x25: 3.5,
    0x28: 4.0, 0x2B: 4.5, 0x2D: 5.0, 0x30: 5.6, 0x33: 6.3, 0x35: 7.1, 0x38: 8.0,
    0x3B: 9.0, 0x3D: 10.0, 0x40: 11.0, 0x43: 13.0, 0x45: 14.0, 0x48: 16.0, 0x4B: 18.0,
    0x4D: 20.0, 0x50: 22.0,
}  # fmt: skip
ISO_MARKED: dict[int, int] = {
    0x48: 100, 0x4B: 125, 0x4D: 160, 0x50: 200, 0x53: 250, 0x55: 320, 0x58: 400,
    0x5B: 500, 0x5D: 640, 0x60: 800, 0x63: 1000, 0x65: 1250, 0x68: 1600, 0x6B: 2000,
    0x6D: 2500, 0x70: 3200, 0x73: 4000, 0x75: 5000, 0x78: 6400, 0x7B: 8000,
    0x7D: 10000, 0x80: 12800, 0x83: 16000, 0x85: 20000, 0x88: 25600,
}  # fmt: skip
#: config.c canon_expcompensation2: -3 ... +3 EV in thirds, as signed eighths of a stop
#: (a third is 3/8, two thirds 5/8: 0x03 = +1/3, 0x08 = +1, 0xF8 = -1, 0xFD = -1/3)
EXP_COMP_CODES: tuple[int, ...] = tuple(
    (sign * (8 * (k // 3) + (0, 3, 5)[k % 3])) & 0xFF
    for sign, k in [(-1, k) for k in range(9, 0, -1)] + [(1, k) for k in range(10)]
)
#: ImageFormat condensed values: Large Fine JPEG, RAW, RAW + Large Fine JPEG
JPEG_FINE, RAW, RAW_JPEG = 0x0300, 0x0C00, 0x0C03
IMAGE_FILES = {JPEG_FINE: ("jpeg",), RAW: ("dng",), RAW_JPEG: ("dng", "jpeg")}

#: value kind of each EOS property in a PropValueChanged record (ptp-pack.c)
KINDS = {
    AV: "u16", TV: "u16", ISO: "u16", EXP_COMP: "u8", AE_MODE: "u16", FOCUS_MODE: "u16",
    BATTERY_POWER: "u16", MODEL_ID: "u32", AVAILABLE_SHOTS: "u32", CAPTURE_DEST: "u32",
    IMAGE_FORMAT: "image", EVF_OUTPUT: "u16", EVF_MODE: "u16",
}  # fmt: skip
READ_ONLY = frozenset({FOCUS_MODE, BATTERY_POWER, MODEL_ID, AVAILABLE_SHOTS})


def seconds_of_tv(code: int) -> Fraction:
    """Marked exposure time of a Tv code of this body."""
    return Fraction(TV_MARKED[code])


def tv_of_seconds(seconds: float) -> int:
    """The Tv code marked ``seconds`` (nearest)."""
    return min(TV_MARKED, key=lambda c: abs(float(Fraction(TV_MARKED[c])) - seconds))


# --------------------------------------------------------------------------- packing


def pack_image_format(value: int) -> bytes:
    """ImageFormat structure of a condensed value (ptp-pack.c ptp_pack_EOS_ImageFormat)."""
    entries = [(value >> 8) & 0xFF] + ([value & 0xFF] if value & 0xFF else [])
    out = [struct.pack("<I", len(entries))]
    for e in entries:
        size, comp = e >> 4, e & 0xF
        out.append(struct.pack("<IIII", 0x10, 6 if comp & 8 else 1, size, comp & 0x7))
    return b"".join(out)


def unpack_image_format(data: bytes) -> int | None:
    """Condensed value of an ImageFormat structure, or None if it is not one."""
    if len(data) < 4:
        return None
    n = struct.unpack_from("<I", data)[0]
    if n not in (1, 2) or len(data) < 4 + 16 * n:
        return None
    nib = []
    for k in range(n):
        size, kind, img, comp = struct.unpack_from("<IIII", data, 4 + 16 * k)
        if size != 0x10:
            return None
        nib.append(((img & 0xF) << 4) | ((comp | (8 if kind == 6 else 0)) & 0xF))
    return nib[0] << 8 | (nib[1] if n == 2 else 0)


def _record(rtype: int, body: bytes) -> bytes:
    return struct.pack("<II", 8 + len(body), rtype) + body


def _value_bytes(code: int, value: Any) -> bytes:
    kind = KINDS.get(code, "u32")
    if kind == "image":
        return pack_image_format(int(value))
    width = {"u8": 1, "u16": 2}.get(kind, 4)
    return int(value).to_bytes(width, "little").ljust(4, b"\0")


def prop_record(code: int, value: Any) -> bytes:
    """PropValueChanged 0xC189: u32 property, value."""
    return _record(PROP_VALUE_CHANGED, struct.pack("<I", code) + _value_bytes(code, value))


def avail_record(code: int, values: tuple[Any, ...]) -> bytes:
    """AvailListChanged 0xC18A: u32 property, u32 type 3, u32 count, values."""
    if KINDS.get(code) == "image":
        body = b"".join(pack_image_format(int(v)) for v in values)
    else:
        body = b"".join(struct.pack("<I", int(v)) for v in values)
    return _record(AVAIL_LIST_CHANGED, struct.pack("<III", code, 3, len(values)) + body)


def status_record(status: int) -> bytes:
    """CameraStatusChanged 0xC18B: u32 status (1 busy)."""
    return _record(CAMERA_STATUS_CHANGED, struct.pack("<I", status))


def object_added_record(
    handle: int, storage: int, fmt: int, size: int, *, parent: int, name: str
) -> bytes:
    """ObjectAddedEx 0xC181.

    Handle @8, storage @0x0C, format @0x10, size @0x1C, parent @0x20, name @0x28.
    """
    body = bytearray(0x28 - 8)
    struct.pack_into("<III", body, 0, handle, storage, fmt)
    struct.pack_into("<I", body, 0x1C - 8, size)
    struct.pack_into("<I", body, 0x20 - 8, parent)
    body += name.encode("ascii") + b"\0"
    return _record(OBJECT_ADDED_EX, bytes(body))


def transfer_record(handle: int, fmt: int, size: int, name: str) -> bytes:
    """RequestObjectTransfer 0xC186 (handle @8, format @0x0C, size @0x14, name @0x1C)."""
    body = bytearray(0x1C - 8)
    struct.pack_into("<II", body, 0, handle, fmt)
    struct.pack_into("<I", body, 0x14 - 8, size)
    body += name.encode("ascii") + b"\0"
    return _record(REQUEST_OBJECT_TRANSFER, bytes(body))


TERMINATOR = struct.pack("<II", 8, 0)
_STATUS_TYPE = struct.pack("<I", CAMERA_STATUS_CHANGED)
#: DeviceInfo ImageFormats of the body (cameras/canon-eos5dmark4.txt summary)
IMAGE_FORMATS_LISTED = (
    ObjectFormat.ASSOCIATION, ObjectFormat.SCRIPT, ObjectFormat.DPOF, ObjectFormat.AVI,
    ObjectFormat.WAV, ObjectFormat.EXIF_JPEG, 0xB101, CR2, 0xBF02,
    ObjectFormat.UNDEFINED_IMAGE, 0xB104, 0xB105,
)  # fmt: skip


@dataclasses.dataclass
class EosProp:
    """One EOS property of the simulated body."""

    value: Any
    allowed: tuple[Any, ...] = ()


class SimulatedCanonEOS(SimulatedCamera):
    """A Canon EOS body (see the module docstring for every fact it follows).

    Accepts every :class:`SimulatedCamera` argument; ``model`` defaults to an EOS name
    (libgphoto2 treats models starting "Canon EOS M" differently, so this is not one).
    """

    personality = "canon-eos"
    data_out_operations = frozenset({*SimulatedCamera.data_out_operations, SET_PROP_EX})
    busy_operations = frozenset({RELEASE_ON, REMOTE_RELEASE, SET_PROP_EX, BULB_START})
    #: first handle of objects held in RAM for the PC
    RAM_HANDLE_BASE = 0x92740000

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("vendor", "Canon Inc.")
        kwargs.setdefault("model", "Canon EOS 5D Mark IV")
        kwargs.setdefault("serial", "SIMEOS00001")
        super().__init__(*args, **kwargs)
        self.remote_mode = 0
        self.event_mode = 0
        self.status = 0
        self._reported_status = 0
        self._records: list[bytes] = []
        self._ram_next = self.RAM_HANDLE_BASE
        self._bulb_started: float | None = None
        self._half_pressed = False
        dng = "dng" in getattr(self.frame_source, "formats", ("jpeg", "dng"))
        formats = (JPEG_FINE, RAW, RAW_JPEG) if dng else (JPEG_FINE,)
        self.eos: dict[int, EosProp] = {
            AV: EosProp(0x38, tuple(AV_MARKED)),
            TV: EosProp(0x70, (TV_BULB, *TV_CODES)),
            ISO: EosProp(0x48, tuple(ISO_MARKED)),
            EXP_COMP: EosProp(0x00, EXP_COMP_CODES),
            AE_MODE: EosProp(3),  # Manual (config.c canon_eos_autoexposuremode)
            FOCUS_MODE: EosProp(3),  # Manual focus (config.c eos_focusmodes)
            BATTERY_POWER: EosProp(2),  # 100% (config.c _get_Canon_EOS_BatteryLevel)
            MODEL_ID: EosProp(0x80000349),
            AVAILABLE_SHOTS: EosProp(999),
            CAPTURE_DEST: EosProp(DEST_CARD, (DEST_CARD, DEST_PC, DEST_BOTH)),
            IMAGE_FORMAT: EosProp(JPEG_FINE, formats),
            EVF_OUTPUT: EosProp(1, (0, 1, 2, 3)),  # TFT
            EVF_MODE: EosProp(0, (0, 1)),
        }

    # ------------------------------------------------------------------ device info
    def _make_props(self) -> dict[int, _Prop]:
        u8, u32, s = DataType.UINT8, DataType.UINT32, DataType.STR
        props = [
            _Prop(PropertyCode.BATTERY_LEVEL, u8, 0, 100, 100, EnumForm((100, 0, 75, 0, 50))),
            _Prop(0xD402, s, 0, self.model, self.model, None),
            _Prop(0xD406, s, 1, "", "Unknown Initiator", None),
            _Prop(0xD407, u32, 0, 1, 1, None),
        ]
        return {p.code: p for p in props}

    def device_info(self) -> DeviceInfo:
        """DeviceInfo in MTP mode: VendorExtensionID 6 with Manufacturer Canon Inc."""
        ops = (
            Op.GET_DEVICE_INFO, Op.OPEN_SESSION, Op.CLOSE_SESSION, Op.GET_STORAGE_IDS,
            Op.GET_STORAGE_INFO, Op.GET_NUM_OBJECTS, Op.GET_OBJECT_HANDLES,
            Op.GET_OBJECT_INFO, Op.GET_OBJECT, Op.GET_THUMB, Op.DELETE_OBJECT,
            Op.GET_DEVICE_PROP_DESC, Op.GET_DEVICE_PROP_VALUE, Op.SET_DEVICE_PROP_VALUE,
            Op.GET_PARTIAL_OBJECT, EOS_GET_STORAGE_IDS, EOS_GET_STORAGE_INFO,
            REMOTE_RELEASE, SET_PROP_EX, SET_REMOTE_MODE, SET_EVENT_MODE, GET_EVENT,
            TRANSFER_COMPLETE, PC_HDD_CAPACITY, SET_UI_LOCK, RESET_UI_LOCK, KEEP_DEVICE_ON,
            BULB_START, BULB_END, RELEASE_ON, RELEASE_OFF, INITIATE_VIEWFINDER,
            TERMINATE_VIEWFINDER, GET_VIEWFINDER_DATA,
        )  # fmt: skip
        return DeviceInfo(
            standard_version=100,
            vendor_extension_id=6,
            vendor_extension_version=100,
            vendor_extension_desc="microsoft.com: 1.0",
            functional_mode=0,
            operations_supported=tuple(int(o) for o in ops),
            events_supported=(0x4002, 0x4004, 0x4005, 0x4006, 0x400C, 0xC181, 0xC189),
            device_properties_supported=tuple(int(c) for c in self._props),
            capture_formats=(ObjectFormat.EXIF_JPEG,),
            image_formats=IMAGE_FORMATS_LISTED,
            manufacturer=self.vendor,
            model=self.model,
            device_version="3-1.0.1",
            serial_number=self.serial,
        )

    def vendor_value(self, code: int) -> Any:
        """Current value of an EOS property (or a standard one), for tests."""
        with self._lock:
            if code in self.eos:
                return self.eos[code].value
        return super().vendor_value(code)

    @property
    def settings(self) -> ExposureSettings:
        """The exposure the next shot will use (marked values of the Canon codes)."""
        with self._lock:
            tv = int(self.eos[TV].value)
            t = float(seconds_of_tv(tv)) if tv in TV_MARKED else 0.0
            return ExposureSettings(
                exposure_time_s=t,
                f_number=AV_MARKED.get(int(self.eos[AV].value), 8.0),
                iso=ISO_MARKED.get(int(self.eos[ISO].value), 100),
            )

    def turn_dial(self, code: int, value: object) -> None:
        """Change an EOS property on the body (it is reported in the next GetEvent)."""
        with self._lock:
            prop = self.eos.get(code)
            if prop is None:
                return super().turn_dial(code, value)
            if prop.allowed and value not in prop.allowed:
                raise ValueError(f"{value!r} is not an allowed value of 0x{code:04X}")
            prop.value = value
            self._records.append(prop_record(code, value))
        return None

    # ------------------------------------------------------------------ events
    def _dump(self) -> None:
        for code, prop in self.eos.items():
            self._records.append(prop_record(code, prop.value))
        for code, prop in self.eos.items():
            if prop.allowed:
                self._records.append(avail_record(code, prop.allowed))
        self._records.append(status_record(self.status))
        self._reported_status = self.status

    def _queue(self, record: bytes) -> None:
        with self._lock:
            self._records.append(record)

    def _get_event(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        now_busy = self._capturing or self.busy
        status = 1 if now_busy else 0
        if status != self._reported_status:
            self._records.append(status_record(status))
            self._reported_status = status
        records, self._records = self._records, []
        if self.faults.silent_status:
            records = [r for r in records if r[4:8] != _STATUS_TYPE]
        return Reply(Resp.OK, data=b"".join(records) + TERMINATOR)

    # ------------------------------------------------------------------ handlers
    def _set_remote_mode(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        self.remote_mode = p[0]
        return Reply(Resp.OK)

    def _set_event_mode(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        self.event_mode = p[0]
        if p[0]:
            self._records.clear()
            self._dump()
        return Reply(Resp.OK)

    def _set_prop_ex(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if data is None or len(data) < 12:
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        size, code = struct.unpack_from("<II", data)
        if size != len(data):
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        prop = self.eos.get(code)
        if prop is None:
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        if code in READ_ONLY:
            return Reply(Resp.ACCESS_DENIED)
        kind = KINDS.get(code, "u32")
        if kind == "image":
            value = unpack_image_format(bytes(data[8:]))
            if value is None:
                return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        else:
            if size != 12:
                return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
            width = {"u8": 1, "u16": 2}.get(kind, 4)
            value = int.from_bytes(data[8 : 8 + width], "little")
        if prop.allowed and value not in prop.allowed:
            return Reply(Resp.INVALID_DEVICE_PROP_VALUE)
        prop.value = value
        self._records.append(prop_record(code, value))
        return Reply(Resp.OK)

    def _ok(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        return Reply(Resp.OK)

    def _pc_hdd_capacity(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        self._records.append(prop_record(AVAILABLE_SHOTS, self.eos[AVAILABLE_SHOTS].value))
        return Reply(Resp.OK)

    def _eos_storage_ids(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        return Reply(Resp.OK, data=codec.pack_value(DataType.AUINT32, [STORAGE_ID]))

    def _eos_storage_info(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        return Reply(Resp.OK, data=self.card.storage_info(self._typical_file_bytes()).pack())

    def _transfer_complete(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] not in self.ram:
            return Reply(Resp.INVALID_OBJECT_HANDLE)
        del self.ram[p[0]]
        return Reply(Resp.OK)

    def shot_formats(self) -> tuple[str, ...]:
        """File kinds the next shot writes, from the ImageFormat property 0xD120."""
        return IMAGE_FILES.get(int(self.eos[IMAGE_FORMAT].value), ("jpeg",))

    def _start(self, tid: int, settings: ExposureSettings, open_s: float | None = None) -> Reply:
        if self._capturing:
            return Reply(Resp.DEVICE_BUSY)
        formats = self.shot_formats()
        if self.card.free_bytes < self._typical_file_bytes() * len(formats):
            return Reply(Resp.STORE_FULL)
        self._records.append(status_record(1))
        self._reported_status = 1
        self.start_shot(tid, settings, formats, open_s)
        return Reply(Resp.OK)

    def _release_on(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        mode = p[0]
        if mode == 1:
            self._half_pressed = True
            return Reply(Resp.OK)
        if mode in (2, 3):
            if int(self.eos[TV].value) == TV_BULB:
                return Reply(Resp.GENERAL_ERROR)  # bulb needs BulbStart/BulbEnd
            return self._start(tid, self.settings)
        return Reply(Resp.INVALID_PARAMETER)

    def _release_off(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] in (1, 3):
            self._half_pressed = False
        return Reply(Resp.OK)

    def _remote_release(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if int(self.eos[TV].value) == TV_BULB:
            return Reply(Resp.OK, (3,))  # refuses to release (library.c result codes)
        reply = self._start(tid, self.settings)
        return Reply(reply.code, (0,)) if reply.code == Resp.OK else reply

    def _bulb_start(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if int(self.eos[TV].value) != TV_BULB or self._capturing:
            return Reply(Resp.GENERAL_ERROR if not self._capturing else Resp.DEVICE_BUSY)
        self._bulb_started = self.clock.now()
        self._records.append(status_record(1))
        self._reported_status = 1
        return Reply(Resp.OK)

    def _bulb_end(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if self._bulb_started is None:
            return Reply(Resp.GENERAL_ERROR)
        open_s = self.clock.now() - self._bulb_started
        self._bulb_started = None
        base = self.settings
        # the shutter was open from BulbStart to BulbEnd: nothing left to wait for
        return self._start(tid, ExposureSettings(open_s, base.f_number, base.iso), 0.0)

    def _viewfinder(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if not int(self.eos[EVF_OUTPUT].value) & 2:
            return Reply(NOT_READY)
        jpeg = self.liveview_jpeg()
        return Reply(Resp.OK, data=struct.pack("<II", 8 + len(jpeg), 1) + jpeg)

    # ------------------------------------------------------------------ shots
    def name_file(self, f: SimFile) -> SimFile:
        """RAW as Canon writes it: ``IMG_nnnn.CR2``, ObjectFormat CR2 0xB103."""
        if f.object_format == ObjectFormat.DNG:
            stem = f.filename.rsplit(".", 1)[0]
            return dataclasses.replace(f, filename=f"{stem}.CR2", object_format=CR2)
        return f

    def deliver(
        self, tid: int, files: list[SimFile], settings: ExposureSettings, index: int
    ) -> None:
        """To the card (ObjectAddedEx) and/or held for the PC (RequestObjectTransfer)."""
        stamp = self._now_string()
        dest = int(self.eos[CAPTURE_DEST].value)
        records = []
        for f in files:
            if dest & DEST_CARD:
                h = self._store(f, settings, index, stamp)
                obj = self.card.get(h)
                records.append(
                    object_added_record(
                        h,
                        STORAGE_ID,
                        f.object_format,
                        len(f.data),
                        parent=obj.parent,
                        name=f.filename,
                    )
                )
            if dest & DEST_PC:
                with self._lock:
                    h = self._ram_next
                    self._ram_next += 1
                self._store(f, settings, index, stamp, handle=h, record=not dest & DEST_CARD)
                records.append(transfer_record(h, f.object_format, len(f.data), f.filename))
        if self.faults.busy_after_shot_s:
            self.busy_for(self.faults.busy_after_shot_s)
        with self._lock:
            if not self.faults.no_object_added:
                self._records.extend(records)

    def after_shot(self, tid: int) -> None:
        """EOS bodies send no CaptureComplete; the status goes to 0 when free."""

    _HANDLERS = {  # noqa: RUF012 - a fixed dispatch table
        **SimulatedCamera._HANDLERS,
        SET_REMOTE_MODE: _set_remote_mode,
        SET_EVENT_MODE: _set_event_mode,
        GET_EVENT: _get_event,
        SET_PROP_EX: _set_prop_ex,
        PC_HDD_CAPACITY: _pc_hdd_capacity,
        SET_UI_LOCK: _ok,
        RESET_UI_LOCK: _ok,
        KEEP_DEVICE_ON: _ok,
        EOS_GET_STORAGE_IDS: _eos_storage_ids,
        EOS_GET_STORAGE_INFO: _eos_storage_info,
        TRANSFER_COMPLETE: _transfer_complete,
        RELEASE_ON: _release_on,
        RELEASE_OFF: _release_off,
        REMOTE_RELEASE: _remote_release,
        BULB_START: _bulb_start,
        BULB_END: _bulb_end,
        INITIATE_VIEWFINDER: _ok,
        TERMINATE_VIEWFINDER: _ok,
        GET_VIEWFINDER_DATA: _viewfinder,
    }


__all__ = [
    "AV",
    "CAPTURE_DEST",
    "CR2",
    "DEST_BOTH",
    "DEST_CARD",
    "DEST_PC",
    "IMAGE_FORMAT",
    "ISO",
    "TV",
    "TV_MARKED",
    "SimulatedCanonEOS",
    "avail_record",
    "object_added_record",
    "prop_record",
    "transfer_record",
    "tv_of_seconds",
]
