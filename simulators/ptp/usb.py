"""The simulated camera as a USB still-image device: a pyusb ``IBackend``.

``usb.core.find(backend=cam.usb_backend())`` finds one high-speed device, VID:PID
``1209:0001`` (pid.codes "Test PID", reserved for private testing, so it never names a
real product), bDeviceClass 0 (class per interface), one configuration with interface
0 of class 6/1/1 (Still Image Capture, PIMA 15740) and three endpoints: 0x81 bulk-in,
0x02 bulk-out (wMaxPacketSize 512) and 0x83 interrupt-in (64 bytes, 8 ms). The real
transport code runs against it unchanged; the endpoint rules are those of USB 2.0
(chapter 5.8, bulk transfers) and the Still Image class spec 1.0:

- A bulk transfer ends with a short packet. A device-to-host data phase whose length is
  an exact multiple of 512 is followed by a zero-length packet: a read with room for
  more returns at the ZLP; a read that the data filled exactly leaves the ZLP pending,
  and the next read returns 0 bytes.
- A read buffer smaller than the rest of the transfer must be a multiple of 512, or the
  packet that does not fit overflows (``LIBUSB_ERROR_OVERFLOW``, errno EOVERFLOW) and
  is lost, as on real hardware.
- The device only sees a host-to-device container when its transfer ends with a short
  packet. A write whose length is a multiple of 512 needs a following zero-length write;
  without it the camera keeps waiting and the host's read of the response times out.
- Errors are raised as pyusb's libusb1 backend raises them: ``usb.core.USBError`` with
  the libusb code and errno (``EPIPE`` for a STALL, ``ENODEV`` once the device is gone,
  ``EBUSY`` when the interface is claimed elsewhere, ``EOVERFLOW``) and
  ``usb.core.USBTimeoutError`` (``ETIMEDOUT``) for a timeout; timeouts are wall-clock
  milliseconds, 0 meaning forever, as in libusb.
- Class requests on endpoint 0 (Still Image class 5.2): 0x64 Cancel (6 bytes:
  u16 0x4001, u32 transaction id) drops that transaction's data and response;
  0x66 Device Reset clears both pipes and halts and closes the PTP session;
  0x67 Get Device Status answers u16 wLength, u16 code (0x2001 OK, 0x2019 busy while
  a capture is in progress, 0x201F TransactionCancelled while an endpoint is halted),
  then the addresses of halted endpoints as u32. 0x65 GetExtendedEventData is not
  supported (control STALL). Standard GET_DESCRIPTOR (device, configuration, string)
  and CLEAR_FEATURE(ENDPOINT_HALT) work as on real hardware.
"""

from __future__ import annotations

import array
import errno
import struct
import threading
import time
from collections import deque
from collections.abc import Iterator
from types import SimpleNamespace
from typing import TYPE_CHECKING

import usb.backend
import usb.core

from drivers.ptp.codec import CONTAINER_HEADER_SIZE, Container
from drivers.ptp.constants import (
    CANCEL_REQUEST,
    DEVICE_RESET_REQUEST,
    GET_DEVICE_STATUS,
    ContainerType,
)
from drivers.ptp.constants import ResponseCode as Resp
from drivers.ptp.errors import PTPProtocolError
from simulators.ptp.responder import Reply

if TYPE_CHECKING:
    from simulators.ptp.responder import SimulatedCamera

VENDOR_ID = 0x1209  # pid.codes
PRODUCT_ID = 0x0001  # pid.codes Test PID
EP_BULK_IN, EP_BULK_OUT, EP_INTR_IN = 0x81, 0x02, 0x83
INTR_MAX_PACKET = 64
INTERFACE = 0
CONFIGURATION = 1
SPEED_HIGH = 3  # usb.util.SPEED_HIGH

