"""A byte-level fake serial port that plays a script (pymeasure ``expected_protocol`` style).

Each script step is ``(expected_write, reply)``: the driver's next ``write`` must be
exactly ``expected_write`` (bytes), and then ``reply`` becomes readable. ``greeting``
is readable right after open (the banner of a board that resets on open).
"""

from __future__ import annotations

from collections import deque


class ScriptedPort:
    """``polls``: when given, a ``?`` the script does not expect next is answered with
    these bytes and not checked (the driver's nudges of an overdue reply)."""

    def __init__(
        self, script: list[tuple[bytes, bytes]], greeting: bytes = b"", polls: bytes | None = None
    ) -> None:
        self.script = deque(script)
        self.buffer = bytearray(greeting)
        self.written: list[bytes] = []
        self.timeout: float | None = 0.0
        self.closed = False
        self.polls = polls
        self.extra_polls = 0

    # pyserial surface used by drivers.motion.link.SerialLink
    @property
    def in_waiting(self) -> int:
        return len(self.buffer)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.buffer[:size])
        del self.buffer[:size]
        return out

    def write(self, data: bytes) -> int:
        if (
            self.polls is not None
            and bytes(data) == b"?"
            and (not self.script or self.script[0][0] != b"?")
        ):
            self.extra_polls += 1
            self.buffer.extend(self.polls)
            return 1
        self.written.append(bytes(data))
        if not self.script:
            raise AssertionError(f"unexpected write {bytes(data)!r}: the script is finished")
        expected, reply = self.script.popleft()
        if bytes(data) != expected:
            raise AssertionError(f"driver sent {bytes(data)!r}, script expected {expected!r}")
        self.buffer.extend(reply)
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def opener(self):
        def open_port(url: str, **kwargs: object) -> ScriptedPort:
            return self

        return open_port

    @property
    def done(self) -> bool:
        return not self.script
