"""A simulated GRBL 1.1 controller: the firmware, without any transport.

Bytes from the host arrive through :meth:`GrblSim.receive`; bytes to the host leave
through the ``send`` callable given to :meth:`GrblSim.attach`. The front ends in
:mod:`simulators.grbl.serve` put this on a pty, a TCP socket or the ``sim://`` pyserial
scheme.

What is modelled (GRBL 1.1h, gnea/grbl ``grbl/*.c`` and ``doc/markdown``); each fact
names the source file (and function) it follows:

* line protocol: one ``ok`` / ``error:N`` per line, lines up to 80 characters
  (``error:11``), a 128-byte receive buffer whose overflow loses bytes, a 15-block
  planner (a line waits, without ``ok``, while it is full) (protocol.c
  ``protocol_main_loop``, serial.c);
* real-time bytes picked off before the buffer: ``?``, ``!``, ``~``, ``0x18``, ``0x85``
  (serial.c ``ISR(SERIAL_RX)``); the override bytes ``0x90..0x9D`` are accepted and
  ignored: overrides stay 100 %;
* G-code: G0, G1, G4, G10 L2/L20, G17, G20, G21, G53, G54..G59, G90, G91, G92, G92.1,
  G94, M0-M9/M30 as no-ops, F, N, S, T (the tool number is only tracked, gcode.c step
  5); anything else is ``error:20``. Coordinate systems G54..G59 live in EEPROM and
  survive resets and power loss; the G92 offset and the whole parser state (modal
  groups, T, F) do not (gcode.h ``coord_offset``: "Cleared upon reset and boot";
  gcode.c ``gc_init``);
* ``$``: ``$``, ``$$``, ``$#``, ``$G``, ``$I``, ``$N``, ``$C``, ``$X``, ``$H``, ``$J=``,
  ``$N=value`` (system.c ``system_execute_line``);
* motion: trapezoidal profiles limited per axis by ``$110..`` (units/min) and
  ``$120..`` (units/s^2), targets rounded to whole steps (``$100..``); feed hold
  decelerates and resumes (a hold while Idle completes at once, protocol.c
  ``protocol_exec_rt_system``); jog cancel decelerates and flushes;
* machine coordinates: the allowed range of every axis is ``[-$13x, 0]`` whatever
  ``$23`` says (system.c ``system_check_travel_limits`` without the
  ``HOMING_FORCE_SET_ORIGIN`` build option, which config.h leaves off); soft limits
  (``$20``) give ``ALARM:2`` for G-code and ``error:15`` for jogs (limits.c
  ``limits_soft_check``, gcode.c);
* homing (``$H``; ``error:5`` when ``$22=0``): cycles in the build's order, by default
  Z first, then X and Y together (config.h ``HOMING_CYCLE_0``/``HOMING_CYCLE_1``); each
  cycle seeks the switches at ``$25`` over at most 1.5 x ``$13x``, pulls off ``$27``,
  locates again at ``$24``, pulls off ``$27``, with a ``$26`` ms debounce after each
  phase; an axis without a switch in reach is ``ALARM:9``, a pull-off that does not
  clear its switch ``ALARM:8``. Afterwards the machine position of a homed axis is
  ``-$27``, or ``-($13x - $27)`` when ``$23`` inverts its direction; nothing sets it to
  0 (limits.c ``limits_go_home``);
* states Idle, Run, Hold:0/1, Jog, Alarm, Check, Home; status reports with MPos or WPos
  and Bf per ``$10``, FS, Pn, WCO and Ov at GRBL's refresh counts (report.c); during a
  homing cycle ``?`` is answered once, after it (limits.c ``limits_go_home`` runs no
  real-time commands; motion_control.c ``mc_homing_cycle`` calls
  ``protocol_execute_realtime`` once the cycles are done);
* alarms: every ``ALARM:N`` is followed by a 500 ms pause in which nothing else runs
  (report.c ``report_alarm_message``: ``delay_ms(500)``); after ALARM:1 and ALARM:2 the
  firmware then prints ``[MSG:Reset to continue]``, drops any soft reset that arrived
  meanwhile and sits in its critical-event loop, answering nothing (not even ``?``)
  until a reset (protocol.c ``protocol_exec_rt_system``). A reset during motion is
  ``ALARM:3`` (``ALARM:6`` during homing), then the banner; a failed homing cycle
  answers its ``$H`` with ``ok`` after the alarm, then resets (system.c, limits.c);
* start-up: homing enabled means the start-up alarm lock (main.c ``HOMING_INIT_LOCK``);
  power-up zeroes the machine position (main.c, ``sys_position``); the welcome banner
  follows every reset (main.c ``report_init_message``);
* the board around the firmware: an Arduino resets when DTR rises (the auto-reset
  capacitor on its DTR line), so opening the port resets it unless DTR was kept
  asserted (the front ends decide, see :mod:`simulators.grbl.serve`), and its
  bootloader eats bytes for ``boot_delay`` before the banner;
* ``buffered_input``: a line is executed only once the next byte (any byte, real-time
  bytes included) arrives after its line end, the way grbl-sim as shipped and some
  USB-serial bridges hold input;
* fault knobs (:class:`Faults` and the ``arm_*`` methods): dropped or corrupted bytes
  either way, a spurious reset mid-move, an alarm mid-move, a stall that never reaches
  Idle, a move that stops short and reports Idle with the rest still queued, an axis
  pushed by hand; the front ends add disconnect / replug.

Physical frame: positions "physical" are those of a homed machine (a homed axis reads
its physical position as MPos). The switch of an axis homing toward + sits at physical
0, that of an axis homing toward - at physical ``-$13x``. At power-up the axes are at
``SimConfig.start`` while MPos reads 0.

Truth for tests: :attr:`GrblSim.stops` records the simulated time each motion truly
came to rest, :attr:`GrblSim.homing_log` each homing phase. The physical position
drives the shared :class:`~simulators.world.World` through
``World.set_axis(logical_name, physical - world_zero)``.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import random
import re
import threading
from collections.abc import Callable, Mapping

from simulators.clock import Clock
from simulators.grbl.motion import Trapezoid
from simulators.world import World

AXES = "XYZ"
RX_BUFFER_SIZE = 128
PLANNER_BLOCKS = 15
LINE_MAX = 80
#: report.c report_alarm_message: delay_ms(500) after every ALARM:N
ALARM_DELAY = 0.5
#: limits.c HOMING_AXIS_SEARCH_SCALAR / HOMING_AXIS_LOCATE_SCALAR
HOMING_SEARCH_SCALAR = 1.5
HOMING_LOCATE_SCALAR = 5.0
MAX_TOOL_NUMBER = 255
COORD_SYSTEMS = ("G54", "G55", "G56", "G57", "G58", "G59")

#: GRBL 1.1 defaults (grbl/defaults.h, DEFAULTS_GENERIC)
DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 0, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0,
    32: 0, 100: 250.0, 101: 250.0, 102: 250.0, 110: 500.0, 111: 500.0, 112: 500.0,
    120: 10.0, 121: 10.0, 122: 10.0, 130: 200.0, 131: 200.0, 132: 200.0,
}  # fmt: skip

_INT_SETTINGS = {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 30, 31, 32}
_BOOL_SETTINGS = {4, 5, 6, 13, 20, 21, 22, 32}

MSG_UNLOCK = "[MSG:'$H'|'$X' to unlock]"
MSG_RESET = "[MSG:Reset to continue]"
MSG_UNLOCKED = "[MSG:Caution: Unlocked]"

_WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")


@dataclasses.dataclass
class Faults:
    """Fault knobs of the link (all off by default).

    Attributes
    ----------
    drop_rate, corrupt_rate : float
        Probability that one byte is lost / has one bit flipped.
    direction : {"out", "in", "both"}
        Which way the noise hits: "out" = controller to host.
    """

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    direction: str = "out"


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static configuration of one simulated controller.

    Attributes
    ----------
    settings : dict
        ``$N`` overrides on top of GRBL's defaults.
    axis_map : dict
        Controller axis letter -> World logical axis (``"azimuth"``, ``"x"``...).
    boot_delay : float
        Simulated seconds between a hardware reset and the banner (bootloader).
    reset_on_open : bool
        The board resets when the host raises DTR by opening the port (Arduino
        auto-reset); False for boards that do not (ESP32 builds, a bridge).
    version, build : str
        Reported by the banner and ``$I``.
    seed : int
        Seed of the fault generator.
    homing_cycles : tuple of str
        The build's homing cycles in order (config.h ``HOMING_CYCLE_0..2``); the
        default build homes ``"Z"`` then ``"XY"``.
    switches : str
        Axes fitted with a homing switch.
    start : dict
        Axis letter -> physical position at power-up (default 0).
    world_zero : dict
        Axis letter -> physical position the World reads as 0 (default 0).
    switch_release : float
        Distance (units) an axis must back off its switch before it opens again; a
        pull-off ``$27`` not larger than this is ``ALARM:8``.
    force_set_origin : bool
        The ``HOMING_FORCE_SET_ORIGIN`` build option (``[OPT:...Z...]``): homing sets 0
        at the switch and axes homed toward - use ``[0, $13x]``.
    buffered_input : bool
        Execute a line only after the next byte arrives (grbl-sim's buffered input).
    """

    settings: Mapping[int, float] = dataclasses.field(default_factory=dict)
    axis_map: Mapping[str, str] = dataclasses.field(default_factory=dict)
    boot_delay: float = 1.0
    reset_on_open: bool = True
    version: str = "1.1h"
    build: str = "20190830"
    seed: int = 0
    homing_cycles: tuple[str, ...] = ("Z", "XY")
    switches: str = "XYZ"
    start: Mapping[str, float] = dataclasses.field(default_factory=dict)
    world_zero: Mapping[str, float] = dataclasses.field(default_factory=dict)
    switch_release: float = 0.1
    force_set_origin: bool = False
    buffered_input: bool = False


