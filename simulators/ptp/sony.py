"""A simulated Sony Alpha body in PC-remote mode: SDIO connect, all-property data, buttons.

It follows the public record of Sony bodies in libgphoto2 ``camlibs/ptp2``, and nothing
of hdrig's driver:

- DeviceInfo with the MTP extension id 0xFFFFFFFF and Manufacturer "Sony Corporation"
  (``library.c`` ``fixup_cached_deviceinfo`` reads it as Sony), listing SDIO_Connect
  0x9201, GetSDIOGetExtDeviceInfo 0x9202, SetControlDeviceA 0x9205,
  SetControlDeviceB 0x9207 and GetAllDevicePropData 0x9209;
- the connect sequence of ``fixup_cached_deviceinfo``: SDIO_Connect phases 1 and 2,
  GetSDIOGetExtDeviceInfo (``ptp.c`` ``ptp_sony_get_vendorpropcodes``: u16 protocol
  version, then a u16 array of codes and a second u16 array; libgphoto2 sorts them by
  ``code & 0x7000`` into operations 0x1000, events 0x4000 and properties 0x5000),
  phase 3, then PriorityMode 0xD25A = 1 (application) by SetControlDeviceA. Until
  phase 3 the body refuses control (AccessDenied);
- GetAllDevicePropData 0x9209 (``ptp.c`` ``ptp_sony_getalldevicepropdesc``): an 8-byte
  header (u32 count, u32 0) and then one Sony DevicePropDesc per property
  (``ptp-pack.c`` ``ptp_unpack_Sony_DPD``: u16 code, u16 datatype, u8 get/set, u8
  is-enabled, default, current, u8 form flag, form);
- properties: ShutterSpeed 0xD20D as ``numerator << 16 | denominator`` (0 = bulb;
  whole and decimal seconds with denominator 10, ``config.c`` ``_get_Sony_ShutterSpeed``),
  FNumber 0x5007 (f x 100), ISO 0xD21E (u32, ISO in the low 24 bits, 0xFFFFFF auto),
  ExposureBiasCompensation 0x5010, CompressionSetting 0x5004 (0x03 Fine, 0x10 RAW,
  0x13 RAW+JPEG, ``library.c`` ``camera_sony_capture``), FocusMode 0x500A (1 manual),
  FocusFound 0xD213, ObjectInMemory 0xD215, PriorityMode 0xD25A;
- writes: SetControlDeviceA 0x9205 with the packed value (``ptp.c``
  ``ptp_generic_setdevicepropvalue`` on Sony). With ``protocol=200`` (a pre-2020 body)
  the exposure settings ignore absolute writes and move only by notches:
  SetControlDeviceB 0x9207 with a u8 signed step (``config.c`` ``PUT_SONY_VALUE_``,
  ``_put_Sony_ShutterSpeedMode2``); a protocol 300 body takes both. The body speaks the
  version it answered GetSDIOGetExtDeviceInfo with: the smaller of the version asked
  for (libgphoto2 asks 0xC8 = 200) and its own;
- capture (``library.c`` ``camera_sony_capture``): SetControlDeviceB AutoFocus 0xD2C1 = 2
  (half press), Capture 0xD2C2 = 2 (full press), then 1 and 1 (release). The shot lands in
  camera RAM: ObjectInMemory becomes 0x8000 + the number of files, PropertyChanged
  0xC203 and ObjectAdded 0xC201 (parameter 0xFFFFC001) are sent; object 0xFFFFC001 is
  the oldest file not yet read, and GetObject of it hands the file over (the next one
  takes its place). RAW files are ARW, ObjectFormat 0xB101 (``PTP_OFC_SONY_RAW``; the
  bytes are the frame source's DNG, which LibRaw reads by content), named
  ``DSCnnnnn.ARW``;
- live view (``library.c`` ``camera_capture_preview``): object 0xFFFFC002, whose data
  starts with a u32 offset to the JPEG.
"""

from __future__ import annotations

import dataclasses
import struct
from collections import deque
from fractions import Fraction
from typing import Any

