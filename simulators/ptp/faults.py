"""Fault knobs of the simulated camera: real misbehaviour at the transport seam.

Every knob is deterministic (counts bytes and calls, never draws random numbers),
thread-safe (one lock; a test may arm a knob while the driver runs in another thread)
and one-shot unless stated, so a test can show that the session recovers afterwards.

=====================  ===================================================================
knob                   what the initiator sees
=====================  ===================================================================
``busy(n, op)``        the next ``n`` operations (all, or only opcode ``op``) are answered
                       DeviceBusy 0x2019 at once, with no data-in phase (a data-out phase
                       the initiator sends is read and discarded)
``stall_data_phase``   USB: the bulk-in endpoint halts after ``after_bytes`` bytes of the
                       data container, header included (reads raise ``EPIPE`` until
                       ClearHalt; the rest of the data phase and its response are dropped).
                       PTP/IP: the responder stops after ``after_bytes`` payload bytes (no
                       End_Data, no response) until the initiator sends Cancel (answered
                       TransactionCancelled 0x201F) or reconnects
``drop_connection``    USB: after ``after_bytes`` more bytes on the bulk endpoints (either
                       direction, counted from the first transfer after arming) the device
                       vanishes (every call raises ``ENODEV``; it re-enumerates with a new
                       address after ``reappear_after_s`` simulated seconds, or when
                       :meth:`SimulatedCamera.replug` is called). PTP/IP: both sockets close
                       after ``after_bytes`` more bytes sent on the command connection
``lying_length``       the next data phase of ``op`` carries a wrong length: USB container
                       length field ``+ extra`` (or ``= length``); PTP/IP Start_Data total
``slow_link``          the link moves ``bytes_per_s`` instead of the modelled bandwidth
``claimed_elsewhere``  USB: claim_interface fails with ``EBUSY`` (another process, e.g.
                       gvfs or ptpcamerad, holds the interface) until switched off
``busy_after_shot_s``  the body answers DeviceBusy to releases and property writes for
                       that many simulated seconds after each shot's files are written
                       (a card write; stays set)
``no_object_added``    the body writes the shot's files but never sends ObjectAdded or
                       CaptureComplete (reported for Fujifilm bodies; stays set)
``silent_status``      a Canon EOS body reports no CameraStatusChanged records, so a
                       release during a busy window meets DeviceBusy (stays set)
``short_object_info``  ObjectInfo ends after the fixed part (``"fixed"``) or lacks the
                       Keywords string (``"keywords"``), as some responders send it
                       (stays set)
=====================  ===================================================================
"""

from __future__ import annotations

import dataclasses
import threading


@dataclasses.dataclass
class _Stall:
    op: int | None
    after_bytes: int


@dataclasses.dataclass
class _Drop:
    after_bytes: int
    reappear_after_s: float | None


@dataclasses.dataclass
class _Lie:
    op: int | None
    extra: int
    length: int | None


