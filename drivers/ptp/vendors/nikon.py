"""Nikon bodies: capture to SDRAM, DeviceReady, CheckEvent, Nikon's vendor properties.

Every fact here is from libgphoto2 ``camlibs/ptp2``: codes from ``ptp.h``
(``PTP_OC_NIKON_*``, ``PTP_EC_Nikon_*``, ``PTP_DPC_NIKON_*``, ``PTP_RC_NIKON_*``), the
capture sequence of ``library.c`` ``camera_nikon_capture``, the event read of ``ptp.c``
``ptp_check_event`` / ``ptp_nikon_check_event``, the vendor property list of
``library.c`` ``fixup_cached_deviceinfo`` (GetVendorPropCodes) and the value tables of
``config.c`` (``_get_Nikon_ShutterSpeed``, ``compressionsetting``).

Session set-up (:meth:`NikonVendor.prepare`): GetVendorPropCodes 0x90CA (a u16 array)
names the vendor properties the body has beyond DeviceInfo's list. Exposure time is
then read and set as ExposureTime 0xD100, ``numerator << 16 | denominator`` (exact
marked times: 1/60 s is 1/60, not 0x500D's 0.0167 s); without 0xD100 the standard
0x500D (0.1 ms units) is used. F-number, ISO and exposure compensation are the
standard 0x5007, 0x500F and 0x5010; the image format is CompressionSetting 0x5004
with Nikon's values (:data:`COMPRESSION`).

Capture (:meth:`NikonVendor.trigger`, :meth:`NikonVendor.poll_events`):
InitiateCaptureRecInSdram 0x90C0 with parameter 0xFFFFFFFF, which releases without
autofocus (focus must not move inside a bracket; libgphoto2 uses AfCaptureSDRAM 0x90CB
only when asked to autofocus). The body answers DeviceReady 0x90C8 with DeviceBusy
until the shot is in its RAM and announces each file with ObjectAddedInSDRAM 0xC101
(its parameter is the handle; 0 means 0xFFFF0001). Events are read with CheckEvent
0x90C7 (``u16 count``, then ``u16 code, u32 parameter`` per event) when the body lists
it, else from the interrupt endpoint / PTP/IP event channel. A shot is complete when
DeviceReady answers OK and its files were announced; it is read with GetObjectInfo and
GetObject and freed with DeleteObject, as libgphoto2 does. A body that answers
DeviceReady OK but announces nothing within :data:`ADDED_GRACE` seconds is asked for
GetObjectInfo(0xFFFF0001) directly.

Live view (``library.c`` ``camera_capture_preview``): LiveViewProhibitCondition 0xD1A4
must be 0; StartLiveView 0x9201 then DeviceReady until OK; GetLiveViewImg 0x9203
returns a model-dependent header followed by the JPEG, found by its start marker;
NotLiveView 0xA00B means live view stopped; EndLiveView 0x9202 ends it.

NEF files have no PTP format code; Nikon bodies report them as 0x3000 (Undefined),
which is why their capture formats read "JPEG Undefined Type"
(``cameras/nikon-zf.txt``).
"""

from __future__ import annotations

import logging
from fractions import Fraction
from typing import TYPE_CHECKING, Any

from drivers.ptp.codec import DeviceInfo, DevicePropDesc, Reader
from drivers.ptp.constants import DataType, EventCode, ObjectFormat, PropertyCode
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.transport import BytesSink, Event
from drivers.ptp.vendors.generic import (
    BULB,
    STANDARD_PROPERTIES,
    GenericVendor,
    LiveViewUnsupported,
    PropertySpec,
    format_exposure_time,
    named_spec,
    parse_exposure_time,
)
from rig.errors import DeviceTimeout, LimitError, RigError

if TYPE_CHECKING:
    from drivers.ptp.session import Session
    from drivers.ptp.transport import DataSink

log = logging.getLogger("drivers.ptp.vendors.nikon")

