"""SerialLink: a port that dies mid-read surfaces as Disconnected, whatever errno path."""

from __future__ import annotations

import termios

import pytest

from drivers.motion.link import SerialLink
from rig.errors import Disconnected
from tests.motion.fakeport import ScriptedPort


class PulledPort(ScriptedPort):
    """A tty whose adapter was pulled: tcsetattr (the timeout setter) fails with EIO.

    pyserial reconfigures the tty with ``termios.tcsetattr`` when ``timeout`` changes and
    lets ``termios.error`` through (it is not an OSError); a real USB-serial adapter
    pulled mid-read fails exactly there.
    """

    def __init__(self) -> None:
        self.pulled = False
        self._timeout: float | None = 0.0
        super().__init__([])

    @property
    def timeout(self) -> float | None:
        return self._timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        if self.pulled:
            raise termios.error(5, "Input/output error")
        self._timeout = value


def test_eio_from_tcsetattr_is_disconnected() -> None:
    port = PulledPort()
    link = SerialLink("/dev/ttyFAKE", open_port=port.opener(), read_timeout=0.05)
    link.open()
    assert link.read_line(0.01) is None  # healthy: nothing to read
    port.pulled = True
    with pytest.raises(Disconnected, match=r"ttyFAKE.*Input/output error.*USB cable"):
        link.read_line(0.05)  # a new deadline changes the timeout step: tcsetattr
    assert not link.is_open
