"""The simulated camera as a PTP/IP responder on TCP (CIPA DC-005-2005).

One listening socket (127.0.0.1, any port; 15740 is the standard one) takes both
connections of an initiator, as real cameras do:

1. the command connection: Init_Command_Request (GUID, friendly name, version; the
   34-byte request libgphoto2 sends with a short host name is accepted) -> Init_Command_Ack
   with a connection number, the camera's GUID and name;
2. the event connection: Init_Event_Request carrying that number -> Init_Event_Ack;
   from then on every camera event goes out as an Event packet.

On the command connection each Operation_Request is answered with an optional data
phase (Start_Data with the total length, Data packets, the last chunk in End_Data), then
Operation_Response. A data phase from the initiator is read whenever the operation has
one (SetDevicePropValue, SendObjectInfo, SendObject) or the request says data-out (2),
because libgphoto2 always sends data-phase 1. Probe_Request is answered Probe_Response on
either connection. One initiator at a time: while a live command connection exists a
second Init_Command_Request gets Init_Fail (reason 2, busy); a dead one is replaced.
Closing the command connection closes the PTP session, as on a camera.

Faults (see :mod:`simulators.ptp.faults`): ``stall_data_phase`` stops sending part-way
through a data phase (no End_Data, no response) until the initiator sends Cancel, which
is answered TransactionCancelled, or reconnects; ``drop_connection`` closes both sockets
after the given number of bytes; ``lying_length`` puts a wrong total in Start_Data;
``slow_link`` and the link model pace every byte sent.

The server is bounded: a fixed set of threads (accept loop, one per connection), every
socket wait has a timeout, and :meth:`PtpIpServer.stop` closes everything and joins the
threads.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time
import uuid

from drivers.ptp.constants import ResponseCode
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.ptpip_packets import (
    PACKET_HEADER_SIZE,
    Cancel,
    Data,
    DataPhase,
    EndData,
    Event,
    InitCommandAck,
    InitCommandRequest,
    InitEventAck,
    InitEventRequest,
    InitFail,
    OperationRequest,
    OperationResponse,
    ProbeRequest,
    ProbeResponse,
    StartData,
    read_header,
    unpack_packet,
)
from simulators.ptp.responder import Reply, SimulatedCamera

DEFAULT_PORT = 15740
#: payload bytes per Data packet of a data phase sent to the initiator
DATA_CHUNK = 256 * 1024
#: largest packet (and data phase) the camera accepts from an initiator
MAX_PACKET = 64 * 1024 * 1024
_POLL_S = 0.2
_INIT_TIMEOUT_S = 10.0
_FAIL_BUSY = 2
_TAKEOVER_WAIT_S = 1.0


class _Closed(Exception):
    """The peer went away or the server is stopping."""


class _Connection:
    """One accepted socket with exact, stop-aware reads."""

    def __init__(self, sock: socket.socket, stopping: threading.Event) -> None:
        self.sock = sock
        self.stopping = stopping
        self.closed = False
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(_POLL_S)

    def recv_exact(self, n: int, *, deadline_s: float | None = None) -> bytes:
        buf = bytearray()
        waited = 0.0
        while len(buf) < n:
            if self.stopping.is_set() or self.closed:
                raise _Closed
            try:
                chunk = self.sock.recv(n - len(buf))
            except TimeoutError:
                waited += _POLL_S
                if deadline_s is not None and waited >= deadline_s:
                    raise _Closed from None
                continue
            except OSError:
                raise _Closed from None
            if not chunk:
                raise _Closed
            buf += chunk
        return bytes(buf)

    def read_packet(self, *, deadline_s: float | None = None) -> object:
        head = self.recv_exact(PACKET_HEADER_SIZE, deadline_s=deadline_s)
        length, ptype = read_header(head)
        if length > MAX_PACKET:
            raise PTPProtocolError(
                f"PTP/IP packet claims {length} bytes; this camera takes at most {MAX_PACKET}",
                field="ptpip.length",
            )
        body = self.recv_exact(length - PACKET_HEADER_SIZE, deadline_s=deadline_s)
        return unpack_packet(ptype, body)

    def send(self, raw: bytes) -> None:
        try:
            self.sock.sendall(raw)
        except OSError:
            raise _Closed from None

    def alive(self) -> bool:
        """False once the peer has closed its end."""
        if self.closed:
            return False
        try:
            readable, _, _ = select.select([self.sock], [], [], 0)
            if readable:
                return self.sock.recv(1, socket.MSG_PEEK) != b""
        except OSError:
            return False
        return True

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()


class PtpIpServer:
    """Serve a :class:`SimulatedCamera` over PTP/IP on TCP.

    Parameters
    ----------
    camera : SimulatedCamera
        The responder.
    host : str
        Address to listen on (loopback by default).
    port : int
        TCP port; 0 picks a free one (see :attr:`address`).
    """

    def __init__(self, camera: SimulatedCamera, host: str = "127.0.0.1", port: int = 0) -> None:
        self.camera = camera
        self.host = host
        self.port = int(port)
        self.guid = uuid.uuid5(uuid.NAMESPACE_URL, f"hdrig-sim:{camera.serial}").bytes
        self._stopping = threading.Event()
        self._listener: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._command: _Connection | None = None
        self._command_number = 0
        self._event: _Connection | None = None
        self._next_number = 1
        self._drop_budget: int | None = None
        self.connections_served = 0

    # ------------------------------------------------------------------ lifecycle
    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` the server listens on (the real port once started)."""
        return self.host, self.port

    @property
    def url(self) -> str:
        """The camera URL of this server, ``ptpip://HOST:PORT``."""
        return f"ptpip://{self.host}:{self.port}"

    def start(self) -> PtpIpServer:
        """Bind, listen and start accepting; returns self."""
        if self._listener is not None:
            return self
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, self.port))
        except OSError as exc:
            listener.close()
            raise OSError(
                exc.errno,
                f"cannot listen for PTP/IP on {self.host}:{self.port}: {exc.strerror} "
                "(is another simulated camera or a PTP/IP service using the port?)",
            ) from exc
        listener.listen(4)
        listener.settimeout(_POLL_S)
        self._listener = listener
        self.port = listener.getsockname()[1]
        self._stopping.clear()
        self._spawn(self._accept_loop, "ptpip-accept")
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Close every socket and join every thread (bounded by ``timeout_s`` each)."""
        self._stopping.set()
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
        with self._lock:
            conns = [c for c in (self._command, self._event) if c is not None]
        for c in conns:
            c.close()
        self.camera.wake_event_waiters()
        current = threading.current_thread()
        for t in list(self._threads):
            if t is not current:
                t.join(timeout_s)
        self._threads.clear()
        self._listener = None

    def __enter__(self) -> PtpIpServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _spawn(self, target: object, name: str, *args: object) -> None:
        t = threading.Thread(target=target, args=args, name=name, daemon=True)  # type: ignore[arg-type]
        self._threads = [x for x in self._threads if x.is_alive()]
        self._threads.append(t)
        t.start()

    # ------------------------------------------------------------------ accept
    def _accept_loop(self) -> None:
        assert self._listener is not None
        while not self._stopping.is_set():
            try:
                sock, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections_served += 1
            self._spawn(self._serve, "ptpip-conn", _Connection(sock, self._stopping))

    def _serve(self, conn: _Connection) -> None:
        try:
            first = conn.read_packet(deadline_s=_INIT_TIMEOUT_S)
            if isinstance(first, InitCommandRequest):
                self._serve_commands(conn)
            elif isinstance(first, InitEventRequest):
                self._serve_events(conn, first.connection_number)
            else:
                conn.send(InitFail(3).pack())
        except (_Closed, PTPProtocolError):
            pass
        finally:
            conn.close()

    # ------------------------------------------------------------------ command channel
    def _serve_commands(self, conn: _Connection) -> None:
        # an initiator that just went away may still have unread bytes before its FIN:
        # give its thread a moment to drain and notice before calling the camera busy
        deadline = time.monotonic() + _TAKEOVER_WAIT_S
        while time.monotonic() < deadline:
            with self._lock:
                old = self._command
            if old is None or not old.alive():
                break
            time.sleep(0.02)
        with self._lock:
            if self._command is not None and self._command.alive():
                busy = True
            else:
                busy = False
                if self._command is not None:
                    self._command.close()
                    self.camera.reset()
                number = self._next_number
                self._next_number += 1
                self._command, self._command_number = conn, number
                self._drop_budget = None
        if busy:
            conn.send(InitFail(_FAIL_BUSY).pack())
            return
        try:
            conn.send(InitCommandAck(number, self.guid, self.camera.model).pack())
            while True:
                packet = conn.read_packet()
                if isinstance(packet, OperationRequest):
                    self._operation(conn, packet)
                elif isinstance(packet, ProbeRequest) and not isinstance(packet, ProbeResponse):
                    self._send(conn, ProbeResponse().pack())
                elif isinstance(packet, Cancel):
                    continue  # nothing in flight to cancel
                else:
                    return  # a packet that has no place here: drop the connection
        finally:
            with self._lock:
                mine = self._command is conn
                if mine:
                    self._command = None
                    event = self._event
                    self._event = None
            if mine:
                self.camera.reset()
                if event is not None:
                    event.close()

    def _operation(self, conn: _Connection, req: OperationRequest) -> None:
        data: bytes | None = None
        if self.camera.expects_data_out(req.code) or req.data_phase == DataPhase.DATA_OUT:
            data = self._receive_data(conn, req.transaction_id)
            if data is None:
                self._send(
                    conn,
                    OperationResponse(ResponseCode.INCOMPLETE_TRANSFER, req.transaction_id).pack(),
                )
                return
        reply = self.camera.execute(req.code, req.transaction_id, req.params, data)
        tid = req.transaction_id
        if reply.data is not None and not self._send_data(conn, req.code, tid, reply):
            return  # stalled and cancelled: the cancel was answered
        self._send(
            conn, OperationResponse(reply.code, req.transaction_id, tuple(reply.params)).pack()
        )

    def _receive_data(self, conn: _Connection, tid: int) -> bytes | None:
        start = conn.read_packet()
        if not isinstance(start, StartData) or start.transaction_id != tid:
            return None
        buf = bytearray()
        while True:
            packet = conn.read_packet()
            if not isinstance(packet, Data) or packet.transaction_id != tid:
                return None
            buf += packet.payload
            if len(buf) > MAX_PACKET:
                raise PTPProtocolError(
                    f"data phase longer than {MAX_PACKET} bytes", field="ptpip.data"
                )
            if isinstance(packet, EndData):
                break
        if start.total_length not in (len(buf), 0xFFFFFFFFFFFFFFFF):
            return None
        return bytes(buf)

    def _send_data(self, conn: _Connection, op: int, tid: int, reply: Reply) -> bool:
        """Send a data phase; False if it stalled and the initiator cancelled it."""
        payload = memoryview(reply.data).cast("B")  # type: ignore[arg-type]
        faults = self.camera.faults
        total = len(payload)
        lie = faults.take_lie(op, total)
        stall = faults.take_stall(op)
        self._send(conn, StartData(tid, total if lie is None else lie).pack())
        pos = 0
        while True:
            end = min(total, pos + DATA_CHUNK)
            if stall is not None and end > stall:
                if stall > pos:
                    self._send_chunk(conn, Data(tid, bytes(payload[pos:stall])), stall - pos)
                self._wait_cancel(conn, tid)
                return False
            last = end == total
            kind = EndData if last else Data
            self._send_chunk(conn, kind(tid, bytes(payload[pos:end])), end - pos)
            pos = end
            if last:
                return True

    def _send_chunk(self, conn: _Connection, packet: Data, n_payload: int) -> None:
        self.camera.link.transfer(n_payload)
        self._send(conn, packet.pack())

    def _wait_cancel(self, conn: _Connection, tid: int) -> None:
        """A stalled data phase: wait for Cancel (answered TransactionCancelled)."""
        while True:
            packet = conn.read_packet()
            if isinstance(packet, Cancel) and packet.transaction_id == tid:
                self._send(conn, OperationResponse(ResponseCode.TRANSACTION_CANCELLED, tid).pack())
                return
            if isinstance(packet, ProbeRequest) and not isinstance(packet, ProbeResponse):
                self._send(conn, ProbeResponse().pack())

    def _send(self, conn: _Connection, raw: bytes) -> None:
        """Send on the command connection, honouring an armed drop_connection fault."""
        with self._lock:
            if self._drop_budget is None:
                drop = self.camera.faults.take_drop()
                if drop is not None:
                    self._drop_budget = drop.after_bytes
            budget = self._drop_budget
        if budget is not None:
            if len(raw) > budget:
                with self._lock:
                    self._drop_budget = None
                    event = self._event
                if budget:
                    with contextlib.suppress(_Closed):
                        conn.send(raw[:budget])
                conn.close()
                if event is not None:
                    event.close()
                raise _Closed
            with self._lock:
                self._drop_budget = budget - len(raw)
        conn.send(raw)

    # ------------------------------------------------------------------ event channel
    def _serve_events(self, conn: _Connection, number: int) -> None:
        with self._lock:
            ok = self._command is not None and number == self._command_number
            if ok:
                if self._event is not None:
                    self._event.close()
                self._event = conn
        if not ok:
            conn.send(InitFail(1).pack())
            return
        conn.send(InitEventAck().pack())
        try:
            while not self._stopping.is_set() and not conn.closed:
                event = self.camera.next_event(_POLL_S)
                if event is not None:
                    with self._lock:
                        current = self._event is conn and not conn.closed
                    if not current:
                        # this initiator left while we waited: keep the event for the next
                        self.camera.requeue_event(event)
                        return
                    code, tid, params = event
                    try:
                        conn.send(Event(code, tid, params).pack())
                    except _Closed:
                        self.camera.requeue_event(event)
                        raise
                readable, _, _ = select.select([conn.sock], [], [], 0)
                if readable:
                    packet = conn.read_packet(deadline_s=_INIT_TIMEOUT_S)
                    if isinstance(packet, ProbeRequest) and not isinstance(packet, ProbeResponse):
                        conn.send(ProbeResponse().pack())
        except (_Closed, PTPProtocolError, OSError, ValueError):
            pass
        finally:
            with self._lock:
                if self._event is conn:
                    self._event = None


def parse_hostport(text: str, default_port: int = DEFAULT_PORT) -> tuple[str, int]:
    """``HOST[:PORT]`` -> ``(host, port)``; raises ValueError with the reason."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(default_port)
    if not host:
        raise ValueError(f"{text!r}: missing host (expected HOST[:PORT])")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: port {port!r} is not a number") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"{text!r}: port {number} is outside 0..65535")
    return host, number


__all__ = ["DATA_CHUNK", "DEFAULT_PORT", "PtpIpServer", "parse_hostport"]
