"""Typed errors of the motion drivers (leaves of :mod:`rig.errors`)."""

from __future__ import annotations

from drivers.motion.codes import POSITION_LOST_ALARMS, alarm_text, error_text
from rig.errors import ConfigError, DeviceBusy, DeviceError, DeviceNotFound, ProtocolError

#: what to do once the position is lost, with and without homing switches
ADVICE_HOME = "home the rig (rig motion home) before moving"
ADVICE_SET_ORIGIN = (
    "put the rig at a known place and declare it (rig motion set-origin, or "
    "--accept-position if it is where the controller says) before moving"
)


class GrblError(ProtocolError):
    """The controller answered ``error:N`` to a line.

    Attributes
    ----------
    code : int
        GRBL's error number.
    text : str
        GRBL's own message and description for the code.
    line : str
        The line that was refused.
    """

    def __init__(self, code: int, line: str, port: str) -> None:
        self.code = int(code)
        self.text = error_text(self.code)
        self.line = line
        self.port = port
        super().__init__(f"GRBL on {port} refused {line!r}: error:{self.code} ({self.text})")


class GrblAlarm(DeviceError):
    """The controller raised ``ALARM:N``; it refuses motion until unlocked or homed.

    Attributes
    ----------
    code : int
        GRBL's alarm number.
    text : str
        GRBL's own message and description.
    position_lost : bool
        True when GRBL says the machine position is likely lost (home before moving).
    """

    def __init__(self, code: int, port: str, *, homing: bool = True) -> None:
        self.code = int(code)
        self.text = alarm_text(self.code)
        self.port = port
        self.position_lost = self.code in POSITION_LOST_ALARMS
        if self.position_lost:
            action = ADVICE_HOME if homing else f"unlock, then {ADVICE_SET_ORIGIN}"
        else:
            action = "unlock (rig motion unlock)" + (" or home (rig motion home)" if homing else "")
        super().__init__(f"GRBL on {port} raised ALARM:{self.code} ({self.text}); {action}")


class MotionLocked(DeviceError):
    """A move was asked while the controller is locked (alarm or lost position).

    Nothing was sent: the user or the plan must unlock or home first.
    """


class HomingRequired(MotionLocked):
    """The position is unknown (reset, power loss, reconnect): home before moving."""


class PositionError(DeviceError):
    """The controller stopped somewhere other than the target."""


class StoppedShort(PositionError):
    """The controller reported Idle short of the target with the rest of the move queued.

    Attributes
    ----------
    position, target : dict
        Axis letter -> where it stopped / where it was going (machine coordinates).
    """

    def __init__(self, message: str, *, position: dict, target: dict) -> None:
        super().__init__(message)
        self.position = dict(position)
        self.target = dict(target)


class FirmwareMismatch(ConfigError):
    """The rig profile asks for something the controller's ``$$`` settings cannot do."""


class SettleTimeout(DeviceBusy):
    """The axes did not come to rest at the target in time (stall or lost sync)."""


class ControllerReset(DeviceError):
    """The controller reset by itself (welcome banner seen unexpectedly)."""

    def __init__(self, port: str, *, during_motion: bool, homing: bool = True) -> None:
        self.port = port
        self.during_motion = during_motion
        where = "during a move" if during_motion else "unexpectedly"
        advice = ADVICE_HOME if homing else ADVICE_SET_ORIGIN
        super().__init__(f"GRBL on {port} reset {where}; the machine position is lost: {advice}")


class NotGrbl(ProtocolError):
    """The port answers, but not like GRBL 1.1."""


class PortNotFound(DeviceNotFound):
    """The serial port or URL cannot be opened."""


__all__ = [
    "ControllerReset",
    "FirmwareMismatch",
    "GrblAlarm",
    "GrblError",
    "HomingRequired",
    "MotionLocked",
    "NotGrbl",
    "PortNotFound",
    "PositionError",
    "SettleTimeout",
    "StoppedShort",
]