@dataclasses.dataclass(frozen=True)
class Stop:
    """One true stop: when motion came to rest (simulated s), where (MPos), and when it began."""

    time: float
    position: tuple[float, ...]
    kind: str
    started: float = math.nan


@dataclasses.dataclass(frozen=True)
class HomingPhase:
    """One phase of a homing cycle as it ran (simulated seconds)."""

    started: float
    ended: float
    axes: str
    phase: str  # "seek", "pull-off", "locate", "pull-off 2"


@dataclasses.dataclass
class _Block:
    target: list[float]
    vmax: float
    accel: float
    kind: str  # "run", "jog", "home", "hold", "pause"
    feed: float  # units/min for FS
    start: list[float] = dataclasses.field(default_factory=list)
    t0: float = math.nan
    profile: Trapezoid | None = None
    stall_at: float | None = None  # fraction of the duration
    short_at: float | None = None  # fraction at which it stops short (fault)
    v0: float = 0.0
    axis_accel: list[float] | None = None  # homing: each axis on its own profile
    pause: float = 0.0  # kind "pause": seconds at rest
    phase: str = ""
    axes: str = ""
    _profiles: list[Trapezoid] = dataclasses.field(default_factory=list)

    def begin(self, start: list[float], t0: float) -> None:
        self.start = list(start)
        self.t0 = t0
        if self.axis_accel is not None:
            self._profiles = [
                Trapezoid(abs(b - a), self.vmax, acc)
                for a, b, acc in zip(start, self.target, self.axis_accel, strict=True)
            ]
            self.profile = None
            return
        length = math.dist(start, self.target)
        self.profile = Trapezoid(length, self.vmax, self.accel, self.v0)

    @property
    def duration(self) -> float:
        if self.kind == "pause":
            return self.pause
        if self.axis_accel is not None:
            return max((p.duration for p in self._profiles), default=0.0)
        assert self.profile is not None
        return self.profile.duration

    @property
    def end_time(self) -> float:
        if self.stall_at is not None:
            return math.inf
        if self.short_at is not None:
            return self.t0 + self.short_at * self.duration
        return self.t0 + self.duration

    def at(self, t: float) -> tuple[list[float], float]:
        """Position and speed at time ``t``."""
        if self.kind == "pause":
            return list(self.start), 0.0
        frozen = None
        if self.stall_at is not None:
            frozen = self.t0 + self.stall_at * self.duration
        elif self.short_at is not None:
            frozen = self.t0 + self.short_at * self.duration
        if frozen is not None and t >= frozen:
            pos, _ = self._at(frozen)
            return pos, 0.0
        return self._at(t)

    def _at(self, t: float) -> tuple[list[float], float]:
        if self.axis_accel is not None:
            pos, speed2 = [], 0.0
            for a, b, p in zip(self.start, self.target, self._profiles, strict=True):
                s, v = p.at(t - self.t0)
                pos.append(a + math.copysign(s, b - a) if p.length else b)
                speed2 += v * v
            return pos, math.sqrt(speed2)
        assert self.profile is not None
        s, v = self.profile.at(t - self.t0)
        length = self.profile.length
        if length == 0:
            return list(self.target), 0.0
        f = s / length
        return [a + (b - a) * f for a, b in zip(self.start, self.target, strict=True)], v


