"""The seam between the PTP session and the link that carries it.

The session (:mod:`drivers.ptp.session`) runs transactions; a :class:`Transport` moves
their phases over one kind of link: USB bulk and interrupt pipes
(:mod:`drivers.ptp.usb`) or the two TCP channels of PTP/IP (:mod:`drivers.ptp.ptpip`).
The session never knows which one it has.

A transaction is, on every link (ISO 15740 clause 9; USB still image class 1.0 §7;
CIPA DC-005 PTP/IP §2.3):

1. the operation request (code, transaction id, up to five u32 parameters);
2. optionally a data phase, initiator to responder (:meth:`Transport.send_data`) or
   responder to initiator (streamed by :meth:`Transport.receive` into a
   :class:`DataSink`, chunk by chunk, so a 100 MB object never sits in memory);
3. the response (code, transaction id, parameters).

Events arrive on their own channel (the interrupt endpoint, the PTP/IP event socket)
and are read by :meth:`Transport.read_event`, which the session calls from a
background thread.

Transports raise the errors defined here; the session decides what to recover from.
Traffic is logged in one place, :func:`trace`, on the ``drivers.ptp.traffic`` logger
at DEBUG level (a hex dump of the first bytes of each packet).
"""

from __future__ import annotations

import array
import dataclasses
import logging
import queue
import threading
import time
from typing import Protocol, runtime_checkable

from drivers.ptp.constants import name_of
from drivers.ptp.errors import PTPProtocolError
from rig.errors import DeviceError, DeviceTimeout, Disconnected

traffic_log = logging.getLogger("drivers.ptp.traffic")

#: bytes of each packet the traffic log shows
TRACE_BYTES = 64


# --------------------------------------------------------------------------- errors


class TransportError(DeviceError):
    """The link failed mid-transaction (I/O error, overflow); the session resets it."""


class TransportTimeout(TransportError, DeviceTimeout):
    """A phase of a transaction did not complete before its deadline."""


class TransportStall(TransportError):
    """A USB endpoint answered STALL (halted) in the middle of a transaction."""


class TransportClosed(TransportError, Disconnected):
    """The device is gone: cable pulled, device reset away, or the socket closed."""


# --------------------------------------------------------------------------- phases


@dataclasses.dataclass(frozen=True)
class Response:
    """A PTP response: code, transaction id and up to five u32 parameters."""

    code: int
    transaction_id: int
    params: tuple[int, ...] = ()

    @property
    def name(self) -> str:
        """Human name of the response code, e.g. ``Ok (0x2001)``."""
        return name_of(self.code)


@dataclasses.dataclass(frozen=True)
class Event:
    """A PTP event: code, transaction id and up to three u32 parameters."""

    code: int
    transaction_id: int
    params: tuple[int, ...] = ()

    @property
    def name(self) -> str:
        """Human name of the event code, e.g. ``ObjectAdded (0x4002)``."""
        return name_of(self.code)


class DataSink(Protocol):
    """Where a responder-to-initiator data phase goes.

    ``start`` is called once per data phase with the payload length the device
    announced (``None`` when it did not say); it must discard anything written before,
    because a transaction retried after a recovery streams its data again. ``write`` is
    called with consecutive chunks; a chunk is only valid during the call (transports
    reuse their buffers).
    """

    def start(self, total_length: int | None) -> None:
        """Begin (or restart) a data phase of ``total_length`` payload bytes."""
        ...

    def write(self, chunk: memoryview) -> None:
        """Consume the next chunk of the payload."""
        ...


class BytesSink:
    """Collect a data phase in memory, refusing more than ``limit`` bytes.

    For datasets (DeviceInfo, ObjectInfo, DevicePropDesc): a lying length field must not
    make the driver allocate gigabytes.
    """

    def __init__(self, limit: int = 16 << 20, *, what: str = "data phase") -> None:
        self.limit = limit
        self.what = what
        self.total_length: int | None = None
        self._buf = bytearray()

    def start(self, total_length: int | None) -> None:
        """Reset; refuse an announced length above the limit."""
        if total_length is not None and total_length > self.limit:
            raise PTPProtocolError(
                f"{self.what}: the device announced {total_length} bytes, more than the "
                f"{self.limit} this dataset may hold",
                field="data.length",
            )
        self.total_length = total_length
        self._buf.clear()

    def write(self, chunk: memoryview) -> None:
        """Append a chunk."""
        if len(self._buf) + len(chunk) > self.limit:
            raise PTPProtocolError(
                f"{self.what}: more than {self.limit} bytes arrived", field="data.length"
            )
        self._buf += chunk

    @property
    def data(self) -> bytes:
        """Everything written since the last :meth:`start`."""
        return bytes(self._buf)


class DiscardSink:
    """Count and drop a data phase nobody asked for (e.g. a stale one)."""

    def __init__(self) -> None:
        self.count = 0

    def start(self, total_length: int | None) -> None:
        """Reset the counter."""
        self.count = 0

    def write(self, chunk: memoryview) -> None:
        """Drop the chunk."""
        self.count += len(chunk)


