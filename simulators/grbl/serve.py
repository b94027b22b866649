"""Front ends that put a :class:`~simulators.grbl.firmware.GrblSim` on a real port.

* :class:`PtyPort`: a pseudo-terminal (``os.openpty``); real pyserial opens the slave
  ``/dev/pts/N`` (or the stable symlink given as ``link_path``, like
  ``/dev/serial/by-id``). The host opening and closing the tty is detected through
  ``POLLHUP`` on the master. It models DTR the way Linux drives it on a USB serial
  port: opening the tty raises DTR, closing it drops DTR only while the tty's
  ``HUPCL`` flag is set (``termios(3)``: "lower modem control lines after last process
  closes the device"). An Arduino resets on the rising edge (its auto-reset capacitor),
  so the first open resets the board and a later open resets it again only if the
  last close dropped DTR; a host that clears ``HUPCL`` (``stty -hupcl``) keeps the
  board running across opens. The slave starts with ``HUPCL`` set, as a USB serial
  tty does (the kernel's ``tty_std_termios``); a pty would start without it.
* :class:`SocketPort`: ``socket://HOST:PORT`` (one client at a time, like ser2net).
* :class:`InProcessLink`: used by the ``sim://grbl`` pyserial scheme.

Each front end has ``unplug(power_cycle=...)`` / ``replug()``: the disconnect fault.
With ``power_cycle=True`` (a board powered over USB) the controller loses power while
unplugged and reboots, losing its position; with ``False`` (only the USB-serial
adapter is pulled) it keeps running.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import termios
import threading
import time
import tty

from simulators.grbl.firmware import GrblSim


class PtyPort:
    """Serve ``sim`` on a pseudo-terminal.

    Parameters
    ----------
    sim : GrblSim
    link_path : str, optional
        A symlink kept pointing at the current ``/dev/pts/N`` (it changes on replug).
    """

    def __init__(self, sim: GrblSim, *, link_path: str | None = None) -> None:
        self.sim = sim
        self.link_path = link_path
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._master = -1
        self.device = ""
        self.dtr = False  # the host holds DTR asserted
        self.resets = 0  # resets the DTR line caused
        self.host_open = False  # a process has the tty open (as this end last saw it)
        self._open_pty()
        self._thread = threading.Thread(target=self._serve, name="grbl-pty", daemon=True)
        self._thread.start()

    @property
    def path(self) -> str:
        """What the host should open: the symlink if any, else ``/dev/pts/N``."""
        return self.link_path or self.device

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[2] |= termios.HUPCL  # like a fresh /dev/ttyACM0 (tty_std_termios)
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        self.device = os.ttyname(slave)
        self.dtr = False  # a new device: nobody has raised DTR yet
        os.close(slave)  # the host's open is then visible as the end of POLLHUP
        os.set_blocking(master, False)
        self._master = master
        # a replug may get the same fd number back: the serve loop tells ptys apart by this
        self._generation = getattr(self, "_generation", 0) + 1
        if self.link_path:
            tmp = self.link_path + ".tmp"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.device, tmp)
            os.replace(tmp, self.link_path)

    def _write(self, data: bytes) -> None:
        with self._lock:
            fd = self._master
        if fd < 0:
            return
        try:
            os.write(fd, data)
        except BlockingIOError:
            pass  # the host is not reading: bytes are lost, as on a real UART
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EBADF):
                raise

    def _serve(self) -> None:
        # the master fd the firmware is attached to; a replug opens a new pty, and the
        # firmware must attach to that one even if this loop never saw the gap
        attached: int | None = None
        while not self._stop.is_set():
            with self._lock:
                fd, generation = self._master, getattr(self, "_generation", 0)
            if fd < 0:
                attached = None
                self._stop.wait(0.01)
                continue
            poller = select.poll()
            poller.register(fd, select.POLLIN)
            try:
                events = poller.poll(20)
            except OSError:
                continue
            flags = 0
            for _, ev in events:
                flags |= ev
            if flags & select.POLLNVAL:
                continue  # closed under us by unplug(): look at _master again
            if flags & (select.POLLHUP | select.POLLERR):
                # no process has the slave open: the host closed (or never opened) it
                if attached is not None:
                    attached = None
                    if self._hupcl(fd):
                        self.dtr = False  # the last close lowered DTR
                    self.sim.detach()
                self.host_open = False
                self._stop.wait(0.005)
                continue
            if attached != generation:
                attached = generation  # the host opened the tty: DTR goes up
                self.host_open = True
                edge = not self.dtr
                self.dtr = True
                self.resets += edge
                self.sim.attach(self._write, reset=edge and self.sim.config.reset_on_open)
            if flags & select.POLLIN:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    data = b""
                if data:
                    self.sim.receive(data)

    def wait_host(self, *, open: bool, timeout: float = 5.0) -> bool:
        """Wait until this end has seen the host open (or close) the tty."""
        end = time.monotonic() + timeout
        while self.host_open != open and time.monotonic() < end:
            time.sleep(0.002)
        return self.host_open == open

    def wait_closed(self, timeout: float = 5.0) -> bool:
        """Wait until this end has seen the host close the tty (True if it did)."""
        return self.wait_host(open=False, timeout=timeout)

    @staticmethod
    def _hupcl(fd: int) -> bool:
        try:
            return bool(termios.tcgetattr(fd)[2] & termios.HUPCL)  # the slave's flags
        except termios.error:
            return True

    def unplug(self, *, power_cycle: bool = True) -> None:
        """Pull the cable: the host's reads fail (EIO); the pts and its name go away.

        The ``link_path`` symlink is removed, as udev removes ``/dev/ttyACM0`` when a USB
        serial device is unplugged: a freed ``/dev/pts/N`` is soon reused by another
        program's pty, so the old name must not lead anywhere until :meth:`replug`.
        """
        with self._lock:
            fd, self._master = self._master, -1
            if self.link_path:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.link_path)
        self.sim.detach()
        if power_cycle:
            self.sim.power_off()
        if fd >= 0:
            os.close(fd)

    def replug(self) -> None:
        """Plug back in: a new pts (the ``link_path`` symlink follows it)."""
        with self._lock:
            self._open_pty()
        if not self.sim.powered:
            self.sim.power_on()

    def close(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        self._thread.join(timeout=2)
        with self._lock:
            fd, self._master = self._master, -1
        if fd >= 0:
            os.close(fd)
        if self.link_path:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)


class SocketPort:
    """Serve ``sim`` on ``socket://HOST:PORT`` (port 0 picks a free one)."""

    def __init__(self, sim: GrblSim, host: str = "127.0.0.1", port: int = 0) -> None:
        self.sim = sim
        self._server = socket.create_server((host, port))
        self._server.settimeout(0.05)
        self.host, self.port = self._server.getsockname()[:2]
        self._conn: socket.socket | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._plugged = threading.Event()
        self._plugged.set()
        self._thread = threading.Thread(target=self._serve, name="grbl-socket", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The pyserial URL of this port."""
        return f"socket://{self.host}:{self.port}"

    def _write(self, data: bytes) -> None:
        with self._lock:
            conn = self._conn
        if conn is None:
            return
        with contextlib.suppress(OSError):
            conn.sendall(data)

    def _serve(self) -> None:
        while not self._stop.is_set():
            if not self._plugged.is_set():
                self._stop.wait(0.01)
                continue
            try:
                conn, _ = self._server.accept()
            except (TimeoutError, OSError):
                continue
            conn.settimeout(0.05)
            with self._lock:
                self._conn = conn
            self.sim.attach(self._write)
            while not self._stop.is_set() and self._plugged.is_set():
                try:
                    data = conn.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    break
                if not data:
                    break
                self.sim.receive(data)
            self.sim.detach()
            with self._lock:
                self._conn = None
            with contextlib.suppress(OSError):
                conn.close()

    def unplug(self, *, power_cycle: bool = True) -> None:
        """Drop the connection and refuse new ones until :meth:`replug`."""
        self._plugged.clear()
        with self._lock:
            conn = self._conn
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
        if power_cycle:
            self.sim.power_off()

    def replug(self) -> None:
        """Accept connections again."""
        if not self.sim.powered:
            self.sim.power_on()
        self._plugged.set()

    def close(self) -> None:
        """Stop serving."""
        self._stop.set()
        self.unplug(power_cycle=False)
        self._thread.join(timeout=2)
        self._server.close()


class InProcessLink:
    """The host end of the ``sim://grbl`` scheme: a byte queue to and from ``sim``."""

    def __init__(self, sim: GrblSim) -> None:
        self.sim = sim
        self._buf = bytearray()
        self._cond = threading.Condition()
        self.plugged = True
        self.connected = False

    def _on_output(self, data: bytes) -> None:
        with self._cond:
            self._buf.extend(data)
            self._cond.notify_all()

    def connect(self) -> None:
        """The host opened the port."""
        if not self.plugged:
            raise OSError(errno.ENOENT, "simulated GRBL is unplugged")
        with self._cond:
            self._buf.clear()
        self.connected = True
        self.sim.attach(self._on_output)

    def disconnect(self) -> None:
        """The host closed the port."""
        if self.connected:
            self.connected = False
            self.sim.detach()

    def write(self, data: bytes) -> None:
        """Host to controller."""
        if not (self.plugged and self.connected):
            raise OSError(errno.EIO, "simulated GRBL was unplugged")
        self.sim.receive(data)

    def read(self, size: int, timeout: float | None) -> bytes:
        """Controller to host: up to ``size`` bytes within ``timeout`` wall seconds."""
        with self._cond:
            if not self._buf and self.plugged and self.connected:
                self._cond.wait_for(
                    lambda: bool(self._buf) or not (self.plugged and self.connected), timeout
                )
            if not (self.plugged and self.connected) and not self._buf:
                raise OSError(errno.EIO, "simulated GRBL was unplugged")
            out = bytes(self._buf[:size])
            del self._buf[:size]
            return out

    @property
    def in_waiting(self) -> int:
        """Bytes ready to read."""
        with self._cond:
            return len(self._buf)

    def unplug(self, *, power_cycle: bool = True) -> None:
        """Pull the cable: reads and writes fail until :meth:`replug` and a reopen."""
        self.plugged = False
        self.disconnect()
        if power_cycle:
            self.sim.power_off()
        with self._cond:
            self._cond.notify_all()

    def replug(self) -> None:
        """Plug back in (the host must reopen)."""
        if not self.sim.powered:
            self.sim.power_on()
        self.plugged = True