# libgphoto2 ptp.h PTP_OC_NIKON_*
CAPTURE_SDRAM = 0x90C0  # InitiateCaptureRecInSdram
AF_CAPTURE_SDRAM = 0x90CB
CHECK_EVENT = 0x90C7
DEVICE_READY = 0x90C8
GET_VENDOR_PROP_CODES = 0x90CA
START_LIVE_VIEW = 0x9201
END_LIVE_VIEW = 0x9202
GET_LIVE_VIEW_IMG = 0x9203

NAMES: dict[int, str] = {
    CAPTURE_SDRAM: "Nikon InitiateCaptureRecInSdram",
    AF_CAPTURE_SDRAM: "Nikon AfCaptureSDRAM",
    CHECK_EVENT: "Nikon CheckEvent",
    DEVICE_READY: "Nikon DeviceReady",
    GET_VENDOR_PROP_CODES: "Nikon GetVendorPropCodes",
    START_LIVE_VIEW: "Nikon StartLiveView",
    END_LIVE_VIEW: "Nikon EndLiveView",
    GET_LIVE_VIEW_IMG: "Nikon GetLiveViewImg",
}

# ptp.h PTP_EC_Nikon_*
EC_OBJECT_ADDED_IN_SDRAM = 0xC101
EC_CAPTURE_COMPLETE_SDRAM = 0xC102

# ptp.h PTP_DPC_NIKON_*
EXPOSURE_TIME = 0xD100
LIVE_VIEW_STATUS = 0xD1A2
LIVE_VIEW_PROHIBIT = 0xD1A4

# ptp.h PTP_RC_NIKON_*
RC_INVALID_STATUS = 0xA004
RC_SHUTTER_SPEED_BULB = 0xA008
RC_NOT_LIVE_VIEW = 0xA00B

#: LiveViewProhibitCondition bits (library.c camera_capture_preview, Nikon)
PROHIBIT_BITS: dict[int, str] = {
    2: "sequence error", 4: "the shutter button is fully pressed",
    5: "minimum aperture warning", 9: "TTL error", 12: "an SDRAM image is not yet read",
    14: "recording to a card, but no card or a protected one",
    15: "a shot is being processed", 17: "temperature too high", 18: "card protected",
    19: "card error", 20: "card unformatted", 21: "bulb warning", 22: "mirror up",
    24: "the lens is retracting", 31: "the exposure program is not P/A/S/M",
}  # fmt: skip
#: first SDRAM object handle (library.c camera_nikon_capture)
SDRAM_HANDLE = 0xFFFF0001
#: release parameter meaning "no autofocus" (library.c: ptp_nikon_capture(params, 0xffffffff))
NO_AF = 0xFFFFFFFF
#: NEF: no PTP format code, reported as Undefined 0x3000
NEF = int(ObjectFormat.UNDEFINED)
#: seconds to wait for ObjectAddedInSDRAM after DeviceReady says OK before asking directly
ADDED_GRACE = 1.0

#: config.c compressionsetting, Nikon rows: CompressionSetting 0x5004 values
COMPRESSION: dict[int, str] = {
    0: "JPEG Basic",
    1: "JPEG Normal",
    2: "JPEG Fine",
    4: "NEF (Raw)",
    5: "NEF+Basic",
    6: "NEF+Normal",
    7: "NEF+Fine",
}
_COMPRESSION_ALIASES = {"jpeg": "JPEG Fine", "raw": "NEF (Raw)", "nef": "NEF (Raw)",
                        "raw+jpeg": "NEF+Fine", "nef+jpeg": "NEF+Fine"}  # fmt: skip
#: 0xD100 special values (config.c _get_Nikon_ShutterSpeed callers: bulb, x200, time)
_SPECIAL_TIMES = {0xFFFFFFFF: BULB, 0xFFFFFFFE: "x200", 0xFFFFFFFD: "time"}


def decode_nikon_time(value: int) -> Fraction | str:
    """ExposureTime 0xD100 -> exact seconds (``numerator << 16 | denominator``) or a name."""
    value = int(value)
    if value in _SPECIAL_TIMES:
        return _SPECIAL_TIMES[value]
    num, den = value >> 16, value & 0xFFFF
    if not num or not den:
        return f"0x{value:08X}"
    return Fraction(num, den)


