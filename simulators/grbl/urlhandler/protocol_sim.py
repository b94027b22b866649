"""pyserial handler for ``sim://grbl``: a simulated GRBL controller in this process.

URL form: ``sim://grbl[?name=NAME]``. ``NAME`` picks a controller published with
``simulators.grbl.register``; without it, one shared default controller (GRBL defaults,
real time) is created on first use. pyserial finds this module as
``<package>.protocol_sim`` once ``simulators.grbl.register_url_scheme()`` has run.
"""

from __future__ import annotations

import threading
import urllib.parse

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

_DEFAULT_LOCK = threading.Lock()


def _resolve(url: str):  # -> InProcessLink
    from simulators import grbl

    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "sim" or parts.netloc != "grbl":
        raise SerialException(f"expected sim://grbl[?name=NAME], got {url!r}")
    options = urllib.parse.parse_qs(parts.query)
    unknown = set(options) - {"name"}
    if unknown:
        raise SerialException(f"unknown option(s) {sorted(unknown)} in {url!r}")
    name = options.get("name", ["default"])[0]
    with _DEFAULT_LOCK:
        try:
            return grbl.lookup(name)
        except KeyError:
            if name != "default":
                raise SerialException(
                    f"no simulated GRBL controller named {name!r} ({url})"
                ) from None
            grbl.register(grbl.GrblSim(), "default")
            return grbl.lookup("default")


class Serial(SerialBase):
    """pyserial port object backed by :class:`simulators.grbl.serve.InProcessLink`."""

    def open(self) -> None:
        """Connect to the simulated controller (triggers its reset-on-open)."""
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        self._link = _resolve(self._port)
        try:
            self._link.connect()
        except OSError as exc:
            raise SerialException(f"could not open port {self._port}: {exc}") from exc
        self.is_open = True

    def close(self) -> None:
        """Disconnect."""
        if self.is_open:
            self._link.disconnect()
            self.is_open = False

    def _reconfigure_port(self, *args: object, **kwargs: object) -> None:
        """Baud rate and framing mean nothing here."""

    @property
    def in_waiting(self) -> int:
        """Bytes waiting to be read."""
        if not self.is_open:
            raise PortNotOpenError()
        return self._link.in_waiting

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout`` seconds."""
        if not self.is_open:
            raise PortNotOpenError()
        try:
            return self._link.read(size, self._timeout)
        except OSError as exc:
            raise SerialException(f"device disconnected: {exc}") from exc

    def write(self, data: bytes) -> int:
        """Send bytes to the simulated controller."""
        if not self.is_open:
            raise PortNotOpenError()
        try:
            self._link.write(bytes(data))
        except OSError as exc:
            raise SerialException(f"write failed: {exc}") from exc
        return len(data)

    def reset_input_buffer(self) -> None:
        """Drop unread bytes."""
        if self.is_open:
            self._link.read(1 << 20, 0)

    def reset_output_buffer(self) -> None:
        """Nothing is buffered on the way out."""

    def flush(self) -> None:
        """Writes are immediate."""

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        """Always asserted."""
        return True

    @property
    def dsr(self) -> bool:
        """Always asserted."""
        return True

    @property
    def ri(self) -> bool:
        """Never ringing."""
        return False

    @property
    def cd(self) -> bool:
        """Always asserted."""
        return True
