"""PTP over USB: the still-image class transport, through pyusb.

Implements :class:`drivers.ptp.transport.Transport` on the bulk-out, bulk-in and
interrupt-in endpoints of a USB still-image class interface (class 6, subclass 1,
protocol 1; "Universal Serial Bus Still Image Capture Device Definition" 1.0, PIMA
15740 over USB). Real devices go through libusb from the ``libusb-package`` wheel (no
system package needed); tests pass the simulator's ``usb.backend.IBackend`` instead and
run exactly this code.

Framing rules this module keeps (USB still image class 1.0 §7.1-7.2, libgphoto2
``ptp-pack``/``usb.c``):

- every phase is one bulk transfer made of a 12-byte container header and its payload;
  a transfer ends with a short packet, so after a write whose length is an exact
  multiple of wMaxPacketSize a zero-length packet (ZLP) follows (ptpy omits it, and
  some bodies then wait forever);
- reads tolerate the trailing ZLP the device sends after such a data phase;
- a data phase is read in large chunks (1 MiB by default, a multiple of
  wMaxPacketSize so no packet overflows) into one reused buffer and handed to the sink;
- recovery: clear halt on every endpoint, the DeviceReset class request (0x66), poll
  GetDeviceStatus (0x67) until OK, drain the bulk-in pipe.
"""

from __future__ import annotations

import array
import contextlib
import errno
import re
import struct
import time
from typing import Any

import usb.core
import usb.util

from drivers.ptp.codec import CONTAINER_HEADER_SIZE, Container
from drivers.ptp.constants import (
    DEVICE_RESET_REQUEST,
    GET_DEVICE_STATUS,
    ContainerType,
    ResponseCode,
    name_of,
)
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.transport import (
    ChunkPipeline,
    DataSink,
    Deadline,
    Event,
    Response,
    TransportClosed,
    TransportError,
    TransportStall,
    TransportTimeout,
    trace,
)
from rig.errors import DeviceInUse, DeviceNotFound

#: USB still image class interface: class, subclass, protocol
PTP_INTERFACE = (6, 1, 1)
#: bytes per bulk read of a data phase (rounded down to a multiple of wMaxPacketSize)
DEFAULT_CHUNK = 1 << 20
#: chunks in flight between the USB reads and the sink's worker thread
PIPELINE_DEPTH = 3
#: bmRequestType of class requests to the interface (host-to-device / device-to-host)
_CLASS_OUT, _CLASS_IN = 0x21, 0xA1
_EVENT_MAX = CONTAINER_HEADER_SIZE + 3 * 4
#: container length of a data phase too long for the u32 field
_UNKNOWN_LENGTH = 0xFFFFFFFF

_CULPRITS = (
    "on Linux the GNOME volume monitor `gvfs-gphoto2-volume-monitor` (stop it, or unmount "
    "the camera in the file manager), on macOS `ptpcamerad` (quit Photos/Image Capture, "
    "then `killall ptpcamerad`), or another gphoto2 or rig process"
)


def default_backend() -> Any:
    """Load libusb 1.0 from the ``libusb-package`` wheel, as a pyusb backend."""
    import libusb_package
    import usb.backend.libusb1

    backend = usb.backend.libusb1.get_backend(find_library=libusb_package.find_library)
    if backend is None:
        raise DeviceNotFound(
            "libusb could not be loaded from the libusb-package wheel; reinstall it with "
            "`pip install --force-reinstall libusb-package`"
        )
    return backend


# --------------------------------------------------------------------------- finding


def parse_selector(selector: str) -> dict[str, int]:
    """Parse the part of a ``usb:`` URL after the colon.

    ``""`` (first camera), ``"VID:PID"`` in hex (``04a9:3218``) or ``"BUS.ADDR"`` in
    decimal (``1.4`` or ``001.004``). Returns keyword arguments for :func:`find_cameras`.
    """
    from rig.errors import ConfigError

    s = selector.strip()
    if not s:
        return {}
    if m := re.fullmatch(r"([0-9a-fA-F]{1,4}):([0-9a-fA-F]{1,4})", s):
        return {"vid": int(m[1], 16), "pid": int(m[2], 16)}
    if m := re.fullmatch(r"(\d{1,3})\.(\d{1,3})", s):
        return {"bus": int(m[1]), "address": int(m[2])}
    raise ConfigError(
        f"usb:{selector} is not a camera selector; use usb: (first camera), "
        "usb:VID:PID in hex (usb:04a9:3218) or usb:BUS.ADDR (usb:1.4, see `lsusb`)"
    )


