"""A scripted USB wire for byte-exact tests: a pyusb ``IBackend`` that records every
bulk-out transfer and answers bulk-in reads from a queue the test fills.

It is a test double of the *hardware* (the libusb layer), not of our code: the real
``UsbTransport`` and ``Session`` run on top of it, so the tests state the exact bytes
each way.
"""

from __future__ import annotations

import errno
import struct
from collections import deque
from types import SimpleNamespace

import usb.backend
import usb.core

MPS = 512


def usb_error(kind: str) -> usb.core.USBError:
    table = {
        "pipe": (-9, errno.EPIPE),
        "no_device": (-4, errno.ENODEV),
        "busy": (-6, errno.EBUSY),
        "access": (-3, errno.EACCES),
        "timeout": (-7, errno.ETIMEDOUT),
    }
    code, err = table[kind]
    if kind == "timeout":
        return usb.core.USBTimeoutError("Operation timed out", code, err)
    return usb.core.USBError(kind, code, err)


def container(ctype: int, code: int, tid: int, *params: int, payload: bytes = b"") -> bytes:
    body = payload if ctype == 2 else b"".join(struct.pack("<I", p) for p in params)
    return struct.pack("<IHHI", 12 + len(body), ctype, code, tid) + body


def response(code: int, tid: int, *params: int) -> bytes:
    return container(3, code, tid, *params)


def data(code: int, tid: int, payload: bytes) -> bytes:
    return container(2, code, tid, payload=payload)


class ScriptedUsb(usb.backend.IBackend):
    """One device (VID:PID 1209:0002) with a 6/1/1 interface: bulk 0x81/0x02, intr 0x83."""

    def __init__(self, *, interface_class: tuple[int, int, int] = (6, 1, 1)) -> None:
        self.interface_class = interface_class
        self.writes: list[bytes] = []  # every bulk-out transfer, ZLPs as b""
        self.reads: deque[bytes | Exception] = deque()  # one entry per bulk-in transfer
        self.read_sizes: list[int] = []  # buffer size of every bulk-in read
        self.events: deque[bytes] = deque()
        self.control: list[tuple[int, int, int, int]] = []
        self.halts_cleared: list[int] = []
        self.claim_error: Exception | None = None
        self.status = b"\x04\x00\x01\x20"  # GetDeviceStatus: length 4, OK
        self.present = True

    # ------------------------------------------------------------------ descriptors
    def enumerate_devices(self):
        if self.present:
            yield "dev"

    def get_device_descriptor(self, dev):
        return SimpleNamespace(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0,
            bDeviceSubClass=0, bDeviceProtocol=0, bMaxPacketSize0=64, idVendor=0x1209,
            idProduct=0x0002, bcdDevice=0x0100, iManufacturer=0, iProduct=0,
            iSerialNumber=0, bNumConfigurations=1, address=7, bus=2, port_number=1,
            port_numbers=(1,), speed=3,
        )  # fmt: skip

    def get_configuration_descriptor(self, dev, config):
        return SimpleNamespace(
            bLength=9, bDescriptorType=2, wTotalLength=39, bNumInterfaces=1,
            bConfigurationValue=1, iConfiguration=0, bmAttributes=0xC0, bMaxPower=50,
            extra_descriptors=[],
        )  # fmt: skip

    def get_interface_descriptor(self, dev, intf, alt, config):
        if intf != 0 or alt != 0:
            raise IndexError("no such interface")
        c, s, p = self.interface_class
        return SimpleNamespace(
            bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=0,
            bNumEndpoints=3, bInterfaceClass=c, bInterfaceSubClass=s, bInterfaceProtocol=p,
            iInterface=0, extra_descriptors=[],
        )  # fmt: skip

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        if ep > 2:
            raise IndexError("no such endpoint")
        addr, attr, mps = [(0x81, 2, MPS), (0x02, 2, MPS), (0x83, 3, 64)][ep]
        return SimpleNamespace(
            bLength=7, bDescriptorType=5, bEndpointAddress=addr, bmAttributes=attr,
            wMaxPacketSize=mps, bInterval=8 if attr == 3 else 0, bRefresh=0,
            bSynchAddress=0, extra_descriptors=[],
        )  # fmt: skip

    # ------------------------------------------------------------------ device
    def open_device(self, dev):
        if not self.present:
            raise usb_error("no_device")
        return "handle"

    def close_device(self, dev_handle):
        pass

    def set_configuration(self, dev_handle, config_value):
        pass

    def get_configuration(self, dev_handle):
        return 1

    def claim_interface(self, dev_handle, intf):
        if self.claim_error is not None:
            raise self.claim_error

    def release_interface(self, dev_handle, intf):
        pass

    def clear_halt(self, dev_handle, ep):
        self.halts_cleared.append(ep)

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        self.control.append((bmRequestType, bRequest, wValue, wIndex))
        if bmRequestType & 0x80:
            n = len(self.status)
            memoryview(data).cast("B")[:n] = self.status
            return n
        return len(data)

    # ------------------------------------------------------------------ pipes
    def bulk_write(self, dev_handle, ep, intf, data, timeout):
        self.writes.append(bytes(data))
        return len(data)

    def bulk_read(self, dev_handle, ep, intf, buff, timeout):
        self.read_sizes.append(len(buff))
        if not self.reads:
            raise usb_error("timeout")
        item = self.reads.popleft()
        if isinstance(item, Exception):
            raise item
        if len(item) > len(buff):
            raise AssertionError(f"test scripted {len(item)} bytes for a {len(buff)}-byte read")
        memoryview(buff).cast("B")[: len(item)] = item
        return len(item)

    def intr_read(self, dev_handle, ep, intf, buff, timeout):
        if not self.events:
            raise usb_error("timeout")
        item = self.events.popleft()
        memoryview(buff).cast("B")[: len(item)] = item
        return len(item)
