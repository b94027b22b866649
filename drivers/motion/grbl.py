"""GRBL 1.1 controller driver: send-and-wait streaming, status state machine, true settle.

Protocol facts (GRBL 1.1 ``doc/markdown/interface.md`` and ``commands.md``, and the
firmware source, gnea/grbl):

* one line in, one ``ok`` or ``error:N`` out, in order; this driver streams
  send-and-wait, the mode GRBL recommends for anything that is not a long G-code job
  and the only one allowed for ``$`` commands. Every line sent is one entry of a FIFO
  and every ``ok``/``error`` completes the oldest entry, so a late reply is never taken
  for the next command's (a ``$G`` reply is never read as ``$$``'s);
* real-time bytes bypass the 128-byte receive buffer: ``?`` status, ``!`` feed hold,
  ``~`` resume, ``0x18`` soft reset, ``0x85`` jog cancel. A link that holds a line until
  the next byte arrives (grbl-sim's buffered input, some USB-serial bridges) is nudged
  with ``?`` while a reply is overdue;
* the ``ok`` of a motion line only means "planned"; ``G4 P0.01`` (a dwell) is
  acknowledged after all earlier motion finished, yet a status report sent just before
  it may still say ``Run``. A move is *settled* when the dwell is acknowledged **and**
  a later status report says ``Idle`` at the target within tolerance, **plus** the
  profile's settle time. Idle short of the target with the dwell unanswered while
  ``?`` is answered is a move that stopped short: feed hold and soft reset clear the
  queued rest, and :class:`~drivers.motion.errors.StoppedShort` says where it stopped;
* moves are absolute in machine coordinates (``G53``); the machine range of the default
  build is ``[-$13x, 0]`` (system.c ``system_check_travel_limits``);
* opening the port resets most Arduino boards, which print ``Grbl 1.1h ['$' for help]``
  after the bootloader; boards that do not reset answer ``?`` at once; a silent board
  gets a soft reset (``0x18``) and then a ``$I`` probe before we give up;
* the position frame lives on the controller: the driver sets the work offset with
  ``G92`` (so GRBL's WPos is the rig's logical position) and marks it with a tool
  number ``T1..T255`` (GRBL only tracks T, gcode.c). A reset clears both (gcode.h:
  the G92 offset is "Cleared upon reset and boot"; gcode.c ``gc_init`` zeroes the
  parser state), so reading ``T0`` back with ``$G`` at connect proves a reset happened
  since (power loss, reset button, another program) even when no banner was seen;
* after ``ALARM:N`` GRBL pauses 500 ms (report.c ``report_alarm_message``); after
  ALARM:1/2 it then prints ``[MSG:Reset to continue]`` and drops any soft reset that
  arrived during the pause (protocol.c ``protocol_exec_rt_system``), so the driver
  waits the pause out before it resets; it sends no motion at all until the user
  unlocks (``$X``) or homes (``$H``).

Lost ``ok`` lines (a noisy cable) are recovered with a barrier: ``$G`` is answered in
every state and only after every earlier line has run, so receiving its ``[GC:...]``
proves that the lines before it were consumed. The final position check then catches
a line that was garbled on the way in.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import random
import time
from collections.abc import Callable, Mapping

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
    StoppedShort,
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
#: alarms a system abort follows (the banner comes after the 500 ms pause)
RESETTING_ALARMS = frozenset({3, 6, 7, 8, 9})
#: report.c report_alarm_message: delay_ms(500) after every ALARM:N
ALARM_PAUSE = 0.5

_AXES_SETTINGS = {"X": 0, "Y": 1, "Z": 2, "A": 3, "B": 4, "C": 5}
_COORDS = ("G54", "G55", "G56", "G57", "G58", "G59")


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


def line_time(
    deltas: Mapping[str, float],
    feed: float | None,
    max_rate: Mapping[str, float],
    accel: Mapping[str, float],
) -> float:
    """Seconds for a straight rest-to-rest move the way GRBL's planner limits it.

    ``deltas`` per axis (units); ``feed`` the programmed feed (units/min, None for a
    rapid); each axis's ``max_rate`` (units/min) and ``accel`` (units/s^2) cap the
    line's speed and acceleration in proportion to its share of the path (planner.c
    ``limit_value_by_axis_maximum``).
    """
    length = math.sqrt(sum(d * d for d in deltas.values()))
    if length == 0:
        return 0.0
    rate = math.inf if feed is None else feed / 60.0
    acc = math.inf
    for ax, d in deltas.items():
        if d == 0:
            continue
        unit = abs(d) / length
        r, a = max_rate.get(ax, math.nan), accel.get(ax, math.nan)
        if math.isfinite(r) and r > 0:
            rate = min(rate, r / 60.0 / unit)
        if math.isfinite(a) and a > 0:
            acc = min(acc, a / unit)
    if not (math.isfinite(rate) and math.isfinite(acc)):
        return 0.0
    return trapezoid_time(length, rate, acc)


@dataclasses.dataclass
class _Line:
    """One line sent and waiting for its ``ok``/``error`` (FIFO order, like GRBL's)."""

    line: str
    replies: list[Message] = dataclasses.field(default_factory=list)
    result: Ok | Error | None = None
    lost: bool = False

    @property
    def done(self) -> bool:
        return self.result is not None or self.lost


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
    homing_timeout : float
        Seconds a homing cycle may take.
    nudge_interval : float
        Wall seconds without the reply to a line before a ``?`` nudges a link that
        holds input until the next byte.
    max_garbage : int
        Consecutive unparseable lines tolerated before ProtocolError.
    rng : random.Random, optional
        Source of the tool-number marks (a system random source by default).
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
        nudge_interval: float = 0.1,
        max_garbage: int = 20,
        rng: random.Random | None = None,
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
        self.nudge_interval = float(nudge_interval)
        self.max_garbage = int(max_garbage)

        self.info: ControllerInfo | None = None
        self.settings: dict[int, float] = {}
        self.options = ""
        self.last_status: Status | None = None
        self.messages: collections.deque[str] = collections.deque(maxlen=100)
        self.position_lost = True
        self.lost_reason = "the controller has not been connected yet"
        self.locked_reason: str | None = None
        self.alarm: GrblAlarm | None = None
        self.needs_reset = False
        self.token = 0  # the tool number marking our frame (0: none)
        self.work_offset: dict[str, float] = {}  # WCO = G5x + G92 per axis
        self.polls_total = 0
        self.lost_oks = 0
        self.garbage_lines = 0

        self._pending: collections.deque[_Line] = collections.deque()
        self._wco: dict[str, float] | None = None
        self._garbage_run = 0
        self._last_poll = -math.inf
        self._banners = 0
        self._queries = 0  # '?' sent; each gets exactly one report (unless a byte is lost)
        self._replies = 0
        self._alarm_at: float | None = None  # clock time of the last ALARM line
        self._reset_msg_seen = False
        self._expect_banner = False
        self._saved_frame: dict[str, float] | None = None  # to put back after our reset
        self._rng = rng or random.SystemRandom()

    @property
    def homing_enabled(self) -> bool:
        """``$22=1`` on this controller (as read at connect)."""
        return bool(self.settings.get(22, 0))

    # ------------------------------------------------------------------ low level
    def _send_line(self, line: str) -> _Line:
        entry = _Line(line)
        self._pending.append(entry)
        self.link.write(line.encode("ascii") + b"\n")
        return entry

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

    def _drop_pending(self) -> None:
        """Every queued line is gone (a reset discards GRBL's input buffer)."""
        for entry in self._pending:
            entry.lost = True
        self._pending.clear()

    def _absorb(self, msg: Message) -> None:
        """State changes every message causes, whoever is waiting for it."""
        if isinstance(msg, Status):
            self._replies += 1
            if msg.wco is not None:
                self._wco = msg.wco
            self.last_status = msg
            if msg.state == "Alarm" and self.locked_reason is None:
                self.locked_reason = "the controller is in the Alarm state"
        elif isinstance(msg, Ok | Error):
            if self._pending:
                self._pending.popleft().result = msg
            else:
                log.info("%s: unsolicited %r ignored", self.port, msg)
        elif isinstance(msg, Alarm):
            self.alarm = GrblAlarm(msg.code, self.port, homing=self.homing_enabled)
            self.locked_reason = f"ALARM:{msg.code}"
            self._alarm_at = self.clock.now()
            self._reset_msg_seen = False
            if msg.code in CRITICAL_ALARMS:
                self.needs_reset = True  # GRBL waits for a reset before anything else
            if self.alarm.position_lost:
                self._lose_position(f"ALARM:{msg.code} ({self.alarm.text.split('.')[0]})")
        elif isinstance(msg, Banner):
            self._banners += 1
            if not self._expect_banner:
                self._lose_position("the controller reset unexpectedly")
            self._drop_pending()  # a reset discards every queued line
            self._replies = self._queries  # and every unanswered status query
            self._wco = None
            self.token = 0  # gc_init: the tool number (our mark) and G92 are gone
        else:  # Feedback, Setting, StartupEcho: part of the oldest line's answer
            if isinstance(msg, Feedback):
                self.messages.append(f"[{msg.kind}:{msg.body}]")
                if msg.kind == "GC":
                    self._gc_seen()
                elif msg.kind == "MSG":
                    if msg.body == MSG_UNLOCK:
                        if self.locked_reason is None:
                            self.locked_reason = "GRBL starts locked ('$H'|'$X' to unlock)"
                    elif msg.body == MSG_RESET_TO_CONTINUE:
                        self.needs_reset = True
                        self._reset_msg_seen = True
                    elif msg.body == MSG_UNLOCKED:
                        self.locked_reason = None
                        self.alarm = None
            if self._pending:
                self._pending[0].replies.append(msg)

    def _gc_seen(self) -> None:
        """``[GC:...]`` answers the oldest ``$G`` waiting: lines before it lost their ok."""
        for i, entry in enumerate(self._pending):
            if entry.line == "$G":
                for _ in range(i):
                    self._pending.popleft().lost = True
                    self.lost_oks += 1
                return

    def _lose_position(self, why: str) -> None:
        self.position_lost = True
        self.lost_reason = why

    def _let_time_pass(self, wall: float) -> None:
        """An instant clock only moves when someone sleeps on it: waiting is sleeping."""
        if self.clock.to_wall(1.0) == 0:
            self.clock.sleep(0.05)

    def _read_until(
        self, done: Callable[[Message], bool], *, sim: float = 0.0, wall: float = 0.0
    ) -> Message | None:
        """Read until ``done(msg)`` or ``sim`` clock seconds and ``wall`` seconds have passed."""
        t_end = self.clock.now() + sim
        w_end = time.monotonic() + wall
        instant = self.clock.to_wall(1.0) == 0
        while True:
            w_left = w_end - time.monotonic()
            t_left = self.clock.to_wall(max(0.0, t_end - self.clock.now()))
            if w_left <= 0 and self.clock.now() >= t_end:
                return None
            msg = self._read(0.002 if instant else max(0.001, min(0.05, max(w_left, t_left))))
            if msg is None:
                self._let_time_pass(0.05)
                continue
            if done(msg):
                return msg

    def _raise_alarm(self) -> None:
        """Raise the alarm just read, after reading what GRBL sends in its wake."""
        alarm = self.alarm
        assert alarm is not None
        self._drop_pending()
        wall = self.response_timeout / 4 + self.clock.to_wall(ALARM_PAUSE)
        if alarm.code in CRITICAL_ALARMS:  # "[MSG:Reset to continue]" after the pause
            self._read_until(
                lambda m: isinstance(m, Feedback) and m.body == MSG_RESET_TO_CONTINUE,
                sim=ALARM_PAUSE + 0.1,
                wall=wall,
            )
        elif alarm.code in RESETTING_ALARMS and self._read_until(  # the abort's banner
            lambda m: isinstance(m, Banner), sim=ALARM_PAUSE + 0.1, wall=wall
        ):
            self._drain(0.05)  # and its lock message
        raise alarm

    def _wait_line(self, entry: _Line, timeout: float) -> bool:
        """Wait up to ``timeout`` wall seconds for ``entry``'s reply; nudge when overdue."""
        end = time.monotonic() + timeout
        instant = self.clock.to_wall(1.0) == 0
        nudge = time.monotonic() + self.nudge_interval
        nudged = False
        while not entry.done:
            now = time.monotonic()
            if now >= end:
                return False
            if now >= nudge:
                # a link that holds a line until the next byte lets it go on this '?'
                self._send_rt(STATUS_QUERY)
                nudged = True
                nudge = now + self.nudge_interval
            wait = max(0.0, min(end, nudge) - now)
            msg = self._read(min(wait, 0.002) if instant else wait)
            if msg is None:
                self._let_time_pass(wait)
                continue
            if isinstance(msg, Alarm):
                self._raise_alarm()
            if isinstance(msg, Banner):
                raise ControllerReset(self.port, during_motion=False, homing=self.homing_enabled)
        if nudged:
            # GRBL answers '?' by a flag: nudges sent while it was busy (homing, an alarm
            # pause) share one report. Owe none, so the next status() waits for its own.
            self._replies = self._queries
        return True

    def _command(self, line: str, *, timeout: float | None = None) -> list[Message]:
        """Send one line and wait for its ``ok``; return what GRBL printed before it."""
        timeout = self.response_timeout if timeout is None else timeout
        entry = self._send_line(line)
        if not self._wait_line(entry, timeout):
            if line.startswith("$H"):
                raise DeviceTimeout(
                    f"GRBL on {self.port} did not finish homing within {timeout:g} s"
                )
            self._barrier()
        if isinstance(entry.result, Error):
            raise GrblError(entry.result.code, line, self.port)
        return entry.replies

    def _barrier(self, attempts: int = 3) -> None:
        """Recover from a lost ``ok``: send ``$G`` and wait for it to come back.

        GRBL runs lines in order and answers ``$G`` in every state, so its answer proves
        every earlier line has been consumed (:meth:`_gc_seen` retires them). A ``$G``
        already on its way is waited for rather than sent again; only after a whole
        ``response_timeout`` of silence are the lines still waiting declared lost.
        """
        for attempt in range(attempts):
            barrier = next((e for e in self._pending if e.line == "$G"), None)
            if barrier is None:
                barrier = self._send_line("$G")
            if self._wait_line(barrier, self.response_timeout):
                if attempt:
                    self._drain(self.response_timeout / 4)
                log.info("%s: recovered a lost ok with a $G barrier", self.port)
                return
            # silence for a whole timeout: what is still waiting will not be answered
            self.lost_oks += len(self._pending)
            self._drop_pending()
        raise DeviceTimeout(
            f"GRBL on {self.port} stopped answering (no reply to {attempts} $G probes); "
            "check the cable and power, then reconnect"
        )

    def _try_barrier(self, timeout: float) -> bool:
        """One ``$G`` within ``timeout``: True if it came back (every earlier line ran)."""
        barrier = self._send_line("$G")
        return self._wait_line(barrier, timeout)

    def _query(self, line: str) -> list[Message]:
        """An idempotent query (``$$``, ``$I``, ``$#``): when its answer was lost, ask again."""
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
                self._let_time_pass(remaining)
                continue
            try:
                msg = parse_line(line, self._wco)
            except ProtocolError:
                self.garbage_lines += 1
                continue  # bootloader noise before the banner
            self._expect_banner = True
            try:
                self._absorb(msg)
            finally:
                self._expect_banner = False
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
                if msg is None:
                    self._let_time_pass(remaining)
        return None

    def connect(self) -> ControllerInfo:
        """Open the port and make sure a GRBL 1.1 controller answers.

        Waits for the welcome banner the reset-on-open prints; a board that does not
        reset is asked for its status, then soft-reset, then probed with ``$I``. Raises
        DeviceTimeout (nothing answers) or NotGrbl (something else answers), both naming
        the port. Afterwards :attr:`position_lost` says whether the machine position
        can be trusted: not after a reset (banner, or a ``T0`` read back with ``$G``).
        """
        self.link.open()
        self._drop_pending()
        self._replies = self._queries
        # what the controller says now replaces what we knew before (banner, [MSG:], status)
        self.needs_reset = False
        self.locked_reason = None
        self.alarm = None
        self.garbage_lines = 0
        self.token = 0
        self.work_offset = {}
        self._lose_position("the controller has not been read yet")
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
        provoked = False
        answering = self._probe_status() if banner is None else None
        if banner is None and answering is None:
            self._send_rt(SOFT_RESET)
            banner = self._await_banner(self.response_timeout)
            provoked = banner is not None
        if answering is not None and answering.state in ("Run", "Jog", "Home"):
            self._wait_until_still()  # a move of an earlier session is still finishing
        info = self._read_identity(banner, reset_seen)
        self._read_frame()
        self.status()
        if reset_seen:
            self._lose_position(
                "the controller reset when the port was opened (an Arduino resets when DTR "
                "rises) and its machine position restarted at 0"
            )
        elif provoked:
            self._lose_position("it did not answer until a soft reset, which cleared its frame")
        elif self.token == 0:
            self._lose_position(
                "the controller has been reset since its position was last set (power loss, "
                "reset button or another program): its work offset and tool mark are gone"
            )
        else:
            self.position_lost = False
            self.lost_reason = ""
        return info

    def _wait_until_still(self) -> Status:
        """A controller still finishing a move when we open it: wait until it rests."""
        deadline = self.clock.now() + self.homing_timeout
        while True:
            st = self.status()
            if st.state not in ("Run", "Jog", "Home") or self.clock.now() > deadline:
                return st
            self.clock.sleep(self.poll_interval)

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
        self.options = options
        return ControllerInfo(
            port=self.port,
            firmware="Grbl",
            version=version,
            options=options,
            settings=dict(self.settings),
            reset_on_open=reset_seen,
            messages=tuple(self.messages),
        )

    def _read_frame(self) -> None:
        """Tool mark (``$G``) and work offset (``$#``: G54..G59 + G92) of the controller."""
        self.token = 0
        self._read_offsets()
        if self.token and not self.work_offset:
            self.token = 0  # a mark without a readable offset is no frame we can use

    def _read_offsets(self) -> None:
        coord = "G54"
        for msg in self._command("$G"):
            if isinstance(msg, Feedback) and msg.kind == "GC":
                for word in msg.body.split():
                    if word in _COORDS:
                        coord = word
                    elif word.startswith("T") and word[1:].isdigit():
                        self.token = int(word[1:])
        offsets: dict[str, list[float]] = {}
        try:
            for msg in self._query("$#"):
                if isinstance(msg, Feedback) and msg.kind in (*_COORDS, "G92"):
                    try:
                        offsets[msg.kind] = [float(v) for v in msg.body.split(",")]
                    except ValueError:
                        continue
        except GrblError as exc:
            if exc.code != 8:
                raise
        if coord in offsets and "G92" in offsets:
            letters = "XYZABC"
            self.work_offset = {
                letters[i]: c + g
                for i, (c, g) in enumerate(zip(offsets[coord], offsets["G92"], strict=False))
            }
            self._wco = dict(self.work_offset)

    def close(self) -> None:
        """Close the port."""
        self.link.close()

    def reconnect(self, timeout: float = 10.0) -> ControllerInfo:
        """Reopen the port after a lost link (retrying for ``timeout`` wall seconds).

        If the controller reset meanwhile (banner on reopen, the usual case when the
        board is powered over USB, or its mark read back as ``T0``), the position is
        lost.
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

    # ------------------------------------------------------------------ the frame
    def set_position(self, work: Mapping[str, float]) -> dict[str, float]:
        """Declare where the axes are (work coordinates) and mark the frame as ours.

        Sends ``G92`` with ``work`` (the rig's logical position for each axis given) and
        a fresh tool number ``T1..T255``; returns the resulting work offset (WCO) per
        axis. Needs an unlocked controller (G-code is refused in Alarm, error:9).
        """
        if work:
            words = " ".join(f"{ax}{format_number(v)}" for ax, v in work.items())
            self._command(f"G92 {words}")
        token = self._rng.randint(1, 255)
        self._command(f"T{token}")
        self._read_offsets()
        if self.token != token or not self.work_offset:
            raise ProtocolError(
                f"GRBL on {self.port} did not keep its new work offset and mark (T{token}); "
                "is it GRBL 1.1?"
            )
        self.position_lost = False
        self.lost_reason = ""
        self._saved_frame = None
        return dict(self.work_offset)

    def _restore_frame(self) -> None:
        """After our own soft reset at rest: MPos kept, G92 and T gone; put them back."""
        saved = self._saved_frame
        if saved is None or self.position_lost or self.locked_reason or self.needs_reset:
            return
        self._read_offsets()
        st = self.status()
        self.set_position({ax: st.mpos[ax] - w for ax, w in saved.items() if ax in st.mpos})

    def accept_position(self) -> None:
        """Declare the controller's current position correct (the user's decision)."""
        self.set_position({})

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
                if msg is None:
                    self._let_time_pass(remaining)
            self._replies = self._queries  # the missing replies were lost: stop waiting
        raise DeviceTimeout(f"GRBL on {self.port} did not answer status queries ('?')")

    def _check_unlocked(self) -> None:
        if self.needs_reset or self.locked_reason:
            reason = self.locked_reason or "GRBL asks for a reset"
            advice = "home (rig motion home)" if self.homing_enabled else "set-origin"
            raise MotionLocked(
                f"GRBL on {self.port} is locked: {reason}; nothing was sent. Unlock "
                f"(rig motion unlock) or {advice} first"
            )
        if self.position_lost:
            advice = (
                "Home the rig (rig motion home)"
                if self.homing_enabled
                else "Set it (rig motion set-origin)"
            )
            raise HomingRequired(
                f"the position of GRBL on {self.port} is unknown ({self.lost_reason}); "
                f"nothing was sent. {advice} first"
            )

    def _predict(
        self, start: Mapping[str, float], target: Mapping[str, float], feed: float | None
    ) -> float:
        """Predicted move time (s) from GRBL's own rate and acceleration settings."""
        deltas = {ax: target[ax] - start.get(ax, target[ax]) for ax in target}
        rates, accels = {}, {}
        for ax in deltas:
            i = _AXES_SETTINGS.get(ax)
            if i is not None:
                rates[ax] = self.settings.get(110 + i, math.nan)
                accels[ax] = self.settings.get(120 + i, math.nan)
        return line_time(deltas, feed, rates, accels)

    # ------------------------------------------------------------------ motion
    def move(
        self,
        target: Mapping[str, float],
        *,
        feed: float | None = None,
        settle_time: float = 0.0,
        tolerance: Mapping[str, float] | None = None,
    ) -> SettleReport:
        """Absolute move in machine coordinates (``G53``), then wait until truly settled.

        ``feed`` None is a rapid (``G0``, each axis at its ``$11x`` max rate); a number is
        a feed move (``G1 ... F``, units/min). Nothing is sent while locked.
        """
        self._check_unlocked()
        if not target:
            raise ValueError("move needs at least one axis")
        words = " ".join(f"{ax}{format_number(v)}" for ax, v in target.items())
        if feed is None:
            line = f"G21 G90 G53 G0 {words}"
        else:
            if feed <= 0:
                raise ValueError(f"feed must be > 0 units/min, got {feed}")
            line = f"G21 G90 G53 G1 {words} F{format_number(feed)}"
        start = self.last_status.mpos if self.last_status else {}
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
        start = self.status().mpos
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
        dwell = self._send_line(f"G4 P{format_number(self.sync_dwell)}") if sync else None
        synced = not sync
        synced_at = sent_at if synced else math.nan
        polls = 0
        idle_unsynced = 0
        idle_since = time.monotonic()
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
            if dwell is not None and not synced and dwell.done:
                if isinstance(dwell.result, Error):
                    raise GrblError(dwell.result.code, dwell.line, self.port)
                synced, synced_at = True, clk.now()
                # confirm with the next allowed poll (never faster than poll_interval)
                next_poll = max(clk.now(), self._last_poll + self.poll_interval)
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
            if isinstance(msg, Alarm):
                self._raise_alarm()
            elif isinstance(msg, Banner):
                self._lose_position("the controller reset during a move")
                raise ControllerReset(self.port, during_motion=True, homing=self.homing_enabled)
            elif isinstance(msg, Status):
                waiting_status = False
                pos = msg.mpos
                moved = last_pos is not None and any(
                    abs(pos.get(ax, 0.0) - last_pos.get(ax, 0.0)) > tol[ax] for ax in target
                )
                last_pos = pos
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
                at = all(abs(pos.get(ax, math.inf) - v) <= tol[ax] for ax, v in target.items())
                if synced and at:
                    idle_at = clk.now()
                    break
                idle_unsynced = idle_unsynced + 1 if not moved else 1
                if idle_unsynced == 1:
                    idle_since = time.monotonic()
                # three Idle polls without the dwell's ok, and (a scaled clock makes polls
                # milliseconds apart) a quarter of the response timeout in wall time
                overdue = idle_unsynced >= 3 and (
                    time.monotonic() - idle_since >= self.response_timeout / 4
                )
                if synced or overdue:
                    if not synced:
                        # Idle for three polls without the dwell's ok: lost, or stuck behind
                        # a rest of the move that never ran
                        assert dwell is not None
                        self._settle_unsynced(dwell, target, msg)
                        synced, synced_at = True, clk.now()
                        next_poll = clk.now()
                        # the barrier took link time, not motion time: a few more polls
                        deadline = max(deadline, clk.now() + 3 * self.poll_interval)
                        continue
                    got = {ax: pos.get(ax, math.nan) for ax in target}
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
            position=dict(msg.mpos),
            sent_at=sent_at,
            synced_at=synced_at,
            idle_at=idle_at,
            settled_at=clk.now(),
            polls=polls,
        )

    def _settle_unsynced(self, dwell: _Line, target: Mapping[str, float], st: Status) -> None:
        """Idle, the dwell unanswered: a lost ok (a ``$G`` comes back) or a stuck queue."""
        if self._try_barrier(self.response_timeout / 2):
            return  # every line ran; the dwell's ok was lost on the way
        # '?' is answered, lines are not: the rest of the move sits in the planner
        here = self.status()
        if all(abs(here.mpos.get(ax, math.inf) - v) <= 0.5 for ax, v in target.items()):
            raise DeviceTimeout(
                f"GRBL on {self.port} answers status queries but runs no more lines (the G4 "
                "dwell and a $G went unanswered); reconnect, and check the link"
            )
        self._stopped_short(target, here)

    def _stopped_short(self, target: Mapping[str, float], st: Status) -> None:
        where = {ax: st.mpos.get(ax, math.nan) for ax in target}
        self._saved_frame = dict(self.work_offset) if self.work_offset else None
        self.link.write(FEED_HOLD)  # a hold while Idle completes at once (protocol.c)
        self.link.write(SOFT_RESET)  # ... and the reset discards the queued rest
        self._drop_pending()
        if self._await_banner(self.response_timeout + self.clock.to_wall(ALARM_PAUSE)) is None:
            self._saved_frame = None
            self._lose_position("a move stopped short and the controller did not come back")
            raise DeviceTimeout(
                f"GRBL on {self.port} stopped short at {_fmt_pos(where)} and did not come back "
                "after a soft reset; check the cable and power"
            )
        # not in motion when reset: GRBL keeps the machine position (no ALARM:3)
        self._restore_frame()
        raise StoppedShort(
            f"GRBL on {self.port} stopped at {_fmt_pos(where)}, short of the target "
            f"{_fmt_pos(target)}, and reported Idle with the rest of the move still queued; "
            "the rest was cleared (feed hold, soft reset) and the position is still known. "
            "Move again; if it happens again, check the motor drivers and the link",
            position=where,
            target=dict(target),
        )

    def _stop_stalled(self, target: Mapping[str, float]) -> None:
        last = self.last_status
        where = f"{last.state} at {_fmt_pos(last.mpos)}" if last else "no status"
        try:
            self.link.write(FEED_HOLD)
            self.link.write(SOFT_RESET)
            self._drop_pending()
            self._await_banner(self.response_timeout + self.clock.to_wall(ALARM_PAUSE))
        finally:
            self._lose_position("a stalled move was stopped with a soft reset")
        advice = "home the rig" if self.homing_enabled else "set the origin again"
        raise SettleTimeout(
            f"GRBL on {self.port} did not settle at {_fmt_pos(target)} in time (last: {where}); "
            f"the move was stopped with a soft reset. Check the mechanics, then {advice}"
        )

    # ------------------------------------------------------------------ commands
    def home(self) -> Status:
        """``$H``: run the homing cycle (a reset first if GRBL asks for one)."""
        if self.needs_reset:
            self.reset()
        self._command("$H", timeout=self.clock.to_wall(self.homing_timeout) + self.response_timeout)
        self.locked_reason = None
        self.alarm = None
        self.position_lost = False
        self.lost_reason = ""
        return self.status()

    def unlock(self) -> None:
        """``$X``: clear the alarm lock (a reset first if GRBL asks for one)."""
        if self.needs_reset:
            self.reset()
        self._command("$X")
        self.locked_reason = None
        self.alarm = None
        self._restore_frame()

    def hold(self) -> None:
        """Feed hold ``!``: decelerate to a stop; :meth:`resume` continues."""
        self.link.write(FEED_HOLD)

    def resume(self) -> None:
        """Cycle start ``~``."""
        self.link.write(CYCLE_START)

    def jog_cancel(self) -> None:
        """Jog cancel ``0x85``."""
        self.link.write(JOG_CANCEL)

    def _wait_alarm_pause(self) -> None:
        """After ALARM:1/2 a reset sent within 500 ms is dropped: let the pause pass."""
        if self._alarm_at is None:
            return
        if not self._reset_msg_seen:
            self._read_until(
                lambda m: isinstance(m, Feedback) and m.body == MSG_RESET_TO_CONTINUE,
                sim=max(0.0, self._alarm_at + ALARM_PAUSE + 0.05 - self.clock.now()),
                wall=0.0,
            )
        left = self._alarm_at + ALARM_PAUSE + 0.01 - self.clock.now()
        if left > 0:
            self.clock.sleep(left)

    def reset(self) -> None:
        """Soft reset ``0x18``: stops at once; GRBL keeps its position only when idle.

        After an alarm the reset waits out GRBL's 500 ms pause (a reset in it is dropped)
        and is sent once more if no banner follows. A reset at rest keeps the machine
        position; the driver then puts its frame (G92, tool mark) back.
        """
        moving = self.last_status is not None and self.last_status.state not in (
            "Idle",
            "Alarm",
            "Hold",
        )
        self._saved_frame = (
            dict(self.work_offset) if self.work_offset and not self.position_lost else None
        )
        for attempt in range(2):
            self._wait_alarm_pause()
            self._drop_pending()
            self.link.write(SOFT_RESET)
            wait = self.response_timeout + self.clock.to_wall(ALARM_PAUSE)
            if self._await_banner(wait) is not None:
                break
            if attempt == 0:
                self._alarm_at = self.clock.now()  # as if a pause had just begun
                self._reset_msg_seen = True
        else:
            raise DeviceTimeout(f"GRBL on {self.port} did not come back after a soft reset")
        self.needs_reset = False
        self._alarm_at = None
        if moving:
            self._lose_position("a soft reset stopped a move")
        self.status()
        self._restore_frame()


def _fmt_pos(pos: Mapping[str, float]) -> str:
    return " ".join(f"{ax}={v:.3f}" for ax, v in pos.items())


register_controller("grbl", GrblController)