def encode_nikon_time(seconds: Any) -> int:
    """Seconds -> ``numerator << 16 | denominator`` (denominator at most 65535)."""
    t = Fraction(seconds).limit_denominator(0xFFFF)
    return (min(t.numerator, 0xFFFF) << 16) | t.denominator


def _stops(a: Any, b: Any) -> float:
    import math

    return abs(math.log2(float(a) / float(b)))


NIKON_EXPOSURE_TIME = PropertySpec(
    "exposure_time", EXPOSURE_TIME, "Exposure time", decode_nikon_time,
    parse_exposure_time, format_exposure_time, _stops, encode_nikon_time,
)  # fmt: skip
IMAGE_FORMAT = named_spec(
    "image_format", PropertyCode.COMPRESSION_SETTING, "Image format", COMPRESSION,
    _COMPRESSION_ALIASES,
)  # fmt: skip


def parse_check_event(data: bytes | memoryview) -> list[Event]:
    """CheckEvent 0x90C7 data: u16 count, then per event u16 code and u32 parameter.

    ptp.c ``ptp_unpack_Nikon_EC``: a count that needs more bytes than the data holds is
    a protocol error naming the field.
    """
    r = Reader(data, what="Nikon CheckEvent")
    if r.remaining() == 0:
        return []
    count = r.u16("count")
    if count * 6 > r.remaining():
        raise PTPProtocolError(
            f"Nikon CheckEvent: {count} events need {count * 6} bytes, {r.remaining()} remain",
            field="CheckEvent.count",
        )
    return [Event(r.u16(f"event[{i}].code"), 0, (r.u32(f"event[{i}].param"),))
            for i in range(count)]  # fmt: skip


def live_view_jpeg(data: bytes | memoryview) -> bytes:
    """The JPEG of GetLiveViewImg data: from the start marker to the last end marker."""
    buf = bytes(data)
    start = buf.find(b"\xff\xd8\xff")
    if start < 0:
        raise PTPProtocolError(
            f"Nikon live view: no JPEG start marker in {len(buf)} bytes",
            field="GetLiveViewImg.data",
        )
    end = buf.rfind(b"\xff\xd9")
    return buf[start : end + 2] if end > start else buf[start:]


def matches(info: DeviceInfo) -> bool:
    """A Nikon body with SDRAM capture, or InitiateCapture with DeviceReady."""
    ops = set(info.operations_supported)
    return CAPTURE_SDRAM in ops or {0x100E, DEVICE_READY} <= ops


def make(info: DeviceInfo) -> NikonVendor:
    """The Nikon module for ``info``."""
    return NikonVendor(info)


