"""A simulated Nikon body: capture to SDRAM, DeviceReady, CheckEvent, vendor properties.

It follows the public record of Nikon bodies in libgphoto2 ``camlibs/ptp2`` (codes of
``ptp.h``; sequences of ``library.c`` and ``ptp.c``), and nothing of hdrig's driver:

- DeviceInfo with VendorExtensionID 0x0A (Nikon) and Manufacturer "Nikon
  Corporation", the standard exposure properties (``cameras/nikon-zf.txt``: FNumber
  0x5007, ExposureTime 0x500D, ExposureIndex 0x500F, CompressionSetting 0x5004,
  ExposureBiasCompensation 0x5010, FocusMode 0x500A, StillCaptureMode 0x5013) and
  the Nikon operations InitiateCaptureRecInSdram 0x90C0, AfCaptureSDRAM 0x90CB,
  CheckEvent 0x90C7, DeviceReady 0x90C8, GetVendorPropCodes 0x90CA and the live view
  operations StartLiveView 0x9201, EndLiveView 0x9202, GetLiveViewImg 0x9203;
- vendor properties listed by GetVendorPropCodes (u16 array; ``library.c``
  ``fixup_cached_deviceinfo`` adds them to the supported properties): ExposureTime
  0xD100 as ``numerator << 16 | denominator`` (``config.c`` ``_get_Nikon_ShutterSpeed``,
  gphoto2's "shutterspeed2"), RecordingMedia 0xD10B (0 card, 1 SDRAM),
  LiveViewStatus 0xD1A2 (u8) and LiveViewProhibitCondition 0xD1A4 (u32, 0 = allowed).
  0x500D (0.1 ms units) and 0xD100 (the exact marked time) always describe the same
  setting; the sensor integrates for the marked time;
- capture (``library.c`` ``camera_nikon_capture``): InitiateCaptureRecInSdram with
  parameter 0xFFFFFFFF (no autofocus) or AfCaptureSDRAM; DeviceReady answers
  DeviceBusy until the shot is in camera RAM, then OK; each file is announced by
  ObjectAddedInSDRAM 0xC101 with its handle (0xFFFF0001; a RAW + JPEG pair is
  0xFFFF0001 and 0xFFFF0002 - libgphoto2 takes the handle from the parameter, 0
  meaning 0xFFFF0001), then CaptureCompleteRecInSdram 0xC102; the initiator reads
  it with GetObjectInfo / GetObject and frees it with DeleteObject;
- events are read with CheckEvent 0x90C7, whose data is ``u16 count`` then per event
  ``u16 code, u32 parameter`` (``ptp.c`` ``ptp_nikon_check_event``; libgphoto2 polls it
  on Nikon bodies that list it);
- NEF files: ObjectFormat 0x3000 (Undefined), as Nikon bodies list their capture
  formats ("JPEG Undefined Type" in ``cameras/nikon-zf.txt``), named ``DSC_nnnn.NEF``
  (the bytes are the frame source's DNG; LibRaw reads them by content);
  CompressionSetting values are libgphoto2's Nikon table (``config.c``
  ``compressionsetting``: 0 JPEG Basic, 1 Normal, 2 Fine, 4 NEF (Raw), 5 NEF+Basic,
  6 NEF+Normal, 7 NEF+Fine);
- live view (``library.c`` ``camera_capture_preview``): StartLiveView, then
  GetLiveViewImg returns a header (its length differs by model; libgphoto2 looks for
  the JPEG start marker) followed by the JPEG; outside live view it answers
  NotLiveView 0xA00B.
"""

from __future__ import annotations

import dataclasses
import struct
from collections import deque
from fractions import Fraction
from typing import Any