from drivers.ptp import codec
from drivers.ptp.codec import DeviceInfo, ObjectInfo
from drivers.ptp.constants import DataType, ObjectFormat, PropertyCode
from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.constants import ResponseCode as Resp
from drivers.ptp.errors import PTPProtocolError
from simulators.frames import ExposureSettings, SimFile
from simulators.ptp.exposure import F_NUMBER_CODES, ISO_CODES, SHUTTER_LABELS
from simulators.ptp.responder import Reply, SimulatedCamera, _Prop
from simulators.ptp.storage import CardObject

# ptp.h PTP_OC_SONY_*
SDIO_CONNECT = 0x9201
GET_EXT_DEVICE_INFO = 0x9202
SET_CONTROL_A = 0x9205
SET_CONTROL_B = 0x9207
GET_ALL_PROP_DATA = 0x9209
# ptp.h PTP_EC_Sony_*
EC_OBJECT_ADDED = 0xC201
EC_PROPERTY_CHANGED = 0xC203
# ptp.h PTP_DPC_SONY_*
SHUTTER_SPEED = 0xD20D
FOCUS_FOUND = 0xD213
OBJECT_IN_MEMORY = 0xD215
ISO = 0xD21E
PRIORITY_MODE = 0xD25A
AUTO_FOCUS = 0xD2C1  # half-press button
CAPTURE = 0xD2C2  # full-press button
#: PTP_OFC_SONY_RAW (ARW)
ARW = 0xB101
#: the shot in camera RAM and the live-view frame (library.c)
SHOT_HANDLE, LIVE_HANDLE = 0xFFFFC001, 0xFFFFC002
#: CompressionSetting codes -> files (library.c: 0x13 is RAW+JPEG)
COMPRESSION_FILES = {0x03: ("jpeg",), 0x10: ("dng",), 0x13: ("jpeg", "dng")}
ISO_AUTO = 0xFFFFFF
#: the exposure settings a protocol-200 body moves only by notches
STEPPED = frozenset({SHUTTER_SPEED, PropertyCode.F_NUMBER, ISO, 0x5010})


def sony_time(label: str) -> int:
    """0xD20D value of a marked time: ``1/n`` as (1, n), seconds as (10 t, 10)."""
    t = Fraction(label)
    if t.numerator == 1 and t.denominator > 1:
        return (1 << 16) | t.denominator
    return (int(t * 10) << 16) | 10


SHUTTER_VALUES = tuple(sony_time(lab) for lab in SHUTTER_LABELS)
BIAS_VALUES = tuple(round(k * 1000 / 3) for k in range(-9, 10))


@dataclasses.dataclass
class SonyProp:
    """One property of the body (Sony DPD fields)."""

    datatype: int
    value: Any
    allowed: tuple[Any, ...] = ()
    get_set: int = 1
    enabled: int = 1

    def pack(self, code: int) -> bytes:
        """ptp-pack.c ptp_unpack_Sony_DPD layout."""
        dt = self.datatype
        out = struct.pack("<HHBB", code, dt, self.get_set, self.enabled)
        out += codec.pack_value(dt, self.value) + codec.pack_value(dt, self.value)
        if not self.allowed:
            return out + b"\x00"
        out += b"\x02" + struct.pack("<H", len(self.allowed))
        return out + b"".join(codec.pack_value(dt, v) for v in self.allowed)


