"""The pyusb backend: descriptors, endpoint rules (ZLP, overflow, STALL), class requests."""

import errno
import struct

import pytest
import usb.core
import usb.util

from drivers.ptp.codec import Container
from simulators.clock import Clock
from simulators.ptp import SimulatedCamera, TestPatternSource
from simulators.world import World
from tests.sim_ptp.conftest import UsbHost

OK = 0x2001


def capture_one(host, cam):
    host.txn(0x1002, (1,))
    assert host.txn(0x100E, (0, 0x3801))[0] == OK
    assert host.event().code == 0x4002
    assert host.event().code == 0x400D
    return cam.captured[-1]


def test_usb_core_finds_a_still_image_interface(cam):
    backend = cam.usb_backend()
    assert cam.usb_backend() is backend
    dev = usb.core.find(backend=backend, idVendor=0x1209, idProduct=0x0001)
    assert dev is not None and dev.bDeviceClass == 0 and dev.speed == usb.util.SPEED_HIGH
    assert (dev.manufacturer, dev.product, dev.serial_number) == ("hdrig", "SimCam 1", "SIM0001")
    dev.set_configuration()
    intf = usb.util.find_descriptor(
        dev.get_active_configuration(),
        bInterfaceClass=6,
        bInterfaceSubClass=1,
        bInterfaceProtocol=1,
    )
    assert intf is not None
    kinds = {
        (usb.util.endpoint_direction(e.bEndpointAddress), usb.util.endpoint_type(e.bmAttributes)):
        (e.bEndpointAddress, e.wMaxPacketSize)
        for e in intf
    }  # fmt: skip
    assert kinds == {
        (usb.util.ENDPOINT_IN, usb.util.ENDPOINT_TYPE_BULK): (0x81, 512),
        (usb.util.ENDPOINT_OUT, usb.util.ENDPOINT_TYPE_BULK): (0x02, 512),
        (usb.util.ENDPOINT_IN, usb.util.ENDPOINT_TYPE_INTR): (0x83, 64),
    }
    raw = bytes(dev.ctrl_transfer(0x80, 6, 0x0100, 0, 18))  # GET_DESCRIPTOR(device)
    assert struct.unpack_from("<HH", raw, 8) == (0x1209, 0x0001)
    cfg = bytes(dev.ctrl_transfer(0x80, 6, 0x0200, 0, 255))
    assert len(cfg) == 39 and cfg[9 + 5 : 9 + 8] == bytes([6, 1, 1])


def test_a_transaction_and_events(host, cam):
    rec = capture_one(host, cam)
    code, _, data = host.txn(0x1009, (rec.handle,))
    assert code == OK
    import hashlib

    assert hashlib.sha256(data).hexdigest() == rec.sha256


def test_data_phase_of_a_multiple_of_512_ends_with_a_zlp(host, cam):
    rec = capture_one(host, cam)
    assert rec.size > 500
    host.send(0x101B, (rec.handle, 0, 500))  # 12 + 500 = 512 bytes of data container
    assert len(host.ep_in.read(1024, timeout=1000)) == 512  # the ZLP ends the read
    assert Container.unpack(bytes(host.ep_in.read(512, timeout=1000))).code == OK
    host.send(0x101B, (rec.handle, 0, 500))
    assert len(host.ep_in.read(512, timeout=1000)) == 512  # buffer full: ZLP still pending
    assert len(host.ep_in.read(512, timeout=1000)) == 0
    assert Container.unpack(bytes(host.ep_in.read(512, timeout=1000))).code == OK
    assert host.backend.stats.zlps_in == 2


def test_a_read_buffer_that_splits_a_packet_overflows(host, cam):
    rec = capture_one(host, cam)
    host.send(0x1009, (rec.handle,))
    with pytest.raises(usb.core.USBError) as info:
        host.ep_in.read(12, timeout=1000)
    assert info.value.errno == errno.EOVERFLOW


def test_host_write_of_a_multiple_of_512_needs_a_zlp(host):
    host.txn(0x1002, (1,))
    host.send(0x100D, (), b"\x00" * 500, zlp=False)  # SendObject data: 512-byte container
    with pytest.raises(usb.core.USBTimeoutError):
        host.ep_in.read(512, timeout=100)  # the camera still waits for the transfer's end
    host.ep_out.write(b"")
    assert Container.unpack(bytes(host.ep_in.read(512, timeout=1000))).code == 0x2005
    assert host.backend.stats.zlps_out == 1


def test_empty_endpoint_times_out(host):
    with pytest.raises(usb.core.USBTimeoutError) as info:
        host.ep_in.read(512, timeout=30)
    assert info.value.errno == errno.ETIMEDOUT
    with pytest.raises(usb.core.USBTimeoutError):
        host.ep_int.read(64, timeout=30)


