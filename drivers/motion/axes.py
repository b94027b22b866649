"""The rig's motion API in user units: logical axes over one controller dialect.

:class:`Motion` maps logical axes (``azimuth`` in degrees, ``x``/``y``/``z`` in mm) onto
controller axes, refuses a target outside the profile's soft limits *before any byte is
sent* (LimitError), refuses motion while the controller is locked or its position is
lost (MotionLocked / HomingRequired, again before any byte), and reports each move only
once it has truly settled (see :meth:`drivers.motion.grbl.GrblController.move`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

from drivers.motion.controller import ControllerInfo, MotionController, SettleReport
from drivers.motion.errors import GrblError, HomingRequired, MotionLocked, PositionError
from rig.errors import ConfigError, LimitError

log = logging.getLogger(__name__)

_SETTING_INDEX = {"X": 0, "Y": 1, "Z": 2, "A": 3, "B": 4, "C": 5}


class StepsPerUnitMismatch(UserWarning):
    """The controller's ``$100..`` disagrees with the rig profile's steps per unit."""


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
        Soft limits (user units, work coordinates).
    tolerance : float
        How close to the target counts as arrived (user units).
    steps_per_unit : float or None
        Expected ``$10x``; a mismatch warns at connect.
    speed : float or None
        Feed for moves (units/min); None = rapid (``G0``, the axis max rate).
    jog_speed : float
        Feed for jogs (units/min).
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
        Refuse moves until :meth:`home` has run on this connection.
    homing_available : bool
        The rig has homing switches (``$H`` works).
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
        self.retries = int(retries)
        self.simulator: Any = None  # set by rig.motion_url for sim:// URLs
        self.info: ControllerInfo | None = None
        self._known: dict[str, float] = {}

    @property
    def port(self) -> str:
        """The controller's port or URL."""
        return self.controller.port

    # ------------------------------------------------------------------ connection
    def connect(self) -> ControllerInfo:
        """Connect; warn when ``$10x`` disagrees with the profile's steps per unit."""
        info = self.controller.connect()
        self.info = info
        self._check_settings(info)
        if not self.require_homing:
            # the operator set the rig at its zero before opening it: accept that position
            self.controller.accept_position()
        self._known = {}
        return info

    def _check_settings(self, info: ControllerInfo) -> None:
        for spec in self.axes.values():
            if spec.steps_per_unit is None:
                continue
            i = _SETTING_INDEX.get(spec.letter)
            actual = info.settings.get(100 + i) if i is not None else None
            if actual is None:
                continue
            if not math.isclose(actual, spec.steps_per_unit, rel_tol=1e-4):
                warnings.warn(
                    StepsPerUnitMismatch(
                        f"{info.port}: ${100 + i}={actual:g} steps/{spec.unit} for axis "
                        f"{spec.letter}, but the rig profile expects {spec.steps_per_unit:g} "
                        f"for {spec.name}; moves will land in the wrong place until one of "
                        "them is fixed"
                    ),
                    stacklevel=3,
                )

    def reconnect(self, timeout: float = 10.0) -> ControllerInfo:
        """Reopen after a lost link; if the controller reset, homing is required."""
        info = self.controller.reconnect(timeout)
        self.info = info
        self._known = {}
        return info

    def close(self) -> None:
        """Close the link."""
        self.controller.close()

    # ------------------------------------------------------------------ checks
    def check(self, targets: Mapping[str, float]) -> dict[str, float]:
        """Validate logical targets; return controller-axis targets. Sends nothing."""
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
        return out

    def _check_ready(self) -> None:
        c = self.controller
        if c.locked_reason or getattr(c, "needs_reset", False):
            raise MotionLocked(
                f"{self.port} is locked ({c.locked_reason or 'GRBL asks for a reset'}); "
                "nothing was sent. Run `rig motion unlock` or `rig motion home` first"
            )
        if c.position_lost:
            why = getattr(c, "lost_reason", "") or "the controller reset"
            if self.homing_available:
                raise HomingRequired(
                    f"the rig position on {self.port} is lost ({why}); nothing was sent. "
                    "Run `rig motion home` first"
                )
            raise HomingRequired(
                f"the rig position on {self.port} is lost ({why}) and this rig cannot home; "
                "nothing was sent. Put it back at its zero by hand, then run "
                "`rig motion unlock --accept-position`"
            )

    # ------------------------------------------------------------------ motion
    def move_to(self, targets: Mapping[str, float], *, feed: float | None = None) -> MoveReport:
        """Absolute move of the given logical axes; returns once settled."""
        letters = self.check(targets)
        self._check_ready()
        if feed is None:
            speeds = [self.axes[n].speed for n in targets]
            feed = min((s for s in speeds if s), default=None)
        tol = {self.axes[n].letter: self.axes[n].tolerance for n in targets}
        for attempt in range(self.retries + 1):
            try:
                report = self.controller.move(
                    letters, feed=feed, settle_time=self.settle_time, tolerance=tol
                )
                break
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
        here = self.position()
        targets = {n: here[n] + float(d) for n, d in deltas.items()} if deltas else {}
        self.check(targets)
        self._check_ready()
        letters = {self.axes[n].letter: float(d) for n, d in deltas.items()}
        if feed is None:
            feed = min(self.axes[n].jog_speed for n in deltas)
        tol = {self.axes[n].letter: self.axes[n].tolerance for n in deltas}
        report = self.controller.jog(
            letters, feed=feed, settle_time=self.settle_time, tolerance=tol
        )
        return self._report(targets, report)

    def _report(self, targets: Mapping[str, float], report: SettleReport) -> MoveReport:
        position = {
            spec.name: report.position[spec.letter]
            for spec in self.axes.values()
            if spec.letter in report.position
        }
        self._known = dict(position)
        return MoveReport(dict(targets), position, report)

    def position(self) -> dict[str, float]:
        """Logical positions: the last settled ones, else one status query."""
        if self._known and set(self._known) >= set(self.axes):
            return dict(self._known)
        st = self.controller.status()
        return {s.name: st.wpos.get(s.letter, math.nan) for s in self.axes.values()}

    def status(self) -> Any:
        """One fresh status report from the controller."""
        self._known = {}
        return self.controller.status()

    def home(self) -> dict[str, float]:
        """Run the homing cycle; return the logical positions afterwards."""
        if not self.homing_available:
            raise ConfigError(
                f"the rig profile says this rig has no homing switches; {self.port} cannot "
                "home. Set [homing] enabled = true if it has them"
            )
        st = self.controller.home()
        self._known = {}
        return {s.name: st.wpos.get(s.letter, math.nan) for s in self.axes.values()}

    def unlock(self, *, accept_position: bool = False) -> None:
        """Clear the alarm lock; with ``accept_position`` also trust the current position."""
        self.controller.unlock()
        if accept_position:
            self.controller.accept_position()
        self._known = {}