class SimulatedSony(SimulatedCamera):
    """A Sony Alpha body (see the module docstring for every fact it follows).

    Parameters
    ----------
    protocol : int
        200 for a pre-2020 body (exposure settings move by notches only), 300 (default)
        for one that also takes absolute writes.
    """

    personality = "sony"
    data_out_operations = frozenset(
        {*SimulatedCamera.data_out_operations, SET_CONTROL_A, SET_CONTROL_B}
    )
    busy_operations = frozenset({SET_CONTROL_A, SET_CONTROL_B})

    def __init__(self, *args: Any, protocol: int = 300, **kwargs: Any) -> None:
        kwargs.setdefault("vendor", "Sony Corporation")
        kwargs.setdefault("model", "ILCE-7M4")
        kwargs.setdefault("serial", "00000000005000")
        super().__init__(*args, **kwargs)
        self.protocol = int(protocol)
        #: protocol version in use (GetSDIOGetExtDeviceInfo answers min(asked, protocol))
        self.mode = self.protocol
        self.phase = 0
        self._queue: deque[CardObject] = deque()
        self._pressed: set[int] = set()
        u8, u16, i16, u32 = DataType.UINT8, DataType.UINT16, DataType.INT16, DataType.UINT32
        nef = "dng" in getattr(self.frame_source, "formats", ("jpeg", "dng"))
        self.sony: dict[int, SonyProp] = {
            PropertyCode.F_NUMBER: SonyProp(u16, 800, F_NUMBER_CODES),
            SHUTTER_SPEED: SonyProp(u32, sony_time("1/125"), SHUTTER_VALUES),
            ISO: SonyProp(u32, 100, (ISO_AUTO, *ISO_CODES)),
            0x5010: SonyProp(i16, 0, BIAS_VALUES),
            PropertyCode.COMPRESSION_SETTING: SonyProp(
                u8, 0x03, tuple(COMPRESSION_FILES) if nef else (0x03,)
            ),
            PropertyCode.FOCUS_MODE: SonyProp(u16, 1, (1, 2, 3), enabled=2),
            PropertyCode.EXPOSURE_PROGRAM_MODE: SonyProp(u16, 1, (1,), get_set=0, enabled=2),
            FOCUS_FOUND: SonyProp(u8, 1, get_set=0, enabled=2),
            OBJECT_IN_MEMORY: SonyProp(u16, 0, get_set=0, enabled=2),
            PRIORITY_MODE: SonyProp(u8, 0, (0, 1)),
            PropertyCode.BATTERY_LEVEL: SonyProp(u8, 100, get_set=0, enabled=2),
            # the shutter buttons are listed as properties too (1 up, 2 down)
            AUTO_FOCUS: SonyProp(u16, 1, (1, 2)),
            CAPTURE: SonyProp(u16, 1, (1, 2)),
        }

    # ------------------------------------------------------------------ device info
    def _make_props(self) -> dict[int, _Prop]:
        return {
            PropertyCode.BATTERY_LEVEL: _Prop(
                PropertyCode.BATTERY_LEVEL, DataType.UINT8, 0, 100, 100, None
            )
        }

    def device_info(self) -> DeviceInfo:
        """DeviceInfo with the MTP id and Sony Corporation (read as Sony by libgphoto2)."""
        ops = (
            Op.GET_DEVICE_INFO, Op.OPEN_SESSION, Op.CLOSE_SESSION, Op.GET_STORAGE_IDS,
            Op.GET_STORAGE_INFO, Op.GET_NUM_OBJECTS, Op.GET_OBJECT_HANDLES,
            Op.GET_OBJECT_INFO, Op.GET_OBJECT, Op.GET_DEVICE_PROP_DESC,
            Op.GET_DEVICE_PROP_VALUE, SDIO_CONNECT, GET_EXT_DEVICE_INFO, SET_CONTROL_A,
            SET_CONTROL_B, GET_ALL_PROP_DATA,
        )  # fmt: skip
        return DeviceInfo(
            standard_version=100,
            vendor_extension_id=0xFFFFFFFF,
            vendor_extension_version=100,
            vendor_extension_desc="",
            functional_mode=0,
            operations_supported=tuple(int(o) for o in ops),
            events_supported=(0x4002, 0x4004, 0x4005),
            device_properties_supported=(int(PropertyCode.BATTERY_LEVEL),),
            capture_formats=(ObjectFormat.EXIF_JPEG, ARW),
            image_formats=(ObjectFormat.EXIF_JPEG, ARW, ObjectFormat.ASSOCIATION),
            manufacturer=self.vendor,
            model=self.model,
            device_version="1.00",
            serial_number=self.serial,
        )

    def vendor_value(self, code: int) -> Any:
        """Current value of a Sony property (for tests)."""
        with self._lock:
            if code in self.sony:
                return self.sony[code].value
        return super().vendor_value(code)

    @property
    def settings(self) -> ExposureSettings:
        """The exposure of the next shot (the marked values; 0 s in bulb)."""
        with self._lock:
            v = int(self.sony[SHUTTER_SPEED].value)
            t = 0.0 if v == 0 else (v >> 16) / (v & 0xFFFF)
            iso = int(self.sony[ISO].value) & 0xFFFFFF
            return ExposureSettings(
                exposure_time_s=t,
                f_number=int(self.sony[PropertyCode.F_NUMBER].value) / 100.0,
                iso=100 if iso == ISO_AUTO else iso,
            )

    def shot_formats(self) -> tuple[str, ...]:
        """Files from CompressionSetting 0x5004."""
        return COMPRESSION_FILES[int(self.sony[PropertyCode.COMPRESSION_SETTING].value)]

    def turn_dial(self, code: int, value: object) -> None:
        """Change a Sony property on the body (PropertyChanged 0xC203 follows)."""
        with self._lock:
            prop = self.sony.get(code)
            if prop is None:
                return super().turn_dial(code, value)
            if prop.allowed and value not in prop.allowed:
                raise ValueError(f"{value!r} is not an allowed value of 0x{code:04X}")
            prop.value = value
        self.post_event(EC_PROPERTY_CHANGED, (code,))
        return None

    # ------------------------------------------------------------------ handlers
    def _sdio_connect(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] not in (1, 2, 3):
            return Reply(Resp.INVALID_PARAMETER)
        self.phase = max(self.phase, p[0])
        return Reply(Resp.OK, data=bytes(8))  # libgphoto2 reads and discards it

    def _ext_device_info(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        version = min(p[0] or 0xC8, self.protocol)
        self.mode = version  # the body then speaks the version it answered
        controls = [AUTO_FOCUS, CAPTURE]
        codes = [c for c in self.sony if c not in controls]
        codes += [EC_OBJECT_ADDED, EC_PROPERTY_CHANGED]
        body = struct.pack("<H", version) + codec.pack_value(DataType.AUINT16, codes)
        body += codec.pack_value(DataType.AUINT16, controls)
        return Reply(Resp.OK, data=body)

    def _all_prop_data(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        props = [prop.pack(code) for code, prop in self.sony.items()]
        return Reply(Resp.OK, data=struct.pack("<II", len(props), 0) + b"".join(props))

    def _control_a(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if self.phase < 3:
            return Reply(Resp.ACCESS_DENIED)
        prop = self.sony.get(p[0])
        if prop is None or p[0] in (AUTO_FOCUS, CAPTURE):
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        if data is None:
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        dt = DataType.INT8 if p[0] == PRIORITY_MODE else prop.datatype
        try:
            value, end = codec.unpack_value(dt, data)
        except PTPProtocolError:
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        if end != len(data):
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        if not prop.get_set:
            return Reply(Resp.ACCESS_DENIED)
        if self.mode < 300 and p[0] in STEPPED:
            return Reply(Resp.OK)  # a protocol-200 body answers OK and leaves it
        if prop.allowed and value not in prop.allowed:
            return Reply(Resp.INVALID_DEVICE_PROP_VALUE)
        prop.value = value
        self.post_event(EC_PROPERTY_CHANGED, (p[0],))
        return Reply(Resp.OK)

    def _control_b(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if self.phase < 3:
            return Reply(Resp.ACCESS_DENIED)
        code = p[0]
        if code in (AUTO_FOCUS, CAPTURE):
            if data is None or len(data) != 2:
                return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
            return self._button(tid, code, struct.unpack("<H", data)[0])
        prop = self.sony.get(code)
        if prop is None or code not in STEPPED or data is None or len(data) != 1:
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        step = struct.unpack("<b", data)[0]
        values = list(prop.allowed)
        k = values.index(prop.value) if prop.value in values else 0
        prop.value = values[max(0, min(len(values) - 1, k + step))]
        self.post_event(EC_PROPERTY_CHANGED, (code,))
        return Reply(Resp.OK)

    def _button(self, tid: int, code: int, state: int) -> Reply:
        if state in (1, 2):
            self.sony[code].value = state
        if state == 2:
            self._pressed.add(code)
            if code == CAPTURE:
                if self._capturing:
                    return Reply(Resp.DEVICE_BUSY)
                if int(self.sony[SHUTTER_SPEED].value) == 0:
                    return Reply(Resp.OK)  # bulb: the shutter opens, nothing is timed here
                self.start_shot(tid, self.settings, self.shot_formats())
            return Reply(Resp.OK)
        if state == 1:
            self._pressed.discard(code)
            return Reply(Resp.OK)
        return Reply(Resp.INVALID_PARAMETER)

    def _set_memory(self) -> None:
        n = len(self._queue)
        self.sony[OBJECT_IN_MEMORY].value = 0x8000 + n if n else 0

    def _get_object_info(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] == LIVE_HANDLE:
            if self.phase < 3:
                return Reply(Resp.INVALID_OBJECT_HANDLE)
            info = ObjectInfo(object_format=ObjectFormat.EXIF_JPEG, filename="LiveView.JPG")
            return Reply(Resp.OK, data=info.pack())
        if p[0] == SHOT_HANDLE:
            if not self._queue:
                return Reply(Resp.INVALID_OBJECT_HANDLE)
            return Reply(Resp.OK, data=self._queue[0].info().pack())
        return super()._get_object_info(tid, p, data)

    def _get_object(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] == LIVE_HANDLE:
            if self.phase < 3:
                return Reply(Resp.ACCESS_DENIED)
            jpeg = self.liveview_jpeg()
            header = struct.pack("<I", 16) + bytes(12)
            return Reply(Resp.OK, data=header + jpeg)
        if p[0] == SHOT_HANDLE:
            if not self._queue:
                return Reply(Resp.ACCESS_DENIED)
            obj = self._queue.popleft()
            self._set_memory()
            return Reply(Resp.OK, data=memoryview(obj.data))
        return super()._get_object(tid, p, data)

    # ------------------------------------------------------------------ shots
    def name_file(self, f: SimFile) -> SimFile:
        """Sony names: ``DSCnnnnn.JPG`` and ``DSCnnnnn.ARW`` (format 0xB101)."""
        number = int(f.filename.rsplit(".", 1)[0].split("_", 1)[-1])
        if f.object_format == ObjectFormat.DNG:
            return dataclasses.replace(f, filename=f"DSC{number:05d}.ARW", object_format=ARW)
        return dataclasses.replace(f, filename=f"DSC{number:05d}.JPG")

    def deliver(
        self, tid: int, files: list[SimFile], settings: ExposureSettings, index: int
    ) -> None:
        """Into camera RAM at 0xFFFFC001 (JPEG first); ObjectInMemory = 0x8000 + n."""
        stamp = self._now_string()
        order = sorted(files, key=lambda f: f.object_format == ARW)
        with self._lock:
            for f in order:
                obj = CardObject(0, 0, f.filename, f.object_format, bytes(f.data),
                                 f.thumbnail, stamp)  # fmt: skip
                obj.storage_id = 0
                self._queue.append(obj)
                self.record_capture(SHOT_HANDLE, f, settings, index)
            self._set_memory()
        if self.faults.busy_after_shot_s:
            self.busy_for(self.faults.busy_after_shot_s)
        if not self.faults.no_object_added:
            self.post_event(EC_PROPERTY_CHANGED, (OBJECT_IN_MEMORY,))
            self.post_event(EC_OBJECT_ADDED, (SHOT_HANDLE,))

    def after_shot(self, tid: int) -> None:
        """Sony bodies send no CaptureComplete."""

    _HANDLERS = {  # noqa: RUF012 - a fixed dispatch table
        **SimulatedCamera._HANDLERS,
        Op.GET_OBJECT_INFO: _get_object_info,
        Op.GET_OBJECT: _get_object,
        SDIO_CONNECT: _sdio_connect,
        GET_EXT_DEVICE_INFO: _ext_device_info,
        GET_ALL_PROP_DATA: _all_prop_data,
        SET_CONTROL_A: _control_a,
        SET_CONTROL_B: _control_b,
    }


__all__ = [
    "ARW",
    "ISO",
    "LIVE_HANDLE",
    "SHOT_HANDLE",
    "SHUTTER_SPEED",
    "SimulatedSony",
    "sony_time",
]
