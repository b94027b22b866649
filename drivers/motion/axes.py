"""The rig's motion API in user units: logical axes over one controller dialect.

:class:`Motion` maps logical axes (``azimuth`` in degrees, ``x``/``y``/``z`` in mm) onto
controller axes and machine coordinates:

* the frame: logical position = machine position - origin, per axis. The origin lives
  on the controller as its work offset (GRBL: ``G92``, so GRBL's WPos *is* the logical
  position), marked as ours; it is set by homing (to the profile's ``origin``, the
  machine coordinate of logical 0 on a homed machine), by :meth:`Motion.set_origin`
  ("the rig is at logical P now") or by :meth:`Motion.accept_position` ("the rig is
  where the controller says"). A reset clears it, so a position is never claimed that
  a reset (power loss, the reset-on-open of an Arduino) has made unknowable: moves are
  then refused until one of the three happens;
* the profile against the firmware: on connect the profile is compared with ``$$``;
  what cannot work (a range outside GRBL's travel ``[-$13x, 0]``, a homing side
  ``$23`` contradicts, homing off ``$22=0`` on a rig that homes) is refused before any
  move, naming both numbers and the setting; what only costs time or accuracy (steps
  ``$10x``, rates ``$11x``, accelerations ``$12x``, pull-off ``$27``) warns;
* a target outside the profile's soft limits (or, with ``$20=1``, outside GRBL's travel)
  is refused *before any byte is sent* (LimitError); so is motion while the controller
  is locked or its position unknown (MotionLocked / HomingRequired);
* each move is reported only once it has truly settled (see
  :meth:`drivers.motion.grbl.GrblController.move`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

from drivers.motion.controller import ControllerInfo, MotionController, SettleReport
from drivers.motion.errors import (
    FirmwareMismatch,
    GrblError,
    HomingRequired,
    MotionLocked,
    PositionError,
    StoppedShort,
)
from drivers.motion.grbl import line_time
from rig.errors import ConfigError, LimitError

log = logging.getLogger(__name__)

_SETTING_INDEX = {"X": 0, "Y": 1, "Z": 2, "A": 3, "B": 4, "C": 5}


class StepsPerUnitMismatch(UserWarning):
    """The controller's ``$100..`` disagrees with the rig profile's steps per unit."""


class FirmwareWarning(UserWarning):
    """A ``$$`` setting differs from the profile in a way that costs time, not safety."""


@dataclasses.dataclass(frozen=True)
class AxisSpec:
    """One logical axis of the rig.

    Attributes
    ----------
    name : str
        Logical name (``azimuth``, ``x``, ``y``, ``z``).
    letter : str
        Controller axis (``X``, ``Y``, ``Z``...).
    unit : str
        ``deg`` or ``mm``; the controller is configured in these units.
    minimum, maximum : float
        Soft limits (user units, logical coordinates).
    tolerance : float
        How close to the target counts as arrived (user units).
    steps_per_unit : float or None
        Expected ``$10x``; a mismatch warns at connect.
    speed : float or None
        Feed for moves (units/min); None = rapid (``G0``, the axis max rate).
    jog_speed : float
        Feed for jogs (units/min).
    origin : float
        Machine coordinate of logical 0 once homed (GRBL's machine range is
        ``[-$13x, 0]``, so a range ``[0, 300]`` needs ``origin = -300``).
    home : {"min", "max"} or None
        Which end of the logical range the homing switch is at (``$23``: "min" homes
        toward -, bit set; "max" toward +, bit clear).
    max_rate, acceleration : float or None
        Expected ``$11x`` (units/min) and ``$12x`` (units/s^2); estimates use them.
    """

    name: str
    letter: str
    unit: str
    minimum: float
    maximum: float
    tolerance: float = 0.01
    steps_per_unit: float | None = None
    speed: float | None = None
    jog_speed: float = 300.0
    origin: float = 0.0
    home: str | None = None
    max_rate: float | None = None
    acceleration: float | None = None


@dataclasses.dataclass(frozen=True)
class MoveReport:
    """A settled move in user units, with the controller's timing record."""

    target: dict[str, float]
    position: dict[str, float]
    settle: SettleReport


