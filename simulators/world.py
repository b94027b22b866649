"""The one shared world: scene, rig pose and clock.

The motion simulator writes the rig pose as its axes move; the camera simulator reads
the pose when it exposes and renders the scene from there. Both hold the same
:class:`World`, which is how a turntable move shows up in the next frame.

Conventions (``docs/design.md``, "World axes and azimuth"): right-handed, +Y up; at
azimuth 0 the camera sits on +Z looking along -Z at the origin; azimuth turns the camera
about +Y, counter-clockwise seen from above. Gantry ``x_mm``/``y_mm`` translate the
camera in its own image plane (x to the camera's right, y up), ``z_mm`` along its
optical axis toward the scene.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

from simulators.clock import Clock

#: logical axis names a rig profile may map controller axes onto
LOGICAL_AXES = ("azimuth", "x", "y", "z")


@dataclasses.dataclass(frozen=True)
class RigPose:
    """Where the rig has put the camera (degrees and millimetres)."""

    azimuth_deg: float = 0.0
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """Plain-dict form for JSON truth files."""
        return dataclasses.asdict(self)


class World:
    """Scene, rig pose and clock, shared by the simulated devices (thread-safe).

    Parameters
    ----------
    scene : object, optional
        Whatever the camera's frame source renders (see ``simulators.scenes``).
    clock : Clock, optional
        Simulated time; defaults to real time.
    seed : int
        Root seed; frame ``k`` uses a generator derived from ``(seed, k)`` so every
        frame is reproducible bit for bit.
    """

    def __init__(self, scene: Any = None, *, clock: Clock | None = None, seed: int = 0) -> None:
        self.scene = scene
        self.clock = clock or Clock(1.0)
        self.seed = int(seed)
        self._pose = RigPose()
        self._lock = threading.Lock()

    @property
    def pose(self) -> RigPose:
        """The rig pose right now."""
        with self._lock:
            return self._pose

    def set_axis(self, name: str, value: float) -> None:
        """Set one logical axis (``azimuth`` in degrees, ``x``/``y``/``z`` in mm)."""
        field = {"azimuth": "azimuth_deg", "x": "x_mm", "y": "y_mm", "z": "z_mm"}.get(name)
        if field is None:
            raise ValueError(f"unknown logical axis {name!r}; expected one of {LOGICAL_AXES}")
        with self._lock:
            self._pose = dataclasses.replace(self._pose, **{field: float(value)})

    def set_pose(self, pose: RigPose) -> None:
        """Replace the whole pose."""
        with self._lock:
            self._pose = pose


_shared: World | None = None
_shared_lock = threading.Lock()


def shared_world(*, clock: Clock | None = None, scene: Any = None) -> World:
    """The process-wide world that in-process simulated devices share.

    ``sim:`` cameras and ``sim://grbl`` controllers opened in one process use this
    world, so a simulated turntable move is seen by the simulated camera. The first
    call creates it (with ``clock`` and ``scene`` when given); later calls return it.
    """
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = World(scene, clock=clock)
        return _shared


def reset_shared_world() -> None:
    """Forget the shared world (tests and ``rig demo`` start from a fresh one)."""
    global _shared
    with _shared_lock:
        _shared = None
