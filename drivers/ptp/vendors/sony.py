"""Sony Alpha bodies in PC-remote mode: SDIO connect, all-property data, shutter buttons.

Every fact here is from libgphoto2 ``camlibs/ptp2``: codes from ``ptp.h``
(``PTP_OC_SONY_*``, ``PTP_EC_Sony_*``, ``PTP_DPC_SONY_*``, ``PTP_OFC_SONY_RAW``), the
connect sequence of ``library.c`` ``fixup_cached_deviceinfo``, the capture sequence of
``library.c`` ``camera_sony_capture``, the live view of ``library.c``
``camera_capture_preview``, the data layouts of ``ptp.c``
(``ptp_sony_get_vendorpropcodes``, ``ptp_sony_getalldevicepropdesc``,
``ptp_sony_setdevicecontrolvaluea/b``) and ``ptp-pack.c`` (``ptp_unpack_Sony_DPD``), and
the value encodings of ``config.c`` (``_get_Sony_ShutterSpeed``, the Sony ISO and
CompressionSetting values, ``PUT_SONY_VALUE_`` and ``_put_Sony_ShutterSpeedMode2`` for
stepping).

Session set-up (:meth:`SonyVendor.prepare`): SDIO_Connect 0x9201 phases 1 and 2 (each
with a data phase that is discarded), GetSDIOGetExtDeviceInfo 0x9202 (u16 protocol
version, then u16 arrays of vendor codes: ``code & 0x7000`` is 0x1000 for operations,
0x4000 for events, 0x5000 for properties), phase 3, then PriorityMode 0xD25A = 1
(application) by SetControlDeviceA. The version asked for is 300 (0x12C); a body that
answers 200 (0xC8) is a pre-2020 body.

Properties are read all at once with GetAllDevicePropData 0x9209: an 8-byte header
(u32 count, u32 0), then Sony DevicePropDescs (:func:`parse_all_props`): u16 code,
u16 datatype, u8 get/set, u8 is-enabled (0 greyed out, 1 enabled, 2 display only),
default, current, u8 form flag and the form; newer bodies may follow an enumeration
with a second one (its count is below 0x200, unlike a property code), which then holds
the values that can be set. Exposure time is ShutterSpeed 0xD20D,
``numerator << 16 | denominator`` (0 is bulb); ISO is 0xD21E (low 24 bits, 0xFFFFFF
auto); f-number, exposure compensation and image format are the standard 0x5007,
0x5010 and 0x5004. A value is set with SetControlDeviceA 0x9205 (packed value);
protocol-200 bodies ignore that for the exposure settings, which move only by notches of
SetControlDeviceB 0x9207 (a signed u8 step), so the module steps them and reads back
after each step until the value is reached.

Capture: SetControlDeviceB AutoFocus 0xD2C1 = 2 (half press), Capture 0xD2C2 = 2
(full press); when FocusMode 0x500A is not manual, the press is held until FocusFound
0xD213 reads 2 or 3 (at most 1 s); then Capture = 1 and AutoFocus = 1. The shot is in
camera RAM when ObjectInMemory 0xD215 reads 0x8000 + n (n files); the oldest is object
0xFFFFC001, read with GetObjectInfo and GetObject, after which the next takes its place.
The module names the files of one shot ``0xFFFFC001 | k << 32`` (k = 0, 1) so that a
RAW + JPEG pair has two handles; reading the second before the first makes it hold the
first in memory, and a JPEG is kept after it is read so that it can be read again (a
metering look, then the download). RAW files are ARW, 0xB101.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
from fractions import Fraction
from typing import TYPE_CHECKING, Any

from drivers.ptp import codec
from drivers.ptp.codec import DeviceInfo, DevicePropDesc, EnumForm, ObjectInfo, RangeForm, Reader
from drivers.ptp.constants import DataType, EventCode, PropertyCode
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.transport import BytesSink, DiscardSink, Event
from drivers.ptp.vendors.generic import (
    AUTO,
    BULB,
    STANDARD_PROPERTIES,
    GenericVendor,
    PropertySpec,
    format_exposure_time,
    named_spec,
    parse_exposure_time,
    parse_iso,
)
from rig.errors import DeviceTimeout, LimitError, RigError

if TYPE_CHECKING:
    from drivers.ptp.session import Session
    from drivers.ptp.transport import DataSink

log = logging.getLogger("drivers.ptp.vendors.sony")

# libgphoto2 ptp.h PTP_OC_SONY_*
SDIO_CONNECT = 0x9201
GET_EXT_DEVICE_INFO = 0x9202
SET_CONTROL_A = 0x9205
SET_CONTROL_B = 0x9207
GET_ALL_PROP_DATA = 0x9209
NAMES: dict[int, str] = {
    SDIO_CONNECT: "Sony SDIO_Connect",
    GET_EXT_DEVICE_INFO: "Sony GetSDIOGetExtDeviceInfo",
    SET_CONTROL_A: "Sony SetControlDeviceA",
    SET_CONTROL_B: "Sony SetControlDeviceB",
    GET_ALL_PROP_DATA: "Sony GetAllDevicePropData",
}
# ptp.h PTP_EC_Sony_*
EC_OBJECT_ADDED = 0xC201
EC_PROPERTY_CHANGED = 0xC203
# ptp.h PTP_DPC_SONY_*
SHUTTER_SPEED = 0xD20D
FOCUS_FOUND = 0xD213
OBJECT_IN_MEMORY = 0xD215
ISO = 0xD21E
PRIORITY_MODE = 0xD25A
AUTO_FOCUS = 0xD2C1
CAPTURE = 0xD2C2
#: PTP_OFC_SONY_RAW (ARW)
ARW = 0xB101
SHOT_HANDLE, LIVE_HANDLE = 0xFFFFC001, 0xFFFFC002
#: protocol versions (GetSDIOGetExtDeviceInfo parameter / answer)
PROTOCOL_300, PROTOCOL_200 = 0x12C, 0xC8
ISO_AUTO = 0xFFFFFF
#: exposure settings a protocol-200 body moves only by notches (config.c)
STEPPED = frozenset({SHUTTER_SPEED, PropertyCode.F_NUMBER, ISO, 0x5010})
#: CompressionSetting values (library.c camera_sony_capture: 0x13 = RAW + JPEG)
COMPRESSION: dict[int, str] = {0x03: "JPEG Fine", 0x10: "RAW", 0x13: "RAW+JPEG"}
_COMPRESSION_ALIASES = {"jpeg": "JPEG Fine", "arw": "RAW", "raw+jpeg": "RAW+JPEG"}
#: JPEGs up to this size are kept after GetObject hands them over (a second read)
KEEP_JPEG = 64 << 20
#: seconds a Sony body may take to apply a write (it is asynchronous)
APPLY_TIMEOUT = 1.0


@dataclasses.dataclass(frozen=True)
class SonyDesc:
    """One property of GetAllDevicePropData: the desc and its is-enabled flag."""

    desc: DevicePropDesc
    enabled: int


def parse_ext_device_info(data: bytes | memoryview) -> tuple[int, tuple[int, ...]]:
    """GetSDIOGetExtDeviceInfo: (protocol version, every code of its u16 arrays)."""
    r = Reader(data, what="Sony ExtDeviceInfo")
    if r.remaining() == 0:
        return 0, ()
    version = r.u16("version")
    codes = list(r.array(DataType.UINT16, "codes"))
    if r.remaining() >= 4:
        codes += r.array(DataType.UINT16, "controls")
    return version, tuple(codes)


def _sony_dpd(r: Reader) -> SonyDesc:
    code = r.u16("code")
    dt = r.u16("datatype")
    get_set = r.u8("get_set")
    enabled = r.u8("is_enabled")
    default = r.value(dt, "default")
    current = r.value(dt, "current")
    flag = r.u8("form_flag")
    form: RangeForm | EnumForm | None = None
    if flag == 1:
        form = RangeForm(r.value(dt, "min"), r.value(dt, "max"), r.value(dt, "step"))
    elif flag == 2:
        n = r.u16("enum.count")
        form = EnumForm(tuple(r.value(dt, f"enum[{i}]") for i in range(n)))
        if r.remaining() >= 2 and struct.unpack_from("<H", r.buf, r.offset)[0] < 0x200:
            # ptp-pack.c: a second list (newer bodies) holds the values that can be set
            n = r.u16("enum2.count")
            form = EnumForm(tuple(r.value(dt, f"enum2[{i}]") for i in range(n)))
    elif flag != 0:
        raise PTPProtocolError(
            f"Sony DevicePropDesc 0x{code:04X}: form flag {flag} is not 0, 1 or 2",
            field="form_flag",
        )
    writable = 1 if (get_set and enabled == 1) else 0
    return SonyDesc(DevicePropDesc(code, dt, writable, default, current, form), enabled)


def parse_all_props(data: bytes | memoryview) -> dict[int, SonyDesc]:
    """GetAllDevicePropData 0x9209 -> {code: SonyDesc} (layout in the module doc)."""
    r = Reader(data, what="Sony GetAllDevicePropData")
    count = r.u32("count")
    r.u32("reserved")
    out: dict[int, SonyDesc] = {}
    while r.remaining() > 0:
        d = _sony_dpd(r)
        out[d.desc.code] = d
        if len(out) > max(count, 0) + 4096:
            raise PTPProtocolError(
                "Sony GetAllDevicePropData: more properties than the header says",
                field="count",
            )
    return out


# --------------------------------------------------------------------------- values


def decode_sony_time(value: int) -> Fraction | str:
    """ShutterSpeed 0xD20D -> exact seconds, or ``"bulb"`` for 0."""
    value = int(value)
    if value == 0:
        return BULB
    num, den = value >> 16, value & 0xFFFF
    if not num or not den:
        return f"0x{value:08X}"
    return Fraction(num, den)


def encode_sony_time(seconds: Any) -> int:
    """Seconds -> 0xD20D: ``1/n`` as (1, n), others in tenths (n, 10)."""
    t = Fraction(seconds)
    if t < 1 and (1 / t).denominator == 1:
        return (1 << 16) | int(1 / t)
    return (round(t * 10) << 16) | 10


def decode_sony_iso(value: int) -> int | str:
    """ISO 0xD21E: the low 24 bits; 0xFFFFFF is auto."""
    iso = int(value) & 0xFFFFFF
    return AUTO if iso == ISO_AUTO else iso


def _stops(a: Any, b: Any) -> float:
    return abs(math.log2(float(a) / float(b)))


SONY_EXPOSURE_TIME = PropertySpec(
    "exposure_time", SHUTTER_SPEED, "Exposure time", decode_sony_time, parse_exposure_time,
    format_exposure_time, _stops, encode_sony_time,
)  # fmt: skip
SONY_ISO = PropertySpec(
    "iso", ISO, "ISO", decode_sony_iso, parse_iso,
    lambda iso: f"ISO {iso}" if isinstance(iso, int) else str(iso), _stops,
    lambda iso: ISO_AUTO if iso == AUTO else int(iso),
)  # fmt: skip
IMAGE_FORMAT = named_spec(
    "image_format", PropertyCode.COMPRESSION_SETTING, "Image format", COMPRESSION,
    _COMPRESSION_ALIASES,
)  # fmt: skip


def live_view_jpeg(data: bytes | memoryview) -> bytes:
    """The JPEG of live-view object 0xFFFFC002: at the u32 offset it starts with."""
    buf = bytes(data)
    start = -1
    if len(buf) > 4:
        offset = struct.unpack_from("<I", buf)[0]
        if offset + 1 < len(buf) and buf[offset : offset + 2] == b"\xff\xd8":
            start = offset
    if start < 0:
        start = buf.find(b"\xff\xd8\xff")
    if start < 0:
        raise PTPProtocolError(
            f"Sony live view: no JPEG in {len(buf)} bytes", field="liveview.data"
        )
    end = buf.rfind(b"\xff\xd9")
    return buf[start : end + 2] if end > start else buf[start:]


def matches(info: DeviceInfo) -> bool:
    """A Sony body with SDIO_Connect and GetSDIOGetExtDeviceInfo (PC remote)."""
    ops = set(info.operations_supported)
    return {SDIO_CONNECT, GET_EXT_DEVICE_INFO} <= ops


def make(info: DeviceInfo) -> SonyVendor:
    """The Sony module for ``info``."""
    return SonyVendor(info)


class SonyVendor(GenericVendor):
    """Sony PC-remote control (see the module doc for every operation and layout)."""

    name = "Sony"
    key = "sony"
    polls_handles = False
    event_poll_interval = 0.05
    names = NAMES

    def __init__(self, info: DeviceInfo) -> None:
        super().__init__(info, maker="Sony")
        self.reports_capture_complete = False
        self.version = 0
        self.vendor_codes: frozenset[int] = frozenset()
        self.cache: dict[int, SonyDesc] = {}
        self._wanted: dict[int, Any] = {}
        self._waiting = False
        self._expected = 1
        self._seen_at: float | None = None
        self._shot = 0  # shot counter, so handles of different shots differ
        self._next = 0  # index (within the shot) of the file now at 0xFFFFC001
        self._infos: dict[int, ObjectInfo] = {}
        self._held: dict[int, bytes] = {}
        self.properties = {}

    # ------------------------------------------------------------------ session
    def refresh(self, session: Session) -> dict[int, SonyDesc]:
        """GetAllDevicePropData: every property's desc, cached."""
        _, data = session.request(GET_ALL_PROP_DATA)
        self.cache = parse_all_props(data)
        return self.cache

    def prepare(self, session: Session) -> None:
        """SDIO_Connect 1, 2, GetSDIOGetExtDeviceInfo, SDIO_Connect 3, PriorityMode 1."""
        session.busy_backoff_max = 0.05
        session.request(SDIO_CONNECT, (1, 0, 0))
        session.request(SDIO_CONNECT, (2, 0, 0))
        version, codes = 0, ()
        for _ in range(5):  # newer libgphoto2 asks again while the list is empty
            _, data = session.request(GET_EXT_DEVICE_INFO, (PROTOCOL_300,))
            version, codes = parse_ext_device_info(data)
            if codes:
                break
            session.clock.sleep(0.1)
        self.version, self.vendor_codes = version, frozenset(codes)
        session.request(SDIO_CONNECT, (3, 0, 0))
        try:
            self._control(session, SET_CONTROL_A, PRIORITY_MODE, DataType.INT8, 1)
        except RigError as exc:  # libgphoto2 only logs it too
            log.warning("%s: PriorityMode (application) refused: %s", session.device, exc)
        self.refresh(session)
        self._setup_properties()

    def _setup_properties(self) -> None:
        have = set(self.cache)
        props: dict[str, PropertySpec] = {}
        if SHUTTER_SPEED in have:
            props["exposure_time"] = SONY_EXPOSURE_TIME
        for name in ("f_number", "exposure_compensation"):
            spec = STANDARD_PROPERTIES[name]
            if spec.code in have:
                props[name] = spec
        if ISO in have:
            props["iso"] = SONY_ISO
        if PropertyCode.COMPRESSION_SETTING in have:
            props["image_format"] = IMAGE_FORMAT
        self.properties = props

    def _control(self, session: Session, op: int, code: int, dtype: int, value: Any) -> None:
        session.transact(op, (code,), data=codec.pack_value(dtype, value))

    # ------------------------------------------------------------------ properties
    def read_desc(self, session: Session, spec: PropertySpec) -> DevicePropDesc:
        """The property from a fresh GetAllDevicePropData."""
        found = self.refresh(session).get(spec.code)
        if found is None:
            from drivers.ptp.session import PTPPropertyNotSupported

            raise PTPPropertyNotSupported(
                f"camera {session.device} does not report {spec.label.lower()} "
                f"(0x{spec.code:04X}); set the body to PC Remote and retry",
                code=0x200A,
                operation=GET_ALL_PROP_DATA,
            )
        return found.desc

    def write_value(
        self, session: Session, spec: PropertySpec, desc: DevicePropDesc, raw: Any
    ) -> None:
        """SetControlDeviceA; on a protocol-200 body the exposure settings by notches."""
        self._wanted[spec.code] = raw
        if self.version >= PROTOCOL_300 or spec.code not in STEPPED:
            self._control(session, SET_CONTROL_A, spec.code, desc.datatype, raw)
            return
        self._step_to(session, spec, desc, raw)

    def _step_to(self, session: Session, spec: PropertySpec, desc: DevicePropDesc, raw: Any):
        values = list(desc.allowed or ())
        if raw not in values:
            raise LimitError(f"camera {session.device}: {spec.label} does not offer {raw}")
        current = desc.current_value
        for _ in range(len(values) + 4):
            if current == raw:
                return
            if current not in values:
                break
            delta = values.index(raw) - values.index(current)
            step = max(-127, min(127, delta))
            self._control(session, SET_CONTROL_B, spec.code, DataType.INT8, step)
            moved = self._await(session, spec.code, lambda v, c=current: v != c)
            if moved is None:
                break
            current = moved
        if current != raw:
            raise LimitError(
                f"camera {session.device}: {spec.label.lower()} stayed at "
                f"{spec.format(spec.decode(current))} (the body did not step further; is "
                "the mode dial on M?)"
            )

    def _await(self, session: Session, code: int, done: Any) -> Any:
        """Poll GetAllDevicePropData until ``done(value)``; the value, or None on timeout."""
        clock = session.clock
        deadline = clock.now() + APPLY_TIMEOUT
        while True:
            found = self.refresh(session).get(code)
            value = found.desc.current_value if found is not None else None
            if value is not None and done(value):
                return value
            if clock.now() >= deadline:
                return None
            clock.sleep(0.05)

    def read_value(self, session: Session, spec: PropertySpec, desc: DevicePropDesc) -> Any:
        """The value once the body applied the write (it applies asynchronously)."""
        wanted = self._wanted.pop(spec.code, None)
        value = self._await(session, spec.code, lambda v: wanted is None or v == wanted)
        if value is None:
            value = self.cache[spec.code].desc.current_value
        return value

    # ------------------------------------------------------------------ capture
    def files_per_shot(self) -> int | None:
        """2 for RAW + JPEG (CompressionSetting 0x13), else 1."""
        return self._expected

    def trigger(self, session: Session, object_format: int = 0) -> None:
        """Half press, full press, (hold for focus when not MF), release both."""
        props = self.refresh(session)
        self._drop_leftovers(session, props)
        comp = props.get(PropertyCode.COMPRESSION_SETTING)
        value = int(comp.desc.current_value) if comp else 0x03
        self._expected = 2 if (value & 0x10 and value & 0x0F) else 1
        self._shot += 1
        self._next, self._infos, self._held = 0, {}, {}
        self._seen_at, self._waiting = None, True
        u16 = DataType.UINT16
        self._control(session, SET_CONTROL_B, AUTO_FOCUS, u16, 2)
        self._control(session, SET_CONTROL_B, CAPTURE, u16, 2)
        focus = props.get(PropertyCode.FOCUS_MODE)
        if focus is not None and int(focus.desc.current_value) != 1:
            # library.c: hold at most 1 s until FocusFound reads 2 or 3
            self._await(session, FOCUS_FOUND, lambda v: int(v) in (2, 3))
        self._control(session, SET_CONTROL_B, CAPTURE, u16, 1)
        self._control(session, SET_CONTROL_B, AUTO_FOCUS, u16, 1)

    def _drop_leftovers(self, session: Session, props: dict[int, SonyDesc]) -> None:
        """Read out files an earlier shot left in camera RAM (logged, not kept).

        0xFFFFC001 is always the oldest file, so one left over would be taken as this
        shot's.
        """
        found = props.get(OBJECT_IN_MEMORY)
        count = int(found.desc.current_value) if found is not None else 0
        for _ in range(max(0, count - 0x8000)):
            info = session.get_object_info(SHOT_HANDLE)
            session.get_object(SHOT_HANDLE, DiscardSink(), size=info.object_compressed_size)
            log.warning(
                "%s: dropped %r (%d bytes), left unread in camera RAM by an earlier shot",
                session.device,
                info.filename,
                info.object_compressed_size,
            )
        if count > 0x8000:
            self.refresh(session)

    def poll_events(self, session: Session, pushed: list[Event]) -> list[Event]:
        """ObjectInMemory 0xD215 >= 0x8000: the shot's files are at 0xFFFFC001."""
        if not self._waiting:
            return pushed
        passed = [e for e in pushed if e.code not in (EC_OBJECT_ADDED, EC_PROPERTY_CHANGED)]
        found = self.refresh(session).get(OBJECT_IN_MEMORY)
        count = int(found.desc.current_value) if found is not None else 0
        if count < 0x8001:
            return passed
        n = count - 0x8000
        clock = session.clock
        if self._seen_at is None:
            self._seen_at = clock.now()
        if n < self._expected and clock.now() - self._seen_at < APPLY_TIMEOUT:
            return passed  # the second file of a pair is still being written
        self._waiting = False
        handles = [self.handle(k) for k in range(n)]
        return passed + [Event(EventCode.OBJECT_ADDED, 0, (h,)) for h in handles]

    def handle(self, k: int) -> int:
        """The handle this module gives file ``k`` of the current shot."""
        return SHOT_HANDLE | (self._shot << 40) | (k << 32)

    def _index(self, handle: int) -> int:
        if handle & 0xFFFFFFFF != SHOT_HANDLE or handle >> 40 != self._shot:
            raise LimitError(
                f"object 0x{handle:X} is not a file of the last shot; a Sony body hands "
                "each shot over once, in order"
            )
        return (handle >> 32) & 0xFF

    def _advance_to(self, session: Session, k: int) -> None:
        """Hold files before ``k`` in memory so that file ``k`` is at 0xFFFFC001."""
        while self._next < k:
            info = self._info_now(session)
            sink = BytesSink(max(info.object_compressed_size, 0) + (1 << 20),
                             what="Sony object")  # fmt: skip
            session.get_object(SHOT_HANDLE, sink, size=info.object_compressed_size)
            self._held[self._next] = sink.data
            self._next += 1

    def _info_now(self, session: Session) -> ObjectInfo:
        info = self._infos.get(self._next)
        if info is None:
            info = session.get_object_info(SHOT_HANDLE)
            self._infos[self._next] = info
        return info

    def object_info(self, session: Session, handle: int) -> ObjectInfo:
        """GetObjectInfo(0xFFFFC001) for the file that is there now."""
        k = self._index(handle)
        if k in self._infos:
            return self._infos[k]
        self._advance_to(session, k)
        return self._info_now(session)

    def download(self, session: Session, handle: int, sink: DataSink, size: int) -> None:
        """GetObject(0xFFFFC001) (or the copy held while a later file was read first)."""
        k = self._index(handle)
        held = self._held.pop(k, None)
        if held is not None:
            sink.start(len(held))
            sink.write(memoryview(held))
            return
        if k < self._next:
            raise LimitError(f"camera {session.device}: file {k} of the shot was already read")
        self._advance_to(session, k)
        info = self._info_now(session)
        if info.object_format in (0x3801, 0x3808) and size <= KEEP_JPEG:
            # a JPEG may be looked at (metering) before it is saved, and GetObject hands
            # it over: keep a copy for a second read (dropped at the next release)
            keep = BytesSink(size + 1, what="Sony JPEG")
            session.get_object(SHOT_HANDLE, keep, size=size)
            self._next += 1
            data = keep.data
            self._held[k] = data
            sink.start(len(data))
            sink.write(memoryview(data))
            return
        session.get_object(SHOT_HANDLE, sink, size=size)
        self._next += 1

    def finish_download(self, session: Session, handle: int) -> None:
        """Nothing: GetObject handed the file over."""

    def delete(self, session: Session, handle: int) -> None:
        """A file of the shot not wanted (a metering shot's RAW): read it out of RAM.

        A PC-remote shot lives only in camera RAM until it is read; one that is never
        read would come back as the first file of the next shot.
        """
        k = self._index(handle)
        if self._held.pop(k, None) is not None or k < self._next:
            return
        self._advance_to(session, k)
        info = self._info_now(session)
        session.get_object(SHOT_HANDLE, DiscardSink(), size=info.object_compressed_size)
        self._next += 1

    def raw_format(self, info: DeviceInfo) -> int:
        """ARW, 0xB101."""
        return ARW

    def capabilities(self) -> dict[str, Any]:
        """Exposure, button capture to RAM, ARW, live view from object 0xFFFFC002."""
        return {
            "exposure": sorted(self.properties),
            "capture": True,
            "raw": "ARW (0xB101)",
            "liveview": True,
            "protocol": self.version,
        }

    # ------------------------------------------------------------------ live view
    def liveview_start(self, session: Session) -> None:
        """Nothing to switch on: a PC-remote body keeps object 0xFFFFC002 current."""

    def liveview_frame(self, session: Session) -> bytes:
        """GetObjectInfo / GetObject of 0xFFFFC002, retried while it is not ready."""
        clock = session.clock
        for _ in range(50):
            r = session.transact(0x1008, (LIVE_HANDLE,), sink=BytesSink(), check=False)
            if r.code == 0x2009:  # InvalidObjectHandle: not there yet
                clock.sleep(0.05)
                continue
            sink = BytesSink(64 << 20, what="Sony live view")
            r = session.transact(0x1009, (LIVE_HANDLE,), sink=sink, check=False)
            if r.code == 0x2001:
                return live_view_jpeg(sink.data)
            if r.code != 0x200F:  # AccessDenied: asked too fast
                raise session.error(r, 0x1009)
            clock.sleep(0.02)
        raise DeviceTimeout(f"camera {session.device}: no live-view frame after 50 tries")

    def liveview_stop(self, session: Session) -> None:
        """Nothing to stop."""


__all__ = [
    "ARW",
    "COMPRESSION",
    "SonyDesc",
    "SonyVendor",
    "decode_sony_iso",
    "decode_sony_time",
    "encode_sony_time",
    "live_view_jpeg",
    "make",
    "matches",
    "parse_all_props",
    "parse_ext_device_info",
]