class GrblSim:
    """The simulated controller (thread-safe; runs one worker thread).

    Parameters
    ----------
    config : SimConfig, optional
    world : World, optional
        The shared world whose rig pose this controller moves.
    clock : Clock, optional
        Simulated time (defaults to the world's clock, else real time).
    """

    def __init__(
        self,
        config: SimConfig | None = None,
        *,
        world: World | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.config = config or SimConfig()
        self.world = world
        self.clock = clock or (world.clock if world is not None else Clock(1.0))
        self.settings: dict[int, float] = {**DEFAULT_SETTINGS, **self.config.settings}
        self.faults = Faults()
        self.stops: list[Stop] = []
        self.homing_log: list[HomingPhase] = []
        self.lines_received: list[str] = []
        #: hooks (called from the simulator's thread, under its lock): the physical
        #: position whenever the world is updated; ("start"|"stop", physical) per motion
        self.on_physical: Callable[[tuple[float, ...]], None] | None = None
        self.on_motion: Callable[[str, tuple[float, ...]], None] | None = None
        self._rng = random.Random(self.config.seed)
        self._cond = threading.Condition(threading.RLock())
        self._send: Callable[[bytes], None] | None = None
        self._rx = bytearray()
        self._held_eol: int | None = None
        self._mpos = [0.0] * len(AXES)
        start = self.config.start
        # physical = MPos + offset; power-up: MPos 0 wherever the axes stand
        self._phys_offset = [float(start.get(a, 0.0)) for a in AXES]
        # the switches are bolted to the frame: where $23 and $13x put them at build time
        self._switch_at = [
            -float(self.settings[130 + i]) if int(self.settings[23]) >> i & 1 else 0.0
            for i in range(len(AXES))
        ]
        self._coords = {name: [0.0] * len(AXES) for name in COORD_SYSTEMS}  # EEPROM
        self._blocks: collections.deque[_Block] = collections.deque()
        self._active: _Block | None = None
        self._power = True
        self._booting_until: float | None = None
        self._alarm_on_boot = False
        self._stopping = False
        self._pending_alarm: tuple[float, int] | None = None
        self._pending_reset: float | None = None
        self._arm: dict[str, tuple[float, int]] = {}
        self._run_started: float | None = None
        self._pins = ""
        self._reports_wco = 0
        self._reports_ovr = 0
        self._alarm_until: float | None = None  # the 500 ms after ALARM:N
        self._after_alarm: list[str] = []
        self._reset_after_alarm = False
        self._status_deferred = False
        self._homing: collections.deque[tuple[str, str]] | None = None
        self._set_initial_state()
        self._thread = threading.Thread(target=self._run, name="grbl-sim", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ lifecycle
    def _set_initial_state(self) -> None:
        self.state = "Alarm" if self.settings[22] else "Idle"
        self._hold: str | None = None  # None, "decel", "held"
        self._short = False  # stopped short: held, but reporting Idle
        self._resume_pending = False
        self._critical = False
        self._check_mode = False
        self._wait: tuple[str, float] | None = None
        self._after_dwell: Callable[[float], None] | None = None
        # gc_init: parser state back to defaults, G92 and the tool number cleared
        self._modal = {"motion": 0, "distance": 90, "units": 21, "feed": 0.0, "coord": "G54"}
        self._tool = 0
        self._g92 = [0.0] * len(AXES)
        self._rx.clear()
        self._held_eol = None
        self._blocks.clear()
        self._active = None
        self._homing = None
        self._phase_check: Callable[[], str | None] | None = None
        self._alarm_until = None
        self._after_alarm = []
        self._reset_after_alarm = False
        self._status_deferred = False

    def close(self) -> None:
        """Stop the worker thread."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._thread.join(timeout=2)

    def attach(self, send: Callable[[bytes], None], *, reset: bool | None = None) -> None:
        """The host opened the port; output now goes to ``send``.

        ``reset`` says whether the open reset the board (a DTR edge on a board that
        resets on DTR); None means ``config.reset_on_open``.
        """
        with self._cond:
            self._send = send
            if self.config.reset_on_open if reset is None else reset:
                self._hardware_reset()
            self._cond.notify_all()

    def detach(self) -> None:
        """The host closed the port; output is discarded."""
        with self._cond:
            self._send = None

    def power_off(self) -> None:
        """Cut power (USB-powered board unplugged): motion stops, position is lost."""
        with self._cond:
            self._advance(self.clock.now())
            self._power = False
            self._stop_all("power")

    def power_on(self) -> None:
        """Power back on: boots like a hardware reset."""
        with self._cond:
            self._power = True
            self._hardware_reset()
            self._cond.notify_all()

    @property
    def powered(self) -> bool:
        """False while the board has no power (unplugged USB-powered board)."""
        return self._power

    # ------------------------------------------------------------------ fault knobs
    def set_noise(
        self, *, drop_rate: float = 0.0, corrupt_rate: float = 0.0, direction: str = "out"
    ) -> None:
        """Drop or corrupt bytes on the link (``direction``: "out", "in" or "both")."""
        if direction not in ("out", "in", "both"):
            raise ValueError(f"direction must be out, in or both, got {direction!r}")
        with self._cond:
            self.faults = Faults(drop_rate, corrupt_rate, direction)

    def arm_reset_mid_move(self, at: float = 0.5) -> None:
        """The next move triggers a spurious hardware reset at fraction ``at`` of its time."""
        with self._cond:
            self._arm["reset"] = (at, 0)

    def arm_alarm_mid_move(self, code: int = 1, at: float = 0.5) -> None:
        """The next move raises ``ALARM:code`` (1 = hard limit) at fraction ``at``."""
        with self._cond:
            self._arm["alarm"] = (at, code)

    def arm_stall(self, at: float = 0.5) -> None:
        """The next move freezes at fraction ``at`` and never reaches Idle."""
        with self._cond:
            self._arm["stall"] = (at, 0)

    def arm_stop_short(self, at: float = 0.5) -> None:
        """The next move stops at fraction ``at``, reports Idle and keeps the rest queued.

        The line executor waits behind the queued rest (a dwell is not acknowledged); a
        cycle start (``~``) finishes the move, a feed hold then a reset clears it.
        """
        with self._cond:
            self._arm["short"] = (at, 0)

    def push(self, axis: str, delta: float) -> None:
        """Move an idle axis by hand (motors unpowered): the controller does not notice."""
        with self._cond:
            i = AXES.index(axis.upper())
            self._phys_offset[i] += float(delta)
            self._update_world()

    # ------------------------------------------------------------------ truth
    @property
    def position(self) -> tuple[float, ...]:
        """Machine position (MPos) right now."""
        with self._cond:
            self._advance(self.clock.now())
            return tuple(self._current()[0])

    @property
    def physical_position(self) -> tuple[float, ...]:
        """Where the axes physically are (differs from MPos after a lost position)."""
        with self._cond:
            self._advance(self.clock.now())
            return self._physical()

    @property
    def world_position(self) -> tuple[float, ...]:
        """Where the World sees each axis (physical minus ``world_zero``)."""
        with self._cond:
            self._advance(self.clock.now())
            zero = self.config.world_zero
            return tuple(p - zero.get(a, 0.0) for a, p in zip(AXES, self._physical(), strict=True))

    @property
    def is_moving(self) -> bool:
        """True while a block is executing (including a stall)."""
        with self._cond:
            self._advance(self.clock.now())
            return self._active is not None

    def _physical(self) -> tuple[float, ...]:
        pos = self._current()[0]
        return tuple(p + o for p, o in zip(pos, self._phys_offset, strict=True))

    # ------------------------------------------------------------------ output
    def _noisy(self, data: bytes, direction: str) -> bytes:
        f = self.faults
        if f.direction not in (direction, "both") or not (f.drop_rate or f.corrupt_rate):
            return data
        out = bytearray()
        for byte in data:
            r = self._rng.random()
            if r < f.drop_rate:
                continue
            flip = 1 << self._rng.randrange(7) if r < f.drop_rate + f.corrupt_rate else 0
            out.append(byte ^ flip)
        return bytes(out)

    def _emit(self, text: str) -> None:
        if self._send is None or not self._power:
            return
        data = self._noisy((text + "\r\n").encode("ascii"), "out")
        if data:
            self._send(data)

    # ------------------------------------------------------------------ input
    def receive(self, data: bytes) -> None:
        """Bytes from the host (called by the front end's reader)."""
        with self._cond:
            if not self._power:
                return
            now = self.clock.now()
            if self._booting_until is not None and now < self._booting_until:
                return  # the bootloader eats what arrives before GRBL runs
            self._advance(now)
            data = self._noisy(data, "in")
            for b in data:
                if self._held_eol is not None:  # the next byte releases a held line end
                    self._buffer(self._held_eol)
                    self._held_eol = None
                if b == 0x3F:  # ?
                    self._status_query()
                elif b == 0x21:  # !
                    self._feed_hold()
                elif b == 0x7E:  # ~
                    self._cycle_start()
                elif b == 0x18:
                    self._reset_byte()
                elif b == 0x85:
                    self._jog_cancel()
                elif b >= 0x80:
                    pass  # overrides and other extended real-time commands: not modelled
                elif b in (0x0A, 0x0D) and self.config.buffered_input:
                    self._held_eol = b
                else:
                    self._buffer(b)
            self._cond.notify_all()

    def _buffer(self, b: int) -> None:
        if len(self._rx) < RX_BUFFER_SIZE:
            self._rx.append(b)
        # else: receive buffer overflow, the byte is lost (as on the real UART)

    def _in_alarm_pause(self) -> bool:
        return self._alarm_until is not None

    def _status_query(self) -> None:
        if self._booting_until is not None:
            return
        if self._in_alarm_pause() or self.state == "Home":
            # EXEC_STATUS_REPORT waits for protocol.c; limits_go_home has "no time to run
            # protocol_execute_realtime()", so a homing cycle answers after it is done
            self._status_deferred = True
            return
        if self._critical:
            return  # the critical-event loop reports nothing until a reset
        self._emit(self._status_report())

    def _reset_byte(self) -> None:
        if self._in_alarm_pause():
            if self._critical:
                return  # protocol.c clears EXEC_RESET after the pause: this reset is lost
            self._reset_after_alarm = True  # runs once the pause is over
            return
        self._soft_reset()

    # ------------------------------------------------------------------ time
    def _run(self) -> None:
        with self._cond:
            while not self._stopping:
                now = self.clock.now()
                self._advance(now)
                self._execute_lines(now)
                wake = self._next_event(now)
                if wake is None:
                    timeout = 0.05
                else:
                    timeout = min(0.05, max(0.0002, self.clock.to_wall(wake - now)))
                self._cond.wait(timeout)

    def _next_event(self, now: float) -> float | None:
        times = []
        if self._active is not None and self._hold != "held":
            times.append(self._active.end_time)
        if self._wait is not None and self._wait[0] == "dwell":
            times.append(self._wait[1])
        for t in (self._booting_until, self._pending_reset, self._alarm_until):
            if t is not None:
                times.append(t)
        if self._pending_alarm is not None:
            times.append(self._pending_alarm[0])
        finite = [t for t in times if math.isfinite(t)]
        if self.world is not None and self._active is not None:
            finite.append(now + 0.02)  # keep the world's pose fresh during motion
        return min(finite) if finite else None

    def _advance(self, now: float) -> None:
        """Bring every time-driven state change up to ``now``."""
        if not self._power:
            return
        for _ in range(64):  # each step handles one event, in time order
            events = []
            if self._booting_until is not None:
                events.append((self._booting_until, "boot"))
            if self._pending_reset is not None:
                events.append((self._pending_reset, "reset"))
            if self._pending_alarm is not None:
                events.append((self._pending_alarm[0], "alarm"))
            if self._alarm_until is not None:
                events.append((self._alarm_until, "pause"))
            due = [e for e in events if e[0] <= now]
            if not due:
                break
            t, kind = min(due)
            self._advance_motion(t)
            if kind == "boot":
                self._booting_until = None
                self._boot_banner()
            elif kind == "reset":
                self._pending_reset = None
                self._hardware_reset(at=t)
            elif kind == "alarm":
                assert self._pending_alarm is not None
                code = self._pending_alarm[1]
                self._pending_alarm = None
                self._raise_alarm(code, at=t)
            else:
                self._end_alarm_pause(t)
        self._advance_motion(now)

    def _advance_motion(self, now: float) -> None:
        while self._active is not None and self._hold != "held" and now >= self._active.end_time:
            blk = self._active
            end = blk.end_time
            if blk.short_at is not None:
                # stopped short: rest where it stands, the rest of the block stays queued
                self._mpos = blk.at(end)[0]
                self._active = None
                rest = _Block(list(blk.target), blk.vmax, blk.accel, blk.kind, blk.feed)
                self._blocks.appendleft(rest)
                self._hold, self._short = "held", True
                self.state = "Idle"
                self._stops_append(end, "short")
                break
            self._mpos = list(blk.target)
            self._active = None
            if blk.kind == "hold":
                self._hold = "held"
                self._stops_append(end, "hold")
                if self._resume_pending:
                    self._resume(end)
                break
            if blk.kind in ("home", "pause"):
                self.homing_log.append(HomingPhase(blk.t0, end, blk.axes, blk.phase))
                check, self._phase_check = self._phase_check, None
                failure = check() if check is not None else None
                if failure:
                    self._homing_failed(failure, end)
                    break
                if self._blocks:
                    self._start_next(end)  # the debounce pause after the phase
                else:
                    self._homing_step(end)
                continue
            if self._blocks:
                self._start_next(end)
            else:
                self._stops_append(end, blk.kind)
                if self.state in ("Run", "Jog"):
                    self.state = "Idle"
        self._update_world()

    def _stops_append(self, t: float, kind: str) -> None:
        started, self._run_started = self._run_started, None
        self.stops.append(Stop(t, tuple(round(p, 6) for p in self._mpos), kind, started or t))
        if self.on_motion is not None:
            phys = tuple(p + o for p, o in zip(self._mpos, self._phys_offset, strict=True))
            self.on_motion("stop", phys)

    def _start_next(self, t0: float) -> None:
        if self._run_started is None:
            self._run_started = t0
            if self.on_motion is not None:
                phys = tuple(p + o for p, o in zip(self._mpos, self._phys_offset, strict=True))
                self.on_motion("start", phys)
        blk = self._blocks.popleft()
        blk.begin(self._mpos, t0)
        self._active = blk
        if blk.kind in ("run", "jog"):
            self._pins = ""  # the axes leave whatever switch they sat on
            duration = blk.duration
            for name in ("reset", "alarm", "stall", "short"):
                if name in self._arm:
                    at, code = self._arm.pop(name)
                    when = t0 + at * duration
                    if name == "reset":
                        self._pending_reset = when
                    elif name == "alarm":
                        self._pending_alarm = (when, code)
                    elif name == "stall":
                        blk.stall_at = at
                    else:
                        blk.short_at = at

    def _current(self) -> tuple[list[float], float]:
        if self._active is None:
            return list(self._mpos), 0.0
        if self._hold == "held":
            return list(self._mpos), 0.0
        return self._active.at(self.clock.now())

    def _update_world(self) -> None:
        if self.world is None and self.on_physical is None:
            return
        phys = self._physical()
        if self.world is not None:
            zero = self.config.world_zero
            for i, letter in enumerate(AXES):
                name = self.config.axis_map.get(letter)
                if name:
                    self.world.set_axis(name, phys[i] - zero.get(letter, 0.0))
        if self.on_physical is not None:
            self.on_physical(phys)

    # ------------------------------------------------------------------ resets and alarms
    def _stop_all(self, kind: str, at: float | None = None) -> None:
        """Stop at once where the axes are at time ``at`` (reset, alarm, power loss)."""
        t = self.clock.now() if at is None else at
        if self._active is not None:
            pos = list(self._mpos) if self._hold == "held" else self._active.at(t)[0]
            self._mpos = pos
            self._active = None
            self._stops_append(t, kind)
        self._blocks.clear()
        self._hold = None
        self._short = False
        self._wait = None
        self._homing = None
        self._phase_check = None
        self._pending_alarm = None
        self._pending_reset = None
        self._update_world()

    def _hardware_reset(self, at: float | None = None) -> None:
        """Power-on / DTR reset: the position counter restarts at zero (main.c)."""
        self._stop_all("reset", at)
        for i in range(len(AXES)):
            self._phys_offset[i] += self._mpos[i]
        self._mpos = [0.0] * len(AXES)
        self._set_initial_state()
        self._pins = ""
        self._booting_until = (self.clock.now() if at is None else at) + self.config.boot_delay
        self._alarm_on_boot = bool(self.settings[22])

    def _banner(self) -> str:
        return f"\r\nGrbl {self.config.version} ['$' for help]"

    def _boot_banner(self) -> None:
        self._emit(self._banner())
        if self._alarm_on_boot or self.state == "Alarm":
            self.state = "Alarm"
            self._emit(MSG_UNLOCK)

    def _soft_reset(self) -> None:
        """``0x18`` (serial.c -> mc_reset): stop; during motion that is ALARM:3 / ALARM:6."""
        now = self.clock.now()
        self._advance(now)
        moving = self._active is not None or self.state in ("Run", "Jog", "Home")
        homing = self.state == "Home"
        if moving:
            self._stop_all("reset")
            self._raise_alarm(6 if homing else 3, at=now, reset_after=True)
            if homing:
                self._after_alarm.append("ok")  # the $H line returns after the alarm
            return
        self._reinit()

    def _reinit(self) -> None:
        """What main.c does after a system abort: re-initialise, banner, alarm lock."""
        was_alarm = self.state == "Alarm"
        self._stop_all("reset")
        self._set_initial_state()
        self.state = "Alarm" if was_alarm else "Idle"
        self._emit(self._banner())
        if self.state == "Alarm":
            self._emit(MSG_UNLOCK)

    def _raise_alarm(self, code: int, *, at: float, reset_after: bool = False) -> None:
        self._stop_all("alarm", at)
        self.state = "Alarm"
        if code == 1:
            moving = [i for i in range(len(AXES)) if AXES[i] in self.config.axis_map]
            self._pins = AXES[moving[0]] if moving else "X"
        self._emit(f"ALARM:{code}")
        self._alarm_until = at + ALARM_DELAY
        self._critical = code in (1, 2)
        self._reset_after_alarm = reset_after
        self._status_deferred = False

    def _end_alarm_pause(self, t: float) -> None:
        self._alarm_until = None
        for line in self._after_alarm:
            self._emit(line)
        self._after_alarm = []
        status, self._status_deferred = self._status_deferred, False
        if self._critical:
            self._emit(MSG_RESET)  # then the critical loop: a reset is the only way out
            self._reset_after_alarm = False
            return
        if self._reset_after_alarm:
            self._reset_after_alarm = False
            self._reinit()  # EXEC_RESET: abort before any status report
            return
        if status:
            self._emit(self._status_report())

    # ------------------------------------------------------------------ real-time
    def _feed_hold(self) -> None:
        self._advance(self.clock.now())
        if self.state == "Jog":
            self._jog_cancel()
            return
        if self.state == "Idle" and not self._check_mode:
            # protocol.c: "If IDLE, Grbl is not in motion. Simply indicate suspend state
            # and hold is complete."
            self.state = "Hold"
            self._hold = "held"
            self._short = False
            return
        if self.state != "Run" or self._active is None or self._hold is not None:
            return
        now = self.clock.now()
        blk = self._active
        pos, v = blk.at(now)
        remaining = _Block(list(blk.target), blk.vmax, blk.accel, blk.kind, blk.feed)
        self._blocks.appendleft(remaining)
        if v <= 0:
            self._mpos = pos
            self._active = None
            self._hold = "held"
        else:
            d = v * v / (2 * blk.accel)
            length = math.dist(pos, blk.target)
            f = min(1.0, d / length) if length > 0 else 0.0
            stop_at = [a + (b - a) * f for a, b in zip(pos, blk.target, strict=True)]
            decel = _Block(stop_at, v, blk.accel, "hold", blk.feed, v0=v)
            decel.begin(pos, now)
            self._mpos = pos
            self._active = decel
            self._hold = "decel"
        self.state = "Hold"
        self._cond.notify_all()

    def _cycle_start(self) -> None:
        self._advance(self.clock.now())
        if self.state == "Idle" and self._short:
            self._resume(self.clock.now())  # the stopped-short rest runs on
            return
        if self.state != "Hold":
            return
        if self._hold == "held":
            self._resume(self.clock.now())
        else:
            self._resume_pending = True

    def _resume(self, t: float) -> None:
        self._hold = None
        self._short = False
        self._resume_pending = False
        self.state = "Run"
        if self._blocks:
            self._start_next(t)
        else:
            self.state = "Idle"
        self._cond.notify_all()

    def _jog_cancel(self) -> None:
        self._advance(self.clock.now())
        if self.state != "Jog" or self._active is None:
            return
        now = self.clock.now()
        blk = self._active
        pos, v = blk.at(now)
        self._blocks.clear()
        if v <= 0:
            self._mpos = pos
            self._active = None
            self.state = "Idle"
            self._stops_append(now, "jog")
            return
        d = v * v / (2 * blk.accel)
        length = math.dist(pos, blk.target)
        f = min(1.0, d / length) if length > 0 else 0.0
        stop_at = [a + (b - a) * f for a, b in zip(pos, blk.target, strict=True)]
        decel = _Block(stop_at, v, blk.accel, "jog", blk.feed, v0=v)
        decel.begin(pos, now)
        self._mpos = pos
        self._active = decel
        self._cond.notify_all()

    # ------------------------------------------------------------------ status
    def _wco(self) -> list[float]:
        coord = self._coords[self._modal["coord"]]
        return [c + g for c, g in zip(coord, self._g92, strict=True)]

    def _status_report(self) -> str:
        pos, v = self._current()
        if self.state == "Hold":
            state = f"Hold:{0 if self._hold == 'held' else 1}"
        elif self._check_mode:
            state = "Check"
        else:
            state = self.state
        inches = bool(self.settings[13])
        scale, nd = (1 / 25.4, 4) if inches else (1.0, 3)
        wco = self._wco()
        mask = int(self.settings[10])
        if mask & 1:
            fields = ["MPos:" + ",".join(f"{p * scale:.{nd}f}" for p in pos)]
        else:
            work = [p - w for p, w in zip(pos, wco, strict=True)]
            fields = ["WPos:" + ",".join(f"{p * scale:.{nd}f}" for p in work)]
        if mask & 2:
            rx_free = RX_BUFFER_SIZE - len(self._rx)
            used = len(self._blocks) + (1 if self._active is not None else 0)
            fields.append(f"Bf:{PLANNER_BLOCKS - used},{rx_free}")
        fields.append(f"FS:{round(v * 60 * scale)},0")
        if self._pins:
            fields.append(f"Pn:{self._pins}")
        busy = self.state in ("Run", "Jog", "Home", "Hold")
        wco_shown = False
        if self._reports_wco > 0:
            self._reports_wco -= 1
        else:
            self._reports_wco = (30 if busy else 10) - 1
            fields.append("WCO:" + ",".join(f"{w * scale:.{nd}f}" for w in wco))
            wco_shown = True
        if self._reports_ovr > 0:
            self._reports_ovr -= 1
        elif not wco_shown:
            self._reports_ovr = (20 if busy else 10) - 1
            fields.append("Ov:100,100,100")
        return "<" + state + "|" + "|".join(fields) + ">"

    def _wco_changed(self) -> None:
        self._reports_wco = 0  # system_flag_wco_change: in the next report

    # ------------------------------------------------------------------ lines
    def _execute_lines(self, now: float) -> None:
        if not self._power or self._booting_until is not None or self._in_alarm_pause():
            return
        while True:
            if self._wait is not None and not self._resolve_wait(now):
                return
            if self._critical or self._in_alarm_pause():
                return  # GRBL sits in its critical-event loop until reset
            end = -1
            for i, b in enumerate(self._rx):
                if b in (0x0A, 0x0D):
                    end = i
                    break
            if end < 0:
                if len(self._rx) >= RX_BUFFER_SIZE:
                    # a full buffer without a line end: GRBL's line overflows
                    self._rx.clear()
                    self._emit("error:11")
                return
            raw = bytes(self._rx[:end]).decode("ascii", errors="replace")
            del self._rx[: end + 1]
            # like GRBL, "\r\n" from a host is a line and an empty line: two oks
            self._line(raw, now)

    def _resolve_wait(self, now: float) -> bool:
        """True when the blocked line is done and the next line may run."""
        assert self._wait is not None
        kind, t = self._wait
        if kind == "planner":
            if len(self._blocks) >= PLANNER_BLOCKS:
                return False
            self._wait = None  # the line was put back in the buffer: it runs again
            return True
        if kind == "sync":
            if self._active is not None or self._blocks:
                return False
            # planner empty: the dwell starts now (GRBL's mc_dwell syncs first)
            self._wait = ("dwell", now + t)
            kind, t = self._wait
        if kind == "dwell":
            if now < t:
                return False
            self._wait = None
            after, self._after_dwell = self._after_dwell, None
            if after is not None:
                after(now)
            self._emit("ok")
            return True
        return kind != "home"  # the homing cycle answers its own line

    def _line(self, raw: str, now: float) -> None:
        self.lines_received.append(raw)
        line = re.sub(r"\([^)]*\)", "", raw)
        line = line.split(";", 1)[0]
        line = "".join(line.split()).upper()
        if len(raw) > LINE_MAX:
            self._emit("error:11")
            return
        if not line:
            self._emit("ok")
            return
        if line.startswith("$"):
            self._system(line, now)
        else:
            if self.state in ("Alarm", "Jog"):
                self._emit("error:9")
                return
            code = self._gcode(line, now)
            if code is not None:
                self._emit("ok" if code == 0 else f"error:{code}")

    # ------------------------------------------------------------------ $ commands
    def _idle_or_alarm(self) -> bool:
        return self.state in ("Idle", "Alarm") and self._active is None

    def _system(self, line: str, now: float) -> None:
        emit = self._emit
        if line == "$":
            emit("[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]")
        elif line == "$$":
            if not self._idle_or_alarm():
                emit("error:8")
                return
            for key in sorted(self.settings):
                v = self.settings[key]
                emit(f"${key}={int(v)}" if key in _INT_SETTINGS else f"${key}={v:.3f}")
        elif line == "$#":
            if not self._idle_or_alarm():
                emit("error:8")
                return
            zero = ",".join("0.000" for _ in AXES)
            for name in COORD_SYSTEMS:
                emit(f"[{name}:" + ",".join(f"{c:.3f}" for c in self._coords[name]) + "]")
            for name in ("G28", "G30"):
                emit(f"[{name}:{zero}]")
            emit("[G92:" + ",".join(f"{g:.3f}" for g in self._g92) + "]")
            emit("[TLO:0.000]")
            emit(f"[PRB:{zero}:0]")
        elif line == "$G":
            m = self._modal
            emit(
                f"[GC:G{m['motion']} {m['coord']} G17 G{m['units']} G{m['distance']} G94 M5 "
                f"M9 T{self._tool} F{m['feed']:g} S0]"
            )
        elif line == "$I":
            if not self._idle_or_alarm():
                emit("error:8")
                return
            opt = "VZ" if self.config.force_set_origin else "V"
            emit(f"[VER:{self.config.version}.{self.config.build}:]")
            emit(f"[OPT:{opt},{PLANNER_BLOCKS},{RX_BUFFER_SIZE}]")
        elif line == "$N":
            emit("$N0=")
            emit("$N1=")
        elif line == "$C":
            if self._check_mode:
                emit("[MSG:Disabled]")
                emit("ok")
                self._reinit()
                return
            if self.state != "Idle":
                emit("error:8")
                return
            self._check_mode = True
            emit("[MSG:Enabled]")
        elif line == "$X":
            if self.state == "Alarm":
                self.state = "Idle"
                emit(MSG_UNLOCKED)
        elif line == "$H":
            if not self.settings[22]:
                emit("error:5")
                return
            if not self._idle_or_alarm() or self._check_mode:
                emit("error:8")
                return
            self._home(now)
            return  # ok when homing completes
        elif line.startswith("$J="):
            code = self._jog(line[3:], now)
            emit("ok" if code == 0 else f"error:{code}")
            return
        elif re.fullmatch(r"\$\d+=.*", line):
            key_s, _, value_s = line[1:].partition("=")
            emit(self._set_setting(int(key_s), value_s))
            return
        else:
            emit("error:3")
            return
        emit("ok")

    def _set_setting(self, key: int, value_s: str) -> str:
        if not self._idle_or_alarm():
            return "error:8"
        if key not in self.settings:
            return "error:3"
        if not re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)", value_s):
            return "error:2"
        value = float(value_s)
        if value < 0:
            return "error:4"
        if key in _BOOL_SETTINGS and value not in (0, 1):
            return "error:3"
        if key == 20 and value and not self.settings[22]:
            return "error:10"
        self.settings[key] = int(value) if key in _INT_SETTINGS else value
        return "ok"

    # ------------------------------------------------------------------ homing
    def _home(self, now: float) -> None:
        """``$H``: the build's homing cycles in order (limits.c ``limits_go_home``)."""
        self.state = "Home"
        self._pins = ""
        self._homing = collections.deque()
        for cycle in self.config.homing_cycles:
            for phase in ("seek", "pull-off", "locate", "pull-off 2"):
                self._homing.append((cycle, phase))
        self._wait = ("home", 0.0)
        self._run_started = now
        self._homing_step(now)

    def _homing_step(self, t: float) -> None:
        """Check how the phase that just ended went, then start the next one."""
        assert self._homing is not None
        if not self._homing:
            self._homing_done(t)
            return
        cycle, phase = self._homing.popleft()
        axes = [AXES.index(a) for a in cycle if a in AXES]
        phys = self._physical()
        pull = float(self.settings[27])
        seek, feed = float(self.settings[25]) / 60.0, float(self.settings[24]) / 60.0
        target = list(self._mpos)
        direction = {i: -1.0 if int(self.settings[23]) >> i & 1 else 1.0 for i in axes}
        reached: dict[int, bool] = {}
        for i in axes:
            d = direction[i]
            if phase in ("seek", "locate"):
                reach = (
                    HOMING_SEARCH_SCALAR * float(self.settings[130 + i])
                    if phase == "seek"
                    else HOMING_LOCATE_SCALAR * pull
                )
                gap = (self._switch_at[i] - phys[i]) * d
                found = AXES[i] in self.config.switches and 0 <= gap <= reach
                reached[i] = found
                target[i] = self._mpos[i] + d * (gap if found else reach)
            else:
                target[i] = self._mpos[i] - d * pull
        rate = seek if phase != "locate" else feed
        accel = [float(self.settings[120 + i]) for i in range(len(AXES))]
        blk = _Block(target, max(rate, 1e-6), 1.0, "home", rate * 60, axis_accel=accel)
        blk.phase, blk.axes = phase, cycle
        debounce = float(self.settings[26]) / 1000.0

        def check() -> str | None:
            if phase in ("seek", "locate") and not all(reached.values()):
                return "approach"
            if phase.startswith("pull-off") and pull <= self.config.switch_release:
                return "pull-off"
            return None

        self._phase_check = check
        self._blocks.append(blk)
        if debounce > 0:
            pause = _Block(list(target), 1.0, 1.0, "pause", 0.0, pause=debounce)
            pause.phase, pause.axes = "debounce", cycle
            self._blocks.append(pause)
        self._start_next(t)

    def _homing_failed(self, why: str, t: float) -> None:
        # ALARM:9 "could not find limit switch", ALARM:8 "pull off failed to clear"
        code = 9 if why == "approach" else 8
        self._homing = None
        self._raise_alarm(code, at=t, reset_after=True)
        self._after_alarm.append("ok")  # system.c: $H returns STATUS_OK after the alarm

    def _homing_done(self, t: float) -> None:
        """Set the machine position of the homed axes (limits.c ``limits_go_home`` end)."""
        phys = self._physical()
        homed = {AXES.index(a) for cycle in self.config.homing_cycles for a in cycle}
        pull = float(self.settings[27])
        for i in sorted(homed):
            steps = float(self.settings[100 + i]) or 1.0
            if self.config.force_set_origin:
                mpos = 0.0
            elif int(self.settings[23]) >> i & 1:
                mpos = round((-float(self.settings[130 + i]) + pull) * steps) / steps
            else:
                mpos = round(-pull * steps) / steps
            self._mpos[i] = mpos
            self._phys_offset[i] = phys[i] - mpos
        self._homing = None
        self._blocks.clear()
        self._active = None
        self._wait = None
        self._stops_append(t, "home")
        self._update_world()
        if self._status_deferred:  # mc_homing_cycle's protocol_execute_realtime, still Home
            self._status_deferred = False
            self._emit(self._status_report())
        self.state = "Idle"
        self._emit("ok")

    # ------------------------------------------------------------------ limits
    def _travel_ok(self, machine_target: list[float]) -> bool:
        """system.c ``system_check_travel_limits``: every axis in [-$13x, 0]."""
        for i, p in enumerate(machine_target):
            travel = float(self.settings[130 + i])
            lo, hi = -travel, 0.0
            if self.config.force_set_origin and int(self.settings[23]) >> i & 1:
                lo, hi = 0.0, travel
            if not lo - 1e-6 <= p <= hi + 1e-6:
                return False
        return True

    def _jog(self, body: str, now: float) -> int:
        if self.state not in ("Idle", "Jog") or self._check_mode:
            return 8
        words = _WORD.findall(body)
        if "".join(a + b for a, b in words) != body:
            return 1 if re.search(r"\d", body[:1]) else 2
        distance, units, machine = self._modal["distance"], self._modal["units"], False
        target = list(self._work_target_base(distance))
        feed = None
        seen_axis = False
        for letter, value_s in words:
            value = float(value_s)
            if letter == "G":
                if value in (90, 91):
                    distance = int(value)
                elif value in (20, 21):
                    units = int(value)
                elif value == 53:
                    machine = True
                else:
                    return 16
            elif letter == "F":
                feed = value
            elif letter in AXES:
                seen_axis = True
            elif letter != "N":
                return 16
        if feed is None or not seen_axis:
            return 16
        k = 25.4 if units == 20 else 1.0
        pos = self._current()[0]
        wco = self._wco()
        for letter, value_s in words:
            if letter in AXES:
                i = AXES.index(letter)
                v = float(value_s) * k
                if distance == 91:
                    target[i] = pos[i] + v
                else:
                    target[i] = v if machine else v + wco[i]
        target = self._quantise(target)
        if self.settings[20] and not self._travel_ok(target):
            return 15
        if self._plan(target, feed * k, now, kind="jog"):
            self.state = "Jog"
        return 0

    def _work_target_base(self, distance: int) -> list[float]:
        end = self._blocks[-1].target if self._blocks else None
        if end is None and self._active is not None:
            end = self._active.target
        return list(end) if end is not None else self._current()[0]

    def _quantise(self, target: list[float]) -> list[float]:
        out = []
        for i, p in enumerate(target):
            steps = self.settings[100 + i]
            out.append(round(p * steps) / steps if steps > 0 else p)
        return out

    def _plan(self, target: list[float], feed: float | None, now: float, *, kind: str) -> bool:
        """Queue a block; False when it is empty (GRBL's planner drops zero-length blocks)."""
        start = self._work_target_base(90)
        delta = [b - a for a, b in zip(start, target, strict=True)]
        length = math.sqrt(sum(d * d for d in delta))
        if length == 0:
            return False
        vmax = math.inf if feed is None else feed / 60.0
        accel = math.inf
        for i, d in enumerate(delta):
            if d == 0:
                continue
            u = abs(d) / length
            vmax = min(vmax, self.settings[110 + i] / 60.0 / u)
            accel = min(accel, self.settings[120 + i] / u)
        blk = _Block(target, vmax, accel, kind, vmax * 60)
        self._blocks.append(blk)
        if self._active is None and self._hold is None:
            self._start_next(now)
        self._cond.notify_all()
        return True

    # ------------------------------------------------------------------ G-code
    def _gcode(self, line: str, now: float) -> int | None:
        """Execute one G-code block; return an error code, 0 for ok, None if it waits."""
        words = _WORD.findall(line)
        if "".join(a + b for a, b in words) != line:
            bad = re.sub(_WORD, "", line)
            return 1 if bad and bad[0].isdigit() else (2 if bad and bad[0].isalpha() else 1)
        modal = dict(self._modal)
        gs: list[float] = []
        axes: dict[int, float] = {}
        dwell = None
        l_word = None
        tool = None
        seen: set[str] = set()
        for letter, value_s in words:
            value = float(value_s)
            if letter in seen and letter not in {"G", "M"}:
                return 25
            if letter == "G":
                gs.append(value)
            elif letter == "M":
                if value not in (0, 1, 2, 3, 4, 5, 7, 8, 9, 30):
                    return 20
            elif letter in AXES:
                axes[AXES.index(letter)] = value
            elif letter == "F":
                if value <= 0:
                    return 4 if value < 0 else 22
                modal["feed"] = value
            elif letter == "P":
                if value < 0:
                    return 4
                dwell = value
            elif letter == "L":
                l_word = value
            elif letter == "T":
                if value < 0:
                    return 4
                if value != int(value):
                    return 23
                if value > MAX_TOOL_NUMBER:
                    return 38
                tool = int(value)
            elif letter in "NS":
                pass
            else:
                return 20
            seen.add(letter)
        g92 = g921 = g4 = g53 = g10 = False
        motion_seen = False
        for g in gs:
            if g in (0, 1):
                if motion_seen:
                    return 21
                motion_seen = True
                modal["motion"] = int(g)
            elif g == 4:
                g4 = True
            elif g == 10:
                g10 = True
            elif g in (90, 91):
                modal["distance"] = int(g)
            elif g in (20, 21):
                modal["units"] = int(g)
            elif g == 53:
                g53 = True
            elif g == 92:
                g92 = True
            elif abs(g - 92.1) < 1e-9:
                g921 = True
            elif g in (54, 55, 56, 57, 58, 59):
                modal["coord"] = f"G{int(g)}"
            elif g in (17, 94):
                pass
            else:
                return 20
        if g4 and dwell is None:
            return 28
        if (g92 or g10) and not axes:
            return 26
        if g53 and modal["motion"] not in (0, 1):
            return 30
        k = 25.4 if modal["units"] == 20 else 1.0
        if modal["motion"] == 1 and axes and not (g92 or g10) and modal["feed"] <= 0:
            return 22
        if g10:
            if dwell is None or l_word not in (2, 20):
                return 28 if dwell is None else 20
            if dwell != int(dwell) or dwell > 6:
                return 29
        self._modal = modal
        if tool is not None:
            self._tool = tool
        if self._check_mode:
            return 0
        pos = self._work_target_base(90)
        if g921:
            self._g92 = [0.0] * len(AXES)
            self._wco_changed()
        if g10:
            assert dwell is not None
            name = self._modal["coord"] if dwell == 0 else COORD_SYSTEMS[int(dwell) - 1]
            coord = self._coords[name]
            for i, v in axes.items():
                # L2: the offset itself; L20: so that the current point reads v
                coord[i] = v * k if l_word == 2 else pos[i] - self._g92[i] - v * k
            self._wco_changed()
            return 0
        coord = self._coords[self._modal["coord"]]
        if g92:
            for i, v in axes.items():
                self._g92[i] = pos[i] - coord[i] - v * k
            self._wco_changed()
            return 0
        target = list(pos)
        if axes:
            wco = self._wco()
            for i, word in axes.items():
                v = word * k
                if g53:
                    target[i] = v
                elif modal["distance"] == 91:
                    target[i] = pos[i] + v
                else:
                    target[i] = v + wco[i]
            target = self._quantise(target)
            if self.settings[20] and not self._travel_ok(target):
                # limits.c limits_soft_check: the block never runs; ALARM:2, retained position
                self._raise_alarm(2, at=now)
                return None
        feed = None if modal["motion"] == 0 else modal["feed"] * k
        if g4:
            assert dwell is not None
            # GRBL runs the dwell (non-modal group) before the block's motion; the dwell
            # first waits for the planner to empty; the ok comes after both
            self._wait = ("sync", dwell)
            if axes:

                def after(t: float, to: list[float] = target, feed: float | None = feed) -> None:
                    if self._plan(to, feed, t, kind="run"):
                        self.state = "Run"

                self._after_dwell = after
            return None
        if axes:
            if len(self._blocks) >= PLANNER_BLOCKS:
                self._blocks_waiting_line(line)
                return None
            if self._plan(target, feed, now, kind="run") and self._hold is None:
                self.state = "Run"
        return 0

    def _blocks_waiting_line(self, line: str) -> None:
        """Planner full: put the line back and wait (GRBL withholds its ok)."""
        self._rx[0:0] = (line + "\n").encode("ascii")
        self.lines_received.pop()
        self._wait = ("planner", 0.0)
