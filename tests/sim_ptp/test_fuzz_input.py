"""Garbage from an initiator never breaks the simulated camera.

Whatever bytes arrive, the USB side answers with USB errors only (a STALL after a
protocol violation, or silence) and works again after a Device Reset; the PTP/IP side
drops the connection and serves the next one.
"""

import errno
import socket
import struct

import pytest
import usb.core
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.ptp.codec import Container
from drivers.ptp.ptpip_packets import InitCommandAck, OperationRequest
from simulators.clock import Clock
from simulators.ptp import PtpIpServer, SimulatedCamera, TestPatternSource
from simulators.world import World
from tests.sim_ptp.conftest import PtpIpHost, UsbHost

COMMANDS = st.builds(
    lambda op, tid, params: Container(1, op, tid, tuple(params)).pack(),
    st.sampled_from([0x1001, 0x1002, 0x1004, 0x1008, 0x1009, 0x1014, 0x1016, 0x101B, 0x9999]),
    st.integers(0, 2**32 - 1),
    st.lists(st.integers(0, 2**32 - 1), max_size=5),
)
MUTATED = st.one_of(
    st.binary(max_size=600),
    COMMANDS,
    st.builds(
        lambda c, i, b: c[:i] + bytes([b]) + c[i + 1 :],
        COMMANDS,
        st.integers(0, 31),
        st.integers(0, 255),
    ),
)


@pytest.fixture(scope="module")
def usb_cam():
    cam = SimulatedCamera(World(clock=Clock(0)), frame_source=TestPatternSource(32, 32))
    yield cam
    cam.wait_idle()


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(writes=st.lists(MUTATED, min_size=1, max_size=4))
def test_usb_bulk_out_garbage(usb_cam, writes):
    host = UsbHost(usb_cam)
    for raw in writes:
        try:
            host.ep_out.write(raw, timeout=100)
            host.ep_in.read(64 * 1024, timeout=5)
        except usb.core.USBError as exc:
            assert exc.errno in (errno.EPIPE, errno.ETIMEDOUT, errno.EOVERFLOW)
    host.dev.ctrl_transfer(0x21, 0x66, 0, 0, None)  # Device Reset: a clean slate
    host.tid = 0
    assert host.txn(0x1002, (1,))[0] == 0x2001
    assert host.txn(0x1001)[0] == 0x2001


@pytest.fixture(scope="module")
def server():
    cam = SimulatedCamera(World(clock=Clock(0)), frame_source=TestPatternSource(32, 32))
    with PtpIpServer(cam) as srv:
        yield srv


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(junk=st.binary(min_size=1, max_size=200), first=st.booleans())
def test_ptpip_garbage(server, junk, first):
    if first:  # garbage instead of Init_Command_Request
        s = socket.create_connection(server.address, timeout=5)
        s.sendall(junk)
        s.close()
    else:  # garbage after a good handshake
        h = PtpIpHost(server.address)
        assert isinstance(h.ack, InitCommandAck)
        h.cmd.sendall(junk)
        h.close()
    h = PtpIpHost(server.address)  # the next initiator is served
    assert isinstance(h.ack, InitCommandAck)
    h.cmd.sendall(OperationRequest(1, 0x1002, 0, (1,)).pack())
    assert h.read().code in (0x2001, 0x201E)
    h.close()


def test_ptpip_refuses_a_giant_data_packet(server):
    h = PtpIpHost(server.address)
    h.cmd.sendall(struct.pack("<II", 2**31, 10))  # Data packet of 2 GiB announced
    h.cmd.settimeout(5)
    assert h.cmd.recv(10) == b""  # dropped at once, nothing allocated
    h.close()
