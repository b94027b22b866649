"""The simulated PTP camera: the responder's state machine, independent of transport.

:class:`SimulatedCamera` answers ISO 15740 operations (``execute``) and posts events;
the pyusb backend (:mod:`simulators.ptp.usb`) and the PTP/IP server
(:mod:`simulators.ptp.ptpip`) carry its bytes, each with its own endpoint rules and
fault behaviour. Frames come from a pluggable :class:`~simulators.frames.FrameSource`.

Session rules (ISO 15740 9.2): GetDeviceInfo and OpenSession work outside a session;
every other operation then needs one (SessionNotOpen). OpenSession's session id must be
non-zero (InvalidParameter); a second OpenSession gets SessionAlreadyOpen with the open
id as parameter. Inside a session a transaction id must be larger than the previous
one (a repeated or older id gets InvalidTransactionID); gaps are tolerated, because an
initiator that cancelled a transaction moves on to the next id.

Capture (ISO 15740 10.4.14): InitiateCapture is answered OK at once; after the exposure
time and the processing time have passed on the clock the camera writes the files and
posts one ObjectAdded per file, then CaptureComplete, all carrying the InitiateCapture
transaction id. A second InitiateCapture while one is in progress gets DeviceBusy.

Image format: CompressionSetting 0x5004 (u8) uses Nikon's codes: 2 JPEG fine, 4 RAW
(DNG here), 7 RAW+JPEG (libgphoto2 names them only for Nikon bodies; for this camera,
vendor extension 0, gphoto2 lists them as "Unknown value 0002" and so on).
InitiateCapture's ObjectFormat parameter 0 means "as CompressionSetting says"; 0x3801
or 0x3811 asks for that one file.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import threading
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

from drivers.ptp import codec
from drivers.ptp.codec import DeviceInfo, DevicePropDesc, EnumForm, RangeForm
from drivers.ptp.constants import DataType, EventCode, ObjectFormat, PropertyCode
from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.constants import ResponseCode as Resp
from drivers.ptp.errors import PTPProtocolError
from simulators.clock import Clock
from simulators.frames import ExposureSettings, FrameSource, SimFile
from simulators.ptp.exposure import (
    F_NUMBER_CODES,
    ISO_CODES,
    SHUTTER_CODES,
    exposure_time_s,
    shutter_code,
)
from simulators.ptp.faults import Faults
from simulators.ptp.storage import (
    ALL_HANDLES,
    STORAGE_ID,
    Card,
    CardObject,
    ptp_datetime,
    sha256_hex,
)
from simulators.ptp.timing import USB2_BYTES_PER_S, Link
from simulators.world import World

if TYPE_CHECKING:
    from simulators.ptp.usb import SimUsbBackend

#: CompressionSetting codes (Nikon's, as libgphoto2 labels them) -> files per shot
IMAGE_FORMATS: dict[int, tuple[str, ...]] = {2: ("jpeg",), 4: ("dng",), 7: ("dng", "jpeg")}
#: ExposureProgramMode 0x500E: 1 = manual (the only mode; the simulator has no meter)
PROGRAM_MANUAL = 1

#: operations whose data phase goes from the initiator to the camera
DATA_OUT_OPERATIONS = frozenset({Op.SET_DEVICE_PROP_VALUE, Op.SEND_OBJECT_INFO, Op.SEND_OBJECT})

_SUPPORTED_OPS = (
    Op.GET_DEVICE_INFO,
    Op.OPEN_SESSION,
    Op.CLOSE_SESSION,
    Op.GET_STORAGE_IDS,
    Op.GET_STORAGE_INFO,
    Op.GET_NUM_OBJECTS,
    Op.GET_OBJECT_HANDLES,
    Op.GET_OBJECT_INFO,
    Op.GET_OBJECT,
    Op.GET_THUMB,
    Op.DELETE_OBJECT,
    Op.INITIATE_CAPTURE,
    Op.GET_DEVICE_PROP_DESC,
    Op.GET_DEVICE_PROP_VALUE,
    Op.SET_DEVICE_PROP_VALUE,
    Op.RESET_DEVICE_PROP_VALUE,
    Op.GET_PARTIAL_OBJECT,
)
_SUPPORTED_EVENTS = (
    EventCode.OBJECT_ADDED,
    EventCode.OBJECT_REMOVED,
    EventCode.DEVICE_PROP_CHANGED,
    EventCode.STORE_FULL,
    EventCode.DEVICE_RESET,
    EventCode.CAPTURE_COMPLETE,
)
_EVENT_QUEUE_LIMIT = 4096
#: bytes of ObjectInfo before its first string (ISO 15740 5.5.2: 15 fixed fields)
OBJECT_INFO_FIXED = 52


@dataclasses.dataclass(frozen=True)
class Reply:
    """The camera's answer to one operation.

    Attributes
    ----------
    code : int
        Response code.
    params : tuple of int
        Response parameters.
    data : bytes or memoryview or None
        Payload of the data-in phase (camera to initiator), None when there is none.
    """

    code: int
    params: tuple[int, ...] = ()
    data: bytes | memoryview | None = None


@dataclasses.dataclass(frozen=True)
class CapturedFile:
    """One file the camera wrote: what the initiator must get back byte for byte."""

    handle: int
    filename: str
    sha256: str
    size: int
    settings: ExposureSettings
    object_format: int
    frame_index: int


@dataclasses.dataclass
class _Prop:
    code: int
    datatype: int
    get_set: int
    default: object
    value: object
    form: RangeForm | EnumForm | None

    def desc(self) -> DevicePropDesc:
        return DevicePropDesc(
            self.code, self.datatype, self.get_set, self.default, self.value, self.form
        )

    def allows(self, value: object) -> bool:
        if isinstance(self.form, EnumForm):
            return value in self.form.values
        if isinstance(self.form, RangeForm) and isinstance(value, int):
            lo, hi, step = self.form.minimum, self.form.maximum, self.form.step
            return lo <= value <= hi and (step <= 0 or (value - lo) % step == 0)
        return True


class SimulatedCamera:
    """A still camera that speaks PTP (ISO 15740), for tests, benchmarks and demos.

    Parameters
    ----------
    world : World, optional
        Scene, rig pose and clock (a fresh :class:`World` on real time if None).
    frame_source : FrameSource, optional
        Renders each shot (:class:`~simulators.ptp.pattern.TestPatternSource` if None).
    clock : Clock, optional
        Simulated time (the world's clock if None).
    faults : Faults, optional
        Fault knobs (a fresh, disarmed set if None).
    vendor, model, serial : str
        DeviceInfo Manufacturer, Model and SerialNumber.
    link_bytes_per_s : float
        Modelled link bandwidth (USB 2.0 high speed: 35 MB/s).
    usb_max_packet : int
        wMaxPacketSize of the bulk endpoints (512 for high speed, 64 for full speed).
    processing_s : float
        Fixed time from the end of the exposure to the files being on the card.
    card_write_bytes_per_s : float
        Card write speed; adds ``bytes / speed`` to the processing time.
    card_capacity_bytes : int
        Size of the simulated card.
    """

    def __init__(
        self,
        world: World | None = None,
        *,
        frame_source: FrameSource | None = None,
        clock: Clock | None = None,
        faults: Faults | None = None,
        vendor: str = "hdrig",
        model: str = "SimCam 1",
        serial: str = "SIM0001",
        link_bytes_per_s: float = USB2_BYTES_PER_S,
        usb_max_packet: int = 512,
        processing_s: float = 0.25,
        card_write_bytes_per_s: float = 90e6,
        card_capacity_bytes: int = 32 * 1024**3,
    ) -> None:
        if clock is None:
            clock = world.clock if world is not None else Clock(1.0)
        self.world = world if world is not None else World(clock=clock)
        self.clock = clock
        if frame_source is None:
            from simulators.ptp.pattern import TestPatternSource

            frame_source = TestPatternSource()
        self.frame_source = frame_source
        self.faults = faults if faults is not None else Faults()
        self.vendor, self.model, self.serial = vendor, model, serial
        self.usb_max_packet = int(usb_max_packet)
        self.processing_s = float(processing_s)
        self.card_write_bytes_per_s = float(card_write_bytes_per_s)
        self.link = Link(clock, link_bytes_per_s, override=lambda: self.faults.link_override)
        self.card = Card(card_capacity_bytes)
        self.captured: list[CapturedFile] = []
        self.frame_count = 0

        self._lock = threading.RLock()
        self._session_id = 0
        self._last_tid = 0
        self._capturing = False
        self._capture_threads: list[threading.Thread] = []
        self._events: deque[tuple[int, int, tuple[int, ...]]] = deque(maxlen=_EVENT_QUEUE_LIMIT)
        self._event_cv = threading.Condition()
        self._base_time = _dt.datetime(2026, 1, 1, 12, 0, 0)
        self._base_clock = clock.now()
        self._busy_until = -1.0
        #: how many operations were answered DeviceBusy by a busy window
        self.busy_answers = 0
        #: objects held in camera RAM, not on the card (Canon PC transfer, Nikon SDRAM)
        self.ram: dict[int, CardObject] = {}
        #: every (operation, params) the camera executed, for sequence tests
        self.log: list[tuple[int, tuple[int, ...]]] = []
        self._liveview_frames = 0
        self._props = self._make_props()
        self._usb_backend: SimUsbBackend | None = None

    # ------------------------------------------------------------------ properties
    def _make_props(self) -> dict[int, _Prop]:
        u8, u16, u32 = DataType.UINT8, DataType.UINT16, DataType.UINT32
        jpeg_only = "dng" not in getattr(self.frame_source, "formats", ("jpeg", "dng"))
        formats = (2,) if jpeg_only else tuple(IMAGE_FORMATS)
        t = shutter_code("1/125")
        props = [
            _Prop(PropertyCode.BATTERY_LEVEL, u8, 0, 100, 100, RangeForm(0, 100, 1)),
            _Prop(PropertyCode.COMPRESSION_SETTING, u8, 1, 2, 2, EnumForm(formats)),
            _Prop(PropertyCode.F_NUMBER, u16, 1, 800, 800, EnumForm(F_NUMBER_CODES)),
            _Prop(PropertyCode.EXPOSURE_TIME, u32, 1, t, t, EnumForm(SHUTTER_CODES)),
            _Prop(PropertyCode.EXPOSURE_PROGRAM_MODE, u16, 0, 1, 1, EnumForm((PROGRAM_MANUAL,))),
            _Prop(PropertyCode.EXPOSURE_INDEX, u16, 1, 100, 100, EnumForm(ISO_CODES)),
            _Prop(PropertyCode.DATE_TIME, DataType.STR, 1, "", "", None),
        ]
        return {p.code: p for p in props}

    def property_value(self, code: int) -> object:
        """Current value of property ``code`` (for tests and the CLI)."""
        with self._lock:
            if code == PropertyCode.DATE_TIME:
                return self._now_string()
            return self._props[code].value

    def vendor_value(self, code: int) -> object:
        """Current value of property ``code`` in the body's own encoding (for tests).

        A vendor personality answers for its vendor properties (Canon Tv 0xD102...).
        """
        return self.property_value(code)

    def turn_dial(self, code: int, value: object) -> None:
        """Change a property on the camera body, as the photographer would.

        The camera then posts DevicePropChanged(code), as ISO 15740 asks for changes the
        initiator did not make. Raises ValueError for an unknown property or a value
        outside its enumeration or range.
        """
        with self._lock:
            prop = self._props.get(code)
            if prop is None or code == PropertyCode.DATE_TIME:
                raise ValueError(f"the simulated camera has no dial for property 0x{code:04X}")
            if not prop.allows(value):
                raise ValueError(f"{value!r} is not an allowed value of property 0x{code:04X}")
            prop.value = value
        self.post_event(EventCode.DEVICE_PROP_CHANGED, (code,))

    @property
    def settings(self) -> ExposureSettings:
        """The exposure the next shot will use (exact seconds of the ExposureTime code)."""
        with self._lock:
            return ExposureSettings(
                exposure_time_s=exposure_time_s(int(self._props[PropertyCode.EXPOSURE_TIME].value)),
                f_number=int(self._props[PropertyCode.F_NUMBER].value) / 100.0,
                iso=int(self._props[PropertyCode.EXPOSURE_INDEX].value),
            )

    def _now(self) -> _dt.datetime:
        return self._base_time + _dt.timedelta(seconds=self.clock.now() - self._base_clock)

    def _now_string(self) -> str:
        return ptp_datetime(self._now())

    # ------------------------------------------------------------------ device info
    def device_info(self) -> DeviceInfo:
        """The DeviceInfo dataset."""
        return DeviceInfo(
            standard_version=100,
            vendor_extension_id=0,
            vendor_extension_version=0,
            vendor_extension_desc="",
            functional_mode=0,
            operations_supported=tuple(int(o) for o in _SUPPORTED_OPS),
            events_supported=tuple(int(e) for e in _SUPPORTED_EVENTS),
            device_properties_supported=tuple(int(c) for c in self._props),
            capture_formats=(ObjectFormat.EXIF_JPEG, ObjectFormat.DNG),
            image_formats=(ObjectFormat.EXIF_JPEG, ObjectFormat.DNG, ObjectFormat.ASSOCIATION),
            manufacturer=self.vendor,
            model=self.model,
            device_version="1.0",
            serial_number=self.serial,
        )

    # ------------------------------------------------------------------ sessions
    @property
    def session_open(self) -> bool:
        """Whether a PTP session is open."""
        with self._lock:
            return self._session_id != 0

    @property
    def capturing(self) -> bool:
        """Whether a capture is between shutter release and CaptureComplete."""
        with self._lock:
            return self._capturing

    def reset(self) -> None:
        """What a device reset does: close the session, forget queued events."""
        with self._lock:
            self._session_id = 0
            self._last_tid = 0
        with self._event_cv:
            self._events.clear()

    # ------------------------------------------------------------------ events
    def post_event(self, code: int, params: Sequence[int] = (), transaction_id: int = 0) -> None:
        """Queue an event for the initiator (interrupt endpoint / PTP/IP event channel)."""
        with self._event_cv:
            self._events.append((int(code), int(transaction_id), tuple(int(p) for p in params)))
            self._event_cv.notify_all()

    def next_event(self, timeout_s: float | None) -> tuple[int, int, tuple[int, ...]] | None:
        """Pop the oldest event ``(code, transaction_id, params)``; wait up to ``timeout_s``.

        ``timeout_s`` is wall-clock seconds (the initiator's timeout); None waits forever.
        """
        with self._event_cv:
            if not self._events:
                self._event_cv.wait_for(lambda: bool(self._events), timeout=timeout_s)
            return self._events.popleft() if self._events else None

    def requeue_event(self, event: tuple[int, int, tuple[int, ...]]) -> None:
        """Put back an event a transport popped but could not deliver (it goes first)."""
        with self._event_cv:
            self._events.appendleft(event)
            self._event_cv.notify_all()

    def wake_event_waiters(self) -> None:
        """Wake threads blocked in :meth:`next_event` (on shutdown or unplug)."""
        with self._event_cv:
            self._event_cv.notify_all()

    # ------------------------------------------------------------------ operations
    #: operations whose data phase goes from the initiator to the camera
    data_out_operations: frozenset[int] = DATA_OUT_OPERATIONS
    #: operations answered DeviceBusy while the body is busy (writing to its card)
    busy_operations: frozenset[int] = frozenset({Op.INITIATE_CAPTURE})
    #: the personality name (``rig sim camera --vendor``)
    personality = "generic"

    def expects_data_out(self, op: int) -> bool:
        """Whether operation ``op`` is followed by a data phase from the initiator."""
        return op in self.data_out_operations

    def busy_for(self, seconds: float) -> None:
        """Answer DeviceBusy to :attr:`busy_operations` for ``seconds`` (simulated) from now."""
        with self._lock:
            self._busy_until = max(self._busy_until, self.clock.now() + float(seconds))

    @property
    def busy(self) -> bool:
        """Whether the body is inside a busy window now."""
        return self.clock.now() < self._busy_until

    def execute(
        self,
        op: int,
        transaction_id: int,
        params: Sequence[int] = (),
        data_out: bytes | None = None,
    ) -> Reply:
        """Carry out one operation and return the camera's reply.

        Parameters
        ----------
        op : int
            Operation code.
        transaction_id : int
            Transaction id of the request.
        params : sequence of int
            Up to five operation parameters (missing ones read as 0).
        data_out : bytes, optional
            The data phase the initiator sent, for operations that have one.
        """
        p = [*(int(x) for x in params), 0, 0, 0, 0, 0][:5]
        with self._lock:
            self.log.append((int(op), tuple(int(x) for x in params)))
            if op == Op.GET_DEVICE_INFO:
                if self.faults.take_busy(op):
                    return Reply(Resp.DEVICE_BUSY)
                return Reply(Resp.OK, data=self.device_info().pack())
            if op == Op.OPEN_SESSION:
                if self.faults.take_busy(op):
                    return Reply(Resp.DEVICE_BUSY)
                if self._session_id:
                    return Reply(Resp.SESSION_ALREADY_OPEN, (self._session_id,))
                if p[0] == 0:
                    return Reply(Resp.INVALID_PARAMETER)
                self._session_id, self._last_tid = p[0], transaction_id
                return Reply(Resp.OK)
            if not self._session_id:
                return Reply(Resp.SESSION_NOT_OPEN)
            if transaction_id <= self._last_tid:
                return Reply(Resp.INVALID_TRANSACTION_ID)
            self._last_tid = transaction_id
            if self.faults.take_busy(op):
                return Reply(Resp.DEVICE_BUSY)
            if op in self.busy_operations and self.clock.now() < self._busy_until:
                self.busy_answers += 1
                return Reply(Resp.DEVICE_BUSY)
            handler = self._HANDLERS.get(op)
            if handler is None:
                return Reply(Resp.OPERATION_NOT_SUPPORTED)
            return handler(self, transaction_id, p, data_out)

    # each handler: (self, tid, params[5], data_out) -> Reply
    def _close_session(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        self._session_id = 0
        self._last_tid = 0
        return Reply(Resp.OK)

    def _get_storage_ids(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        return Reply(Resp.OK, data=codec.pack_value(DataType.AUINT32, [STORAGE_ID]))

    def _get_storage_info(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] != STORAGE_ID:
            return Reply(Resp.INVALID_STORAGE_ID)
        return Reply(Resp.OK, data=self.card.storage_info(self._typical_file_bytes()).pack())

    def _storage_ok(self, storage_id: int) -> bool:
        return storage_id in (STORAGE_ID, ALL_HANDLES)

    def _parent_ok(self, parent: int) -> bool:
        if parent in (0, ALL_HANDLES):
            return True
        obj = self.card.get(parent)
        return obj is not None and obj.is_folder

    def _get_num_objects(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if not self._storage_ok(p[0]):
            return Reply(Resp.INVALID_STORAGE_ID)
        if not self._parent_ok(p[2]):
            return Reply(Resp.INVALID_PARENT_OBJECT)
        return Reply(Resp.OK, (len(self.card.handles(p[1], p[2])),))

    def _get_object_handles(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if not self._storage_ok(p[0]):
            return Reply(Resp.INVALID_STORAGE_ID)
        if not self._parent_ok(p[2]):
            return Reply(Resp.INVALID_PARENT_OBJECT)
        handles = self.card.handles(p[1], p[2])
        return Reply(Resp.OK, data=codec.pack_value(DataType.AUINT32, handles))

    def lookup(self, handle: int) -> CardObject | None:
        """The object with ``handle`` on the card or in camera RAM."""
        obj = self.card.get(handle)
        return obj if obj is not None else self.ram.get(handle)

    def _get_object_info(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        obj = self.lookup(p[0])
        if obj is None:
            return Reply(Resp.INVALID_OBJECT_HANDLE)
        data = obj.info().pack()
        short = self.faults.short_object_info
        if short == "fixed":
            data = data[:OBJECT_INFO_FIXED]
        elif short == "keywords":
            data = data[:-1]  # the empty Keywords string is the single byte 0x00
        return Reply(Resp.OK, data=data)

    def _get_object(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        obj = self.lookup(p[0])
        if obj is None or obj.is_folder:
            return Reply(Resp.INVALID_OBJECT_HANDLE)
        return Reply(Resp.OK, data=memoryview(obj.data))

    def _get_partial_object(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        obj = self.lookup(p[0])
        if obj is None or obj.is_folder:
            return Reply(Resp.INVALID_OBJECT_HANDLE)
        offset, max_bytes = p[1], p[2]
        if offset > len(obj.data):
            return Reply(Resp.INVALID_PARAMETER)
        end = len(obj.data) if max_bytes == ALL_HANDLES else min(len(obj.data), offset + max_bytes)
        chunk = memoryview(obj.data)[offset:end]
        return Reply(Resp.OK, (len(chunk),), data=chunk)

    def _get_thumb(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        obj = self.lookup(p[0])
        if obj is None:
            return Reply(Resp.INVALID_OBJECT_HANDLE)
        if not obj.thumbnail:
            return Reply(Resp.NO_THUMBNAIL_PRESENT)
        return Reply(Resp.OK, data=obj.thumbnail)

    def _delete_object(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        if p[0] in self.ram:
            del self.ram[p[0]]
            return Reply(Resp.OK)
        if p[0] != ALL_HANDLES:
            obj = self.card.get(p[0])
            if obj is None:
                return Reply(Resp.INVALID_OBJECT_HANDLE)
            if obj.is_folder:
                return Reply(Resp.OBJECT_WRITE_PROTECTED)
        self.card.delete(p[0], p[1])
        return Reply(Resp.OK)

    def _get_prop_desc(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        prop = self._props.get(p[0])
        if prop is None:
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        desc = prop.desc()
        if prop.code == PropertyCode.DATE_TIME:
            desc = dataclasses.replace(desc, current_value=self._now_string())
        return Reply(Resp.OK, data=desc.pack())

    def _get_prop_value(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        prop = self._props.get(p[0])
        if prop is None:
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        value = self._now_string() if prop.code == PropertyCode.DATE_TIME else prop.value
        return Reply(Resp.OK, data=codec.pack_value(prop.datatype, value))

    def _set_prop_value(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        prop = self._props.get(p[0])
        if prop is None:
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        if prop.get_set != 1:
            return Reply(Resp.ACCESS_DENIED)
        if data is None:
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        try:
            value, end = codec.unpack_value(prop.datatype, data, field="SetDevicePropValue")
        except PTPProtocolError:
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        if end != len(data):
            return Reply(Resp.INVALID_DEVICE_PROP_FORMAT)
        if prop.code == PropertyCode.DATE_TIME:
            return self._set_clock(str(value))
        if not prop.allows(value):
            return Reply(Resp.INVALID_DEVICE_PROP_VALUE)
        prop.value = value
        return Reply(Resp.OK)

    def _set_clock(self, text: str) -> Reply:
        try:
            when = _dt.datetime.strptime(text[:15], "%Y%m%dT%H%M%S")
        except ValueError:
            return Reply(Resp.INVALID_DEVICE_PROP_VALUE)
        self._base_time, self._base_clock = when, self.clock.now()
        return Reply(Resp.OK)

    def _reset_prop_value(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        prop = self._props.get(p[0])
        if prop is None:
            return Reply(Resp.DEVICE_PROP_NOT_SUPPORTED)
        if prop.get_set != 1:
            return Reply(Resp.ACCESS_DENIED)
        prop.value = prop.default
        return Reply(Resp.OK)

    # ------------------------------------------------------------------ capture
    def _typical_file_bytes(self) -> int:
        sizes = [c.size for c in self.captured[-8:]]
        return max(1, sum(sizes) // len(sizes)) if sizes else 8 * 1024**2

    def _initiate_capture(self, tid: int, p: list[int], data: bytes | None) -> Reply:
        storage, fmt = p[0], p[1]
        if storage not in (0, STORAGE_ID):
            return Reply(Resp.INVALID_STORAGE_ID)
        if fmt == 0:
            formats = self.shot_formats()
        elif fmt == ObjectFormat.EXIF_JPEG:
            formats = ("jpeg",)
        elif fmt == ObjectFormat.DNG and 4 in self._compression_choices():
            formats = ("dng",)
        else:
            return Reply(Resp.INVALID_OBJECT_FORMAT_CODE)
        if self._capturing:
            return Reply(Resp.DEVICE_BUSY)
        if self.card.free_bytes < self._typical_file_bytes() * len(formats):
            self.post_event(EventCode.STORE_FULL, (STORAGE_ID,), tid)
            return Reply(Resp.STORE_FULL)
        self.start_shot(tid, self.settings, formats)
        return Reply(Resp.OK)

    def start_shot(
        self,
        tid: int,
        settings: ExposureSettings,
        formats: tuple[str, ...],
        open_s: float | None = None,
    ) -> None:
        """Release the shutter: expose, write and announce on a worker thread.

        The caller holds the lock and has checked that no capture is in progress.
        """
        self._capturing = True
        index = self.frame_count
        self.frame_count += 1
        worker = threading.Thread(
            target=self._expose,
            args=(tid, settings, index, formats, open_s),
            name=f"simcam-{self.personality}-capture-{index}",
            daemon=True,
        )
        self._capture_threads = [t for t in self._capture_threads if t.is_alive()]
        self._capture_threads.append(worker)
        worker.start()

    def shot_formats(self) -> tuple[str, ...]:
        """File kinds the next shot writes, from CompressionSetting 0x5004."""
        return IMAGE_FORMATS[int(self._props[PropertyCode.COMPRESSION_SETTING].value)]

    def _compression_choices(self) -> tuple[int, ...]:
        form = self._props[PropertyCode.COMPRESSION_SETTING].form
        return form.values if isinstance(form, EnumForm) else ()

    def _expose(
        self,
        tid: int,
        settings: ExposureSettings,
        index: int,
        formats: tuple[str, ...],
        open_s: float | None = None,
    ) -> None:
        """Expose, write and announce one shot (on a worker thread).

        ``open_s`` is how long the shutter is still to stay open (the exposure time
        when None; 0 for a bulb shot whose shutter was already open).
        """
        try:
            # the pose is read once, when the shutter opens (FrameSource contract)
            files = self.frame_source.capture(
                settings, self.world, frame_index=index, formats=formats
            )
            files = [self.name_file(f) for f in files]
            self.clock.sleep(settings.exposure_time_s if open_s is None else open_s)
            total = sum(len(f.data) for f in files)
            self.clock.sleep(self.processing_s + total / self.card_write_bytes_per_s)
            self.deliver(tid, files, settings, index)
        finally:
            with self._lock:
                self._capturing = False
        self.after_shot(tid)

    def name_file(self, f: SimFile) -> SimFile:
        """The file as this body names and labels it (a vendor renames its RAW)."""
        return f

    def deliver(
        self, tid: int, files: list[SimFile], settings: ExposureSettings, index: int
    ) -> None:
        """Write the shot's files and tell the initiator (standard: ObjectAdded each)."""
        stamp = self._now_string()
        added = [self._store(f, settings, index, stamp) for f in files]
        if not self.faults.no_object_added:
            for handle in added:
                self.post_event(EventCode.OBJECT_ADDED, (handle,), tid)

    def after_shot(self, tid: int) -> None:
        """After the files are written (standard: CaptureComplete)."""
        if not self.faults.no_object_added:
            self.post_event(EventCode.CAPTURE_COMPLETE, (), tid)

    def _store(
        self,
        f: SimFile,
        settings: ExposureSettings,
        index: int,
        stamp: str,
        *,
        handle: int | None = None,
        record: bool = True,
    ) -> int:
        """Put a shot's file on the card (or, with ``handle``, into camera RAM).

        ``record=False`` keeps it out of :attr:`captured` (a second copy of a file
        already recorded, such as the RAM copy of a shot also written to the card).
        """
        if handle is None:
            obj = self.card.add_file(
                f.filename, f.data, f.object_format, thumbnail=f.thumbnail, captured_at=stamp
            )
        else:
            obj = CardObject(
                handle, 0, f.filename, f.object_format, bytes(f.data), f.thumbnail, stamp
            )
            obj.storage_id = 0
            self.ram[handle] = obj
        if record:
            self.record_capture(obj.handle, f, settings, index)
        return obj.handle

    def record_capture(
        self, handle: int, f: SimFile, settings: ExposureSettings, index: int
    ) -> None:
        """Note a written file in :attr:`captured` (what the initiator must get back)."""
        with self._lock:
            self.captured.append(
                CapturedFile(
                    handle,
                    f.filename,
                    sha256_hex(f.data),
                    len(f.data),
                    settings,
                    f.object_format,
                    index,
                )
            )

    def liveview_jpeg(self, max_width: int = 960) -> bytes:
        """One live-view frame: a JPEG of what the sensor sees now, at most ``max_width``.

        It is exposed at the current settings like a shot (noise from its own frame
        counter), but nothing is stored, counted or announced, and no ground truth is
        written.
        """
        import copy

        import cv2
        import numpy as np

        source = self.frame_source
        if getattr(source, "truth_dir", None) is not None:
            source = copy.copy(source)
            source.truth_dir = None  # type: ignore[attr-defined]
        with self._lock:
            self._liveview_frames += 1
            index = 1_000_000 + self._liveview_frames
            settings = self.settings
        if settings.exposure_time_s <= 0:  # bulb: preview at 1/30 s
            settings = ExposureSettings(1 / 30, settings.f_number, settings.iso)
        files = source.capture(settings, self.world, frame_index=index, formats=("jpeg",))
        jpeg = bytes(files[0].data)
        img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        if img is None or img.shape[1] <= max_width:
            return jpeg
        h = max(1, round(img.shape[0] * max_width / img.shape[1]))
        small = cv2.resize(img, (max_width, h), interpolation=cv2.INTER_AREA)
        ok, enc = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 85])
        return enc.tobytes() if ok else jpeg

    def store_file(self, file: SimFile) -> int:
        """Put a file on the card as if shot earlier (no event); return its handle."""
        return self._store(file, self.settings, -1, self._now_string())

    def wait_idle(self, timeout_s: float = 30.0) -> None:
        """Block until every capture in flight has finished (for tests and shutdown)."""
        for t in list(self._capture_threads):
            t.join(timeout_s)

    # ------------------------------------------------------------------ transports
    def usb_backend(self, *, kernel_driver_active: bool = False) -> SimUsbBackend:
        """The pyusb backend presenting this camera (one per camera, made on first use).

        ``usb.core.find(backend=cam.usb_backend())`` finds it. ``kernel_driver_active``
        makes the interface start with a kernel driver bound (detach it first).
        """
        from simulators.ptp.usb import SimUsbBackend

        with self._lock:
            if self._usb_backend is None:
                self._usb_backend = SimUsbBackend(self, kernel_driver_active=kernel_driver_active)
            return self._usb_backend

    def replug(self) -> None:
        """Plug the USB device back in after a drop (it re-enumerates with a new address)."""
        self.usb_backend().replug()

    _HANDLERS = {  # noqa: RUF012 - a fixed dispatch table
        Op.CLOSE_SESSION: _close_session,
        Op.GET_STORAGE_IDS: _get_storage_ids,
        Op.GET_STORAGE_INFO: _get_storage_info,
        Op.GET_NUM_OBJECTS: _get_num_objects,
        Op.GET_OBJECT_HANDLES: _get_object_handles,
        Op.GET_OBJECT_INFO: _get_object_info,
        Op.GET_OBJECT: _get_object,
        Op.GET_THUMB: _get_thumb,
        Op.DELETE_OBJECT: _delete_object,
        Op.INITIATE_CAPTURE: _initiate_capture,
        Op.GET_DEVICE_PROP_DESC: _get_prop_desc,
        Op.GET_DEVICE_PROP_VALUE: _get_prop_value,
        Op.SET_DEVICE_PROP_VALUE: _set_prop_value,
        Op.RESET_DEVICE_PROP_VALUE: _reset_prop_value,
        Op.GET_PARTIAL_OBJECT: _get_partial_object,
    }


__all__ = [
    "DATA_OUT_OPERATIONS",
    "IMAGE_FORMATS",
    "CapturedFile",
    "Reply",
    "SimulatedCamera",
]