def ptp_interface(device: Any) -> tuple[Any, Any] | None:
    """``(configuration, interface)`` of the first class 6/1/1 interface of ``device``."""
    for cfg in device:
        for intf in cfg:
            triple = (intf.bInterfaceClass, intf.bInterfaceSubClass, intf.bInterfaceProtocol)
            if triple == PTP_INTERFACE:
                return cfg, intf
    return None


def find_cameras(
    *,
    backend: Any = None,
    vid: int | None = None,
    pid: int | None = None,
    bus: int | None = None,
    address: int | None = None,
) -> list[Any]:
    """Every USB device with a PTP interface (class 6/1/1) matching the filters.

    The interface class is checked, not the device class: most cameras report device
    class 0 ("defined by the interface").
    """
    backend = backend if backend is not None else default_backend()

    def match(dev: Any) -> bool:
        if vid is not None and dev.idVendor != vid:
            return False
        if pid is not None and dev.idProduct != pid:
            return False
        if bus is not None and dev.bus != bus:
            return False
        if address is not None and dev.address != address:
            return False
        try:
            return ptp_interface(dev) is not None
        except usb.core.USBError:
            return False  # a device whose descriptors cannot be read is not ours

    return list(usb.core.find(find_all=True, backend=backend, custom_match=match))


def device_url(device: Any) -> str:
    """``usb:BUS.ADDR`` of a pyusb device (``usb:VID:PID`` if the bus is unknown)."""
    if device.bus is not None and device.address is not None:
        return f"usb:{device.bus:03d}.{device.address:03d}"
    return f"usb:{device.idVendor:04x}:{device.idProduct:04x}"


# --------------------------------------------------------------------------- transport


def _round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def _errno(exc: usb.core.USBError) -> int | None:
    return exc.errno if exc.errno is not None else None


