"""The PTP/IP responder, byte for byte over real sockets on loopback."""

import hashlib
import socket
import struct
import threading

import pytest

from drivers.ptp.codec import DeviceInfo
from drivers.ptp.ptpip_packets import (
    Cancel,
    Data,
    EndData,
    Event,
    InitCommandAck,
    InitEventAck,
    InitFail,
    OperationRequest,
    OperationResponse,
    ProbeRequest,
    ProbeResponse,
    StartData,
)
from simulators.clock import Clock
from simulators.ptp import PtpIpServer, SimulatedCamera, TestPatternSource
from simulators.world import World
from tests.sim_ptp.conftest import PtpIpHost

OK = 0x2001


@pytest.fixture
def server(cam):
    with PtpIpServer(cam) as srv:
        yield srv


def transact(h: PtpIpHost, op: int, params=(), data: bytes | None = None, phase: int = 1):
    h.tid += 1
    tid = h.tid
    h.cmd.sendall(OperationRequest(phase, op, tid, tuple(params)).pack())
    if data is not None:
        h.cmd.sendall(StartData(tid, len(data)).pack() + EndData(tid, data).pack())
    payload, chunks = None, 0
    while True:
        p = h.read()
        if isinstance(p, StartData):
            assert p.transaction_id == tid
            payload, total = bytearray(), p.total_length
        elif isinstance(p, Data):  # Data or EndData
            payload += p.payload
            chunks += 1
        elif isinstance(p, OperationResponse):
            assert p.transaction_id == tid
            if payload is not None:
                assert len(payload) == total
            return p.code, p.params, (bytes(payload) if payload is not None else None), chunks
        else:
            raise AssertionError(p)


def connect(server, **kw) -> PtpIpHost:
    h = PtpIpHost(server.address, **kw)
    assert isinstance(h.ack, InitCommandAck), h.ack
    assert isinstance(h.open_events(server.address), InitEventAck)
    return h


def test_handshake_and_device_info(server):
    h = connect(server)
    assert h.ack.friendly_name == "SimCam 1" and len(h.ack.guid) == 16
    code, _, data, _ = transact(h, 0x1001)
    assert code == OK and DeviceInfo.unpack(data).serial_number == "SIM0001"
    h.close()


def test_libgphoto2_style_short_request(server):
    # 34 bytes: header, GUID, a two-letter host name, u16 major, u16 minor (libgphoto2)
    body = bytes(range(16)) + "ab\0".encode("utf-16-le") + struct.pack("<HH", 1, 0)
    raw = struct.pack("<II", 8 + len(body), 1) + body
    assert len(raw) == 34
    h = connect(server, request=raw)
    assert transact(h, 0x1002, (1,))[0] == OK
    h.close()
    # and one without any version field at all
    body = bytes(16) + "host\0".encode("utf-16-le")
    h = connect(server, request=struct.pack("<II", 8 + len(body), 1) + body)
    assert transact(h, 0x1002, (1,))[0] == OK
    h.close()


def test_data_out_with_libgphoto2_data_phase_field(server, cam):
    h = connect(server)
    transact(h, 0x1002, (1,))
    # libgphoto2 always sends data-phase 1, even for SetDevicePropValue
    assert transact(h, 0x1016, (0x500D,), struct.pack("<I", 40), phase=1)[0] == OK
    assert cam.property_value(0x500D) == 40
    assert transact(h, 0x1016, (0x5007,), struct.pack("<H", 1100), phase=2)[0] == OK
    assert cam.property_value(0x5007) == 1100
    h.close()


