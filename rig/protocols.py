"""The capabilities the session runner needs from devices (small Protocols).

``rig`` depends on these, never on a vendor class: the PTP camera and the GRBL rig are
adapted to them in :mod:`rig.devices`, and a new camera family or controller is a new
adapter, not an ``if`` in the runner.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from rig.plans import Exposure

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class CapturedObject:
    """A file the camera wrote for one shot, still on the camera."""

    handle: Any
    filename: str
    size: int
    object_format: int = 0


@dataclass(frozen=True)
class SavedFile:
    """A file now on our disk: fsynced, renamed, hashed while streaming."""

    path: Path
    sha256: str
    size: int
    camera_name: str


@runtime_checkable
class Camera(Protocol):
    """What the runner needs from a camera."""

    label: str

    def describe(self) -> dict[str, Any]:
        """Device identity for session.json (manufacturer, model, serial, ...)."""
        ...

    def allowed_exposure_times(self) -> list[Fraction]:
        """The exposure times the camera accepts, exact seconds."""
        ...

    def current_exposure_time(self) -> Fraction:
        """The exposure time set now."""
        ...

    def apply(self, exposure: Exposure) -> Exposure:
        """Set the exposure (snapped to allowed values); return what was applied."""
        ...

    def trigger(self) -> list[CapturedObject]:
        """Expose once; return when the camera has written every file of the shot."""
        ...

    def download(self, obj: CapturedObject, dest: Path, progress: Progress | None) -> SavedFile:
        """Stream one object to ``dest`` (temporary name, fsync, rename)."""
        ...

    def thumbnail(self, obj: CapturedObject) -> bytes | None:
        """A small JPEG of the object, if the camera makes one."""
        ...

    def preview(self, obj: CapturedObject) -> bytes | None:
        """The object's bytes if it is a JPEG (for metering), else None."""
        ...

    def delete(self, obj: CapturedObject) -> None:
        """Remove the object from the card."""
        ...

    def close(self) -> None:
        """Release the device."""
        ...


@runtime_checkable
class Rig(Protocol):
    """What the runner needs from the motion side: logical-axis moves."""

    label: str

    def describe(self) -> dict[str, Any]:
        """Controller identity and profile for session.json."""
        ...

    can_home: bool

    def position(self) -> dict[str, float]:
        """Where the controller says the rig is (logical units)."""
        ...

    @property
    def position_known(self) -> bool:
        """False when a reset made the position unknowable (no homing or origin since)."""
        ...

    def accept_position(self) -> dict[str, float]:
        """Trust the reported position (the operator's decision); return it."""
        ...

    def check(self, target: Mapping[str, float]) -> None:
        """Refuse (LimitError) a target the rig cannot reach; sends nothing."""
        ...

    def centre(self) -> dict[str, float]:
        """Middle of each axis's travel (where a grid goes by default)."""
        ...

    def move_to(self, target: Mapping[str, float]) -> dict[str, float]:
        """Move and return once settled; return the position reached (logical units)."""
        ...

    def estimate_seconds(self, start: Mapping[str, float], end: Mapping[str, float]) -> float:
        """Time a move takes, from the profile's speeds and accelerations."""
        ...

    def hold(self) -> None:
        """Feed hold now (Ctrl-C); the position stays known."""
        ...

    def close(self) -> None:
        """Release the port."""
        ...