# libusb error codes (libusb.h) and the errno pyusb's libusb1 backend maps them to
_LIBUSB = {
    "io": (-1, errno.EIO, "Input/output error"),
    "invalid": (-2, errno.EINVAL, "Invalid parameter"),
    "no_device": (-4, errno.ENODEV, "No such device (it may have been disconnected)"),
    "not_found": (-5, errno.ENOENT, "Entity not found"),
    "busy": (-6, errno.EBUSY, "Resource busy"),
    "timeout": (-7, errno.ETIMEDOUT, "Operation timed out"),
    "overflow": (-8, errno.EOVERFLOW, "Overflow"),
    "pipe": (-9, errno.EPIPE, "Pipe error"),
}


def _usb_error(kind: str) -> usb.core.USBError:
    code, err, text = _LIBUSB[kind]
    if kind == "timeout":
        return usb.core.USBTimeoutError(text, code, err)
    return usb.core.USBError(text, code, err)


class _Transfer:
    """One device-to-host bulk transfer queued on the bulk-in endpoint."""

    def __init__(
        self, parts: list[bytes | memoryview], tid: int, max_packet: int, stall_at: int | None
    ) -> None:
        self.parts = [memoryview(p).cast("B") for p in parts]
        self.length = sum(len(p) for p in self.parts)
        self.pos = 0
        self.tid = tid
        # a transfer that fills its last packet (or is empty) ends with a ZLP
        self.needs_zlp = self.length % max_packet == 0
        self.stall_at = stall_at

    def copy_into(self, out: memoryview, n: int) -> None:
        """Copy the next ``n`` bytes into ``out[:n]`` and advance."""
        done, skip = 0, self.pos
        for part in self.parts:
            if skip >= len(part):
                skip -= len(part)
                continue
            take = min(len(part) - skip, n - done)
            out[done : done + take] = part[skip : skip + take]
            done += take
            skip = 0
            if done == n:
                break
        self.pos += n


class _DeviceId:
    """What enumerate_devices yields: one plug-in of the camera (new after a replug)."""

    def __init__(self, address: int, generation: int) -> None:
        self.bus = 1
        self.address = address
        self.generation = generation


class _Handle:
    def __init__(self, dev: _DeviceId) -> None:
        self.dev = dev
        self.claimed: set[int] = set()
        self.open = True


