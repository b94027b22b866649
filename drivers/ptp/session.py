"""PTP sessions: transactions, typed responses, events, timeouts and recovery.

A :class:`Session` runs ISO 15740 transactions over any
:class:`~drivers.ptp.transport.Transport` (USB or PTP/IP; it never knows which):

- transaction ids: OpenSession uses 0, every later transaction counts from 1 and wraps
  past 0xFFFFFFFE back to 1 (0 and 0xFFFFFFFF are reserved, ISO 15740 §9.3.1);
- OpenSession answered SessionAlreadyOpen (0x201E) counts as open (libgphoto2 does the
  same: a body that kept its session across a host crash is still usable);
- data phases both ways (``data=`` bytes to the device, ``sink=`` for data from it);
- every non-OK response becomes a typed error (:data:`RESPONSE_ERRORS`, subclasses of
  :class:`~drivers.ptp.errors.PTPResponseError` and a :mod:`rig.errors` leaf), except
  DeviceBusy (0x2019), which is retried with exponential backoff until a deadline;
- per-class timeouts (:class:`Timeouts`: open 8 s, operation 20 s, capture 100 s, the
  libgphoto2 defaults; transfers get extra time in proportion to their size);
- events read by a background thread into a queue; :meth:`Session.wait_events`
  returns every queued event at once, not one per call;
- recovery: when a phase times out, stalls, breaks the framing or answers for another
  transaction, the session stops, has the transport reset the link (USB: clear halt,
  DeviceReset, drain; PTP/IP: reconnect), opens the session again with transaction id
  0, and retries the transaction once if repeating it is harmless. It never carries on
  with a transport that may hold a stale data phase.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import logging
import threading
import time
from collections.abc import Iterable
from typing import Any

from drivers.ptp.codec import (
    DeviceInfo,
    DevicePropDesc,
    ObjectInfo,
    Reader,
    StorageInfo,
    pack_value,
    unpack_value,
)
from drivers.ptp.constants import ALL, DataType, OperationCode, ResponseCode, name_of
from drivers.ptp.errors import PTPProtocolError, PTPResponseError
from drivers.ptp.transport import (
    BytesSink,
    DataSink,
    DiscardSink,
    Event,
    Response,
    Transport,
    TransportClosed,
    TransportError,
)
from rig.errors import (
    DeviceBusy,
    Disconnected,
    LimitError,
    ProtocolError,
    RigError,
    StorageError,
)

log = logging.getLogger("drivers.ptp.session")

Op = OperationCode
RC = ResponseCode

#: largest dataset (DeviceInfo, ObjectInfo, DevicePropDesc...) held in memory
DATASET_LIMIT = 16 << 20
_LAST_TID = 0xFFFFFFFE


# --------------------------------------------------------------------------- typed errors


class PTPBusy(PTPResponseError, DeviceBusy):
    """DeviceBusy (0x2019) past the retry deadline."""


class PTPOperationNotSupported(PTPResponseError, NotImplementedError):
    """OperationNotSupported (0x2005): this body does not implement the operation."""


class PTPPropertyNotSupported(PTPResponseError, LookupError):
    """DevicePropNotSupported (0x200A): the camera has no such property."""


class PTPInvalidValue(PTPResponseError, LimitError):
    """The camera refused a value or parameter (0x201C, 0x201B, 0x2006, 0x201D)."""


class PTPStoreFull(PTPResponseError, StorageError):
    """StoreFull (0x200C): the card in the camera is full."""


class PTPInvalidObject(PTPResponseError, LookupError):
    """No such object, storage or parent (0x2009, 0x2008, 0x201A, 0x2010)."""


class PTPAccessDenied(PTPResponseError, PermissionError):
    """AccessDenied, write-protected object, read-only store (0x200F, 0x200D, 0x200E)."""


class PTPSessionError(PTPResponseError, ProtocolError):
    """SessionNotOpen (0x2003) or InvalidTransactionID (0x2004): host and camera disagree."""


class PTPTransactionCancelled(PTPResponseError):
    """TransactionCancelled (0x201F) or IncompleteTransfer (0x2007)."""


#: response code -> (error class, what the user can do next)
RESPONSE_ERRORS: dict[int, tuple[type[PTPResponseError], str]] = {
    RC.DEVICE_BUSY: (PTPBusy, "wait for the camera to finish (buffer, card write) and retry"),
    RC.OPERATION_NOT_SUPPORTED: (
        PTPOperationNotSupported,
        "this camera does not offer it over PTP; check `rig camera info`",
    ),
    RC.DEVICE_PROP_NOT_SUPPORTED: (
        PTPPropertyNotSupported,
        "this camera does not expose that setting; see `rig camera props`",
    ),
    RC.INVALID_DEVICE_PROP_VALUE: (
        PTPInvalidValue,
        "pick a value from `rig camera props`, and check the mode dial is on M",
    ),
    RC.INVALID_DEVICE_PROP_FORMAT: (PTPInvalidValue, "the value has the wrong data type"),
    RC.PARAMETER_NOT_SUPPORTED: (PTPInvalidValue, "the camera does not take that parameter"),
    RC.INVALID_PARAMETER: (PTPInvalidValue, "the camera refused a parameter"),
    RC.STORE_FULL: (PTPStoreFull, "free space on the card (or let rig delete after download)"),
    RC.INVALID_OBJECT_HANDLE: (PTPInvalidObject, "the file is no longer on the card"),
    RC.INVALID_STORAGE_ID: (PTPInvalidObject, "insert a card or pick another storage"),
    RC.INVALID_PARENT_OBJECT: (PTPInvalidObject, "the folder is no longer on the card"),
    RC.NO_THUMBNAIL_PRESENT: (PTPInvalidObject, "this file has no thumbnail"),
    RC.ACCESS_DENIED: (PTPAccessDenied, "unlock the camera or close its menu"),
    RC.OBJECT_WRITE_PROTECTED: (PTPAccessDenied, "the file is protected on the camera"),
    RC.STORE_READ_ONLY: (PTPAccessDenied, "the card is write-protected (check its lock switch)"),
    RC.SESSION_NOT_OPEN: (PTPSessionError, "the session was reset; run again"),
    RC.INVALID_TRANSACTION_ID: (PTPSessionError, "the session was reset; run again"),
    RC.TRANSACTION_CANCELLED: (PTPTransactionCancelled, "it was cancelled on the camera"),
    RC.INCOMPLETE_TRANSFER: (PTPTransactionCancelled, "the transfer broke off; run again"),
}


def response_error(
    response: Response, operation: int, device: str, names: dict[int, str] | None = None
) -> PTPResponseError:
    """The typed error for a non-OK ``response`` to ``operation`` from ``device``.

    ``names`` adds the vendor's names of its own operation codes (``RemoteReleaseOn``).
    """
    cls, hint = RESPONSE_ERRORS.get(response.code, (PTPResponseError, ""))
    params = f" {response.params}" if response.params else ""
    op = _named(operation, names)
    msg = f"camera {device}: {op} answered {name_of(response.code)}{params}"
    if hint:
        msg += f"; {hint}"
    return cls(msg, code=response.code, operation=operation, params=tuple(response.params))


def _named(code: int, names: dict[int, str] | None) -> str:
    if names and code in names:
        return f"{names[code]} (0x{code:04X})"
    return name_of(code)


class WallClock:
    """Real time: what a :class:`Session` waits with unless given another clock.

    A session takes any object with ``now()`` (seconds) and ``sleep(seconds)``; tests
    hand it the simulator's clock so waits and the body's busy windows share one time
    base.
    """

    @staticmethod
    def now() -> float:
        """Seconds on the monotonic clock."""
        return time.monotonic()

    @staticmethod
    def sleep(seconds: float) -> None:
        """Sleep ``seconds`` (nothing if not positive)."""
        if seconds > 0:
            time.sleep(seconds)


# --------------------------------------------------------------------------- timeouts


@dataclasses.dataclass(frozen=True)
class Timeouts:
    """Per-class timeouts in seconds (defaults: libgphoto2's open 8, operation 20, capture 100).

    Attributes
    ----------
    open : float
        OpenSession / CloseSession.
    operation : float
        Any other operation, until its response (or the first byte of its data).
    capture : float
        InitiateCapture, and waiting for its ObjectAdded / CaptureComplete events.
    transfer_floor : float
        Bytes per second the slowest link we still wait for: a transfer of ``n`` bytes
        gets ``operation + n / transfer_floor`` seconds.
    busy : float
        How long DeviceBusy is retried before :class:`PTPBusy` is raised.
    """

    open: float = 8.0
    operation: float = 20.0
    capture: float = 100.0
    transfer_floor: float = 1e6
    busy: float = 20.0

    def transfer(self, nbytes: int) -> float:
        """Timeout for a data phase of ``nbytes``: operation + nbytes / transfer_floor."""
        return self.operation + max(0, nbytes) / self.transfer_floor

    def for_operation(self, code: int) -> float:
        """The class timeout of an operation code."""
        if code in (Op.OPEN_SESSION, Op.CLOSE_SESSION):
            return self.open
        if code in (Op.INITIATE_CAPTURE, _INITIATE_OPEN_CAPTURE):
            return self.capture
        return self.operation


_INITIATE_OPEN_CAPTURE = 0x101C

#: operations that are harmless to repeat after a recovery
IDEMPOTENT: frozenset[int] = frozenset(
    {
        Op.GET_DEVICE_INFO,
        Op.GET_STORAGE_IDS,
        Op.GET_STORAGE_INFO,
        Op.GET_NUM_OBJECTS,
        Op.GET_OBJECT_HANDLES,
        Op.GET_OBJECT_INFO,
        Op.GET_OBJECT,
        Op.GET_THUMB,
        Op.GET_DEVICE_PROP_DESC,
        Op.GET_DEVICE_PROP_VALUE,
        Op.SET_DEVICE_PROP_VALUE,
        Op.GET_PARTIAL_OBJECT,
    }
)


# --------------------------------------------------------------------------- events


class EventQueue:
    """Events as they arrive, and a wait that hands back all of them at once."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: collections.deque[Event] = collections.deque()
        self.error: BaseException | None = None

    def put(self, event: Event) -> None:
        """Queue one event and wake waiters."""
        with self._cond:
            self._items.append(event)
            self._cond.notify_all()

    def fail(self, error: BaseException) -> None:
        """Record that the event channel died; waiters get ``error``."""
        with self._cond:
            self.error = error
            self._cond.notify_all()

    def drain(self) -> list[Event]:
        """Remove and return every queued event, oldest first (no waiting)."""
        with self._cond:
            items = list(self._items)
            self._items.clear()
            return items

    def wait(self, codes: Iterable[int] | None = None, *, timeout: float) -> list[Event]:
        """Wait for an event (one whose code is in ``codes``, if given); return all queued.

        Returns every queued event, oldest first, as soon as a matching one is among
        them; on timeout returns whatever is queued (possibly nothing). Raises the
        channel's error if the event channel died and nothing is queued.
        """
        wanted = None if codes is None else frozenset(codes)
        deadline = time.monotonic() + timeout

        def ready() -> bool:
            if wanted is None:
                return bool(self._items)
            return any(e.code in wanted for e in self._items)

        with self._cond:
            while not ready():
                left = deadline - time.monotonic()
                if left <= 0 or self.error is not None:
                    break
                self._cond.wait(left)
            if not self._items and self.error is not None:
                raise self.error
            items = list(self._items)
            self._items.clear()
            return items


class _EventPump:
    """Background thread: ``transport.read_event`` -> :class:`EventQueue`."""

    POLL = 0.1

    def __init__(self, transport: Transport, queue: EventQueue, device: str) -> None:
        self._transport = transport
        self._queue = queue
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"ptp-events {device}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                event = self._transport.read_event(self.POLL)
            except TransportClosed as exc:
                if not self._stop.is_set():
                    self._queue.fail(exc)
                return
            except (TransportError, PTPProtocolError) as exc:
                if self._stop.is_set():
                    return
                log.warning("event channel: %s", exc)
                time.sleep(self.POLL)
                continue
            if event is not None:
                log.debug("event %s %s", event.name, event.params)
                self._queue.put(event)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)


