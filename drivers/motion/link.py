"""The byte link to a motion controller, and the one place that logs its traffic.

A :class:`SerialLink` opens any pyserial URL or path through ``serial.serial_for_url``
(a tty, ``socket://``, ``rfc2217://``, ``loop://`` or a registered scheme such as
``sim://``); the controller dialects above it never learn which.

On a tty it clears ``HUPCL`` right after opening (``stty -hupcl``): Linux then keeps DTR
asserted when the port closes, so the next open raises no DTR edge and an Arduino-based
controller (whose auto-reset fires on that edge) keeps running, and keeps its machine
position, between ``rig`` commands. The first open after plugging in still resets it.

Every byte each way goes through :meth:`SerialLink.write` and
:meth:`SerialLink.read_line`, which log it to the ``drivers.motion.traffic`` logger (a
hexdump at DEBUG when ``hexdump=True``, like pyserial's ``spy://``) and append it to an
optional :class:`TrafficLog`.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from drivers.motion.errors import PortNotFound
from rig.errors import DeviceInUse, Disconnected

log = logging.getLogger("drivers.motion.traffic")


class Timebase(Protocol):
    """What the drivers need of a clock (``simulators.clock.Clock`` fits, so does wall time)."""

    def now(self) -> float:
        """Seconds."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass."""
        ...

    def to_wall(self, seconds: float) -> float:
        """Wall seconds that ``seconds`` take."""
        ...


class WallClock:
    """Real time (the default timebase)."""

    def now(self) -> float:
        """Monotonic seconds."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Sleep ``seconds``."""
        if seconds > 0:
            time.sleep(seconds)

    def to_wall(self, seconds: float) -> float:
        """Identity."""
        return seconds


@dataclasses.dataclass(frozen=True)
class Traffic:
    """One chunk on the wire: ``direction`` is ``"tx"`` (to the device) or ``"rx"``."""

    wall_time: float
    direction: str
    data: bytes


class TrafficLog:
    """Records every byte each way (thread-safe); tests use it as the byte log."""

    def __init__(self) -> None:
        self._items: list[Traffic] = []
        self._lock = threading.Lock()

    def add(self, direction: str, data: bytes) -> None:
        """Append one chunk."""
        with self._lock:
            self._items.append(Traffic(time.monotonic(), direction, bytes(data)))

    @property
    def items(self) -> list[Traffic]:
        """A copy of all chunks so far."""
        with self._lock:
            return list(self._items)

    def sent(self) -> bytes:
        """Every byte sent to the device, concatenated."""
        return b"".join(t.data for t in self.items if t.direction == "tx")

    def received(self) -> bytes:
        """Every byte received from the device, concatenated."""
        return b"".join(t.data for t in self.items if t.direction == "rx")

    def mark(self) -> int:
        """Position to pass to :meth:`sent_since`."""
        with self._lock:
            return len(self._items)

    def sent_since(self, mark: int) -> bytes:
        """Bytes sent since :meth:`mark` returned ``mark``."""
        items = self.items[mark:]
        return b"".join(t.data for t in items if t.direction == "tx")


def hexdump(data: bytes) -> str:
    """``0000  47 30 20 58  G0 X`` style dump (16 bytes a row)."""
    rows = []
    for i in range(0, len(data), 16):
        chunk = data[i : i + 16]
        hexes = " ".join(f"{b:02x}" for b in chunk)
        text = "".join(chr(b) if 32 <= b < 127 else "." for b in chunk)
        rows.append(f"{i:04x}  {hexes:<47}  {text}")
    return "\n".join(rows)


PortOpener = Callable[..., Any]


def _default_opener(url: str, **kwargs: Any) -> Any:
    import serial

    return serial.serial_for_url(url, **kwargs)


try:
    import termios

    _TERMIOS_ERRORS: tuple[type[BaseException], ...] = (termios.error,)
except ImportError:  # not POSIX
    _TERMIOS_ERRORS = ()


