"""GRBL 1.1 controller driver: send-and-wait streaming, status state machine, true settle.

Protocol facts (GRBL 1.1 ``doc/markdown/interface.md`` and ``commands.md``, gnea/grbl):

* one line in, one ``ok`` or ``error:N`` out; this driver streams send-and-wait, the
  mode GRBL recommends for anything that is not a long G-code job and the only one
  allowed for ``$`` commands;
* real-time bytes bypass the 128-byte receive buffer: ``?`` status, ``!`` feed hold,
  ``~`` resume, ``0x18`` soft reset, ``0x85`` jog cancel;
* the ``ok`` of a motion line only means "planned"; ``G4 P0.01`` (a dwell) is
  acknowledged after all earlier motion finished, yet a status report sent just before
  it may still say ``Run``. A move is *settled* when the dwell is acknowledged **and**
  a later status report says ``Idle`` at the target within tolerance, **plus** the
  profile's settle time;
* opening the port resets most Arduino boards, which print ``Grbl 1.1h ['$' for help]``
  after the bootloader; boards that do not reset answer ``?`` at once; a silent board
  gets a soft reset (``0x18``) and then a ``$I`` probe before we give up;
* after ``ALARM:N`` GRBL locks out G-code (``error:9``); this driver sends no motion at
  all until the user unlocks (``$X``) or homes (``$H``).

Lost ``ok`` lines (a noisy cable) are recovered with a barrier: ``$G`` is answered in
every state and only after every earlier line has run, so receiving its ``[GC:...]``
proves that the lines before it were consumed. The final position check then catches
a line that was garbled on the way in.
"""

from __future__ import annotations

import collections
import logging
import math
import time
from collections.abc import Mapping

from drivers.motion.controller import ControllerInfo, SettleReport, register_controller
from drivers.motion.errors import (
    ControllerReset,
    GrblAlarm,
    GrblError,
    HomingRequired,
    MotionLocked,
    NotGrbl,
    PositionError,
    SettleTimeout,
)
from drivers.motion.grbl_lines import (
    Alarm,
    Banner,
    Error,
    Feedback,
    Message,
    Ok,
    Setting,
    Status,
    parse_line,
)
from drivers.motion.link import SerialLink, Timebase, WallClock
from rig.errors import DeviceNotFound, DeviceTimeout, Disconnected, ProtocolError

log = logging.getLogger(__name__)

STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
SOFT_RESET = b"\x18"
JOG_CANCEL = b"\x85"

MSG_UNLOCK = "'$H'|'$X' to unlock"
MSG_RESET_TO_CONTINUE = "Reset to continue"
MSG_UNLOCKED = "Caution: Unlocked"

#: hard and soft limit: GRBL's critical event, only a reset gets out (protocol.c)
CRITICAL_ALARMS = frozenset({1, 2})

_AXES_SETTINGS = {"X": 0, "Y": 1, "Z": 2, "A": 3, "B": 4, "C": 5}


def format_number(value: float) -> str:
    """G-code number: at most 4 decimals, no trailing zeros, no ``-0`` (``10``, ``-2.5``)."""
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def trapezoid_time(distance: float, rate: float, accel: float) -> float:
    """Seconds for a rest-to-rest move of ``distance`` at cruise ``rate`` (units/s).

    Trapezoidal velocity profile with acceleration ``accel`` (units/s^2): cruise when
    ``distance >= rate^2 / accel``, else a triangle peaking at ``sqrt(distance * accel)``.
    """
    if distance <= 0:
        return 0.0
    if rate <= 0 or accel <= 0:
        return math.inf
    if distance >= rate * rate / accel:
        return distance / rate + rate / accel
    return 2.0 * math.sqrt(distance / accel)


