"""Fixtures for the simulated-camera tests: an instant-clock camera and raw hosts.

The hosts here speak the wire format directly (containers over pyusb, packets over a
socket) so the simulator is tested byte for byte, independently of the driver.
"""

from __future__ import annotations

import socket
import struct

import pytest
import usb.core
import usb.util

from drivers.ptp.codec import Container
from drivers.ptp.ptpip_packets import (
    PACKET_HEADER_SIZE,
    InitCommandRequest,
    InitEventRequest,
    read_header,
    unpack_packet,
)
from simulators.clock import Clock
from simulators.ptp import SimulatedCamera, TestPatternSource
from simulators.world import World


@pytest.fixture
def cam() -> SimulatedCamera:
    camera = SimulatedCamera(
        World(clock=Clock(0)), frame_source=TestPatternSource(64, 48), processing_s=0.05
    )
    yield camera
    camera.wait_idle()


class UsbHost:
    """A minimal PTP-over-USB initiator on pyusb (reads in multiples of 512)."""

    def __init__(self, camera: SimulatedCamera) -> None:
        self.backend = camera.usb_backend()
        self.dev = usb.core.find(backend=self.backend)
        assert self.dev is not None
        self.dev.set_configuration()
        intf = self.dev.get_active_configuration()[(0, 0)]
        self.ep_in = usb.util.find_descriptor(intf, bEndpointAddress=0x81)
        self.ep_out = usb.util.find_descriptor(intf, bEndpointAddress=0x02)
        self.ep_int = usb.util.find_descriptor(intf, bEndpointAddress=0x83)
        self.tid = 0

    def send(self, op: int, params=(), data: bytes | None = None, *, zlp: bool = True) -> int:
        tid = self.tid
        self.tid += 1
        self.ep_out.write(Container(1, op, tid, tuple(params)).pack())
        if data is not None:
            raw = Container(2, op, tid, (), data).pack()
            self.ep_out.write(raw)
            if zlp and len(raw) % 512 == 0:
                self.ep_out.write(b"")
        return tid

    def receive(self, timeout: int = 2000) -> tuple[Container, bytes | None]:
        payload = None
        while True:
            chunk = bytes(self.ep_in.read(64 * 1024, timeout=timeout))
            if not chunk:
                continue  # a zero-length packet after a data phase
            length, ctype, _, _ = Container.header(chunk)
            if ctype == 2:
                buf = bytearray(chunk)
                while len(buf) < length:
                    more = bytes(self.ep_in.read(64 * 1024, timeout=timeout))
                    if not more:
                        break
                    buf += more
                payload = bytes(buf[12:])
                continue
            return Container.unpack(chunk), payload

    def txn(self, op: int, params=(), data: bytes | None = None):
        self.send(op, params, data)
        resp, payload = self.receive()
        return resp.code, resp.params, payload

    def event(self, timeout: int = 5000) -> Container:
        return Container.unpack(bytes(self.ep_int.read(64, timeout=timeout)))

    def status(self) -> bytes:
        return bytes(self.dev.ctrl_transfer(0xA1, 0x67, 0, 0, 64))


@pytest.fixture
def host(cam: SimulatedCamera) -> UsbHost:
    return UsbHost(cam)


class PtpIpHost:
    """A minimal PTP/IP initiator: command and event sockets."""

    def __init__(self, address: tuple[str, int], *, request: bytes | None = None) -> None:
        self.cmd = socket.create_connection(address, timeout=5)
        self.cmd.sendall(request or InitCommandRequest(b"\x11" * 16, "pytest-host").pack())
        self.ack = self.read(self.cmd)
        self.evt = None
        self.tid = 0

    def open_events(self, address: tuple[str, int]):
        self.evt = socket.create_connection(address, timeout=5)
        self.evt.sendall(InitEventRequest(self.ack.connection_number).pack())
        return self.read(self.evt)

    @staticmethod
    def recv_exact(sock: socket.socket, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("closed by the camera")
            buf += chunk
        return buf

    def read(self, sock: socket.socket | None = None):
        sock = sock or self.cmd
        length, ptype = read_header(self.recv_exact(sock, PACKET_HEADER_SIZE))
        return unpack_packet(ptype, self.recv_exact(sock, length - PACKET_HEADER_SIZE))

    def close(self) -> None:
        for s in (self.cmd, self.evt):
            if s is not None:
                s.close()


def u32(value: int) -> bytes:
    return struct.pack("<I", value)