def test_stall_in_the_data_phase_then_clear_halt(host, cam):
    rec = capture_one(host, cam)
    cam.faults.stall_data_phase(0x1009, after_bytes=1000)
    host.send(0x1009, (rec.handle,))
    with pytest.raises(usb.core.USBError) as info:
        host.ep_in.read(64 * 1024, timeout=1000)
    assert info.value.errno == errno.EPIPE
    with pytest.raises(usb.core.USBError):
        host.ep_in.read(512, timeout=100)  # stays halted until cleared
    assert host.status() == struct.pack("<HHI", 8, 0x201F, 0x81)
    host.dev.clear_halt(0x81)
    assert host.status() == struct.pack("<HH", 4, OK)
    code, _, data = host.txn(0x1009, (rec.handle,))  # the session goes on
    assert code == OK and len(data) == rec.size


def test_cancel_request_drops_the_transaction(host, cam):
    rec = capture_one(host, cam)
    tid = host.send(0x1009, (rec.handle,))
    host.dev.ctrl_transfer(0x21, 0x64, 0, 0, struct.pack("<HI", 0x4001, tid))
    with pytest.raises(usb.core.USBTimeoutError):
        host.ep_in.read(512, timeout=50)
    assert host.txn(0x1004)[0] == OK


def test_device_reset_request_closes_the_session(host):
    host.txn(0x1002, (1,))
    host.dev.ctrl_transfer(0x21, 0x66, 0, 0, None)
    assert host.txn(0x1004)[0] == 0x2003
    assert host.txn(0x1002, (1,))[0] == OK
    with pytest.raises(usb.core.USBError) as info:
        host.dev.ctrl_transfer(0xA1, 0x65, 0, 0, 64)  # GetExtendedEventData: STALL
    assert info.value.errno == errno.EPIPE


def test_device_status_is_busy_while_capturing():
    cam = SimulatedCamera(
        World(clock=Clock(0.05)), frame_source=TestPatternSource(32, 32), processing_s=2.0
    )
    host = UsbHost(cam)
    host.txn(0x1002, (1,))
    host.txn(0x100E, (0, 0))
    assert host.status() == struct.pack("<HH", 4, 0x2019)
    while host.event().code != 0x400D:
        pass
    cam.wait_idle()
    assert host.status() == struct.pack("<HH", 4, OK)


def test_dropped_device_vanishes_and_replugs_with_a_new_address(host, cam):
    rec = capture_one(host, cam)
    old = host.dev.address
    cam.faults.drop_connection(after_bytes=rec.size // 2)
    host.send(0x1009, (rec.handle,))
    with pytest.raises(usb.core.USBError) as info:
        while True:
            host.ep_in.read(1024, timeout=1000)
    assert info.value.errno == errno.ENODEV
    with pytest.raises(usb.core.USBError) as info:
        host.ep_out.write(b"x")
    assert info.value.errno == errno.ENODEV
    assert usb.core.find(backend=host.backend) is None
    cam.replug()
    again = UsbHost(cam)
    assert again.dev.address == old + 1
    assert again.txn(0x1004)[0] == 0x2003  # the session died with the device
    assert again.txn(0x1002, (1,))[0] == OK
    assert again.txn(0x1009, (rec.handle,))[2] is not None  # the card kept the file


def test_dropped_device_reappears_by_itself(host, cam):
    host.txn(0x1002, (1,))
    cam.faults.drop_connection(after_bytes=0, reappear_after_s=0.0)
    with pytest.raises(usb.core.USBError):
        host.txn(0x1004)
    assert usb.core.find(backend=host.backend) is not None


def test_interface_held_elsewhere_or_by_a_kernel_driver():
    cam = SimulatedCamera(World(clock=Clock(0)), frame_source=TestPatternSource(32, 32))
    backend = cam.usb_backend(kernel_driver_active=True)
    dev = usb.core.find(backend=backend)
    assert dev.is_kernel_driver_active(0)
    with pytest.raises(usb.core.USBError) as info:
        usb.util.claim_interface(dev, 0)
    assert info.value.errno == errno.EBUSY
    dev.detach_kernel_driver(0)
    cam.faults.claimed_elsewhere()
    with pytest.raises(usb.core.USBError) as info:
        usb.util.claim_interface(dev, 0)
    assert info.value.errno == errno.EBUSY
    cam.faults.claimed_elsewhere(False)
    usb.util.claim_interface(dev, 0)


def test_lying_length_field(host, cam):
    rec = capture_one(host, cam)
    cam.faults.lying_length(0x1009, extra=4096)
    host.send(0x1009, (rec.handle,))
    first = bytes(host.ep_in.read(64 * 1024, timeout=1000))
    length, ctype, code, _ = Container.header(first)
    assert (ctype, code) == (2, 0x1009)
    assert length == 12 + rec.size + 4096 and len(first) == 12 + rec.size  # short packet
    assert Container.unpack(bytes(host.ep_in.read(512, timeout=1000))).code == OK


def test_link_time_is_modelled(host, cam):
    rec = capture_one(host, cam)
    before = cam.clock.now()
    host.txn(0x1009, (rec.handle,))
    assert cam.clock.now() - before >= rec.size / 35e6
    cam.faults.slow_link(1000.0)  # 1 kB/s: the transfer takes seconds of simulated time
    before = cam.clock.now()
    host.txn(0x1009, (rec.handle,))
    assert cam.clock.now() - before >= rec.size / 1000.0