def test_capture_events_and_a_multi_packet_download():
    cam = SimulatedCamera(World(clock=Clock(0)), frame_source=TestPatternSource(640, 480))
    with PtpIpServer(cam) as server:
        h = connect(server)
        transact(h, 0x1002, (1,))
        transact(h, 0x1016, (0x5004,), b"\x07")
        assert transact(h, 0x100E, (0, 0))[0] == OK
        events = [h.read(h.evt) for _ in range(3)]
        assert all(isinstance(e, Event) for e in events)
        assert [e.code for e in events] == [0x4002, 0x4002, 0x400D]
        assert {e.transaction_id for e in events} == {h.tid}
        dng = next(c for c in cam.captured if c.filename.endswith(".DNG"))
        code, _, data, chunks = transact(h, 0x1009, (dng.handle,))
        assert code == OK and hashlib.sha256(data).hexdigest() == dng.sha256
        assert chunks == -(-dng.size // (256 * 1024)) > 1
        h.close()
        cam.wait_idle()


def test_probe_on_both_channels(server):
    h = connect(server)
    h.cmd.sendall(ProbeRequest().pack())
    assert isinstance(h.read(), ProbeResponse)
    h.evt.sendall(ProbeRequest().pack())
    assert isinstance(h.read(h.evt), ProbeResponse)
    h.close()


def test_one_initiator_at_a_time(server):
    first = connect(server)
    second = PtpIpHost(server.address)
    assert isinstance(second.ack, InitFail) and second.ack.reason == 2
    second.close()
    transact(first, 0x1002, (1,))
    first.close()
    third = connect(server)  # the dead connection is replaced, the session was closed
    assert transact(third, 0x1004)[0] == 0x2003
    assert transact(third, 0x1002, (1,))[0] == OK
    third.close()


def test_event_channel_needs_the_right_connection_number(server):
    h = PtpIpHost(server.address)
    evt = socket.create_connection(server.address, timeout=5)
    evt.sendall(struct.pack("<III", 12, 3, h.ack.connection_number + 7))
    assert isinstance(PtpIpHost.read(h, evt), InitFail)
    evt.close()
    h.close()


def shoot(h, cam):
    transact(h, 0x1002, (1,))
    transact(h, 0x100E, (0, 0x3801))
    while h.read(h.evt).code != 0x400D:
        pass
    return cam.captured[-1]


def test_stalled_data_phase_is_cancelled(server, cam):
    h = connect(server)
    rec = shoot(h, cam)
    cam.faults.stall_data_phase(0x1009, after_bytes=100)
    h.tid += 1
    h.cmd.sendall(OperationRequest(1, 0x1009, h.tid, (rec.handle,)).pack())
    assert isinstance(h.read(), StartData)
    first = h.read()
    assert isinstance(first, Data) and not isinstance(first, EndData)
    assert len(first.payload) == 100
    h.cmd.settimeout(0.3)
    with pytest.raises(TimeoutError):
        h.read()  # nothing more comes
    h.cmd.settimeout(5)
    h.cmd.sendall(Cancel(h.tid).pack())
    resp = h.read()
    assert isinstance(resp, OperationResponse) and resp.code == 0x201F
    assert transact(h, 0x1009, (rec.handle,))[2] is not None  # the session goes on
    h.close()


def test_dropped_connection_then_reconnect(server, cam):
    h = connect(server)
    rec = shoot(h, cam)
    cam.faults.drop_connection(after_bytes=rec.size // 2)
    with pytest.raises(ConnectionError):
        transact(h, 0x1009, (rec.handle,))
    h.close()
    again = connect(server)
    assert transact(again, 0x1002, (1,))[0] == OK
    assert transact(again, 0x1009, (rec.handle,))[0] == OK
    again.close()


def test_lying_start_data_length(server, cam):
    h = connect(server)
    rec = shoot(h, cam)
    cam.faults.lying_length(0x1009, extra=777)
    h.tid += 1
    h.cmd.sendall(OperationRequest(1, 0x1009, h.tid, (rec.handle,)).pack())
    start = h.read()
    assert start.total_length == rec.size + 777
    end = h.read()
    assert isinstance(end, EndData) and len(end.payload) == rec.size
    assert h.read().code == OK
    h.close()


def test_garbage_closes_the_connection(server):
    h = PtpIpHost(server.address)
    h.cmd.sendall(struct.pack("<II", 4, 6))  # length shorter than the header
    h.cmd.settimeout(5)
    assert h.cmd.recv(100) == b""
    h.close()


def test_stop_is_bounded_and_frees_the_port(cam):
    srv = PtpIpServer(cam).start()
    h = connect(srv)
    srv.stop(timeout_s=5)
    assert not any(t.is_alive() for t in threading.enumerate() if t.name.startswith("ptpip"))
    with pytest.raises(OSError):
        socket.create_connection(srv.address, timeout=1)
    h.close()


def test_port_in_use_is_a_clear_error(cam):
    with PtpIpServer(cam) as srv, pytest.raises(OSError, match="cannot listen for PTP/IP"):
        PtpIpServer(cam, port=srv.port).start()