from drivers.ptp import codec
from drivers.ptp.codec import DeviceInfo, EnumForm, RangeForm
from drivers.ptp.constants import DataType, EventCode, ObjectFormat, PropertyCode
from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.constants import ResponseCode as Resp
from simulators.frames import ExposureSettings, SimFile
from simulators.ptp.exposure import (
    F_NUMBER_CODES,
    ISO_CODES,
    SHUTTER_CODES,
    SHUTTER_LABELS,
    shutter_code,
)
from simulators.ptp.responder import Reply, SimulatedCamera, _Prop

# ptp.h PTP_OC_NIKON_*
CAPTURE_SDRAM = 0x90C0  # InitiateCaptureRecInSdram
AF_DRIVE = 0x90C1
DEL_IMAGE_SDRAM = 0x90C3
CHECK_EVENT = 0x90C7
DEVICE_READY = 0x90C8
GET_VENDOR_PROP_CODES = 0x90CA
AF_CAPTURE_SDRAM = 0x90CB
START_LIVE_VIEW = 0x9201
END_LIVE_VIEW = 0x9202
GET_LIVE_VIEW_IMG = 0x9203

# ptp.h PTP_EC_Nikon_*
OBJECT_ADDED_IN_SDRAM = 0xC101
CAPTURE_COMPLETE_SDRAM = 0xC102

# ptp.h PTP_DPC_NIKON_*
EXPOSURE_TIME = 0xD100
RECORDING_MEDIA = 0xD10B
LIVE_VIEW_STATUS = 0xD1A2
LIVE_VIEW_PROHIBIT = 0xD1A4

#: PTP_RC_NIKON_NotLiveView
NOT_LIVE_VIEW = 0xA00B
#: first SDRAM handle (library.c: "newobject = 0xffff0001")
SDRAM_HANDLE = 0xFFFF0001
#: NEF has no PTP format code: Nikon bodies report 0x3000 (Undefined)
NEF = ObjectFormat.UNDEFINED
#: CompressionSetting (config.c compressionsetting, Nikon) -> files per shot
COMPRESSION_FILES: dict[int, tuple[str, ...]] = {
    0: ("jpeg",), 1: ("jpeg",), 2: ("jpeg",), 4: ("dng",),
    5: ("dng", "jpeg"), 6: ("dng", "jpeg"), 7: ("dng", "jpeg"),
}  # fmt: skip
#: ExposureBiasCompensation 0x5010, -3 ... +3 EV in thirds (units of 0.001 EV)
BIAS_CODES = tuple(round(k * 1000 / 3) for k in range(-9, 10))
#: live-view header length of this body (models differ; the JPEG start is searched)
LIVE_VIEW_HEADER = 384
#: ExposureTime 0x500D code meaning bulb (config.c _get_ExpTime, Nikon)
BULB_500D = 0xFFFFFFFF


def nikon_time(label: str) -> int:
    """0xD100 value of a marked time: ``numerator << 16 | denominator``."""
    t = Fraction(label)
    return (t.numerator << 16) | t.denominator


#: 0xD100 values in the order of SHUTTER_LABELS
NIKON_TIMES = tuple(nikon_time(lab) for lab in SHUTTER_LABELS)


