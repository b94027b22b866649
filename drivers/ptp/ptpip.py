"""PTP over TCP/IP (PTP/IP, CIPA DC-005): the network transport.

Implements :class:`drivers.ptp.transport.Transport` on the two TCP connections of
PTP/IP (default port 15740):

- the command channel: Init_Command_Request (our GUID and friendly name) answered by
  Init_Command_Ack (the connection number, the responder's GUID and name), then
  Operation Request / Start_Data, Data..., End_Data / Operation Response;
- the event channel, opened second: Init_Event_Request carrying the connection number,
  Init_Event_Ack, then Event packets (and Probe keep-alives, which we answer).

A data phase to the initiator is streamed: each Data packet's payload is read from the
socket in 1 MiB pieces straight into the sink, never whole. Recovery is a reconnect: a
PTP/IP session lives and dies with its command connection, so closing both channels
and doing the handshake again leaves no stale transaction behind.
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import threading
import uuid
from typing import Any

from drivers.ptp import ptpip_packets as pk
from drivers.ptp.constants import name_of
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.transport import (
    ChunkPipeline,
    DataSink,
    Deadline,
    Event,
    Response,
    TransportClosed,
    TransportTimeout,
    trace,
)
from rig.errors import DeviceInUse, DeviceNotFound

DEFAULT_PORT = 15740
#: Fujifilm's own network protocol: command, event and JPEG pipes (libgphoto2
#: camlibs/ptp2/fujiptpip.c). Only the set-up packet resembles PTP/IP; the rest is
#: framed like the USB bulk protocol, so a PTP/IP initiator must not talk to it.
FUJI_PORTS = {55740: "command", 55741: "event", 55742: "JPEG"}
#: payload bytes per socket read of a data phase, and per Data packet we send
CHUNK = 1 << 20
#: chunks in flight between the socket reads and the sink's worker thread
PIPELINE_DEPTH = 3
_TID = struct.Struct("<I")


def default_guid() -> bytes:
    """A GUID stable per host: cameras remember the initiators they paired with."""
    return uuid.uuid5(uuid.NAMESPACE_DNS, f"hdrig.{socket.gethostname()}").bytes


def default_name() -> str:
    """Friendly name shown on the camera's screen: ``hdrig@HOST``."""
    return f"hdrig@{socket.gethostname()}"[:64]


def parse_address(text: str) -> tuple[str, int]:
    """``HOST[:PORT]`` (or ``[v6]:PORT``) -> ``(host, port)``; the port defaults to 15740."""
    from rig.errors import ConfigError

    s = text.strip().rstrip("/")
    host, port = s, DEFAULT_PORT
    if s.startswith("["):
        end = s.find("]")
        if end < 0:
            raise ConfigError(f"ptpip://{text}: unterminated IPv6 address")
        host, rest = s[1:end], s[end + 1 :]
        if rest:
            if not rest.startswith(":"):
                raise ConfigError(f"ptpip://{text}: expected :PORT after the address")
            port = _port(rest[1:], text)
    elif s.count(":") == 1:
        host, p = s.split(":")
        port = _port(p, text)
    if not host:
        raise ConfigError(f"ptpip://{text}: no host; use ptpip://HOST[:PORT]")
    return host, port


def _port(p: str, text: str) -> int:
    from rig.errors import ConfigError

    if not p.isdigit() or not 0 < int(p) < 65536:
        raise ConfigError(f"ptpip://{text}: port {p!r} is not a number from 1 to 65535")
    port = int(p)
    if port in FUJI_PORTS:
        raise ConfigError(
            f"ptpip://{text}: port {port} is the {FUJI_PORTS[port]} pipe of Fujifilm's own "
            "network protocol (its packets are framed like USB, not like PTP/IP), which "
            "hdrig does not speak; connect the body by USB, or use its standard PTP/IP "
            f"port {DEFAULT_PORT} if it offers one"
        )
    return port


