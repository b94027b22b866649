"""Motion controllers: the line-protocol seam, the GRBL dialect, axes in user units."""

from drivers.motion.axes import (
    AxisSpec,
    FirmwareWarning,
    Motion,
    MoveReport,
    StepsPerUnitMismatch,
)
from drivers.motion.controller import (
    CONTROLLERS,
    ControllerInfo,
    MotionController,
    SettleReport,
    make_controller,
    register_controller,
)
from drivers.motion.errors import (
    ControllerReset,
    FirmwareMismatch,
    GrblAlarm,
    GrblError,
    HomingRequired,
    MotionLocked,
    NotGrbl,
    PortNotFound,
    PositionError,
    SettleTimeout,
    StoppedShort,
)
from drivers.motion.link import SerialLink, TrafficLog, WallClock

__all__ = [
    "CONTROLLERS",
    "AxisSpec",
    "ControllerInfo",
    "ControllerReset",
    "FirmwareMismatch",
    "FirmwareWarning",
    "GrblAlarm",
    "GrblError",
    "HomingRequired",
    "Motion",
    "MotionController",
    "MotionLocked",
    "MoveReport",
    "NotGrbl",
    "PortNotFound",
    "PositionError",
    "SerialLink",
    "SettleReport",
    "SettleTimeout",
    "StepsPerUnitMismatch",
    "StoppedShort",
    "TrafficLog",
    "WallClock",
    "make_controller",
    "register_controller",
]