class ChunkPipeline:
    """Feed a sink from a worker thread so the link never waits for the disk.

    A synchronous driver leaves the link idle while it hashes and writes each chunk
    (a USB device NAKs between bulk reads). The transport reads into one of ``depth``
    buffers and submits it; the worker calls ``sink.write`` and recycles the buffer.
    Memory is bounded by ``depth * size``. An error in the sink is raised in the
    reading thread at the next :meth:`buffer` or at :meth:`close`.
    """

    def __init__(self, sink: DataSink, size: int, depth: int = 3) -> None:
        self._sink = sink
        self.size = size
        self._free: queue.Queue[array.array] = queue.Queue()
        for _ in range(depth):
            self._free.put(array.array("B", b"\0") * size)
        self._full: queue.Queue[tuple[array.array, int, bool] | None] = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="ptp-sink", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._full.get()
            if item is None:
                return
            buf, n, recycle = item
            if self._error is None:
                try:
                    self._sink.write(memoryview(buf)[:n])
                except BaseException as exc:
                    self._error = exc
            if recycle:
                self._free.put(buf)

    def _check(self) -> None:
        if self._error is not None:
            raise self._error

    def buffer(self) -> array.array:
        """A free buffer of :attr:`size` bytes (waits while all are being written)."""
        self._check()
        return self._free.get()

    def submit(self, buf: array.array, n: int, *, recycle: bool = True) -> None:
        """Hand ``buf[:n]`` to the sink; ``recycle`` returns the buffer to the pool."""
        self._full.put((buf, n, recycle))

    def release(self, buf: array.array) -> None:
        """Return an unused buffer to the pool."""
        self._free.put(buf)

    def close(self, *, check: bool = True) -> None:
        """Wait for every submitted chunk to be written; raise the sink's error if any."""
        self._full.put(None)
        self._thread.join()
        if check:
            self._check()


# --------------------------------------------------------------------------- the seam


@runtime_checkable
class Transport(Protocol):
    """What the session needs from a link. Implemented by USB and PTP/IP.

    All timeouts are wall-clock seconds for the whole phase. Methods raise
    :class:`TransportTimeout`, :class:`TransportStall`, :class:`TransportClosed`,
    :class:`TransportError` or :class:`~drivers.ptp.errors.PTPProtocolError` (bytes
    that break the framing: a lying length, a data phase of another transaction).
    """

    #: where the device is, in URL form (``usb:001.004``, ``ptpip://10.0.0.2:15740``)
    url: str

    def send_request(
        self,
        code: int,
        transaction_id: int,
        params: tuple[int, ...],
        *,
        data_out: bool,
        timeout: float,
    ) -> None:
        """Send the operation request; ``data_out`` announces a data phase to the device."""
        ...

    def send_data(self, code: int, transaction_id: int, data: bytes, *, timeout: float) -> None:
        """Send the initiator-to-responder data phase."""
        ...

    def receive(
        self, code: int, transaction_id: int, sink: DataSink, *, timeout: float
    ) -> Response:
        """Stream an optional data phase into ``sink``; return the response.

        A data phase must carry ``code`` and ``transaction_id``.
        """
        ...

    def read_event(self, timeout: float) -> Event | None:
        """Wait up to ``timeout`` for one event; ``None`` if none came."""
        ...

    def reset(self) -> None:
        """Bring the link back to idle after a failed transaction.

        Afterwards no stale data phase or response is pending and the device has no open
        session (USB: clear halts, DeviceReset class request, drain; PTP/IP: reconnect).
        """
        ...

    def reconnect(self) -> None:
        """Find and open the same device again after :class:`TransportClosed`."""
        ...

    def close(self) -> None:
        """Release the device. Idempotent."""
        ...


# --------------------------------------------------------------------------- helpers


class Deadline:
    """A point in wall-clock time a phase must finish by."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.at = time.monotonic() + seconds

    def remaining(self) -> float:
        """Seconds left (never negative)."""
        return max(0.0, self.at - time.monotonic())

    def expired(self) -> bool:
        """True once the deadline has passed."""
        return time.monotonic() >= self.at


def trace(direction: str, what: str, data: bytes | memoryview) -> None:
    """Log one packet on ``drivers.ptp.traffic`` (DEBUG): direction, kind, hex dump."""
    if traffic_log.isEnabledFor(logging.DEBUG):
        head = bytes(data[:TRACE_BYTES]).hex(" ")
        more = f" ... (+{len(data) - TRACE_BYTES} bytes)" if len(data) > TRACE_BYTES else ""
        traffic_log.debug("%s %s [%d] %s%s", direction, what, len(data), head, more)


__all__ = [
    "BytesSink",
    "ChunkPipeline",
    "DataSink",
    "Deadline",
    "DiscardSink",
    "Event",
    "Response",
    "Transport",
    "TransportClosed",
    "TransportError",
    "TransportStall",
    "TransportTimeout",
    "trace",
]
