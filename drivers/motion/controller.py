"""The line-protocol seam: what every motion-controller dialect provides.

A dialect (GRBL today; Marlin's ``N.. *checksum`` lines with ``M400``, or Zaber's ASCII
``/1 move abs``) is one module implementing :class:`MotionController` over a
:class:`~drivers.motion.link.SerialLink`, registered in :data:`CONTROLLERS`. The rig
layer (:class:`drivers.motion.axes.Motion`) speaks only this interface, in controller
axis letters and controller units (which the rig profile makes equal to user units:
degrees for a rotary axis configured in steps per degree, millimetres otherwise).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

from drivers.motion.grbl_lines import Status


@dataclasses.dataclass(frozen=True)
class ControllerInfo:
    """What the controller said about itself at connect time."""

    port: str
    firmware: str
    version: str
    options: str = ""
    settings: Mapping[int, float] = dataclasses.field(default_factory=dict)
    reset_on_open: bool = True
    messages: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class SettleReport:
    """How one move ended (times on the driver's timebase, seconds).

    Attributes
    ----------
    target : dict
        Axis letter -> commanded machine position.
    position : dict
        Axis letter -> machine position in the status report that settled it.
    sent_at : float
        When the move line was sent.
    synced_at : float
        When the planner sync (``G4`` dwell) was acknowledged.
    idle_at : float
        When the first report of Idle at the target arrived.
    settled_at : float
        ``idle_at`` plus the settle time: when "settled" was reported.
    polls : int
        Status queries sent for this move.
    """

    target: dict[str, float]
    position: dict[str, float]
    sent_at: float
    synced_at: float
    idle_at: float
    settled_at: float
    polls: int


@runtime_checkable
class MotionController(Protocol):
    """A motion controller dialect (controller axes and units)."""

    port: str
    position_lost: bool
    locked_reason: str | None
    #: axis letter -> machine coordinate of logical 0 (the work offset), once known
    work_offset: dict[str, float]

    def connect(self) -> ControllerInfo:
        """Open the link, wait for/provoke the banner, read settings."""
        ...

    def close(self) -> None:
        """Close the link."""
        ...

    def reconnect(self, timeout: float) -> ControllerInfo:
        """Reopen after a lost link; sets ``position_lost`` if the controller reset."""
        ...

    def status(self) -> Status:
        """Query one status report."""
        ...

    def set_position(self, work: Mapping[str, float]) -> dict[str, float]:
        """Declare the current work (logical) position of the given axes.

        The frame is stored on the controller, marked so that a later reset shows;
        returns the work offset per axis.
        """
        ...

    def move(
        self,
        target: Mapping[str, float],
        *,
        feed: float | None,
        settle_time: float,
        tolerance: Mapping[str, float],
    ) -> SettleReport:
        """Absolute move in machine coordinates; returns once truly settled."""
        ...

    def jog(
        self,
        delta: Mapping[str, float],
        *,
        feed: float,
        settle_time: float,
        tolerance: Mapping[str, float],
    ) -> SettleReport:
        """Relative jog; returns once at rest (positions in machine coordinates)."""
        ...

    def home(self) -> Status:
        """Run the homing cycle."""
        ...

    def unlock(self) -> None:
        """Clear an alarm lock (the user's explicit decision)."""
        ...

    def hold(self) -> None:
        """Feed hold (decelerate and pause)."""
        ...

    def resume(self) -> None:
        """Resume after a hold."""
        ...

    def reset(self) -> None:
        """Soft reset (stops at once)."""
        ...


#: dialect name -> factory ``(link, **options) -> MotionController``
CONTROLLERS: dict[str, Callable[..., Any]] = {}


def register_controller(name: str, factory: Callable[..., Any]) -> None:
    """Make a dialect available to :func:`make_controller` under ``name``."""
    CONTROLLERS[name] = factory


def make_controller(name: str, link: Any, **options: Any) -> MotionController:
    """Build the dialect ``name`` on ``link``."""
    if name == "grbl" and name not in CONTROLLERS:
        import drivers.motion.grbl  # noqa: F401 - registers itself
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        from rig.errors import ConfigError

        raise ConfigError(
            f"unknown motion controller {name!r}; known: {', '.join(sorted(CONTROLLERS))}"
        ) from None
    return factory(link, **options)
