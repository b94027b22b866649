"""Byte-exact tests of the PTP/IP transport and session against a scripted TCP responder."""

from __future__ import annotations

import socket
import struct
import threading

import pytest

from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.ptpip import PtpIpTransport, parse_address
from drivers.ptp.session import Session, Timeouts
from drivers.ptp.transport import BytesSink
from rig.errors import ConfigError, DeviceInUse, DeviceNotFound

GUID = bytes(range(16))
NAME = "hd"
T = Timeouts(open=2.0, operation=2.0, busy=1.0)


def pkt(ptype: int, body: bytes) -> bytes:
    return struct.pack("<II", 8 + len(body), ptype) + body


def recv_exact(sock: socket.socket, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        if not chunk:
            raise ConnectionError("closed")
        out += chunk
    return out


def recv_packet(sock: socket.socket) -> bytes:
    head = recv_exact(sock, 8)
    length = struct.unpack_from("<I", head)[0]
    return head + recv_exact(sock, length - 8)


class Responder:
    """Accepts the command and event connections and runs a script on the command one."""

    def __init__(self, script, *, fail_init: bool = False) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.received: list[bytes] = []
        self.script = script
        self.fail_init = fail_init
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        socks: list[socket.socket] = [self.listener]
        try:
            cmd, _ = self.listener.accept()
            socks.append(cmd)
            self.received.append(recv_packet(cmd))
            if self.fail_init:
                cmd.sendall(pkt(5, struct.pack("<I", 1)))
                return
            ack = struct.pack("<I", 7) + bytes(16) + "cam\0".encode("utf-16-le")
            cmd.sendall(pkt(2, ack + struct.pack("<I", 0x00010000)))
            evt, _ = self.listener.accept()
            socks.append(evt)
            self.received.append(recv_packet(evt))
            evt.sendall(pkt(4, b""))
            self.script(cmd, evt, self)
        except BaseException as exc:
            self.error = exc
        finally:
            for sock in socks:
                sock.close()  # data already sent stays readable by the client


def test_handshake_bytes_and_open_session() -> None:
    def script(cmd, evt, r):
        r.received.append(recv_packet(cmd))  # OpenSession
        cmd.sendall(pkt(7, struct.pack("<HI", 0x2001, 0)))

    r = Responder(script)
    t = PtpIpTransport("127.0.0.1", r.port, guid=GUID, friendly_name=NAME)
    s = Session(t, timeouts=T, events=False)
    s.open()
    r.thread.join(2)
    assert r.error is None
    init, init_evt, open_req = r.received
    assert init == (
        struct.pack("<II", 8 + 16 + 6 + 4, 1) + GUID + "hd\0".encode("utf-16-le") + b"\0\0\1\0"
    )
    assert t.connection_number == 7 and t.responder_name == "cam"
    assert init_evt == bytes.fromhex("0c000000 03000000 07000000")
    # Operation Request: data phase 1, OpenSession, tid 0, session id 1
    assert open_req == bytes.fromhex("16000000 06000000 01000000 0210 00000000 01000000")
    t.close()


def test_data_in_is_streamed_and_data_out_is_start_data_then_end_data() -> None:
    payload = bytes(i % 251 for i in range(3 * (1 << 20) + 5))

    def script(cmd, evt, r):
        recv_packet(cmd)
        cmd.sendall(pkt(7, struct.pack("<HI", 0x2001, 0)))
        r.received.append(recv_packet(cmd))  # GetObject
        cmd.sendall(pkt(9, struct.pack("<IQ", 1, len(payload))))
        cmd.sendall(pkt(10, struct.pack("<I", 1) + payload[:1000]))
        cmd.sendall(pkt(12, struct.pack("<I", 1) + payload[1000:]))
        cmd.sendall(pkt(7, struct.pack("<HI", 0x2001, 1)))
        for _ in range(3):  # SetDevicePropValue: request, Start_Data, End_Data
            r.received.append(recv_packet(cmd))
        cmd.sendall(pkt(7, struct.pack("<HI", 0x2001, 2)))

    r = Responder(script)
    s = Session(PtpIpTransport("127.0.0.1", r.port, guid=GUID), timeouts=T, events=False)
    s.open()
    sink = BytesSink(limit=8 << 20)
    s.get_object(5, sink, size=len(payload))
    assert sink.data == payload
    s.set_prop_value(0x500D, 6, 40)
    r.thread.join(2)
    assert r.error is None
    get, req, start, end = r.received[2:]
    assert get == bytes.fromhex("16000000 06000000 01000000 0910 01000000 05000000")
    assert req == bytes.fromhex("16000000 06000000 02000000 1610 02000000 0d500000")
    assert start == bytes.fromhex("14000000 09000000 02000000 0400000000000000")
    assert end == bytes.fromhex("10000000 0c000000 02000000 28000000")
    s.transport.close()


def test_end_data_short_of_start_data_total_is_a_protocol_error() -> None:
    def script(cmd, evt, r):
        recv_packet(cmd)
        cmd.sendall(pkt(7, struct.pack("<HI", 0x2001, 0)))
        recv_packet(cmd)
        cmd.sendall(pkt(9, struct.pack("<IQ", 1, 100)))
        cmd.sendall(pkt(12, struct.pack("<I", 1) + bytes(40)))

    r = Responder(script)
    t = PtpIpTransport("127.0.0.1", r.port)
    s = Session(t, timeouts=T, events=False)
    s.open()
    t.send_request(Op.GET_THUMB, 1, (3,), data_out=False, timeout=1)
    with pytest.raises(PTPProtocolError, match="announced 100 bytes"):
        t.receive(Op.GET_THUMB, 1, BytesSink(), timeout=1)
    t.close()


def test_init_fail_is_device_in_use() -> None:
    r = Responder(lambda *a: None, fail_init=True)
    with pytest.raises(DeviceInUse, match="Init_Fail"):
        PtpIpTransport("127.0.0.1", r.port)


def test_nothing_listening_is_device_not_found() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceNotFound, match=r"ptpip://127\.0\.0\.1"):
        PtpIpTransport("127.0.0.1", port, connect_timeout=1)


def test_a_server_that_is_not_ptpip_is_device_not_found_in_plain_words() -> None:
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def http_server() -> None:
        conn, _ = listener.accept()
        with conn:
            conn.recv(1000)
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")

    t = threading.Thread(target=http_server, daemon=True)
    t.start()
    try:
        with pytest.raises(DeviceNotFound, match=r"not Init_Command_Ack.*HTTP/1\.1.*15740"):
            PtpIpTransport("127.0.0.1", port, connect_timeout=2)
    finally:
        t.join(5)
        listener.close()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("192.168.1.1", ("192.168.1.1", 15740)),
        ("cam.local:1234", ("cam.local", 1234)),
        ("[::1]:99", ("::1", 99)),
        ("[fe80::1]", ("fe80::1", 15740)),
    ],
)
def test_parse_address(text, expected) -> None:
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", ":15740", "host:0", "host:x", "[::1"])
def test_parse_address_rejects(text) -> None:
    with pytest.raises(ConfigError):
        parse_address(text)