class Faults:
    """The fault knobs of one simulated camera (set any time, from any thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._busy_left = 0
        self._busy_op: int | None = None
        self._stall: _Stall | None = None
        self._drop: _Drop | None = None
        self._lie: _Lie | None = None
        self._slow: float | None = None
        self._claimed = False
        self.fired: list[str] = []  # which knobs went off, in order (for test messages)
        #: simulated seconds of DeviceBusy after each shot (0: none)
        self.busy_after_shot_s = 0.0
        #: never send ObjectAdded / CaptureComplete after a capture
        self.no_object_added = False
        #: None, "fixed" (ObjectInfo without its strings) or "keywords" (without Keywords)
        self.short_object_info: str | None = None
        #: Canon EOS: leave CameraStatusChanged out of GetEvent
        self.silent_status = False

    # ------------------------------------------------------------------ arming
    def busy(self, n_calls: int, op: int | None = None) -> None:
        """Answer DeviceBusy to the next ``n_calls`` operations (only ``op`` if given)."""
        if n_calls < 0:
            raise ValueError(f"n_calls must be >= 0, got {n_calls}")
        with self._lock:
            self._busy_left, self._busy_op = int(n_calls), op

    def stall_data_phase(self, op: int | None = 0x1009, after_bytes: int = 0) -> None:
        """Halt the next data-in phase of ``op`` (any op if None) after ``after_bytes``."""
        if after_bytes < 0:
            raise ValueError(f"after_bytes must be >= 0, got {after_bytes}")
        with self._lock:
            self._stall = _Stall(op, int(after_bytes))

    def drop_connection(self, after_bytes: int = 0, reappear_after_s: float | None = None) -> None:
        """Vanish (USB) or close the sockets (PTP/IP) after ``after_bytes`` more bytes."""
        if after_bytes < 0:
            raise ValueError(f"after_bytes must be >= 0, got {after_bytes}")
        with self._lock:
            self._drop = _Drop(int(after_bytes), reappear_after_s)

    def lying_length(
        self, op: int | None = 0x1009, extra: int = 1000, *, length: int | None = None
    ) -> None:
        """Make the next data phase of ``op`` announce ``real + extra`` (or ``length``) bytes."""
        with self._lock:
            self._lie = _Lie(op, int(extra), length)

    def slow_link(self, bytes_per_s: float | None) -> None:
        """Throttle the link to ``bytes_per_s`` (``None`` restores the modelled bandwidth)."""
        if bytes_per_s is not None and bytes_per_s <= 0:
            raise ValueError(f"bytes_per_s must be > 0, got {bytes_per_s}")
        with self._lock:
            self._slow = None if bytes_per_s is None else float(bytes_per_s)

    def claimed_elsewhere(self, on: bool = True) -> None:
        """Pretend another process holds the USB interface (claim fails with EBUSY)."""
        with self._lock:
            self._claimed = bool(on)

    def clear(self) -> None:
        """Disarm every knob."""
        with self._lock:
            self._busy_left, self._busy_op = 0, None
            self._stall = self._drop = self._lie = None
            self._slow = None
            self._claimed = False

    # ------------------------------------------------------------------ consuming
    def take_busy(self, op: int) -> bool:
        """True (and count one down) if operation ``op`` must be answered DeviceBusy."""
        with self._lock:
            if self._busy_left > 0 and (self._busy_op is None or self._busy_op == op):
                self._busy_left -= 1
                self.fired.append(f"busy 0x{op:04X}")
                return True
            return False

    def take_stall(self, op: int) -> int | None:
        """Byte offset at which the data phase of ``op`` halts, or None (one-shot)."""
        with self._lock:
            s = self._stall
            if s is not None and (s.op is None or s.op == op):
                self._stall = None
                self.fired.append(f"stall 0x{op:04X}@{s.after_bytes}")
                return s.after_bytes
            return None

    def take_drop(self) -> _Drop | None:
        """The armed drop, if any (one-shot: the caller counts bytes from here on)."""
        with self._lock:
            d, self._drop = self._drop, None
            if d is not None:
                self.fired.append(f"drop@{d.after_bytes}")
            return d

    def take_lie(self, op: int, real_length: int) -> int | None:
        """The lying length for a data phase of ``op`` whose true length is ``real_length``."""
        with self._lock:
            lie = self._lie
            if lie is None or not (lie.op is None or lie.op == op):
                return None
            self._lie = None
            value = lie.length if lie.length is not None else real_length + lie.extra
            self.fired.append(f"lie 0x{op:04X}={value}")
            return max(0, value)

    @property
    def link_override(self) -> float | None:
        """Bandwidth set by :meth:`slow_link`, or None."""
        with self._lock:
            return self._slow

    @property
    def interface_claimed_elsewhere(self) -> bool:
        """Whether :meth:`claimed_elsewhere` is on."""
        with self._lock:
            return self._claimed


__all__ = ["Faults"]