class NikonVendor(GenericVendor):
    """Nikon capture to SDRAM (see the module doc for every operation and event)."""

    name = "Nikon"
    key = "nikon"
    event_poll_interval = 0.05
    names = NAMES

    def __init__(self, info: DeviceInfo) -> None:
        super().__init__(info, maker="Nikon")
        self.vendor_props: frozenset[int] = frozenset()
        self._sdram = self.supports(CAPTURE_SDRAM)
        # standard body events (ObjectAdded) drive a card capture; SDRAM shots are
        # announced by ObjectAddedInSDRAM and gated by DeviceReady
        self.polls_handles = not self._sdram
        self.reports_capture_complete = not self._sdram and self.reports_capture_complete
        self._waiting = False
        self._announced: list[int] = []
        self._ready_at: float | None = None
        self._expected: int | None = None
        self._in_ram: set[int] = set()
        self._live = False
        self._setup_properties()

    def _all_props(self) -> set[int]:
        return {*self.info.device_properties_supported, *self.vendor_props}

    def _setup_properties(self) -> None:
        have = self._all_props()
        props = {k: s for k, s in STANDARD_PROPERTIES.items() if s.code in have}
        if EXPOSURE_TIME in have:
            props["exposure_time"] = NIKON_EXPOSURE_TIME
        if PropertyCode.COMPRESSION_SETTING in have:
            props["image_format"] = IMAGE_FORMAT
        self.properties = props

    # ------------------------------------------------------------------ session
    def prepare(self, session: Session) -> None:
        """GetVendorPropCodes 0x90CA: the vendor properties beyond DeviceInfo's list."""
        session.busy_backoff_max = 0.05
        if self.supports(GET_VENDOR_PROP_CODES):
            _, data = session.request(GET_VENDOR_PROP_CODES)
            codes = Reader(data, what="Nikon GetVendorPropCodes").array(
                DataType.UINT16, "property_codes"
            )
            self.vendor_props = frozenset(int(c) for c in codes)
            self._setup_properties()

    # ------------------------------------------------------------------ events
    def _check_event(self, session: Session) -> list[Event]:
        if not self.supports(CHECK_EVENT):
            return []
        _, data = session.request(CHECK_EVENT)
        return parse_check_event(data)

    def _device_ready(self, session: Session) -> bool:
        response = session.transact(DEVICE_READY, check=False)
        if response.code == 0x2001:
            return True
        if response.code == 0x2019:
            return False
        raise session.error(response, DEVICE_READY)

    # ------------------------------------------------------------------ capture
    def files_per_shot(self) -> int | None:
        """Files of the shot in progress (NEF+JPEG: 2), read before the release."""
        return self._expected

    def trigger(self, session: Session, object_format: int = 0) -> None:
        """InitiateCaptureRecInSdram(0xFFFFFFFF): release without autofocus, into RAM.

        A body without it gets the standard InitiateCapture (to its card).
        ``object_format`` is not used: a Nikon body writes what CompressionSetting says.
        """
        if not self._sdram:
            super().trigger(session, object_format)
            return
        self._expected = None
        if PropertyCode.COMPRESSION_SETTING in self._all_props():
            value = session.get_prop_value(PropertyCode.COMPRESSION_SETTING, DataType.UINT8)
            self._expected = 2 if int(value) >= 5 else 1
        stale = self._check_event(session)
        if stale:
            log.debug("%s: %d stale Nikon events before the release", session.device, len(stale))
        self._announced, self._ready_at, self._waiting = [], None, True
        response = session.transact(CAPTURE_SDRAM, (NO_AF,), idempotent=False, check=False)
        if response.code == RC_SHUTTER_SPEED_BULB:
            self._waiting = False
            raise LimitError(
                f"camera {session.device} is set to bulb, which a remote release cannot "
                "time; set an exposure time"
            )
        if response.code != 0x2001:
            self._waiting = False
            raise session.error(response, CAPTURE_SDRAM)

    def poll_events(self, session: Session, pushed: list[Event]) -> list[Event]:
        """CheckEvent and DeviceReady; the shot's files once the body is ready."""
        if not self._waiting:
            return pushed
        passed = []
        for ev in [*pushed, *self._check_event(session)]:
            if ev.code == EC_OBJECT_ADDED_IN_SDRAM:
                handle = (ev.params[0] if ev.params else 0) or SDRAM_HANDLE
                if handle not in self._announced:
                    self._announced.append(handle)
            elif ev.code in (EC_CAPTURE_COMPLETE_SDRAM, EventCode.OBJECT_ADDED):
                log.debug("%s: %s during an SDRAM capture", session.device, ev.name)
            else:
                passed.append(ev)
        if not self._device_ready(session):
            return passed
        clock = session.clock
        if self._ready_at is None:
            self._ready_at = clock.now()
        enough = self._expected is not None and len(self._announced) >= self._expected
        late = clock.now() - self._ready_at >= ADDED_GRACE
        if not self._announced and late:
            self._announced = self._probe(session)
        if self._announced and (enough or late or self._expected is None):
            self._waiting = False
            self._in_ram.update(self._announced)
            return passed + [Event(EventCode.OBJECT_ADDED, 0, (h,)) for h in self._announced]
        return passed

    def _probe(self, session: Session) -> list[int]:
        """Ask for 0xFFFF0001 when the body never said a file arrived."""
        try:
            session.get_object_info(SDRAM_HANDLE)
        except RigError:
            raise DeviceTimeout(
                f"camera {session.device} is ready but announced no file and holds none "
                "in its RAM; check that it fired (card, battery, mode dial) and retry"
            ) from None
        log.warning(
            "%s: no ObjectAddedInSDRAM; found the shot at 0x%08X", session.device, SDRAM_HANDLE
        )
        return [SDRAM_HANDLE]

    def download(self, session: Session, handle: int, sink: DataSink, size: int) -> None:
        """GetObject (0x1009), from SDRAM or the card."""
        session.get_object(handle, sink, size=size)

    def finish_download(self, session: Session, handle: int) -> None:
        """DeleteObject frees a shot held in SDRAM once it is on disk (library.c)."""
        if handle not in self._in_ram:
            return
        self._in_ram.discard(handle)
        try:
            session.delete_object(handle)
        except RigError as exc:  # the file is safe; the body reuses the slot anyway
            log.warning("%s: freeing SDRAM object 0x%08X failed: %s", session.device, handle, exc)

    def delete(self, session: Session, handle: int) -> None:
        """DeleteObject for a card file; an SDRAM shot is already freed by its download."""
        if handle >= SDRAM_HANDLE and handle not in self._in_ram:
            return
        session.delete_object(handle)

    def raw_format(self, info: DeviceInfo) -> int:
        """NEF, which Nikon bodies report as 0x3000 (Undefined)."""
        return NEF

    def capabilities(self) -> dict[str, Any]:
        """Exposure, SDRAM capture, NEF, live view by StartLiveView / GetLiveViewImg."""
        return {
            "exposure": sorted(self.properties),
            "capture": self._sdram or self.supports(0x100E),
            "raw": "NEF (0x3000)",
            "liveview": self.supports(START_LIVE_VIEW) and self.supports(GET_LIVE_VIEW_IMG),
        }

    # ------------------------------------------------------------------ live view
    def liveview_start(self, session: Session) -> None:
        """StartLiveView 0x9201 after checking LiveViewProhibitCondition 0xD1A4."""
        if not (self.supports(START_LIVE_VIEW) and self.supports(GET_LIVE_VIEW_IMG)):
            raise LiveViewUnsupported(
                f"camera {session.device} lists no StartLiveView / GetLiveViewImg"
            )
        if LIVE_VIEW_PROHIBIT in self._all_props():
            why = int(session.get_prop_value(LIVE_VIEW_PROHIBIT, DataType.UINT32))
            if why:
                said = [text for bit, text in PROHIBIT_BITS.items() if why & (1 << bit)]
                raise LiveViewUnsupported(
                    f"camera {session.device} refuses live view now: "
                    f"{'; '.join(said) or 'reason not named'} (prohibit condition 0x{why:08X})"
                )
        response = session.transact(START_LIVE_VIEW, check=False)
        if response.code not in (0x2001, 0x2019):
            raise session.error(response, START_LIVE_VIEW)
        self._live = True
        clock = session.clock
        deadline = clock.now() + 5.0
        while not self._device_ready(session):
            if clock.now() > deadline:
                raise DeviceTimeout(f"camera {session.device}: live view did not start")
            clock.sleep(0.05)

    def liveview_frame(self, session: Session) -> bytes:
        """GetLiveViewImg 0x9203: the JPEG after the header (restarts once if stopped)."""
        for attempt in range(2):
            sink = BytesSink()
            response = session.transact(GET_LIVE_VIEW_IMG, sink=sink, check=False)
            if response.code == 0x2001:
                return live_view_jpeg(sink.data)
            if response.code == RC_NOT_LIVE_VIEW and attempt == 0:
                self.liveview_start(session)
                continue
            raise session.error(response, GET_LIVE_VIEW_IMG)
        raise AssertionError("unreachable")

    def liveview_stop(self, session: Session) -> None:
        """EndLiveView 0x9202 (when this module started live view)."""
        if self._live and self.supports(END_LIVE_VIEW):
            self._live = False
            session.transact(END_LIVE_VIEW, check=False)

    def read_desc(self, session: Session, spec: PropertySpec) -> DevicePropDesc:
        """GetDevicePropDesc (vendor properties included)."""
        return session.get_prop_desc(spec.code)


__all__ = [
    "COMPRESSION",
    "NEF",
    "NIKON_EXPOSURE_TIME",
    "NikonVendor",
    "decode_nikon_time",
    "encode_nikon_time",
    "live_view_jpeg",
    "make",
    "matches",
    "parse_check_event",
]