class PtpIpTransport:
    """PTP/IP initiator: command and event TCP channels to one responder.

    Parameters
    ----------
    host, port : str, int
        The responder (a camera on the network, or the simulator).
    guid : bytes, optional
        Our 16-byte initiator GUID (:func:`default_guid` if omitted).
    friendly_name : str, optional
        Our name as the camera shows it (:func:`default_name` if omitted).
    connect_timeout : float
        Seconds for each TCP connect and init handshake.
    """

    def __init__(
        self,
        host: str,
        port: int = DEFAULT_PORT,
        *,
        guid: bytes | None = None,
        friendly_name: str | None = None,
        connect_timeout: float = 8.0,
    ) -> None:
        if int(port) in FUJI_PORTS:
            _port(str(int(port)), f"{host}:{port}")  # raises the one-line refusal
        self.host, self.port = host, port
        self.url = f"ptpip://{host}:{port}" if ":" not in host else f"ptpip://[{host}]:{port}"
        self.guid = guid if guid is not None else default_guid()
        if len(self.guid) != 16:
            raise ValueError(f"a PTP/IP GUID is 16 bytes, got {len(self.guid)}")
        self.friendly_name = friendly_name if friendly_name is not None else default_name()
        self.connect_timeout = connect_timeout
        self.connection_number = 0
        self.responder_guid = b""
        self.responder_name = ""
        self._cmd: socket.socket | None = None
        self._evt: socket.socket | None = None
        self._evt_lock = threading.Lock()
        self._last_head = b""
        self._buf = bytearray(CHUNK)
        self._view = memoryview(self._buf)
        self.connect()

    # ------------------------------------------------------------------ handshake
    def connect(self) -> None:
        """Open the command channel, then the event channel (CIPA DC-005 §2.3.1)."""
        deadline = Deadline(self.connect_timeout)
        self._cmd = self._dial(deadline)
        try:
            self._send(self._cmd, pk.InitCommandRequest(self.guid, self.friendly_name))
            ack = self._read_handshake(self._cmd, deadline, "Init_Command_Ack")
            if isinstance(ack, pk.InitFail):
                raise self._refused(ack.reason)
            if not isinstance(ack, pk.InitCommandAck):
                raise PTPProtocolError(
                    f"{self.url}: expected Init_Command_Ack, got {type(ack).__name__}",
                    field="ptpip.type",
                )
            self.connection_number = ack.connection_number
            self.responder_guid = ack.guid
            self.responder_name = ack.friendly_name
            self._evt = self._dial(deadline)
            self._send(self._evt, pk.InitEventRequest(self.connection_number))
            ack2 = self._read_handshake(self._evt, deadline, "Init_Event_Ack")
            if isinstance(ack2, pk.InitFail):
                raise self._refused(ack2.reason)
            if not isinstance(ack2, pk.InitEventAck):
                raise PTPProtocolError(
                    f"{self.url}: expected Init_Event_Ack, got {type(ack2).__name__}",
                    field="ptpip.type",
                )
        except BaseException:
            self._close_sockets()
            raise

    def _read_handshake(self, sock: socket.socket | None, deadline: Deadline, what: str) -> Any:
        """Read a handshake answer; a peer that is not PTP/IP gets a plain-words error."""
        self._last_head = b""
        try:
            return self._read_control(sock, deadline, what)
        except PTPProtocolError as exc:
            first = self._last_head
            raise DeviceNotFound(
                f"no PTP/IP camera answers at {self.url}: something listens there but its "
                f"answer to the PTP/IP handshake is not {what} ({exc}; its first bytes: "
                f"{first!r}); check the address and port (PTP/IP cameras listen on "
                f"{DEFAULT_PORT})"
            ) from exc

    def _refused(self, reason: int) -> Exception:
        return DeviceInUse(
            f"camera {self.url} refused the connection (Init_Fail, reason {reason}): it is "
            "paired with or busy serving another initiator; confirm the connection on the "
            "camera's screen, or disconnect the other program (another gphoto2, a vendor app)"
        )

    def _dial(self, deadline: Deadline) -> socket.socket:
        try:
            sock = socket.create_connection(
                (self.host, self.port), timeout=max(0.1, deadline.remaining())
            )
        except (ConnectionRefusedError, socket.gaierror) as exc:
            raise DeviceNotFound(
                f"no PTP/IP camera answers at {self.url} ({exc}); check the address, that "
                "the camera's Wi-Fi/LAN remote mode is on, and that you are on its network"
            ) from exc
        except TimeoutError as exc:
            raise TransportTimeout(f"{self.url} did not accept a connection in time") from exc
        except OSError as exc:
            raise TransportClosed(f"cannot connect to {self.url}: {exc}") from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    # ------------------------------------------------------------------ socket I/O
    def _send(self, sock: socket.socket | None, packet: Any) -> None:
        raw = packet.pack()
        trace(">>", type(packet).__name__, raw)
        self._sendall(sock, raw)

    def _sendall(self, sock: socket.socket | None, raw: bytes | memoryview) -> None:
        if sock is None:
            raise TransportClosed(f"{self.url}: not connected")
        try:
            sock.sendall(raw)
        except TimeoutError as exc:
            raise TransportTimeout(f"{self.url} stopped accepting data") from exc
        except OSError as exc:
            raise self._lost(exc) from exc

    def _lost(self, exc: BaseException | None = None) -> TransportClosed:
        why = f" ({exc})" if exc else ""
        return TransportClosed(
            f"the connection to camera {self.url} was lost{why}; check the network and that "
            "the camera is on, then run again (a session resumes from its journal)"
        )

    def _recv_into(self, sock: socket.socket | None, view: memoryview, deadline: Deadline) -> None:
        """Fill ``view`` completely from ``sock`` before ``deadline``."""
        if sock is None:
            raise TransportClosed(f"{self.url}: not connected")
        got = 0
        while got < len(view):
            if deadline.expired():
                raise TransportTimeout(f"camera {self.url} did not answer in time")
            sock.settimeout(max(0.001, deadline.remaining()))
            try:
                n = sock.recv_into(view[got:])
            except TimeoutError as exc:
                raise TransportTimeout(f"camera {self.url} did not answer in time") from exc
            except OSError as exc:
                raise self._lost(exc) from exc
            if n == 0:
                raise self._lost()
            got += n

    def _read_header(self, sock: socket.socket | None, deadline: Deadline) -> tuple[int, int]:
        head = bytearray(pk.PACKET_HEADER_SIZE)
        self._recv_into(sock, memoryview(head), deadline)
        self._last_head = bytes(head)
        return pk.read_header(head)

    def _read_body(self, sock: socket.socket | None, length: int, deadline: Deadline) -> bytes:
        body = bytearray(length - pk.PACKET_HEADER_SIZE)
        self._recv_into(sock, memoryview(body), deadline)
        return bytes(body)

    def _read_control(self, sock: socket.socket | None, deadline: Deadline, what: str) -> Any:
        length, ptype = self._read_header(sock, deadline)
        body = self._read_body(sock, length, deadline)
        trace("<<", pk.PacketType(ptype).name, body)
        return pk.unpack_packet(ptype, body)

    # ------------------------------------------------------------------ transactions
    def send_request(
        self,
        code: int,
        transaction_id: int,
        params: tuple[int, ...],
        *,
        data_out: bool,
        timeout: float,
    ) -> None:
        """Send an Operation Request; its data-phase field says whether data follows."""
        phase = pk.DataPhase.DATA_OUT if data_out else pk.DataPhase.NO_DATA_OR_DATA_IN
        self._set_timeout(self._cmd, timeout)
        self._send(self._cmd, pk.OperationRequest(phase, code, transaction_id, tuple(params)))

    def send_data(self, code: int, transaction_id: int, data: bytes, *, timeout: float) -> None:
        """Start_Data with the total length, Data packets, End_Data with the last piece."""
        self._set_timeout(self._cmd, timeout)
        self._send(self._cmd, pk.StartData(transaction_id, len(data)))
        view = memoryview(data)
        while len(view) > CHUNK:
            self._send(self._cmd, pk.Data(transaction_id, bytes(view[:CHUNK])))
            view = view[CHUNK:]
        self._send(self._cmd, pk.EndData(transaction_id, bytes(view)))

    def _set_timeout(self, sock: socket.socket | None, timeout: float) -> None:
        if sock is None:
            raise TransportClosed(f"{self.url}: not connected")
        sock.settimeout(max(0.001, timeout))

    def receive(
        self, code: int, transaction_id: int, sink: DataSink, *, timeout: float
    ) -> Response:
        """Stream Start_Data/Data/End_Data into ``sink``; return the Operation Response."""
        deadline = Deadline(timeout)
        op = name_of(code)
        total: int | None = None
        received = 0
        started = False
        while True:
            length, ptype = self._read_header(self._cmd, deadline)
            if ptype in (pk.PacketType.DATA, pk.PacketType.END_DATA):
                if not started:
                    raise PTPProtocolError(
                        f"camera {self.url}: {pk.PacketType(ptype).name} before Start_Data "
                        f"during {op}",
                        field="ptpip.type",
                    )
                received += self._stream_payload(length, transaction_id, sink, deadline, op)
                if total is not None and received > total:
                    raise PTPProtocolError(
                        f"camera {self.url}: {op} Start_Data announced {total} bytes, "
                        f"{received} arrived",
                        field="ptpip.start_data.total_length",
                    )
                if ptype == pk.PacketType.END_DATA:
                    if total is not None and received != total:
                        raise PTPProtocolError(
                            f"camera {self.url}: {op} Start_Data announced {total} bytes, "
                            f"End_Data came after {received}",
                            field="ptpip.start_data.total_length",
                        )
                    started = False
                continue
            body = self._read_body(self._cmd, length, deadline)
            trace("<<", pk.PacketType(ptype).name, body)
            packet = pk.unpack_packet(ptype, body)
            if isinstance(packet, pk.StartData):
                self._check_tid(packet.transaction_id, transaction_id, op, "Start_Data")
                total = None if packet.total_length == pk.UNKNOWN_LENGTH else packet.total_length
                sink.start(total)
                received, started = 0, True
            elif isinstance(packet, pk.OperationResponse):
                if started:
                    raise PTPProtocolError(
                        f"camera {self.url}: {op} response arrived before End_Data",
                        field="ptpip.type",
                    )
                return Response(packet.code, packet.transaction_id, tuple(packet.params))
            elif isinstance(packet, pk.ProbeRequest):
                self._send(self._cmd, pk.ProbeResponse())
            else:
                raise PTPProtocolError(
                    f"camera {self.url}: unexpected {type(packet).__name__} during {op}",
                    field="ptpip.type",
                )

    def _check_tid(self, got: int, want: int, op: str, what: str) -> None:
        if got != want:
            raise PTPProtocolError(
                f"camera {self.url}: {what} of transaction {got} arrived during {op} "
                f"transaction {want} (stale data)",
                field="ptpip.transaction_id",
            )

    def _stream_payload(
        self, length: int, transaction_id: int, sink: DataSink, deadline: Deadline, op: str
    ) -> int:
        """Read one Data/End_Data body (tid + payload) into the sink in chunks."""
        if length < pk.PACKET_HEADER_SIZE + _TID.size:
            raise PTPProtocolError(
                f"camera {self.url}: {op} data packet of {length} bytes has no transaction id",
                field="ptpip.data.length",
            )
        tid = bytearray(_TID.size)
        self._recv_into(self._cmd, memoryview(tid), deadline)
        self._check_tid(_TID.unpack(tid)[0], transaction_id, op, "Data")
        remaining = length - pk.PACKET_HEADER_SIZE - _TID.size
        payload = remaining
        if remaining <= CHUNK:
            self._recv_into(self._cmd, self._view[:remaining], deadline)
            sink.write(self._view[:remaining])
            return payload
        # a big packet: read the next chunk while a worker hashes and writes the last one
        pipe = ChunkPipeline(sink, CHUNK, depth=PIPELINE_DEPTH)
        ok = False
        try:
            while remaining:
                n = min(remaining, CHUNK)
                buf = pipe.buffer()
                try:
                    self._recv_into(self._cmd, memoryview(buf)[:n], deadline)
                except BaseException:
                    pipe.release(buf)
                    raise
                pipe.submit(buf, n)
                remaining -= n
            ok = True
        finally:
            pipe.close(check=ok)
        return payload

    # ------------------------------------------------------------------ events
    def read_event(self, timeout: float) -> Event | None:
        """Wait for one Event packet on the event channel; answer probes on the way."""
        with self._evt_lock:
            sock = self._evt
            if sock is None:
                raise TransportClosed(f"{self.url}: event channel not connected")
            try:
                ready, _, _ = select.select([sock], [], [], timeout)
            except (OSError, ValueError) as exc:
                raise self._lost(exc) from exc
            if not ready:
                return None
            # a packet has started: give the rest of it a few seconds
            packet = self._read_control(sock, Deadline(5.0), "Event")
            if isinstance(packet, pk.ProbeRequest):
                self._send(sock, pk.ProbeResponse())
                return None
            if isinstance(packet, pk.ProbeResponse):
                return None
            if not isinstance(packet, pk.Event):
                raise PTPProtocolError(
                    f"camera {self.url}: {type(packet).__name__} on the event channel",
                    field="ptpip.type",
                )
            return Event(packet.code, packet.transaction_id, tuple(packet.params))

    # ------------------------------------------------------------------ recovery
    def reset(self) -> None:
        """Drop both channels and handshake again: the responder forgets the session."""
        self._close_sockets()
        try:
            self.connect()
        except DeviceNotFound as exc:
            raise TransportClosed(str(exc)) from exc

    def reconnect(self) -> None:
        """Same as :meth:`reset` (a new TCP connection is all a reconnect is)."""
        self.reset()

    def _close_sockets(self) -> None:
        for sock in (self._cmd, self._evt):
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                with contextlib.suppress(OSError):
                    sock.close()
        self._cmd = self._evt = None

    def close(self) -> None:
        """Close both channels. Idempotent."""
        self._close_sockets()


__all__ = [
    "DEFAULT_PORT",
    "PtpIpTransport",
    "default_guid",
    "default_name",
    "parse_address",
]