class Motion:
    """Logical axes in user units over a :class:`MotionController`.

    Parameters
    ----------
    controller : MotionController
    axes : sequence of AxisSpec
    settle_time : float
        Seconds to wait after the controller reports Idle at the target.
    require_homing : bool
        The profile asks for homing before the first move when the position is unknown.
    homing_available : bool
        The rig has homing switches (``$H`` works).
    pull_off : float, optional
        Expected ``$27`` (units); a mismatch warns.
    retries : int
        Times an absolute move is sent again after ``error:N`` or a wrong end position
        (what a garbled line causes); 0 to fail at once.
    """

    def __init__(
        self,
        controller: MotionController,
        axes: Sequence[AxisSpec],
        *,
        settle_time: float = 0.0,
        require_homing: bool = False,
        homing_available: bool = True,
        pull_off: float | None = None,
        retries: int = 1,
    ) -> None:
        if not axes:
            raise ConfigError("a rig needs at least one motion axis")
        self.controller = controller
        self.axes = {a.name: a for a in axes}
        letters = [a.letter for a in axes]
        if len(set(letters)) != len(letters):
            raise ConfigError(f"two logical axes map to the same controller axis: {letters}")
        self.settle_time = float(settle_time)
        self.require_homing = require_homing
        self.homing_available = homing_available
        self.pull_off = pull_off
        self.retries = int(retries)
        self.simulator: Any = None  # set by rig.motion_url for sim:// URLs
        # the caller knows the rig stands at logical 0 on the first connect (a simulated
        # controller it has just built): that connect declares it, like set_origin()
        self.starts_at_zero = False
        self.info: ControllerInfo | None = None
        self.problems: list[str] = []
        self._known: dict[str, float] = {}

    @property
    def port(self) -> str:
        """The controller's port or URL."""
        return self.controller.port

    # ------------------------------------------------------------------ connection
    def connect(self) -> ControllerInfo:
        """Connect and compare the profile with the controller's ``$$`` settings.

        What cannot work is kept in :attr:`problems` and refuses every move; what only
        costs time or accuracy warns (StepsPerUnitMismatch, FirmwareWarning).
        """
        info = self.controller.connect()
        self.info = info
        self.problems = self._compare(info)
        self._known = {}
        if self.starts_at_zero:
            self.starts_at_zero = False
            if not self.position_known and not self.homing_available:
                self.set_origin({})
        return info

    def _setting(self, info: ControllerInfo, base: int, spec: AxisSpec) -> float | None:
        i = _SETTING_INDEX.get(spec.letter)
        return info.settings.get(base + i) if i is not None else None

    def _warn(self, category: type[Warning], text: str) -> None:
        warnings.warn(category(text), stacklevel=4)

    def _compare(self, info: ControllerInfo) -> list[str]:
        s = info.settings
        port = info.port
        problems: list[str] = []
        for spec in self.axes.values():
            i = _SETTING_INDEX.get(spec.letter)
            if i is None:
                continue
            u = spec.unit
            steps = s.get(100 + i)
            if (
                steps is not None
                and spec.steps_per_unit is not None
                and not math.isclose(steps, spec.steps_per_unit, rel_tol=1e-4)
            ):
                self._warn(
                    StepsPerUnitMismatch,
                    f"{port}: ${100 + i}={steps:g} steps/{u} for axis {spec.letter}, but "
                    f"the rig profile expects {spec.steps_per_unit:g} for {spec.name}; "
                    "moves will land in the wrong place until one of them is fixed",
                )
            rate = s.get(110 + i)
            if rate is not None and spec.max_rate is not None:
                if not math.isclose(rate, spec.max_rate, rel_tol=0.01):
                    self._warn(
                        FirmwareWarning,
                        f"{port}: ${110 + i}={rate:g} {u}/min for {spec.name}, the profile "
                        f"says max_rate = {spec.max_rate:g}; GRBL's value limits the moves, "
                        "the profile's the time estimates",
                    )
                if spec.speed is not None and spec.speed > rate * 1.0001:
                    self._warn(
                        FirmwareWarning,
                        f"{port}: {spec.name} speed = {spec.speed:g} {u}/min is above "
                        f"${110 + i}={rate:g}; GRBL moves it at {rate:g}",
                    )
            acc = s.get(120 + i)
            if (
                acc is not None
                and spec.acceleration is not None
                and not math.isclose(acc, spec.acceleration, rel_tol=0.01)
            ):
                self._warn(
                    FirmwareWarning,
                    f"{port}: ${120 + i}={acc:g} {u}/s^2 for {spec.name}, the profile says "
                    f"acceleration = {spec.acceleration:g}",
                )
            if self.homing_available:
                problems += self._compare_homed_axis(info, spec, i)
        if self.homing_available and s.get(22) == 0:
            problems.append(
                f"the profile says the rig homes ([homing] enabled = true) but GRBL on {port} "
                "has homing off ($22=0); set $22=1, or enabled = false if it has no switches"
            )
        if self.homing_available and s.get(22):
            off = [f"${k}=0 ({what})" for k, what in ((20, "soft limits"), (21, "hard limits"))
                   if s.get(k) == 0]  # fmt: skip
            if off:
                self._warn(
                    FirmwareWarning,
                    f"{port}: the rig has switches but GRBL runs with {' and '.join(off)}; "
                    "only the profile's limits keep moves inside the travel",
                )
        if not self.homing_available and s.get(22):
            self._warn(
                FirmwareWarning,
                f"{port}: GRBL has homing on ($22=1) but the profile says the rig has no "
                "switches; GRBL starts locked after every power-up",
            )
        pull = s.get(27)
        if (
            self.homing_available
            and self.pull_off is not None
            and pull is not None
            and not math.isclose(pull, self.pull_off, rel_tol=0.01, abs_tol=1e-6)
        ):
            self._warn(
                FirmwareWarning,
                f"{port}: $27={pull:g} (homing pull-off), the profile says pull_off = "
                f"{self.pull_off:g}; homed positions move by the difference",
            )
        return problems

    def _machine_range(self, info: ControllerInfo, spec: AxisSpec, i: int) -> tuple[float, float]:
        """GRBL's allowed machine range for an axis (system.c system_check_travel_limits)."""
        travel = float(info.settings.get(130 + i, math.inf))
        inverted = bool(int(info.settings.get(23, 0)) >> i & 1)
        force_origin = "Z" in info.options.split(",")[0]  # [OPT:...Z...]
        if force_origin and inverted:
            return 0.0, travel
        return -travel, 0.0

    def _compare_homed_axis(self, info: ControllerInfo, spec: AxisSpec, i: int) -> list[str]:
        s = info.settings
        out: list[str] = []
        bit = int(s.get(23, 0)) >> i & 1
        if spec.home is not None and 23 in s and (spec.home == "min") != bool(bit):
            fix = (
                f"set bit {i} of $23 (add {1 << i})"
                if spec.home == "min"
                else (f"clear bit {i} of $23 (subtract {1 << i})")
            )
            out.append(
                f"the profile puts the {spec.name} switch at its {spec.home} end ([axes."
                f"{spec.name}] home = {spec.home!r}) but $23={int(s[23])} homes {spec.letter} "
                f"toward {'-' if bit else '+'}; {fix}, or change home"
            )
        if 130 + i in s:
            lo, hi = self._machine_range(info, spec, i)
            m_lo, m_hi = spec.minimum + spec.origin, spec.maximum + spec.origin
            if m_lo < lo - 1e-9 or m_hi > hi + 1e-9:
                u = spec.unit
                need = max(-m_lo, m_hi - m_lo) if lo < 0 else m_hi
                out.append(
                    f"{spec.name}: the profile's range [{spec.minimum:g}, {spec.maximum:g}] {u} "
                    f"with origin {spec.origin:g} {u} is machine [{m_lo:g}, {m_hi:g}] {u}, but "
                    f"GRBL's travel is [{lo:g}, {hi:g}] {u} (${130 + i}={s[130 + i]:g}); set "
                    f"${130 + i}={need:g} or more, or change [axes.{spec.name}] min, max or "
                    "origin (GRBL's machine coordinates run from -$13x to 0)"
                )
        return out

    def reconnect(self, timeout: float = 10.0) -> ControllerInfo:
        """Reopen after a lost link; if the controller reset, the position is unknown."""
        info = self.controller.reconnect(timeout)
        self.info = info
        self._known = {}
        return info

    def close(self) -> None:
        """Close the link."""
        self.controller.close()

    # ------------------------------------------------------------------ the frame
    @property
    def position_known(self) -> bool:
        """Whether the controller's position can be trusted (no reset since it was set)."""
        return not self.controller.position_lost

    @property
    def unknown_reason(self) -> str:
        """Why the position is unknown ("" when known)."""
        if self.position_known:
            return ""
        return getattr(self.controller, "lost_reason", "") or "the controller reset"

    @property
    def origin(self) -> dict[str, float]:
        """Machine coordinate of logical 0 per logical axis (the controller's work offset)."""
        wco = getattr(self.controller, "work_offset", {}) or {}
        return {n: float(wco.get(s.letter, 0.0)) for n, s in self.axes.items()}

    def _unlock_for_frame(self) -> None:
        c = self.controller
        if c.locked_reason or getattr(c, "needs_reset", False):
            c.unlock()

    def set_origin(self, at: Mapping[str, float] | None = None) -> dict[str, float]:
        """Declare where the rig is now: logical ``at`` (0 for every axis not given).

        The operator's statement, for rigs without homing switches (or to override a
        homed frame); unlocks a controller in its start-up lock first. Returns the
        logical position afterwards.
        """
        at = dict(at or {})
        unknown = set(at) - set(self.axes)
        if unknown:
            raise ConfigError(
                f"this rig has no axis {sorted(unknown)[0]!r}; its axes are {', '.join(self.axes)}"
            )
        values = {s.letter: float(at.get(n, 0.0)) for n, s in self.axes.items()}
        for n, v in at.items():
            if not math.isfinite(float(v)):
                raise LimitError(f"{n}={v} is not a finite number")
        self._unlock_for_frame()
        self.controller.set_position(values)
        self._known = {}
        return self.position()

    def accept_position(self) -> dict[str, float]:
        """Trust the position the controller reports now (the operator checked it)."""
        self._unlock_for_frame()
        self.controller.set_position({})
        self._known = {}
        return self.position()

    # ------------------------------------------------------------------ checks
    def check(self, targets: Mapping[str, float]) -> dict[str, float]:
        """Validate logical targets; return them per controller axis. Sends nothing."""
        if not targets:
            raise ConfigError("no axis given: use e.g. azimuth=90 or x=10,y=20")
        out: dict[str, float] = {}
        for name, value in targets.items():
            spec = self.axes.get(name)
            if spec is None:
                raise ConfigError(
                    f"this rig has no axis {name!r}; its axes are {', '.join(self.axes)}"
                )
            v = float(value)
            if not math.isfinite(v):
                raise LimitError(f"{name}={value} is not a finite number")
            if not spec.minimum <= v <= spec.maximum:
                raise LimitError(
                    f"{name}={v:g} {spec.unit} is outside the rig profile's soft limits "
                    f"[{spec.minimum:g}, {spec.maximum:g}] {spec.unit}; nothing was sent to "
                    f"{self.port}"
                )
            out[spec.letter] = v
        if self.problems:
            raise FirmwareMismatch(
                f"the rig profile does not fit GRBL on {self.port}; nothing was sent: "
                + "; ".join(self.problems)
            )
        return out

    def _check_ready(self) -> None:
        c = self.controller
        if c.locked_reason or getattr(c, "needs_reset", False):
            advice = "`rig motion home`" if self.homing_available else "`rig motion set-origin`"
            raise MotionLocked(
                f"{self.port} is locked ({c.locked_reason or 'GRBL asks for a reset'}); "
                f"nothing was sent. Run `rig motion unlock` or {advice} first"
            )
        if c.position_lost:
            why = self.unknown_reason
            if self.homing_available:
                raise HomingRequired(
                    f"the rig position on {self.port} is unknown ({why}); nothing was sent. "
                    "Run `rig motion home` first"
                )
            raise HomingRequired(
                f"the rig position on {self.port} is unknown ({why}) and this rig cannot "
                "home; nothing was sent. Put the rig at a known place and run `rig motion "
                "set-origin` (at its zero) or `rig motion set-origin --at AXIS=VALUE`, or "
                "pass --accept-position if it is where the controller reports"
            )

    def _to_machine(self, letters: Mapping[str, float]) -> dict[str, float]:
        """Logical targets (per letter) to machine coordinates; refuse GRBL's soft limits."""
        wco = getattr(self.controller, "work_offset", {}) or {}
        out = {ax: v + float(wco.get(ax, 0.0)) for ax, v in letters.items()}
        info = self.info
        if info is not None and info.settings.get(20):
            by_letter = {s.letter: s for s in self.axes.values()}
            for ax, m in out.items():
                spec = by_letter[ax]
                i = _SETTING_INDEX[ax]
                lo, hi = self._machine_range(info, spec, i)
                if not lo - 1e-9 <= m <= hi + 1e-9:
                    raise LimitError(
                        f"{spec.name}={letters[ax]:g} {spec.unit} is machine {m:g}, outside "
                        f"GRBL's travel [{lo:g}, {hi:g}] (${130 + i}, soft limits $20=1); "
                        f"nothing was sent to {self.port}"
                    )
        return out

    # ------------------------------------------------------------------ motion
    def move_to(self, targets: Mapping[str, float], *, feed: float | None = None) -> MoveReport:
        """Absolute move of the given logical axes; returns once settled."""
        letters = self.check(targets)
        self._check_ready()
        machine = self._to_machine(letters)
        if feed is None:
            speeds = [self.axes[n].speed for n in targets]
            feed = min((s for s in speeds if s), default=None)
        tol = {self.axes[n].letter: self.axes[n].tolerance for n in targets}
        for attempt in range(self.retries + 1):
            try:
                report = self.controller.move(
                    machine, feed=feed, settle_time=self.settle_time, tolerance=tol
                )
                break
            except StoppedShort:
                raise
            except (GrblError, PositionError) as exc:
                # a line garbled on the way in is refused (error:N) or lands elsewhere;
                # an absolute move is safe to send again once
                if attempt >= self.retries or self.controller.locked_reason:
                    raise
                log.warning("%s: %s; sending the move again", self.port, exc)
        return self._report(targets, report)

    def move_by(self, deltas: Mapping[str, float], *, feed: float | None = None) -> MoveReport:
        """Relative move, sent as an absolute target so the limits check is exact."""
        here = self.position()
        return self.move_to({n: here[n] + float(d) for n, d in deltas.items()}, feed=feed)

    def jog(self, deltas: Mapping[str, float], *, feed: float | None = None) -> MoveReport:
        """Jog (``$J=``) by ``deltas``; refused before sending if it would leave the limits."""
        self._check_ready()
        here = self.position()
        targets = {n: here[n] + float(d) for n, d in deltas.items()} if deltas else {}
        self._to_machine(self.check(targets))
        letters = {self.axes[n].letter: float(d) for n, d in deltas.items()}
        if feed is None:
            feed = min(self.axes[n].jog_speed for n in deltas)
        tol = {self.axes[n].letter: self.axes[n].tolerance for n in deltas}
        report = self.controller.jog(
            letters, feed=feed, settle_time=self.settle_time, tolerance=tol
        )
        return self._report(targets, report)

    def _logical(self, machine: Mapping[str, float]) -> dict[str, float]:
        wco = getattr(self.controller, "work_offset", {}) or {}
        return {
            spec.name: machine[spec.letter] - float(wco.get(spec.letter, 0.0))
            for spec in self.axes.values()
            if spec.letter in machine
        }

    def _report(self, targets: Mapping[str, float], report: SettleReport) -> MoveReport:
        position = self._logical(report.position)
        self._known = dict(position)
        return MoveReport(dict(targets), position, report)

    def position(self) -> dict[str, float]:
        """Logical positions: the last settled ones, else one status query.

        While the position is unknown this is what the controller reports (its work
        position), which is exactly what :meth:`accept_position` would trust.
        """
        if self._known and set(self._known) >= set(self.axes):
            return dict(self._known)
        st = self.controller.status()
        return {s.name: st.wpos.get(s.letter, math.nan) for s in self.axes.values()}

    def status(self) -> Any:
        """One fresh status report from the controller."""
        self._known = {}
        return self.controller.status()

    def home(self) -> dict[str, float]:
        """Run the homing cycle, set the frame to the profile's origin; return the position."""
        if not self.homing_available:
            raise ConfigError(
                f"the rig profile says this rig has no homing switches; {self.port} cannot "
                "home. Set [homing] enabled = true if it has them"
            )
        st = self.controller.home()
        self._known = {}
        work = {
            a.letter: st.mpos[a.letter] - a.origin
            for a in self.axes.values()
            if a.letter in st.mpos
        }
        self.controller.set_position(work)
        here = self.position()
        off = [
            f"{n}={v:g} {self.axes[n].unit}"
            for n, v in here.items()
            if not self.axes[n].minimum - 1e-6 <= v <= self.axes[n].maximum + 1e-6
        ]
        if off:
            problem = (
                f"homing left the rig at {', '.join(off)}, outside the profile's range; the "
                "profile's origin (machine coordinate of logical 0) or home side does not "
                "match $23/$27/$13x"
            )
            self.problems.append(problem)
            raise FirmwareMismatch(f"{self.port}: {problem}")
        return here

    def unlock(self, *, accept_position: bool = False) -> None:
        """Clear the alarm lock; with ``accept_position`` also trust the current position."""
        self.controller.unlock()
        if accept_position:
            self.accept_position()
        self._known = {}

    def estimate_seconds(self, start: Mapping[str, float], end: Mapping[str, float]) -> float:
        """Time a move takes with the profile's speed and acceleration, plus the settle time.

        The feed is the profile's ``speed`` (the slowest of the axes moving, as
        :meth:`move_to` sends it) or, without one, rapids at each axis's ``max_rate``;
        GRBL's planner then limits the line by each axis's share (see
        :func:`drivers.motion.grbl.line_time`).
        """
        deltas: dict[str, float] = {}
        for name, target in end.items():
            spec = self.axes.get(name)
            if spec is not None:
                deltas[spec.letter] = float(target) - float(start.get(name, 0.0))
        moving = [s for s in self.axes.values() if deltas.get(s.letter)]
        if not moving:
            return 0.0
        speeds = [s.speed for s in moving if s.speed]
        feed = min(speeds) if speeds else None
        rates = {s.letter: s.max_rate or math.nan for s in self.axes.values()}
        accels = {s.letter: s.acceleration or math.nan for s in self.axes.values()}
        return line_time(deltas, feed, rates, accels) + self.settle_time