class SimulatedNikon(SimulatedCamera):
    """A Nikon body (see the module docstring for every fact it follows)."""

    personality = "nikon"
    busy_operations = frozenset(
        {CAPTURE_SDRAM, AF_CAPTURE_SDRAM, Op.INITIATE_CAPTURE, Op.SET_DEVICE_PROP_VALUE}
    )

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("vendor", "Nikon Corporation")
        kwargs.setdefault("model", "D850")
        kwargs.setdefault("serial", "3000001")
        super().__init__(*args, **kwargs)
        self._nikon_events: deque[tuple[int, int]] = deque(maxlen=256)
        self._sdram_next = SDRAM_HANDLE
        #: whether the shot in progress goes to SDRAM (else the card, InitiateCapture)
        self._to_sdram = False

    # ------------------------------------------------------------------ properties
    def _make_props(self) -> dict[int, _Prop]:
        u8, u16, u32, i16 = DataType.UINT8, DataType.UINT16, DataType.UINT32, DataType.INT16
        nef = "dng" in getattr(self.frame_source, "formats", ("jpeg", "dng"))
        compression = tuple(COMPRESSION_FILES) if nef else (0, 1, 2)
        t = shutter_code("1/125")
        props = [
            _Prop(PropertyCode.BATTERY_LEVEL, u8, 0, 100, 100, RangeForm(1, 100, 1)),
            _Prop(PropertyCode.COMPRESSION_SETTING, u8, 1, 2, 2, EnumForm(compression)),
            _Prop(PropertyCode.F_NUMBER, u16, 1, 800, 800, EnumForm(F_NUMBER_CODES)),
            _Prop(PropertyCode.FOCUS_MODE, u16, 0, 1, 1, EnumForm((1, 0x8010, 0x8011))),
            _Prop(
                PropertyCode.EXPOSURE_TIME, u32, 1, t, t, EnumForm((*SHUTTER_CODES, BULB_500D))
            ),
            _Prop(PropertyCode.EXPOSURE_PROGRAM_MODE, u16, 0, 1, 1, EnumForm((1, 2, 3, 4))),
            _Prop(PropertyCode.EXPOSURE_INDEX, u16, 1, 100, 100, EnumForm(ISO_CODES)),
            _Prop(PropertyCode.EXPOSURE_BIAS_COMPENSATION, i16, 1, 0, 0, EnumForm(BIAS_CODES)),
            _Prop(PropertyCode.DATE_TIME, DataType.STR, 1, "", "", None),
            _Prop(PropertyCode.STILL_CAPTURE_MODE, u16, 1, 1, 1, EnumForm((1, 2, 0x8010))),
            # vendor properties, listed by GetVendorPropCodes only
            _Prop(EXPOSURE_TIME, u32, 1, nikon_time("1/125"), nikon_time("1/125"),
                  EnumForm(NIKON_TIMES)),
            _Prop(RECORDING_MEDIA, u8, 1, 1, 1, EnumForm((0, 1))),
            _Prop(LIVE_VIEW_STATUS, u8, 0, 0, 0, EnumForm((0, 1))),
            _Prop(LIVE_VIEW_PROHIBIT, u32, 0, 0, 0, None),
        ]  # fmt: skip
        return {p.code: p for p in props}

    #: property codes GetVendorPropCodes lists (not in DeviceInfo)
    VENDOR_PROPS = (EXPOSURE_TIME, RECORDING_MEDIA, LIVE_VIEW_STATUS, LIVE_VIEW_PROHIBIT)

    def device_info(self) -> DeviceInfo:
        """DeviceInfo: Nikon extension, standard properties, Nikon operations."""
        ops = (
            Op.GET_DEVICE_INFO, Op.OPEN_SESSION, Op.CLOSE_SESSION, Op.GET_STORAGE_IDS,
            Op.GET_STORAGE_INFO, Op.GET_NUM_OBJECTS, Op.GET_OBJECT_HANDLES,
            Op.GET_OBJECT_INFO, Op.GET_OBJECT, Op.GET_THUMB, Op.DELETE_OBJECT,
            Op.INITIATE_CAPTURE, Op.GET_DEVICE_PROP_DESC, Op.GET_DEVICE_PROP_VALUE,
            Op.SET_DEVICE_PROP_VALUE, Op.RESET_DEVICE_PROP_VALUE, Op.GET_PARTIAL_OBJECT,
            CAPTURE_SDRAM, AF_DRIVE, DEL_IMAGE_SDRAM, CHECK_EVENT, DEVICE_READY,
            GET_VENDOR_PROP_CODES, AF_CAPTURE_SDRAM, START_LIVE_VIEW, END_LIVE_VIEW,
            GET_LIVE_VIEW_IMG,
        )  # fmt: skip
        standard = tuple(c for c in self._props if c not in self.VENDOR_PROPS)
        return DeviceInfo(
            standard_version=100,
            vendor_extension_id=0x0A,
            vendor_extension_version=100,
            vendor_extension_desc="microsoft.com: 1.0",
            functional_mode=0,
            operations_supported=tuple(int(o) for o in ops),
            events_supported=(
                EventCode.OBJECT_ADDED,
                EventCode.STORE_FULL,
                EventCode.DEVICE_PROP_CHANGED,
                EventCode.CAPTURE_COMPLETE,
                OBJECT_ADDED_IN_SDRAM,
                CAPTURE_COMPLETE_SDRAM,
            ),
            device_properties_supported=tuple(int(c) for c in standard),
            capture_formats=(ObjectFormat.EXIF_JPEG, NEF),
            image_formats=(
                NEF,
                ObjectFormat.ASSOCIATION,
                ObjectFormat.SCRIPT,
                ObjectFormat.DPOF,
                ObjectFormat.EXIF_JPEG,
            ),
            manufacturer=self.vendor,
            model=self.model,
            device_version="V1.10",
            serial_number=self.serial,
        )

    @property
    def settings(self) -> ExposureSettings:
        """The exposure of the next shot: the marked time of 0xD100 (0 in bulb)."""
        with self._lock:
            code = int(self._props[PropertyCode.EXPOSURE_TIME].value)
            packed = int(self._props[EXPOSURE_TIME].value)
            t = 0.0 if code == BULB_500D else (packed >> 16) / (packed & 0xFFFF)
            return ExposureSettings(
                exposure_time_s=t,
                f_number=int(self._props[PropertyCode.F_NUMBER].value) / 100.0,
                iso=int(self._props[PropertyCode.EXPOSURE_INDEX].value),
            )

    def shot_formats(self) -> tuple[str, ...]:
        """File kinds from CompressionSetting, Nikon's table."""
        return COMPRESSION_FILES[int(self._props[PropertyCode.COMPRESSION_SETTING].value)]

    def _set_prop_value(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        reply = super()._set_prop_value(tid, p, data)
        if reply.code == Resp.OK:
            self._sync_times(p[0])
        return reply

    def turn_dial(self, code: int, value: object) -> None:
        """Change a property on the body (ExposureTime in either encoding stays in step)."""
        super().turn_dial(code, value)
        with self._lock:
            self._sync_times(code)

    def _sync_times(self, changed: int) -> None:
        std, nik = self._props[PropertyCode.EXPOSURE_TIME], self._props[EXPOSURE_TIME]
        if changed == PropertyCode.EXPOSURE_TIME and int(std.value) in SHUTTER_CODES:
            nik.value = NIKON_TIMES[SHUTTER_CODES.index(int(std.value))]
        elif changed == EXPOSURE_TIME:
            std.value = SHUTTER_CODES[NIKON_TIMES.index(int(nik.value))]

    # ------------------------------------------------------------------ events
    def post_nikon_event(self, code: int, param: int = 0) -> None:
        """Queue an event for CheckEvent 0x90C7."""
        with self._lock:
            self._nikon_events.append((int(code), int(param)))

    def _check_event(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        events, self._nikon_events = list(self._nikon_events), deque(maxlen=256)
        body = struct.pack("<H", len(events)) + b"".join(
            struct.pack("<HI", code, param) for code, param in events
        )
        return Reply(Resp.OK, data=body)

    # ------------------------------------------------------------------ handlers
    def _vendor_prop_codes(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        return Reply(Resp.OK, data=codec.pack_value(DataType.AUINT16, list(self.VENDOR_PROPS)))

    def _device_ready(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        return Reply(Resp.DEVICE_BUSY if (self._capturing or self.busy) else Resp.OK)

    def _capture_sdram(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if self._capturing:
            return Reply(Resp.DEVICE_BUSY)
        if int(self._props[PropertyCode.EXPOSURE_TIME].value) == BULB_500D:
            return Reply(0xA008)  # PTP_RC_NIKON_ShutterSpeedBulb
        self._sdram_next = SDRAM_HANDLE
        self._to_sdram = True
        self.start_shot(tid, self.settings, self.shot_formats())
        return Reply(Resp.OK)

    def _initiate_capture(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        self._to_sdram = False
        return super()._initiate_capture(tid, p, data)

    def _del_image_sdram(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if self.ram.pop(p[0], None) is None:
            return Reply(Resp.INVALID_OBJECT_HANDLE)
        return Reply(Resp.OK)

    def _start_live_view(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if int(self._props[LIVE_VIEW_PROHIBIT].value):
            return Reply(0xA004)  # PTP_RC_NIKON_InvalidStatus
        self._props[LIVE_VIEW_STATUS].value = 1
        return Reply(Resp.OK)

    def _end_live_view(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        self._props[LIVE_VIEW_STATUS].value = 0
        return Reply(Resp.OK)

    def _live_view_img(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if not int(self._props[LIVE_VIEW_STATUS].value):
            return Reply(NOT_LIVE_VIEW)
        jpeg = self.liveview_jpeg()
        header = bytearray(LIVE_VIEW_HEADER)
        struct.pack_into(">I", header, 0, len(jpeg))  # big-endian, as Nikon headers are
        return Reply(Resp.OK, data=bytes(header) + jpeg)

    # ------------------------------------------------------------------ shots
    def name_file(self, f: SimFile) -> SimFile:
        """Nikon names: ``DSC_nnnn.JPG`` and ``DSC_nnnn.NEF`` (format 0x3000)."""
        stem = "DSC_" + f.filename.rsplit(".", 1)[0].split("_", 1)[-1]
        if f.object_format == ObjectFormat.DNG:
            return dataclasses.replace(f, filename=f"{stem}.NEF", object_format=NEF)
        return dataclasses.replace(f, filename=f"{stem}.{f.filename.rsplit('.', 1)[1]}")

    def deliver(
        self, tid: int, files: list[SimFile], settings: ExposureSettings, index: int
    ) -> None:
        """Into SDRAM with ObjectAddedInSDRAM (or to the card after InitiateCapture)."""
        if not self._to_sdram:
            super().deliver(tid, files, settings, index)
            return
        stamp = self._now_string()
        for f in files:
            with self._lock:
                handle = self._sdram_next
                self._sdram_next += 1
            self._store(f, settings, index, stamp, handle=handle)
            if not self.faults.no_object_added:
                self.post_nikon_event(OBJECT_ADDED_IN_SDRAM, handle)
        if self.faults.busy_after_shot_s:
            self.busy_for(self.faults.busy_after_shot_s)

    def after_shot(self, tid: int) -> None:
        """CaptureCompleteRecInSdram after an SDRAM shot, else CaptureComplete."""
        if self._to_sdram:
            if not self.faults.no_object_added:
                self.post_nikon_event(CAPTURE_COMPLETE_SDRAM)
        else:
            super().after_shot(tid)

    _HANDLERS = {  # noqa: RUF012 - a fixed dispatch table
        **SimulatedCamera._HANDLERS,
        Op.SET_DEVICE_PROP_VALUE: _set_prop_value,
        Op.INITIATE_CAPTURE: _initiate_capture,
        CAPTURE_SDRAM: _capture_sdram,
        AF_CAPTURE_SDRAM: _capture_sdram,
        CHECK_EVENT: _check_event,
        DEVICE_READY: _device_ready,
        GET_VENDOR_PROP_CODES: _vendor_prop_codes,
        DEL_IMAGE_SDRAM: _del_image_sdram,
        START_LIVE_VIEW: _start_live_view,
        END_LIVE_VIEW: _end_live_view,
        GET_LIVE_VIEW_IMG: _live_view_img,
    }


__all__ = [
    "CAPTURE_SDRAM",
    "EXPOSURE_TIME",
    "NEF",
    "SDRAM_HANDLE",
    "SimulatedNikon",
    "nikon_time",
]