class UsbTransport:
    """PTP over one USB still-image interface.

    Parameters
    ----------
    device : usb.core.Device
        A device with a class 6/1/1 interface (see :func:`find_cameras`).
    chunk_size : int
        Bytes per bulk read of a data phase; rounded to a multiple of wMaxPacketSize.
    reconnect_wait : float
        Seconds :meth:`reconnect` waits for the device to come back on the bus.
    status_wait : float
        Seconds :meth:`reset` polls GetDeviceStatus for OK (a body finishing a long
        exposure answers DeviceBusy until it is done).
    """

    def __init__(
        self,
        device: Any,
        *,
        chunk_size: int = DEFAULT_CHUNK,
        reconnect_wait: float = 5.0,
        status_wait: float = 35.0,
    ) -> None:
        self.reconnect_wait = reconnect_wait
        self.status_wait = status_wait
        self.device = device
        self.url = device_url(device)
        self._backend = device.backend
        self._ids = (device.idVendor, device.idProduct)
        self._chunk_request = chunk_size
        self._detached = False
        self._closed = False
        self._open()

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, selector: str = "", *, backend: Any = None, **kwargs: Any) -> UsbTransport:
        """Open the camera a ``usb:`` selector names (see :func:`parse_selector`)."""
        filters = parse_selector(selector)
        found = find_cameras(backend=backend, **filters)
        if not found:
            what = f"matching usb:{selector} " if selector else ""
            raise DeviceNotFound(
                f"no PTP camera {what}on USB (interface class 6/1/1); check the cable, "
                "that the camera is switched on and set to PTP/PC mode (not mass storage), "
                "and `lsusb` for its VID:PID or bus.address"
            )
        return cls(found[0], **kwargs)

    def _open(self) -> None:
        dev = self.device
        try:
            found = ptp_interface(dev)
        except usb.core.USBError as exc:
            raise self._map_open_error(exc, "reading descriptors") from exc
        if found is None:
            raise DeviceNotFound(f"{self.url} has no PTP interface (class 6/1/1)")
        cfg, intf = found
        alt = intf.bAlternateSetting
        self.interface_number = intf.bInterfaceNumber
        with contextlib.suppress(NotImplementedError, usb.core.USBError):
            if dev.is_kernel_driver_active(self.interface_number):
                try:
                    dev.detach_kernel_driver(self.interface_number)
                    self._detached = True
                except usb.core.USBError as exc:
                    raise self._map_open_error(exc, "detaching the kernel driver") from exc
        try:
            try:
                active = dev.get_active_configuration()
            except usb.core.USBError:
                active = None
            if active is None or active.bConfigurationValue != cfg.bConfigurationValue:
                dev.set_configuration(cfg.bConfigurationValue)
                active = dev.get_active_configuration()
            intf = active[(self.interface_number, alt)]
            usb.util.claim_interface(dev, self.interface_number)
        except usb.core.USBError as exc:
            raise self._map_open_error(exc, "claiming the PTP interface") from exc
        self._find_endpoints(intf)
        self._closed = False

    def _map_open_error(self, exc: usb.core.USBError, doing: str) -> Exception:
        code = _errno(exc)
        if code in (errno.EBUSY, errno.EACCES):
            extra = ""
            if code == errno.EACCES:
                extra = (
                    "; if nothing else runs, you lack permission: install libgphoto2's udev "
                    "rules or give your user access to /dev/bus/usb"
                )
            return DeviceInUse(
                f"camera {self.url} is held by another program ({doing} failed: {exc}). "
                f"Close it and retry: {_CULPRITS}{extra}"
            )
        if code == errno.ENODEV:
            return TransportClosed(f"camera {self.url} disappeared while {doing}")
        return TransportError(f"camera {self.url}: {doing} failed: {exc}")

    def _find_endpoints(self, intf: Any) -> None:
        def pick(direction: int, kind: int) -> Any:
            for ep in intf:
                if (
                    usb.util.endpoint_direction(ep.bEndpointAddress) == direction
                    and usb.util.endpoint_type(ep.bmAttributes) == kind
                ):
                    return ep
            return None

        ep_out = pick(usb.util.ENDPOINT_OUT, usb.util.ENDPOINT_TYPE_BULK)
        ep_in = pick(usb.util.ENDPOINT_IN, usb.util.ENDPOINT_TYPE_BULK)
        ep_int = pick(usb.util.ENDPOINT_IN, usb.util.ENDPOINT_TYPE_INTR)
        if ep_out is None or ep_in is None:
            raise DeviceNotFound(
                f"{self.url}: the PTP interface lacks a bulk-in or bulk-out endpoint"
            )
        self.ep_out = ep_out.bEndpointAddress
        self.ep_in = ep_in.bEndpointAddress
        self.ep_int = ep_int.bEndpointAddress if ep_int is not None else None
        self.max_packet = ep_in.wMaxPacketSize or 512
        self.max_packet_out = ep_out.wMaxPacketSize or 512
        self._int_size = (
            _round_up(_EVENT_MAX, ep_int.wMaxPacketSize or 8) if ep_int is not None else 0
        )
        self.chunk_size = max(
            self.max_packet, self._chunk_request // self.max_packet * self.max_packet
        )
        self._buf = array.array("B", b"\0") * self.chunk_size
        self._view = memoryview(self._buf)

    # ------------------------------------------------------------------ errors
    def _map_io(self, exc: usb.core.USBError, doing: str) -> Exception:
        code = _errno(exc)
        if isinstance(exc, usb.core.USBTimeoutError) or code == errno.ETIMEDOUT:
            return TransportTimeout(f"camera {self.url} did not answer in time ({doing})")
        if code == errno.EPIPE:
            return TransportStall(f"camera {self.url} stalled the endpoint ({doing})")
        if code in (errno.ENODEV, errno.ENOENT, errno.ESHUTDOWN):
            return TransportClosed(
                f"camera {self.url} is gone ({doing}: {exc}); check the cable and that the "
                "camera is on, then run again (a session resumes from its journal)"
            )
        return TransportError(f"camera {self.url}: USB error while {doing}: {exc}")

    @staticmethod
    def _ms(deadline: Deadline) -> int:
        if deadline.expired():
            raise TransportTimeout("deadline passed")
        return max(1, int(deadline.remaining() * 1000))

    # ------------------------------------------------------------------ writing
    def _write(self, data: bytes, deadline: Deadline, doing: str) -> None:
        try:
            sent = self.device.write(self.ep_out, data, self._ms(deadline))
            if sent != len(data):
                raise TransportError(
                    f"camera {self.url} took {sent} of {len(data)} bytes ({doing})"
                )
            if len(data) % self.max_packet_out == 0:
                # a transfer that fills its last packet is only ended by a ZLP
                trace(">>", "ZLP", b"")
                self.device.write(self.ep_out, b"", self._ms(deadline))
        except usb.core.USBError as exc:
            raise self._map_io(exc, doing) from exc
        except TransportTimeout as exc:
            raise TransportTimeout(f"camera {self.url} did not answer in time ({doing})") from exc

    def send_request(
        self,
        code: int,
        transaction_id: int,
        params: tuple[int, ...],
        *,
        data_out: bool,
        timeout: float,
    ) -> None:
        """Send the command container (the USB framing does not announce data)."""
        packet = Container(ContainerType.COMMAND, code, transaction_id, tuple(params)).pack()
        trace(">>", f"command {name_of(code)} tid={transaction_id}", packet)
        self._write(packet, Deadline(timeout), f"sending {name_of(code)}")

    def send_data(self, code: int, transaction_id: int, data: bytes, *, timeout: float) -> None:
        """Send a data container: header and payload in one bulk transfer."""
        packet = Container(ContainerType.DATA, code, transaction_id, (), bytes(data)).pack()
        trace(">>", f"data {name_of(code)} tid={transaction_id}", packet)
        self._write(packet, Deadline(timeout), f"sending data for {name_of(code)}")

    # ------------------------------------------------------------------ reading
    def _read_into(self, buf: array.array, deadline: Deadline, doing: str) -> int:
        try:
            return self.device.read(self.ep_in, buf, self._ms(deadline))
        except usb.core.USBError as exc:
            raise self._map_io(exc, doing) from exc
        except TransportTimeout as exc:
            raise TransportTimeout(f"camera {self.url} did not answer in time ({doing})") from exc

    def _read_transfer(self, deadline: Deadline, doing: str) -> int:
        """Read the next non-empty transfer into the chunk buffer; skip stray ZLPs."""
        while True:
            n = self._read_into(self._buf, deadline, doing)
            if n:
                return n
            trace("<<", "ZLP", b"")

    def receive(
        self, code: int, transaction_id: int, sink: DataSink, *, timeout: float
    ) -> Response:
        """Read an optional data phase into ``sink``, then the response container."""
        deadline = Deadline(timeout)
        op = name_of(code)
        n = self._read_transfer(deadline, f"waiting for the answer to {op}")
        length, ctype, got_code, got_tid = Container.header(self._view[:n])
        if ctype == ContainerType.DATA:
            self._check_phase(code, transaction_id, got_code, got_tid, "data phase")
            trace("<<", f"data {op} tid={got_tid} length={length}", self._view[:n])
            self._stream_data(length, n, sink, deadline, op)
            n = self._read_transfer(deadline, f"waiting for the response to {op}")
            length, ctype, got_code, got_tid = Container.header(self._view[:n])
        if ctype != ContainerType.RESPONSE:
            raise PTPProtocolError(
                f"camera {self.url}: expected the response to {op}, got a "
                f"{ContainerType(ctype).name.lower()} container",
                field="container.type",
            )
        container = Container.unpack(self._view[:n])
        trace("<<", f"response {name_of(container.code)} tid={got_tid}", self._view[:n])
        return Response(container.code, container.transaction_id, container.params)

    def _check_phase(self, code: int, tid: int, got_code: int, got_tid: int, what: str) -> None:
        if got_tid != tid or got_code != code:
            raise PTPProtocolError(
                f"camera {self.url}: {what} of {name_of(got_code)} transaction {got_tid} "
                f"arrived during {name_of(code)} transaction {tid} (stale data)",
                field="container.transaction_id",
            )

    def _stream_data(
        self, length: int, first: int, sink: DataSink, deadline: Deadline, op: str
    ) -> None:
        if length == _UNKNOWN_LENGTH:
            self._stream_unknown_length(first, sink, deadline, op)
            return
        total = length - CONTAINER_HEADER_SIZE
        sink.start(total)
        received = first - CONTAINER_HEADER_SIZE
        if received > total:
            raise PTPProtocolError(
                f"camera {self.url}: {op} data container says {length} bytes but the "
                f"transfer carried {first}",
                field="container.length",
            )
        sink.write(self._view[CONTAINER_HEADER_SIZE:first])
        if received >= total:
            return
        last, asked = first, self.chunk_size
        pipe = ChunkPipeline(sink, self.chunk_size, depth=PIPELINE_DEPTH)
        ok = False
        try:
            while received < total:
                if last < asked:
                    # a short packet ended the transfer before the announced length
                    raise PTPProtocolError(
                        f"camera {self.url}: {op} data container says {length} bytes, the "
                        f"transfer ended after {received + CONTAINER_HEADER_SIZE}",
                        field="container.length",
                    )
                remaining = total - received
                if remaining >= self.chunk_size:
                    buf, recycle = pipe.buffer(), True
                else:
                    # the rest rounded up to whole packets, so a well-behaved device's final
                    # short packet (or exact end) finishes the read without overflow
                    buf, recycle = (
                        array.array("B", b"\0") * _round_up(remaining, self.max_packet),
                        False,
                    )
                asked = len(buf)
                try:
                    last = self._read_into(buf, deadline, f"reading {op} data")
                except BaseException:
                    if recycle:
                        pipe.release(buf)
                    raise
                if received + last > total:
                    raise PTPProtocolError(
                        f"camera {self.url}: {op} data container says {length} bytes, more arrived",
                        field="container.length",
                    )
                received += last
                pipe.submit(buf, last, recycle=recycle)
            ok = True
        finally:
            pipe.close(check=ok)

    def _stream_unknown_length(
        self, first: int, sink: DataSink, deadline: Deadline, op: str
    ) -> None:
        """A data container of 4 GiB or more says 0xFFFFFFFF: read to the short packet.

        (MTP 1.1 D.2.1 / libgphoto2 ``ptp_usb_getdata``: the u32 length cannot hold it,
        so the end of the transfer marks the end of the data.)
        """
        sink.start(None)
        sink.write(self._view[CONTAINER_HEADER_SIZE:first])
        last, asked = first, self.chunk_size
        pipe = ChunkPipeline(sink, self.chunk_size, depth=PIPELINE_DEPTH)
        ok = False
        try:
            while last == asked:
                buf = pipe.buffer()
                try:
                    last = self._read_into(buf, deadline, f"reading {op} data")
                except BaseException:
                    pipe.release(buf)
                    raise
                pipe.submit(buf, last)
            ok = True
        finally:
            pipe.close(check=ok)

    # ------------------------------------------------------------------ events
    def read_event(self, timeout: float) -> Event | None:
        """Read one event container from the interrupt endpoint."""
        if self.ep_int is None:
            time.sleep(timeout)
            return None
        deadline = Deadline(timeout)
        try:
            data = bytes(self.device.read(self.ep_int, self._int_size, self._ms(deadline)))
            if not data:
                return None
            length = struct.unpack_from("<I", data)[0] if len(data) >= 4 else 0
            # a slow interrupt pipe may split a container over several transfers
            while 4 <= len(data) < length <= _EVENT_MAX:
                more = self.device.read(self.ep_int, self._int_size, 1000)
                if not more:
                    break
                data += bytes(more)
        except usb.core.USBError as exc:
            err = self._map_io(exc, "reading events")
            if isinstance(err, TransportTimeout):
                return None
            raise err from exc
        except TransportTimeout:
            return None
        trace("<<", "event", data)
        container = Container.unpack(data)
        if container.type != ContainerType.EVENT:
            raise PTPProtocolError(
                f"camera {self.url}: a {ContainerType(container.type).name.lower()} container "
                "arrived on the interrupt endpoint",
                field="container.type",
            )
        return Event(container.code, container.transaction_id, container.params)

    # ------------------------------------------------------------------ recovery
    def reset(self) -> None:
        """Clear halts, send DeviceReset (0x66), wait for GetDeviceStatus OK, drain."""
        dev = self.device
        for ep in (self.ep_in, self.ep_out, self.ep_int):
            if ep is not None:
                try:
                    dev.clear_halt(ep)
                except usb.core.USBError as exc:
                    if _errno(exc) == errno.ENODEV:
                        raise self._map_io(exc, "clearing a halt") from exc
        try:
            dev.ctrl_transfer(
                _CLASS_OUT, DEVICE_RESET_REQUEST, 0, self.interface_number, None, 2000
            )
        except usb.core.USBError as exc:
            raise self._map_io(exc, "sending DeviceReset") from exc
        self._wait_status_ok(Deadline(self.status_wait))
        self._drain()

    def device_status(self) -> tuple[int, tuple[int, ...]]:
        """GetDeviceStatus (0x67): the response code and the halted endpoints."""
        try:
            raw = bytes(
                self.device.ctrl_transfer(
                    _CLASS_IN, GET_DEVICE_STATUS, 0, self.interface_number, 64, 2000
                )
            )
        except usb.core.USBError as exc:
            raise self._map_io(exc, "reading GetDeviceStatus") from exc
        if len(raw) < 4:
            raise PTPProtocolError(
                f"camera {self.url}: GetDeviceStatus returned {len(raw)} bytes",
                field="device_status.length",
            )
        length, code = struct.unpack_from("<HH", raw)
        count = max(0, (min(length, len(raw)) - 4) // 4)
        params = struct.unpack_from(f"<{count}I", raw, 4)
        return code, params

    def _wait_status_ok(self, deadline: Deadline) -> None:
        delay = 0.01
        while True:
            code, halted = self.device_status()
            for ep in halted:
                with contextlib.suppress(usb.core.USBError):
                    self.device.clear_halt(ep)
            if code == ResponseCode.OK:
                return
            if deadline.expired():
                raise TransportTimeout(
                    f"camera {self.url} still reports {name_of(code)} after DeviceReset; "
                    "switch it off and on"
                )
            time.sleep(delay)
            delay = min(delay * 2, 0.2)

    def _drain(self) -> None:
        """Discard whatever a half-finished transaction left in the bulk-in pipe."""
        for _ in range(4096):
            try:
                n = self.device.read(self.ep_in, self._buf, 20)
            except usb.core.USBError as exc:
                err = self._map_io(exc, "draining")
                if isinstance(err, TransportTimeout):
                    return
                if isinstance(err, TransportStall):
                    with contextlib.suppress(usb.core.USBError):
                        self.device.clear_halt(self.ep_in)
                    continue
                raise err from exc
            trace("<<", "drained", self._view[:n])

    def reconnect(self) -> None:
        """Find the same VID:PID again (the bus address changes on replug) and open it."""
        with contextlib.suppress(Exception):
            usb.util.dispose_resources(self.device)
        vid, pid = self._ids
        deadline = Deadline(self.reconnect_wait)
        found = find_cameras(backend=self._backend, vid=vid, pid=pid)
        while not found and not deadline.expired():
            time.sleep(0.1)  # a camera re-enumerates a second or two after a glitch
            found = find_cameras(backend=self._backend, vid=vid, pid=pid)
        if not found:
            raise TransportClosed(
                f"camera {self.url} ({vid:04x}:{pid:04x}) is no longer on the bus; plug it "
                "back in or switch it on, then run again"
            )
        self.device = found[0]
        self.url = device_url(self.device)
        self._open()

    def close(self) -> None:
        """Release the interface (and give a detached kernel driver its device back)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            usb.util.release_interface(self.device, self.interface_number)
        if self._detached:
            with contextlib.suppress(Exception):
                self.device.attach_kernel_driver(self.interface_number)
        with contextlib.suppress(Exception):
            usb.util.dispose_resources(self.device)


__all__ = [
    "DEFAULT_CHUNK",
    "PTP_INTERFACE",
    "UsbTransport",
    "default_backend",
    "device_url",
    "find_cameras",
    "parse_selector",
    "ptp_interface",
]