# --------------------------------------------------------------------------- session


class Session:
    """One PTP session over a transport.

    Parameters
    ----------
    transport : Transport
        The link (``UsbTransport``, ``PtpIpTransport``).
    session_id : int
        Session id sent with OpenSession (any non-zero u32).
    timeouts : Timeouts, optional
        Per-class timeouts.
    events : bool
        Read events in a background thread (the default). Byte-exact tests turn it off.
    clock : object, optional
        ``now()``/``sleep()`` used for DeviceBusy retries and vendor polling
        (:class:`WallClock` if omitted).
    """

    #: longest pause between DeviceBusy retries, seconds (vendors may lower it)
    busy_backoff_max = 1.0

    def __init__(
        self,
        transport: Transport,
        *,
        session_id: int = 1,
        timeouts: Timeouts | None = None,
        events: bool = True,
        clock: object | None = None,
    ) -> None:
        if not 0 < session_id <= 0xFFFFFFFF:
            raise ValueError(f"session id must be a non-zero u32, got {session_id}")
        self.transport = transport
        self.session_id = session_id
        self.timeouts = timeouts or Timeouts()
        self.device = transport.url
        self.is_open = False
        self.recoveries = 0
        self.events = EventQueue()
        self.clock: WallClock = clock if clock is not None else WallClock()  # type: ignore[assignment]
        #: vendor names of vendor operation codes, for messages
        self.names: dict[int, str] = {}
        self._want_events = events
        self._pump: _EventPump | None = None
        self._tid = 0
        self._lock = threading.RLock()

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """OpenSession (transaction id 0); SessionAlreadyOpen counts as success."""
        with self._lock:
            self._open_session()
            self._start_events()

    def _open_session(self) -> None:
        self._tid = 0
        response = self._with_busy_retry(Op.OPEN_SESSION, (self.session_id,), None, None, None)
        if response.code not in (RC.OK, RC.SESSION_ALREADY_OPEN):
            raise response_error(response, Op.OPEN_SESSION, self.device)
        if response.code == RC.SESSION_ALREADY_OPEN:
            log.info("%s: session was already open; using it", self.device)
        self.is_open = True

    def close(self) -> None:
        """CloseSession (best effort), stop the event thread, release the transport."""
        with self._lock:
            self._stop_events()
            if self.is_open:
                with contextlib.suppress(RigError):
                    self._with_busy_retry(Op.CLOSE_SESSION, (), None, None, None)
            self.is_open = False
            self.transport.close()

    def __enter__(self) -> Session:
        if not self.is_open:
            self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start_events(self) -> None:
        if self._want_events and self._pump is None:
            self.events.error = None
            self._pump = _EventPump(self.transport, self.events, self.device)

    def _stop_events(self) -> None:
        if self._pump is not None:
            self._pump.stop()
            self._pump = None

    # ------------------------------------------------------------------ transactions
    def name(self, code: int) -> str:
        """Human name of an operation code, vendor names included."""
        return _named(code, self.names)

    def error(self, response: Response, code: int) -> PTPResponseError:
        """The typed error for a non-OK ``response`` to operation ``code``."""
        return response_error(response, code, self.device, self.names)

    @property
    def next_transaction_id(self) -> int:
        """The id the next transaction will carry."""
        return self._tid

    def _take_tid(self, code: int) -> int:
        if code == Op.OPEN_SESSION:
            self._tid = 1
            return 0
        tid = self._tid
        self._tid = 1 if tid >= _LAST_TID else tid + 1
        return tid

    def _once(
        self,
        code: int,
        params: tuple[int, ...],
        data: bytes | None,
        sink: DataSink | None,
        timeout: float,
    ) -> Response:
        tid = self._take_tid(code)
        t = self.transport
        t.send_request(code, tid, params, data_out=data is not None, timeout=timeout)
        if data is not None:
            t.send_data(code, tid, data, timeout=timeout)
        response = t.receive(
            code, tid, sink if sink is not None else DiscardSink(), timeout=timeout
        )
        if response.transaction_id != tid:
            raise PTPProtocolError(
                f"camera {self.device}: response {response.name} carries transaction "
                f"{response.transaction_id}, expected {tid} (stale response)",
                field="response.transaction_id",
            )
        return response

    def _with_busy_retry(
        self,
        code: int,
        params: tuple[int, ...],
        data: bytes | None,
        sink: DataSink | None,
        timeout: float | None,
    ) -> Response:
        timeout = timeout if timeout is not None else self.timeouts.for_operation(code)
        clock = self.clock
        deadline = clock.now() + self.timeouts.busy
        delay = 0.02
        while True:
            response = self._once(code, params, data, sink, timeout)
            if response.code != RC.DEVICE_BUSY:
                return response
            if clock.now() + delay > deadline:
                return response
            log.info("%s: %s busy; retrying in %.2f s", self.device, self.name(code), delay)
            clock.sleep(delay)
            delay = min(delay * 2, self.busy_backoff_max)

    def transact(
        self,
        code: int,
        params: Iterable[int] = (),
        *,
        data: bytes | None = None,
        sink: DataSink | None = None,
        timeout: float | None = None,
        idempotent: bool | None = None,
        check: bool = True,
    ) -> Response:
        """Run one transaction; return its OK response or raise its typed error.

        Parameters
        ----------
        code : int
            Operation code.
        params : iterable of int
            Up to five u32 parameters.
        data : bytes, optional
            Data phase to the device.
        sink : DataSink, optional
            Where a data phase from the device goes (dropped if omitted).
        timeout : float, optional
            Seconds for each phase (default: the operation's class timeout).
        idempotent : bool, optional
            Whether the transaction may be repeated after a recovery (default: by code,
            see :data:`IDEMPOTENT`).
        check : bool
            Raise on a non-OK response (default); with ``False`` return it.
        """
        params = tuple(int(p) for p in params)
        if code == Op.OPEN_SESSION:
            raise ValueError("use Session.open() to open the session")
        repeatable = code in IDEMPOTENT if idempotent is None else idempotent
        with self._lock:
            if not self.is_open and code != Op.GET_DEVICE_INFO:
                self.open()
            attempt = 0
            while True:
                attempt += 1
                try:
                    response = self._with_busy_retry(code, params, data, sink, timeout)
                except (TransportError, PTPProtocolError) as exc:
                    self._recover(exc)
                    if repeatable and attempt == 1:
                        log.warning("%s: retrying %s after recovery", self.device, self.name(code))
                        continue
                    raise _after_recovery(exc, code, repeated=attempt > 1) from exc
                except BaseException as exc:
                    # the sink or a callback failed (disk full, Ctrl-C) mid-phase: the link
                    # may still hold the rest of the data, so reset it before passing it on
                    with contextlib.suppress(RigError):
                        self._recover(exc)
                    raise
                if response.code in (RC.SESSION_NOT_OPEN, RC.INVALID_TRANSACTION_ID):
                    err = self.error(response, code)
                    self._recover(err)
                    if repeatable and attempt == 1:
                        continue
                    raise err
                if check and response.code != RC.OK:
                    raise self.error(response, code)
                return response

    def request(
        self,
        code: int,
        params: Iterable[int] = (),
        *,
        timeout: float | None = None,
        limit: int = DATASET_LIMIT,
    ) -> tuple[Response, bytes]:
        """Run a transaction whose data phase (a dataset) is returned in memory."""
        sink = BytesSink(limit, what=f"{self.name(code)} data")
        response = self.transact(code, params, sink=sink, timeout=timeout)
        return response, sink.data

    # ------------------------------------------------------------------ recovery
    def _recover(self, cause: BaseException) -> None:
        """Reset the link and reopen the session; raise Disconnected if that fails."""
        log.warning("%s: recovering after %s", self.device, cause)
        self.recoveries += 1
        self._stop_events()
        self.is_open = False
        try:
            if isinstance(cause, TransportClosed):
                self.transport.reconnect()
            else:
                try:
                    self.transport.reset()
                except TransportClosed:
                    self.transport.reconnect()
            self._open_session()
        except RigError as exc:
            raise Disconnected(
                f"camera {self.device} did not recover after {cause} ({exc}); switch the "
                "camera off and on (or replug it) and run again"
            ) from exc
        self._start_events()

    # ------------------------------------------------------------------ events
    def wait_events(self, codes: Iterable[int] | None = None, *, timeout: float) -> list[Event]:
        """Wait until an event (with a code in ``codes``) is queued; return every queued one.

        See :meth:`EventQueue.wait`.
        """
        return self.events.wait(codes, timeout=timeout)

    def drain_events(self) -> list[Event]:
        """Every event queued so far, without waiting."""
        return self.events.drain()

    # ------------------------------------------------------------------ operations
    def get_device_info(self) -> DeviceInfo:
        """GetDeviceInfo (0x1001)."""
        _, data = self.request(Op.GET_DEVICE_INFO)
        return DeviceInfo.unpack(data)

    def get_storage_ids(self) -> tuple[int, ...]:
        """GetStorageIDs (0x1004): the storages (cards) present."""
        _, data = self.request(Op.GET_STORAGE_IDS)
        return tuple(Reader(data, what="StorageIDs").array(DataType.UINT32, "storage_ids"))

    def get_storage_info(self, storage_id: int) -> StorageInfo:
        """GetStorageInfo (0x1005)."""
        _, data = self.request(Op.GET_STORAGE_INFO, (storage_id,))
        return StorageInfo.unpack(data)

    def get_object_handles(
        self, storage_id: int = ALL, object_format: int = 0, parent: int = 0
    ) -> tuple[int, ...]:
        """GetObjectHandles (0x1007)."""
        _, data = self.request(Op.GET_OBJECT_HANDLES, (storage_id, object_format, parent))
        return tuple(Reader(data, what="ObjectHandles").array(DataType.UINT32, "object_handles"))

    def get_object_info(self, handle: int) -> ObjectInfo:
        """GetObjectInfo (0x1008)."""
        _, data = self.request(Op.GET_OBJECT_INFO, (handle,))
        return ObjectInfo.unpack(data)

    def get_object(self, handle: int, sink: DataSink, *, size: int = 0) -> None:
        """GetObject (0x1009) streamed into ``sink``; ``size`` scales the timeout."""
        self.transact(Op.GET_OBJECT, (handle,), sink=sink, timeout=self.timeouts.transfer(size))

    def get_partial_object(self, handle: int, offset: int, length: int) -> bytes:
        """GetPartialObject (0x101B): ``length`` bytes from ``offset`` (u32 offsets)."""
        sink = BytesSink(max(length, 0) + 1, what="GetPartialObject data")
        self.transact(
            Op.GET_PARTIAL_OBJECT,
            (handle, offset, length),
            sink=sink,
            timeout=self.timeouts.transfer(length),
        )
        return sink.data

    def get_thumb(self, handle: int) -> bytes:
        """GetThumb (0x100A)."""
        _, data = self.request(Op.GET_THUMB, (handle,))
        return data

    def delete_object(self, handle: int) -> None:
        """DeleteObject (0x100B)."""
        self.transact(Op.DELETE_OBJECT, (handle, 0))

    def get_prop_desc(self, code: int) -> DevicePropDesc:
        """GetDevicePropDesc (0x1014)."""
        _, data = self.request(Op.GET_DEVICE_PROP_DESC, (code,))
        return DevicePropDesc.unpack(data)

    def get_prop_value(self, code: int, datatype: int) -> Any:
        """GetDevicePropValue (0x1015), decoded as ``datatype``."""
        _, data = self.request(Op.GET_DEVICE_PROP_VALUE, (code,))
        value, _ = unpack_value(datatype, data, field=f"{name_of(code)} value")
        return value

    def set_prop_value(self, code: int, datatype: int, value: Any) -> None:
        """SetDevicePropValue (0x1016) with the value encoded as ``datatype``."""
        payload = pack_value(datatype, value, field=f"{name_of(code)} value")
        self.transact(Op.SET_DEVICE_PROP_VALUE, (code,), data=payload)

    def initiate_capture(self, storage_id: int = 0, object_format: int = 0) -> None:
        """InitiateCapture (0x100E); 0, 0 lets the camera choose storage and format."""
        self.transact(Op.INITIATE_CAPTURE, (storage_id, object_format), idempotent=False)


def _after_recovery(exc: BaseException, code: int, *, repeated: bool) -> BaseException:
    """Same error type, with a message saying the session works again."""
    what = "failed again after a retry" if repeated else "was not repeated"
    note = (
        f"{exc}; the session was reset and works again, {name_of(code)} {what}. Run it "
        "again; if this keeps happening check the cable or network link"
    )
    if isinstance(exc, PTPProtocolError):
        return PTPProtocolError(note, field=exc.field)
    try:
        return type(exc)(note)
    except TypeError:
        return exc


__all__ = [
    "DATASET_LIMIT",
    "IDEMPOTENT",
    "RESPONSE_ERRORS",
    "EventQueue",
    "PTPAccessDenied",
    "PTPBusy",
    "PTPInvalidObject",
    "PTPInvalidValue",
    "PTPOperationNotSupported",
    "PTPPropertyNotSupported",
    "PTPSessionError",
    "PTPStoreFull",
    "PTPTransactionCancelled",
    "Session",
    "Timeouts",
    "WallClock",
    "response_error",
]