class SerialLink:
    """A byte link over pyserial, with line reassembly and traffic logging.

    Parameters
    ----------
    url : str
        A path (``/dev/ttyACM0``) or any pyserial URL.
    baudrate : int
        115200 for GRBL 1.1.
    open_port : callable, optional
        ``open_port(url, **kwargs)`` returning an open pyserial-like object; defaults to
        ``serial.serial_for_url``. Unit tests pass a byte-level fake port here.
    traffic : TrafficLog, optional
        Records every byte each way.
    hexdump : bool
        Log a hexdump of each chunk at DEBUG level (otherwise a ``repr``).
    read_timeout : float
        Longest wall time one low-level read may block (shorter near a deadline); lines
        are reassembled across reads.
    keep_dtr : bool
        Clear ``HUPCL`` on a tty so closing it does not drop DTR (no reset on the next
        open of a board that resets on DTR).
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115200,
        open_port: PortOpener | None = None,
        traffic: TrafficLog | None = None,
        hexdump: bool = False,
        read_timeout: float = 0.05,
        keep_dtr: bool = True,
    ) -> None:
        self.url = url
        self.keep_dtr = keep_dtr
        self.hupcl_cleared = False
        self.baudrate = baudrate
        self._open_port = open_port or _default_opener
        self.traffic = traffic
        self.hexdump = hexdump
        self.read_timeout = read_timeout
        self._port: Any = None
        self._rx = bytearray()
        self._timeout_now: float | None = None
        self._write_lock = threading.Lock()

    # ------------------------------------------------------------------ open / close
    @property
    def is_open(self) -> bool:
        """True while the port is open."""
        return self._port is not None

    def open(self) -> None:
        """Open the port; PortNotFound / DeviceInUse name the port on failure."""
        import serial

        self._rx.clear()
        self._timeout_now = self.read_timeout
        try:
            self._port = self._open_port(
                self.url, baudrate=self.baudrate, timeout=self.read_timeout, write_timeout=2.0
            )
        except serial.SerialException as exc:
            text = str(exc)
            if "busy" in text.lower() or "permission" in text.lower():
                raise DeviceInUse(
                    f"motion port {self.url} cannot be opened ({text}); close the other "
                    "program using it or fix its permissions (dialout group)"
                ) from exc
            raise PortNotFound(
                f"motion port {self.url} cannot be opened ({text}); check the cable and the "
                "port name (ls /dev/serial/by-id)"
            ) from exc
        except ValueError as exc:  # pyserial: unknown URL scheme, bad option
            raise PortNotFound(
                f"motion port {self.url!r} is not a valid port or URL: {exc}"
            ) from exc
        except _TERMIOS_ERRORS as exc:  # a tty that vanished between open and tcsetattr
            raise PortNotFound(
                f"motion port {self.url} went away while opening ({exc}); check the cable"
            ) from exc
        self.hupcl_cleared = self._clear_hupcl() if self.keep_dtr else False
        log.debug("%s opened", self.url)

    def _clear_hupcl(self) -> bool:
        """``stty -hupcl`` on a tty: DTR stays up after close (False when not a tty)."""
        if not _TERMIOS_ERRORS:
            return False
        import os
        import termios

        try:
            fd = self._port.fileno()
        except (AttributeError, OSError, ValueError, TypeError):
            return False  # socket://, sim://, loop://: no modem lines
        if not isinstance(fd, int) or not os.isatty(fd):
            return False
        try:
            attrs = termios.tcgetattr(fd)
            if attrs[2] & termios.HUPCL:
                attrs[2] &= ~termios.HUPCL
                termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            log.info("%s: cannot clear HUPCL (%s); a board may reset on each open", self.url, exc)
            return False
        return True

    def close(self) -> None:
        """Close the port (idempotent)."""
        port, self._port = self._port, None
        if port is not None:
            # pyserial's socket:// close() skips socket.close() when shutdown() fails on a
            # connection the peer already dropped; close that socket ourselves
            sock = getattr(port, "_socket", None)
            try:
                port.close()
            except Exception:  # closing a dead port must not raise
                log.debug("%s: close failed", self.url, exc_info=True)
            if sock is not None and hasattr(sock, "close"):
                sock.close()
            log.debug("%s closed", self.url)

    # ------------------------------------------------------------------ bytes
    def _log(self, direction: str, data: bytes) -> None:
        if self.traffic is not None:
            self.traffic.add(direction, data)
        if log.isEnabledFor(logging.DEBUG):
            arrow = ">>" if direction == "tx" else "<<"
            if self.hexdump:
                log.debug("%s %s\n%s", self.url, arrow, hexdump(data))
            else:
                log.debug("%s %s %r", self.url, arrow, data)

    def _lost(self, exc: BaseException) -> Disconnected:
        self.close()
        return Disconnected(
            f"lost the link to motion controller on {self.url} ({exc}); check the USB cable, "
            "then reconnect (the driver reopens the port)"
        )

    def write(self, data: bytes) -> None:
        """Send ``data`` (thread-safe: real-time bytes may come from another thread)."""
        if self._port is None:
            raise Disconnected(f"motion port {self.url} is not open")
        with self._write_lock:
            self._log("tx", data)
            try:
                self._port.write(data)
                self._port.flush()
            except (OSError, ValueError, *_TERMIOS_ERRORS) as exc:  # SerialException: OSError
                raise self._lost(exc) from exc

    def discard_input(self) -> None:
        """Drop bytes already received but not yet read as lines."""
        self._rx.clear()
        if self._port is not None:
            try:
                waiting = self._port.in_waiting
                if waiting:
                    self._log("rx", self._port.read(waiting))
            except (OSError, ValueError, *_TERMIOS_ERRORS) as exc:
                raise self._lost(exc) from exc

    def _take_line(self) -> str | None:
        # GRBL ends lines with \r\n; split on either so a dropped byte never merges lines
        for i, b in enumerate(self._rx):
            if b in (0x0A, 0x0D):
                raw = bytes(self._rx[:i])
                del self._rx[: i + 1]
                if raw.strip():
                    return raw.decode("ascii", errors="replace")
                return self._take_line()
        return None

    _TIMEOUT_STEPS = (0.05, 0.02, 0.01, 0.005, 0.002, 0.001)

    def _set_timeout(self, remaining: float) -> None:
        # a blocking read never overshoots the caller's deadline by much; the port is
        # reconfigured only when the step changes (tcsetattr on a tty)
        step = next((t for t in self._TIMEOUT_STEPS if t <= remaining), 0.0)
        step = min(step, self.read_timeout)
        if step != self._timeout_now:
            self._port.timeout = step
            self._timeout_now = step

    def read_line(self, timeout: float) -> str | None:
        """One line (without line ending) or None after ``timeout`` wall seconds."""
        line = self._take_line()
        if line is not None:
            return line
        if self._port is None:
            raise Disconnected(f"motion port {self.url} is not open")
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            try:
                self._set_timeout(deadline - time.monotonic())
                n = self._port.in_waiting
                chunk = self._port.read(n if n > 0 else 1)
            except (OSError, ValueError, *_TERMIOS_ERRORS) as exc:
                raise self._lost(exc) from exc
            if chunk:
                self._log("rx", chunk)
                self._rx.extend(chunk)
                line = self._take_line()
                if line is not None:
                    return line
            if time.monotonic() >= deadline:
                return None
