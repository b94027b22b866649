"""What a simulated camera records when it fires: the frame-source seam.

The PTP responder knows nothing of optics. When the initiator triggers a capture it
asks its :class:`FrameSource` for the files of one shot, given the exact exposure the
sensor used and the :class:`~simulators.world.World` (scene and rig pose at that
moment). A test pattern is enough for protocol tests; the physically based sources in
``simulators.scenes``/``simulators.sensor`` render the scene through a sensor model and
carry their ground truth.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Protocol

from simulators.world import World

#: PTP ObjectFormat codes (ISO 15740 / PTP 1.1) of the files a simulated camera writes
OBJECT_FORMAT = {"jpeg": 0x3801, "tiff": 0x380D, "dng": 0x3811}


@dataclasses.dataclass(frozen=True)
class ExposureSettings:
    """The exposure the sensor actually used.

    Attributes
    ----------
    exposure_time_s : float
        Integration time in seconds, the camera's exact value.
    f_number : float
        Aperture f-number.
    iso : int
        ISO speed (gain relative to base ISO 100).
    """

    exposure_time_s: float
    f_number: float
    iso: int


@dataclasses.dataclass
class SimFile:
    """One file a capture writes to the simulated card.

    Attributes
    ----------
    filename : str
        Name on the card, e.g. ``IMG_0007.DNG``.
    data : bytes
        The file's bytes exactly as GetObject will return them.
    object_format : int
        PTP ObjectFormat code (see :data:`OBJECT_FORMAT`).
    truth : dict or None
        Ground truth for the frame (exposure, pose, file names of radiance/depth
        arrays); the sources in ``simulators.sensor`` document the layout.
    thumbnail : bytes or None
        Small JPEG served by GetThumb, if the source makes one.
    """

    filename: str
    data: bytes
    object_format: int
    truth: dict[str, Any] | None = None
    thumbnail: bytes | None = None


class FrameSource(Protocol):
    """Makes the files of one shot."""

    def capture(
        self,
        settings: ExposureSettings,
        world: World,
        *,
        frame_index: int,
        formats: Sequence[str],
    ) -> list[SimFile]:
        """Render one shot.

        Parameters
        ----------
        settings : ExposureSettings
            The exposure the sensor used.
        world : World
            Scene, pose (read it once, at the start of the exposure) and clock.
        frame_index : int
            0-based shot counter; seeds the noise so a seed reproduces every frame.
        formats : sequence of str
            Which files to write, from ``"dng"``, ``"jpeg"``, ``"tiff"``
            (``("dng", "jpeg")`` for a RAW+JPEG pair).
        """
        ...