class GrblController:
    """A GRBL 1.1 controller on a :class:`SerialLink`.

    Parameters
    ----------
    link : SerialLink
        The byte link (tty, socket, any pyserial URL); this class never learns which.
    clock : Timebase, optional
        Time for polling, settle times and motion deadlines (wall time by default; a
        simulator's scaled clock in tests).
    poll_interval : float
        Seconds between status queries (0.2 s = 5 Hz, GRBL's advice for real hardware).
    first_poll : {"predicted", "now"}
        First poll just after the move's predicted end (from ``$110..`` and ``$120..``;
        fewer polls and a shorter latency, see bench/motion_settle.py), or poll from
        the start of the move.
    response_timeout : float
        Wall seconds to wait for the answer to one line or status query.
    banner_timeout : float
        Wall seconds to wait for the welcome banner after opening the port.
    sync_dwell : float
        The ``G4 P`` dwell used to sync the planner (seconds).
    motion_timeout_factor, motion_timeout_margin : float
        A move that has not settled after ``factor * predicted + margin`` seconds, and
        has made no progress for ``margin`` seconds, is a stall: the driver stops it
        (feed hold, soft reset) and raises SettleTimeout.
    max_garbage : int
        Consecutive unparseable lines tolerated before ProtocolError.
    """

    name = "grbl"

    def __init__(
        self,
        link: SerialLink,
        *,
        clock: Timebase | None = None,
        poll_interval: float = 0.2,
        first_poll: str = "predicted",
        response_timeout: float = 2.0,
        banner_timeout: float = 2.5,
        sync_dwell: float = 0.01,
        motion_timeout_factor: float = 3.0,
        motion_timeout_margin: float = 10.0,
        homing_timeout: float = 120.0,
        max_garbage: int = 20,
    ) -> None:
        if poll_interval <= 0:
            raise ValueError(f"poll_interval must be > 0 s, got {poll_interval}")
        if first_poll not in ("now", "predicted"):
            raise ValueError(f"first_poll must be 'now' or 'predicted', got {first_poll!r}")
        self.link = link
        self.port = link.url
        self.clock: Timebase = clock or WallClock()
        self.poll_interval = float(poll_interval)
        self.first_poll = first_poll
        self.response_timeout = float(response_timeout)
        self.banner_timeout = float(banner_timeout)
        self.sync_dwell = float(sync_dwell)
        self.motion_timeout_factor = float(motion_timeout_factor)
        self.motion_timeout_margin = float(motion_timeout_margin)
        self.homing_timeout = float(homing_timeout)
        self.max_garbage = int(max_garbage)

        self.info: ControllerInfo | None = None
        self.settings: dict[int, float] = {}
        self.last_status: Status | None = None
        self.messages: collections.deque[str] = collections.deque(maxlen=100)
        self.position_lost = True
        self.lost_reason = "the controller has not been homed since it was opened"
        self.locked_reason: str | None = None
        self.alarm: GrblAlarm | None = None
        self.needs_reset = False
        self.polls_total = 0
        self.lost_oks = 0
        self.garbage_lines = 0

        self._pending: collections.deque[str] = collections.deque()
        self._wco: dict[str, float] | None = None
        self._garbage_run = 0
        self._last_poll = -math.inf
        self._banners = 0
        self._queries = 0  # '?' sent; each gets exactly one report (unless a byte is lost)
        self._replies = 0

    # ------------------------------------------------------------------ low level
    def _send_line(self, line: str) -> None:
        self._pending.append(line)
        self.link.write(line.encode("ascii") + b"\n")

    def _send_rt(self, byte: bytes) -> None:
        if byte == STATUS_QUERY:
            self.polls_total += 1
            self._queries += 1
            self._last_poll = self.clock.now()
        self.link.write(byte)

    def _read(self, timeout: float) -> Message | None:
        """Next parseable message within ``timeout`` wall seconds (None on timeout)."""
        line = self.link.read_line(timeout)
        if line is None:
            return None
        try:
            msg = parse_line(line, self._wco)
        except ProtocolError as exc:
            self.garbage_lines += 1
            self._garbage_run += 1
            log.info("%s: ignoring unparseable line %r (%s)", self.port, line, exc)
            if self._garbage_run > self.max_garbage:
                raise ProtocolError(
                    f"{self.port} keeps sending lines that are not GRBL 1.1 (last: {line!r}); "
                    "wrong baud rate (GRBL 1.1 uses 115200), wrong port or a noisy cable"
                ) from exc
            return None
        self._garbage_run = 0
        self._absorb(msg)
        return msg

    def _absorb(self, msg: Message) -> None:
        """State changes every message causes, whoever is waiting for it."""
        if isinstance(msg, Status):
            self._replies += 1
            if msg.wco is not None:
                self._wco = msg.wco
            self.last_status = msg
            if msg.state == "Alarm" and self.locked_reason is None:
                self.locked_reason = "the controller is in the Alarm state"
        elif isinstance(msg, Alarm):
            self.alarm = GrblAlarm(msg.code, self.port)
            self.locked_reason = f"ALARM:{msg.code} ({self.alarm.text})"
            if msg.code in CRITICAL_ALARMS:
                self.needs_reset = True  # GRBL waits for a reset before anything else
            if self.alarm.position_lost:
                self._lose_position(f"ALARM:{msg.code} ({self.alarm.text.split(':')[0]})")
        elif isinstance(msg, Banner):
            self._banners += 1
            self._pending.clear()  # a reset discards every queued line
            self._replies = self._queries  # and every unanswered status query
            self._wco = None
        elif isinstance(msg, Feedback):
            self.messages.append(f"[{msg.kind}:{msg.body}]")
            if msg.kind == "MSG":
                if msg.body == MSG_UNLOCK:
                    if self.locked_reason is None:
                        self.locked_reason = "GRBL starts locked ('$H'|'$X' to unlock)"
                elif msg.body == MSG_RESET_TO_CONTINUE:
                    self.needs_reset = True
                elif msg.body == MSG_UNLOCKED:
                    self.locked_reason = None
                    self.alarm = None

    def _raise_alarm(self) -> None:
        """Raise the alarm just read, after reading what GRBL sends right behind it."""
        alarm = self.alarm
        assert alarm is not None
        self._pending.clear()
        # after ALARM:3 come the banner and [MSG:...]; after ALARM:1/2 "Reset to continue"
        self._drain(0.05)
        raise alarm

    def _lose_position(self, why: str) -> None:
        self.position_lost = True
        self.lost_reason = why

    def _response(self, timeout: float) -> tuple[Message, list[Message]]:
        """Wait for the ok/error of the oldest pending line; return it and what came before."""
        seen: list[Message] = []
        end = time.monotonic() + timeout
        instant = self.clock.to_wall(1.0) == 0
        while (remaining := end - time.monotonic()) > 0:
            msg = self._read(min(remaining, 0.002) if instant else remaining)
            if msg is None:
                if instant:  # an instant clock: waiting is letting simulated time pass
                    self.clock.sleep(0.05)
                continue
            if isinstance(msg, Ok | Error):
                if not self._pending:
                    log.info("%s: unsolicited %r ignored", self.port, msg)
                    continue
                return msg, seen
            if isinstance(msg, Alarm):
                self._raise_alarm()
            if isinstance(msg, Banner):
                raise ControllerReset(self.port, during_motion=False)
            seen.append(msg)
        pending = self._pending[0] if self._pending else ""
        raise DeviceTimeout(f"GRBL on {self.port} did not answer {pending!r} within {timeout:g} s")

    def _command(self, line: str, *, timeout: float | None = None) -> list[Message]:
        """Send one line and wait for its ``ok``; return the lines that came before it."""
        timeout = self.response_timeout if timeout is None else timeout
        self._send_line(line)
        try:
            msg, seen = self._response(timeout)
        except DeviceTimeout:
            if line.startswith("$H"):
                raise
            return self._barrier()
        self._pending.popleft()
        if isinstance(msg, Error):
            raise GrblError(msg.code, line, self.port)
        return seen

    def _barrier(self, attempts: int = 3) -> list[Message]:
        """Recover from a lost ``ok``: send ``$G`` and wait for ``[GC:...]`` then ``ok``.

        GRBL runs lines in order and answers ``$G`` in every state, so its answer proves
        every earlier pending line has been consumed. Returns the lines read meanwhile.
        """
        seen: list[Message] = []
        for attempt in range(attempts):
            self._send_line("$G")
            got_gc = False
            end = time.monotonic() + self.response_timeout
            while (remaining := end - time.monotonic()) > 0:
                msg = self._read(remaining)
                if msg is None:
                    continue
                if isinstance(msg, Feedback) and msg.kind == "GC":
                    got_gc = True
                elif isinstance(msg, Ok | Error):
                    if got_gc:
                        self.lost_oks += max(0, len(self._pending) - 1 - attempt)
                        self._pending.clear()
                        if attempt:
                            self._drain(self.response_timeout / 4)
                        log.info("%s: recovered a lost ok with a $G barrier", self.port)
                        return seen
                    # the late answer of an earlier line
                    line = self._pending.popleft() if self._pending else ""
                    if isinstance(msg, Error) and line and line != "$G":
                        self._pending.clear()
                        raise GrblError(msg.code, line, self.port)
                elif isinstance(msg, Alarm):
                    self._raise_alarm()
                elif isinstance(msg, Banner):
                    raise ControllerReset(self.port, during_motion=False)
                else:
                    seen.append(msg)
        self._pending.clear()
        raise DeviceTimeout(
            f"GRBL on {self.port} stopped answering (no reply to {attempts} $G probes); "
            "check the cable and power, then reconnect"
        )

    def _query(self, line: str) -> list[Message]:
        """An idempotent query (``$$``, ``$I``): when an ok was lost, ask once more."""
        seen = self._command(line)
        if not seen:
            seen = self._command(line)
        return seen

    # ------------------------------------------------------------------ connect
    def _await_banner(self, timeout: float) -> Banner | None:
        """Read until a welcome banner arrives (None after ``timeout`` wall seconds)."""
        end = time.monotonic() + timeout
        instant = self.clock.to_wall(1.0) == 0
        while (remaining := end - time.monotonic()) > 0:
            line = self.link.read_line(min(remaining, 0.002) if instant else remaining)
            if line is None:
                if instant:  # an instant clock: waiting is letting simulated time pass
                    self.clock.sleep(0.05)
                continue
            try:
                msg = parse_line(line, self._wco)
            except ProtocolError:
                self.garbage_lines += 1
                continue  # bootloader noise before the banner
            self._absorb(msg)
            if isinstance(msg, Banner):
                # GRBL follows its banner with [MSG:...] lines when locked; read them too
                self._drain(0.05)
                return msg
        return None

    def _drain(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while (remaining := end - time.monotonic()) > 0:
            if self._read(remaining) is None:
                return

    def _probe_status(self, attempts: int = 2) -> Status | None:
        for _ in range(attempts):
            self._send_rt(STATUS_QUERY)
            end = time.monotonic() + min(self.response_timeout, 0.5)
            while (remaining := end - time.monotonic()) > 0:
                msg = self._read(remaining)
                if isinstance(msg, Status):
                    return msg
        return None

    def connect(self) -> ControllerInfo:
        """Open the port and make sure a GRBL 1.1 controller answers.

        Waits for the welcome banner the reset-on-open prints; a board that does not
        reset is asked for its status, then soft-reset, then probed with ``$I``. Raises
        DeviceTimeout (nothing answers) or NotGrbl (something else answers), both naming
        the port.
        """
        self.link.open()
        self._pending.clear()
        self._replies = self._queries
        # what the controller says now replaces what we knew before (banner, [MSG:], status)
        self.needs_reset = False
        self.locked_reason = None
        self.alarm = None
        self.garbage_lines = 0
        try:
            info = self._handshake()
        except NotGrbl:
            self.link.close()
            raise
        except (GrblError, GrblAlarm, ControllerReset):
            raise
        except ProtocolError as exc:
            self.link.close()
            raise NotGrbl(f"{self.port} answers, but not like GRBL 1.1: {exc}") from exc
        except DeviceTimeout:
            self.link.close()
            if self.garbage_lines:
                raise NotGrbl(
                    f"{self.port} answers, but not like GRBL 1.1 (no welcome banner, no reply "
                    "to '?', soft reset or $I); wrong port or baud rate (GRBL uses 115200)?"
                ) from None
            raise DeviceTimeout(
                f"no answer from {self.port}: no GRBL banner, no reply to '?', soft reset or "
                "$I; is the controller powered, on this port, at 115200 baud?"
            ) from None
        self.info = info
        return info

    def _handshake(self) -> ControllerInfo:
        banner = self._await_banner(self.banner_timeout)
        reset_seen = banner is not None
        if banner is None and self._probe_status() is None:
            self._send_rt(SOFT_RESET)
            banner = self._await_banner(self.response_timeout)
            reset_seen = banner is not None
        if reset_seen:
            self._lose_position("the controller reset when the port was opened")
        info = self._read_identity(banner, reset_seen)
        self.status()
        return info

    def _read_identity(self, banner: Banner | None, reset_seen: bool) -> ControllerInfo:
        version, options = (banner.version if banner else ""), ""
        try:
            for msg in self._query("$I"):
                if isinstance(msg, Feedback) and msg.kind == "VER":
                    version = msg.body.split(":")[0] or version
                elif isinstance(msg, Feedback) and msg.kind == "OPT":
                    options = msg.body
        except GrblError as exc:
            if exc.code == 8:  # busy (Run/Hold): identity later
                log.info("%s: $I refused while busy", self.port)
            else:
                raise NotGrbl(f"{self.port} refused $I ({exc.text}); not GRBL 1.1?") from exc
        self.settings = {}
        try:
            for msg in self._query("$$"):
                if isinstance(msg, Setting):
                    self.settings[msg.number] = msg.value
        except GrblError as exc:
            if exc.code != 8:
                raise
            log.info("%s: $$ refused while busy", self.port)
        if not version:
            raise NotGrbl(f"{self.port} did not report a GRBL version; not GRBL 1.1?")
        return ControllerInfo(
            port=self.port,
            firmware="Grbl",
            version=version,
            options=options,
            settings=dict(self.settings),
            reset_on_open=reset_seen,
            messages=tuple(self.messages),
        )

    def close(self) -> None:
        """Close the port."""
        self.link.close()

    def reconnect(self, timeout: float = 10.0) -> ControllerInfo:
        """Reopen the port after a lost link (retrying for ``timeout`` wall seconds).

        If the controller reset meanwhile (banner on reopen, the usual case when the
        board is powered over USB), the position is lost and homing is required.
        """
        self.link.close()
        end = time.monotonic() + timeout
        last: Exception | None = None
        while time.monotonic() < end:
            try:
                return self.connect()
            except (Disconnected, DeviceTimeout, DeviceNotFound, OSError) as exc:
                last = exc
                self.link.close()
                time.sleep(0.1)
        raise Disconnected(
            f"motion controller on {self.port} did not come back within {timeout:g} s "
            f"({last}); plug it in and run the command again"
        )

    def accept_position(self) -> None:
        """Declare the controller's current position correct (the user's decision)."""
        self.position_lost = False
        self.lost_reason = ""

    # ------------------------------------------------------------------ state
    def status(self) -> Status:
        """Send ``?`` and return the report that answers it (retries a lost reply twice).

        Reports still in flight from earlier queries are read and skipped: the answer
        to this query is the report after them.
        """
        for _ in range(3):
            self._send_rt(STATUS_QUERY)
            wanted = self._queries
            end = time.monotonic() + self.response_timeout / 3
            while (remaining := end - time.monotonic()) > 0:
                msg = self._read(remaining)
                if isinstance(msg, Status) and self._replies >= wanted:
                    return msg
                if isinstance(msg, Banner):
                    self._lose_position("the controller reset unexpectedly")
            self._replies = self._queries  # the missing replies were lost: stop waiting
        raise DeviceTimeout(f"GRBL on {self.port} did not answer status queries ('?')")

    def _check_unlocked(self) -> None:
        if self.needs_reset or self.locked_reason:
            reason = self.locked_reason or "GRBL asks for a reset"
            raise MotionLocked(
                f"GRBL on {self.port} is locked: {reason}; nothing was sent. Unlock "
                "(rig motion unlock) or home (rig motion home) first"
            )
        if self.position_lost:
            raise HomingRequired(
                f"the position of GRBL on {self.port} is unknown ({self.lost_reason}); "
                "nothing was sent. Home the rig (rig motion home) first"
            )

    def _predict(
        self, start: Mapping[str, float], target: Mapping[str, float], feed: float | None
    ) -> float:
        """Predicted move time (s) from GRBL's own rate and acceleration settings."""
        deltas = {ax: target[ax] - start.get(ax, target[ax]) for ax in target}
        length = math.sqrt(sum(d * d for d in deltas.values()))
        if length == 0:
            return 0.0
        rate = math.inf if feed is None else feed / 60.0
        accel = math.inf
        for ax, d in deltas.items():
            if d == 0:
                continue
            i = _AXES_SETTINGS.get(ax)
            unit = abs(d) / length
            max_rate = self.settings.get(110 + i, math.nan) if i is not None else math.nan
            max_acc = self.settings.get(120 + i, math.nan) if i is not None else math.nan
            if math.isfinite(max_rate) and max_rate > 0:
                rate = min(rate, max_rate / 60.0 / unit)
            if math.isfinite(max_acc) and max_acc > 0:
                accel = min(accel, max_acc / unit)
        if not (math.isfinite(rate) and math.isfinite(accel)):
            return 0.0
        return trapezoid_time(length, rate, accel)

    # ------------------------------------------------------------------ motion
    def move(
        self,
        target: Mapping[str, float],
        *,
        feed: float | None = None,
        settle_time: float = 0.0,
        tolerance: Mapping[str, float] | None = None,
    ) -> SettleReport:
        """Absolute move (work coordinates, G90) then wait until truly settled.

        ``feed`` None is a rapid (``G0``, each axis at its ``$11x`` max rate); a number is
        a feed move (``G1 ... F``, units/min). Nothing is sent while locked.
        """
        self._check_unlocked()
        if not target:
            raise ValueError("move needs at least one axis")
        words = " ".join(f"{ax}{format_number(v)}" for ax, v in target.items())
        if feed is None:
            line = f"G21 G90 G0 {words}"
        else:
            if feed <= 0:
                raise ValueError(f"feed must be > 0 units/min, got {feed}")
            line = f"G21 G90 G1 {words} F{format_number(feed)}"
        start = self.last_status.wpos if self.last_status else {}
        predicted = self._predict(start, target, feed)
        tol = {ax: (tolerance or {}).get(ax, 0.01) for ax in target}
        sent_at = self.clock.now()
        self._command(line)
        return self._settle(dict(target), tol, settle_time, sent_at, predicted, sync=True)

    def jog(
        self,
        delta: Mapping[str, float],
        *,
        feed: float,
        settle_time: float = 0.0,
        tolerance: Mapping[str, float] | None = None,
    ) -> SettleReport:
        """Relative jog (``$J=G21 G91 ... F``) and wait until at rest at the end point."""
        self._check_unlocked()
        if feed <= 0:
            raise ValueError(f"jog feed must be > 0 units/min, got {feed}")
        start = self.status().wpos
        target = {ax: start.get(ax, 0.0) + d for ax, d in delta.items()}
        words = " ".join(f"{ax}{format_number(v)}" for ax, v in delta.items())
        predicted = self._predict(start, target, feed)
        tol = {ax: (tolerance or {}).get(ax, 0.01) for ax in target}
        sent_at = self.clock.now()
        self._command(f"$J=G21 G91 {words} F{format_number(feed)}")
        return self._settle(target, tol, settle_time, sent_at, predicted, sync=False)

    def _settle(
        self,
        target: dict[str, float],
        tol: Mapping[str, float],
        settle_time: float,
        sent_at: float,
        predicted: float,
        *,
        sync: bool,
    ) -> SettleReport:
        """Poll until the dwell is acknowledged and a report says Idle at the target."""
        clk = self.clock
        if sync:
            self._send_line(f"G4 P{format_number(self.sync_dwell)}")
        synced = not sync
        synced_at = sent_at if synced else math.nan
        polls = 0
        idle_unsynced = 0
        elsewhere: dict[str, float] | None = None
        last_pos: dict[str, float] | None = None
        now = clk.now()
        deadline = now + self.motion_timeout_factor * predicted + self.motion_timeout_margin
        if self.first_poll == "now":
            next_poll = now
        else:  # just after the dwell's ok should have come: usually one poll settles it
            next_poll = sent_at + predicted + self.sync_dwell + 0.25 * self.poll_interval
        next_poll = max(next_poll, self._last_poll + self.poll_interval)
        last_rx = time.monotonic()
        # on a scaled clock an OS hiccup of the host is many simulated seconds: a stall
        # also needs response_timeout of wall time without progress
        wall_floor = last_rx + self.response_timeout
        waiting_status = False
        while True:
            now = clk.now()
            if now >= deadline and time.monotonic() >= wall_floor:
                self._stop_stalled(target)
            if now >= next_poll:
                self._send_rt(STATUS_QUERY)
                polls += 1
                waiting_status = True
                next_poll = now + self.poll_interval
            wait = clk.to_wall(max(0.0, min(next_poll, deadline) - clk.now()))
            msg = self._read(wait)
            if msg is None:
                if waiting_status and time.monotonic() - last_rx > self.response_timeout:
                    raise DeviceTimeout(
                        f"GRBL on {self.port} stopped answering status queries during a move "
                        f"(nothing for {self.response_timeout:g} s); check the cable and power"
                    )
                if clk.to_wall(1.0) == 0:
                    clk.sleep(max(0.0, min(next_poll, deadline) - clk.now()))
                continue
            last_rx = time.monotonic()
            if isinstance(msg, Ok | Error) and sync and not synced:
                if not self._pending:
                    continue
                line = self._pending.popleft()
                if isinstance(msg, Error):
                    raise GrblError(msg.code, line, self.port)
                synced, synced_at = True, clk.now()
                # confirm with the next allowed poll (never faster than poll_interval)
                next_poll = max(clk.now(), self._last_poll + self.poll_interval)
            elif isinstance(msg, Alarm):
                self._raise_alarm()
            elif isinstance(msg, Banner):
                self._lose_position("the controller reset during a move")
                raise ControllerReset(self.port, during_motion=True)
            elif isinstance(msg, Status):
                waiting_status = False
                moved = last_pos is not None and any(
                    abs(msg.wpos.get(ax, 0.0) - last_pos.get(ax, 0.0)) > tol[ax] for ax in target
                )
                last_pos = msg.wpos
                if msg.state == "Hold" or (moved and msg.state in ("Run", "Jog")):
                    # a stall is no progress; a held or still-moving axis is not stalled
                    deadline = max(deadline, clk.now() + self.motion_timeout_margin)
                    wall_floor = time.monotonic() + self.response_timeout
                if msg.state == "Alarm":
                    raise self.alarm or MotionLocked(
                        f"GRBL on {self.port} went into Alarm during a move"
                    )
                if msg.state != "Idle":
                    idle_unsynced = 0
                    elsewhere = None
                    continue
                at = all(abs(msg.wpos.get(ax, math.inf) - v) <= tol[ax] for ax, v in target.items())
                if synced and at:
                    idle_at = clk.now()
                    break
                idle_unsynced += 1
                if synced or idle_unsynced >= 3:
                    if not synced:
                        # Idle for three polls without the dwell's ok: the ok was lost
                        self._barrier()
                        synced, synced_at = True, clk.now()
                        next_poll = clk.now()
                        # the barrier took link time, not motion time: a few more polls
                        deadline = max(deadline, clk.now() + 3 * self.poll_interval)
                        continue
                    got = {ax: msg.wpos.get(ax, math.nan) for ax in target}
                    agree = elsewhere is not None and all(
                        abs(got[ax] - elsewhere[ax]) <= tol[ax] for ax in target
                    )
                    if not agree:
                        # one report can lie (a dropped digit still parses): believe two
                        # consecutive reports that agree with each other
                        elsewhere = got
                        next_poll = max(clk.now(), self._last_poll + self.poll_interval)
                        continue
                    raise PositionError(
                        f"GRBL on {self.port} stopped at {_fmt_pos(got)}, not at the target "
                        f"{_fmt_pos(target)}; a garbled line or lost steps. Check the "
                        "position and move again"
                    )
        clk.sleep(settle_time)
        return SettleReport(
            target=target,
            position=dict(msg.wpos),
            sent_at=sent_at,
            synced_at=synced_at,
            idle_at=idle_at,
            settled_at=clk.now(),
            polls=polls,
        )

    def _stop_stalled(self, target: Mapping[str, float]) -> None:
        last = self.last_status
        where = f"{last.state} at {_fmt_pos(last.wpos)}" if last else "no status"
        try:
            self.link.write(FEED_HOLD)
            self.link.write(SOFT_RESET)
            self._pending.clear()
            self._await_banner(self.response_timeout)
        finally:
            self._lose_position("a stalled move was stopped with a soft reset")
        raise SettleTimeout(
            f"GRBL on {self.port} did not settle at {_fmt_pos(target)} in time (last: {where}); "
            "the move was stopped with a soft reset. Check the mechanics, then home the rig"
        )

    # ------------------------------------------------------------------ commands
    def home(self) -> Status:
        """``$H``: run the homing cycle (a reset first if GRBL asks for one)."""
        if self.needs_reset:
            self.reset()
        self._command("$H", timeout=self.clock.to_wall(self.homing_timeout) + self.response_timeout)
        self.locked_reason = None
        self.alarm = None
        self.accept_position()
        return self.status()

    def unlock(self) -> None:
        """``$X``: clear the alarm lock (a reset first if GRBL asks for one)."""
        if self.needs_reset:
            self.reset()
        self._command("$X")
        self.locked_reason = None
        self.alarm = None

    def hold(self) -> None:
        """Feed hold ``!``: decelerate to a stop; :meth:`resume` continues."""
        self.link.write(FEED_HOLD)

    def resume(self) -> None:
        """Cycle start ``~``."""
        self.link.write(CYCLE_START)

    def jog_cancel(self) -> None:
        """Jog cancel ``0x85``."""
        self.link.write(JOG_CANCEL)

    def reset(self) -> None:
        """Soft reset ``0x18``: stops at once; GRBL keeps its position only when idle."""
        moving = self.last_status is not None and self.last_status.state not in ("Idle", "Alarm")
        self._pending.clear()
        self.link.write(SOFT_RESET)
        if self._await_banner(self.response_timeout) is None:
            raise DeviceTimeout(f"GRBL on {self.port} did not come back after a soft reset")
        self.needs_reset = False
        if moving:
            self._lose_position("a soft reset stopped a move")
        self.status()


def _fmt_pos(pos: Mapping[str, float]) -> str:
    return " ".join(f"{ax}={v:.3f}" for ax, v in pos.items())


register_controller("grbl", GrblController)