class SimUsbBackend(usb.backend.IBackend):
    """A pyusb backend with one device: the simulated camera.

    Parameters
    ----------
    camera : SimulatedCamera
        The responder behind the endpoints.
    kernel_driver_active : bool
        Start with a kernel driver bound to interface 0 (claim fails with EBUSY until
        ``detach_kernel_driver``).
    """

    def __init__(self, camera: SimulatedCamera, *, kernel_driver_active: bool = False) -> None:
        super().__init__()
        self.camera = camera
        self.max_packet = camera.usb_max_packet
        self._cv = threading.Condition()
        self._generation = 1
        self._address = 5
        self._plugged = True
        self._kernel_driver = kernel_driver_active
        self._configuration = CONFIGURATION
        self._halted: set[int] = set()
        self._tx: deque[_Transfer] = deque()
        self._rx_transfer = bytearray()  # packets of the host transfer in progress
        self._rx_stream = bytearray()  # completed transfers not yet parsed
        self._pending: tuple[int, int, tuple[int, ...]] | None = None  # data-out awaited
        self._drop_budget: int | None = None
        self._drop_reappear: float | None = None
        self._dev = _DeviceId(self._address, self._generation)
        self.stats = SimpleNamespace(bulk_in_bytes=0, bulk_out_bytes=0, zlps_in=0, zlps_out=0)

    # ------------------------------------------------------------------ plug state
    def replug(self) -> None:
        """Plug the device in again: a fresh device with the next bus address."""
        with self._cv:
            self._generation += 1
            self._address += 1
            self._dev = _DeviceId(self._address, self._generation)
            self._plugged = True
            self._drop_budget = self._drop_reappear = None
            self._reset_pipes()
        self.camera.reset()

    def unplug(self) -> None:
        """Pull the cable: every call on an open handle fails with ENODEV from now on."""
        with self._cv:
            self._plugged = False
            self._cv.notify_all()
        self.camera.reset()
        self.camera.wake_event_waiters()

    @property
    def plugged(self) -> bool:
        """Whether the device is on the bus."""
        self._maybe_reappear()
        with self._cv:
            return self._plugged

    def _maybe_reappear(self) -> None:
        with self._cv:
            due = self._drop_reappear
        if due is not None and not self._plugged and self.camera.clock.now() >= due:
            self.replug()

    def _alive(self, handle: _Handle | _DeviceId) -> None:
        dev = handle.dev if isinstance(handle, _Handle) else handle
        if not self._plugged or dev.generation != self._generation:
            raise _usb_error("no_device")
        if isinstance(handle, _Handle) and not handle.open:
            raise _usb_error("invalid")

    def _reset_pipes(self) -> None:
        self._tx.clear()
        self._rx_transfer.clear()
        self._rx_stream.clear()
        self._pending = None
        self._halted.clear()
        self._cv.notify_all()

    # ------------------------------------------------------------------ descriptors
    def enumerate_devices(self) -> Iterator[_DeviceId]:
        """Yield the camera if it is plugged in."""
        self._maybe_reappear()
        with self._cv:
            devices = [self._dev] if self._plugged else []
        yield from devices

    def get_parent(self, dev: _DeviceId) -> None:
        """The camera hangs off a root hub that pyusb cannot open."""
        return None

    def get_device_descriptor(self, dev: _DeviceId) -> SimpleNamespace:
        """USB device descriptor (USB 2.0 table 9-8) plus bus/address/speed."""
        return SimpleNamespace(
            bLength=18,
            bDescriptorType=1,
            bcdUSB=0x0200,
            bDeviceClass=0,
            bDeviceSubClass=0,
            bDeviceProtocol=0,
            bMaxPacketSize0=64,
            idVendor=VENDOR_ID,
            idProduct=PRODUCT_ID,
            bcdDevice=0x0100,
            iManufacturer=1,
            iProduct=2,
            iSerialNumber=3,
            bNumConfigurations=1,
            address=dev.address,
            bus=dev.bus,
            port_number=1,
            port_numbers=(1,),
            speed=SPEED_HIGH,
        )

    def get_configuration_descriptor(self, dev: _DeviceId, config: int) -> SimpleNamespace:
        """Configuration descriptor (table 9-10); only index 0 exists."""
        if config != 0:
            raise IndexError(f"configuration index {config} out of range")
        return SimpleNamespace(
            bLength=9,
            bDescriptorType=2,
            wTotalLength=9 + 9 + 3 * 7,
            bNumInterfaces=1,
            bConfigurationValue=CONFIGURATION,
            iConfiguration=0,
            bmAttributes=0xC0,  # self-powered
            bMaxPower=1,  # 2 mA
            extra_descriptors=[],
        )

    def get_interface_descriptor(
        self, dev: _DeviceId, intf: int, alt: int, config: int
    ) -> SimpleNamespace:
        """Interface descriptor (table 9-12): class 6 (image), subclass 1, protocol 1."""
        if (intf, alt, config) != (0, 0, 0):
            raise IndexError(f"interface {intf}/{alt} of configuration {config} does not exist")
        return SimpleNamespace(
            bLength=9,
            bDescriptorType=4,
            bInterfaceNumber=INTERFACE,
            bAlternateSetting=0,
            bNumEndpoints=3,
            bInterfaceClass=6,
            bInterfaceSubClass=1,
            bInterfaceProtocol=1,
            iInterface=0,
            extra_descriptors=[],
        )

    def get_endpoint_descriptor(
        self, dev: _DeviceId, ep: int, intf: int, alt: int, config: int
    ) -> SimpleNamespace:
        """Endpoint descriptors (table 9-13): bulk-in, bulk-out, interrupt-in."""
        table = [
            (EP_BULK_IN, 0x02, self.max_packet, 0),
            (EP_BULK_OUT, 0x02, self.max_packet, 0),
            (EP_INTR_IN, 0x03, INTR_MAX_PACKET, 7),  # 2**(7-1) microframes = 8 ms
        ]
        if (intf, alt, config) != (0, 0, 0) or not 0 <= ep < len(table):
            raise IndexError(f"endpoint index {ep} does not exist")
        address, attributes, size, interval = table[ep]
        return SimpleNamespace(
            bLength=7,
            bDescriptorType=5,
            bEndpointAddress=address,
            bmAttributes=attributes,
            wMaxPacketSize=size,
            bInterval=interval,
            bRefresh=0,
            bSynchAddress=0,
            extra_descriptors=[],
        )

    def _descriptor_bytes(self, kind: int, index: int) -> bytes:
        if kind == 1:
            d = self.get_device_descriptor(self._dev)
            return struct.pack(
                "<BBHBBBBHHHBBBB",
                18, 1, d.bcdUSB, 0, 0, 0, 64, VENDOR_ID, PRODUCT_ID, d.bcdDevice, 1, 2, 3, 1,
            )  # fmt: skip
        if kind == 2 and index == 0:
            out = struct.pack("<BBHBBBBB", 9, 2, 39, 1, CONFIGURATION, 0, 0xC0, 1)
            out += struct.pack("<BBBBBBBBB", 9, 4, 0, 0, 3, 6, 1, 1, 0)
            for i in range(3):
                e = self.get_endpoint_descriptor(self._dev, i, 0, 0, 0)
                out += struct.pack(
                    "<BBBBHB", 7, 5, e.bEndpointAddress, e.bmAttributes, e.wMaxPacketSize,
                    e.bInterval,
                )  # fmt: skip
            return out
        if kind == 3:
            if index == 0:
                return bytes([4, 3, 0x09, 0x04])  # LANGID en-US
            texts = {1: self.camera.vendor, 2: self.camera.model, 3: self.camera.serial}
            if index in texts:
                raw = texts[index].encode("utf-16-le")
                return bytes([2 + len(raw), 3]) + raw
        raise _usb_error("pipe")  # a device STALLs requests it cannot answer

    # ------------------------------------------------------------------ handles
    def open_device(self, dev: _DeviceId) -> _Handle:
        """Open the device (ENODEV if it was unplugged since enumeration)."""
        with self._cv:
            self._alive(dev)
            return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        """Close the handle (releases its interfaces)."""
        dev_handle.open = False
        dev_handle.claimed.clear()

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        """SET_CONFIGURATION: resets the endpoints (halts and data toggles)."""
        with self._cv:
            self._alive(dev_handle)
            if config_value not in (0, CONFIGURATION):
                raise _usb_error("not_found")
            self._configuration = config_value
            self._halted.clear()

    def get_configuration(self, dev_handle: _Handle) -> int:
        """The active bConfigurationValue."""
        with self._cv:
            self._alive(dev_handle)
            return self._configuration

    def set_interface_altsetting(self, dev_handle: _Handle, intf: int, altsetting: int) -> None:
        """Only alternate setting 0 exists."""
        with self._cv:
            self._alive(dev_handle)
            if (intf, altsetting) != (INTERFACE, 0):
                raise _usb_error("not_found")

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        """Claim interface 0; EBUSY if a kernel driver or another process holds it."""
        with self._cv:
            self._alive(dev_handle)
            if intf != INTERFACE:
                raise _usb_error("not_found")
            if self._kernel_driver or self.camera.faults.interface_claimed_elsewhere:
                raise _usb_error("busy")
            dev_handle.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        """Release a claimed interface."""
        with self._cv:
            self._alive(dev_handle)
            dev_handle.claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: int) -> bool:
        """Whether a kernel driver is bound to the interface."""
        with self._cv:
            self._alive(dev_handle)
            return self._kernel_driver

    def detach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        """Unbind the kernel driver (ENOENT, libusb's NOT_FOUND, if none is bound)."""
        with self._cv:
            self._alive(dev_handle)
            if not self._kernel_driver:
                raise _usb_error("not_found")
            self._kernel_driver = False

    def attach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        """Bind the kernel driver again."""
        with self._cv:
            self._alive(dev_handle)
            if dev_handle.claimed:
                raise _usb_error("busy")
            self._kernel_driver = True

    def clear_halt(self, dev_handle: _Handle, ep: int) -> None:
        """CLEAR_FEATURE(ENDPOINT_HALT) on ``ep``."""
        with self._cv:
            self._alive(dev_handle)
            self._halted.discard(ep)
            self._cv.notify_all()

    def reset_device(self, dev_handle: _Handle) -> None:
        """USB port reset: pipes emptied, halts cleared, the camera drops its session."""
        with self._cv:
            self._alive(dev_handle)
            self._reset_pipes()
        self.camera.reset()

    # ------------------------------------------------------------------ bulk-out
    def bulk_write(
        self, dev_handle: _Handle, ep: int, intf: int, data: array.array, timeout: int
    ) -> int:
        """Host-to-device bulk transfer on 0x02; a short packet ends the transfer."""
        n = len(data) * data.itemsize
        with self._cv:
            self._alive(dev_handle)
            if ep != EP_BULK_OUT:
                raise _usb_error("invalid")
            if ep in self._halted:
                raise _usb_error("pipe")
        self._spend(dev_handle, n)
        self.camera.link.transfer(n)
        with self._cv:
            self._alive(dev_handle)
            self.stats.bulk_out_bytes += n
            if n == 0:
                self.stats.zlps_out += 1
            self._rx_transfer += memoryview(data).cast("B")
            if n % self.max_packet == 0 and n > 0:
                return n  # full last packet: the transfer goes on until a short packet
            self._rx_stream += self._rx_transfer
            self._rx_transfer.clear()
            self._parse_rx()
        return n

    def _parse_rx(self) -> None:
        """Act on every complete container in the received stream (lock held)."""
        while len(self._rx_stream) >= CONTAINER_HEADER_SIZE:
            try:
                length, ctype, code, tid = Container.header(self._rx_stream)
            except PTPProtocolError:
                self._protocol_violation()
                return
            if len(self._rx_stream) < length:
                return  # the rest of a long data phase is still coming
            raw = bytes(self._rx_stream[:length])
            del self._rx_stream[:length]
            if ctype == ContainerType.COMMAND:
                try:
                    cmd = Container.unpack(raw)
                except PTPProtocolError:
                    self._queue_reply(code, tid, Reply(Resp.GENERAL_ERROR))
                    continue
                if self.camera.expects_data_out(code):
                    self._pending = (code, tid, cmd.params)
                    continue
                self._pending = None
                self._run(code, tid, cmd.params, None)
            elif ctype == ContainerType.DATA:
                if self._pending and self._pending[:2] == (code, tid):
                    op, _, params = self._pending
                    self._pending = None
                    self._run(op, tid, params, raw[CONTAINER_HEADER_SIZE:])
                # a data container nobody asked for is dropped, as devices do
            else:
                self._protocol_violation()
                return
        if 0 < len(self._rx_stream) < CONTAINER_HEADER_SIZE and not self._rx_transfer:
            # a completed transfer shorter than any container header
            self._protocol_violation()

    def _protocol_violation(self) -> None:
        self._rx_stream.clear()
        self._pending = None
        self._halted.add(EP_BULK_OUT)
        self._halted.add(EP_BULK_IN)
        self._cv.notify_all()

    def _run(self, op: int, tid: int, params: tuple[int, ...], data: bytes | None) -> None:
        reply = self.camera.execute(op, tid, params, data)
        self._queue_reply(op, tid, reply)

    def _queue_reply(self, op: int, tid: int, reply: Reply) -> None:
        faults = self.camera.faults
        if reply.data is not None:
            payload = memoryview(reply.data).cast("B")
            real = CONTAINER_HEADER_SIZE + len(payload)
            lie = faults.take_lie(op, real)
            length = real if lie is None else min(lie, 0xFFFFFFFF)
            head = struct.pack("<IHHI", length, ContainerType.DATA, op, tid)
            stall = faults.take_stall(op)
            if stall is not None and stall >= real:
                stall = None
            self._tx.append(_Transfer([head, payload], tid, self.max_packet, stall))
        resp = Container(ContainerType.RESPONSE, reply.code, tid, tuple(reply.params)).pack()
        self._tx.append(_Transfer([resp], tid, self.max_packet, None))
        self._cv.notify_all()

    # ------------------------------------------------------------------ bulk-in
    def bulk_read(
        self, dev_handle: _Handle, ep: int, intf: int, buff: array.array, timeout: int
    ) -> int:
        """Device-to-host bulk transfer on 0x81 (see the module docstring for the rules)."""
        size = len(buff) * buff.itemsize
        out = memoryview(buff).cast("B")
        deadline = None if timeout == 0 else time.monotonic() + timeout / 1000.0
        with self._cv:
            while True:
                self._alive(dev_handle)
                if ep != EP_BULK_IN:
                    raise _usb_error("invalid")
                if ep in self._halted:
                    raise _usb_error("pipe")
                if self._tx:
                    break
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise _usb_error("timeout")
                self._cv.wait(left if left is not None else 0.5)
            t = self._tx[0]
            remaining = t.length - t.pos
            if remaining == 0:  # the pending zero-length packet
                self._tx.popleft()
                self.stats.zlps_in += 1
                return 0
            if t.stall_at is not None and t.pos + min(size, remaining) > t.stall_at:
                # the endpoint halts part-way: drop this transaction's data and response
                while self._tx and self._tx[0].tid == t.tid:
                    self._tx.popleft()
                self._halted.add(EP_BULK_IN)
                raise _usb_error("pipe")
            if size < remaining and size % self.max_packet:
                # the packet that does not fit is lost, the transfer goes on after it
                lost = min(remaining, -(-size // self.max_packet) * self.max_packet)
                t.pos += lost
                if t.pos == t.length and not t.needs_zlp:
                    self._tx.popleft()
                raise _usb_error("overflow")
            n = min(size, remaining)
        self._spend(dev_handle, n)
        with self._cv:
            self._alive(dev_handle)
            if not self._tx or self._tx[0] is not t:
                raise _usb_error("pipe")  # cancelled or reset meanwhile
            t.copy_into(out, n)
            self.stats.bulk_in_bytes += n
            if t.pos == t.length and (not t.needs_zlp or size > n):
                self._tx.popleft()  # short packet, or a ZLP the buffer had room to end on
                if t.needs_zlp:
                    self.stats.zlps_in += 1
        # pace last, so the simulator's own copying is not counted as the host's idle time
        self.camera.link.transfer(n)
        return n

    def _spend(self, dev_handle: _Handle, n: int) -> None:
        """Count bytes toward an armed drop_connection fault; vanish when it fires."""
        with self._cv:
            self._alive(dev_handle)
            if self._drop_budget is None:
                drop = self.camera.faults.take_drop()
                if drop is not None:
                    self._drop_budget = drop.after_bytes
                    self._drop_reappear = (
                        None
                        if drop.reappear_after_s is None
                        else self.camera.clock.now() + drop.reappear_after_s
                    )
            if self._drop_budget is None:
                return
            if n <= self._drop_budget:
                self._drop_budget -= n
                return
            self._drop_budget = None
            self._plugged = False
            self._cv.notify_all()
        self.camera.reset()
        self.camera.wake_event_waiters()
        raise _usb_error("no_device")

    # ------------------------------------------------------------------ interrupt-in
    def intr_read(
        self, dev_handle: _Handle, ep: int, intf: int, buff: array.array, timeout: int
    ) -> int:
        """One event container per interrupt transfer on 0x83."""
        with self._cv:
            self._alive(dev_handle)
            if ep != EP_INTR_IN:
                raise _usb_error("invalid")
            if ep in self._halted:
                raise _usb_error("pipe")
        deadline = None if timeout == 0 else time.monotonic() + timeout / 1000.0
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            event = self.camera.next_event(0.25 if left is None else min(left, 0.25))
            with self._cv:
                self._alive(dev_handle)
            if event is not None:
                break
            if deadline is not None and time.monotonic() >= deadline:
                raise _usb_error("timeout")
        code, tid, params = event
        raw = Container(ContainerType.EVENT, code, tid, params).pack()
        size = len(buff) * buff.itemsize
        if size < len(raw):
            raise _usb_error("overflow")
        memoryview(buff).cast("B")[: len(raw)] = raw
        return len(raw)

    # ------------------------------------------------------------------ control
    def ctrl_transfer(  # noqa: PLR0917 - pyusb's IBackend signature
        self,
        dev_handle: _Handle,
        bmRequestType: int,
        bRequest: int,
        wValue: int,
        wIndex: int,
        data: array.array,
        timeout: int,
    ) -> int:
        """Endpoint-0 requests: standard descriptors/halts and the still-image class set."""
        with self._cv:
            self._alive(dev_handle)
        direction_in = bool(bmRequestType & 0x80)
        kind = (bmRequestType >> 5) & 3  # 0 standard, 1 class
        buf = memoryview(data).cast("B") if data is not None else memoryview(b"")
        if kind == 0 and direction_in and bRequest == 6:  # GET_DESCRIPTOR
            with self._cv:
                raw = self._descriptor_bytes(wValue >> 8, wValue & 0xFF)
            n = min(len(raw), len(buf))
            buf[:n] = raw[:n]
            return n
        if kind == 0 and not direction_in and bRequest == 1 and (bmRequestType & 3) == 2:
            with self._cv:  # CLEAR_FEATURE(ENDPOINT_HALT)
                self._halted.discard(wIndex & 0xFF)
                self._cv.notify_all()
            return 0
        if kind == 0 and direction_in and bRequest == 8:  # GET_CONFIGURATION
            buf[:1] = bytes([self._configuration])
            return 1
        if kind == 1 and bRequest == CANCEL_REQUEST and not direction_in:
            return self._cancel(bytes(buf))
        if kind == 1 and bRequest == DEVICE_RESET_REQUEST and not direction_in:
            with self._cv:
                self._reset_pipes()
            self.camera.reset()
            return 0
        if kind == 1 and bRequest == GET_DEVICE_STATUS and direction_in:
            raw = self._device_status()
            n = min(len(raw), len(buf))
            buf[:n] = raw[:n]
            return n
        raise _usb_error("pipe")

    def _cancel(self, payload: bytes) -> int:
        if len(payload) < 6:
            raise _usb_error("pipe")
        code, tid = struct.unpack_from("<HI", payload, 0)
        if code != 0x4001:
            raise _usb_error("pipe")
        with self._cv:
            self._tx = deque(t for t in self._tx if t.tid != tid)
            if self._pending and self._pending[1] == tid:
                self._pending = None
            self._rx_transfer.clear()
            self._rx_stream.clear()
            self._cv.notify_all()
        return len(payload)

    def _device_status(self) -> bytes:
        with self._cv:
            halted = sorted(self._halted)
        if halted:
            code = Resp.TRANSACTION_CANCELLED
        elif self.camera.capturing:
            code = Resp.DEVICE_BUSY
        else:
            code = Resp.OK
        return struct.pack(f"<HH{len(halted)}I", 4 + 4 * len(halted), code, *halted)


__all__ = ["EP_BULK_IN", "EP_BULK_OUT", "EP_INTR_IN", "PRODUCT_ID", "VENDOR_ID", "SimUsbBackend"]
