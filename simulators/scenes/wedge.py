"""Calibration wedge: a chart of neutral patches of known radiance spanning many stops.

A flat chart stands at the origin, fronto-parallel to the camera at gantry zero and
sized to fill its view (like a back-lit step wedge on a light box). Patch ``k`` of
``stops + 1`` has radiance ``L_max 2^-k`` (``k = 0 .. stops``), so the chart spans
exactly ``stops`` stops; patches sit in a grid, row-major from the top left, each
covering ``fill`` of its cell on a surround of mid radiance ``L_max 2^-(stops/2)``.
"""

from __future__ import annotations

import math

import numpy as np

from simulators.optics import PinholeCamera
from simulators.scenes.base import Scene, SceneError, Shading, plane_hit
from simulators.world import RigPose


class Wedge(Scene):
    """Neutral patches of radiance ``max_radiance * 2**-k`` (see module docstring).

    Parameters
    ----------
    stops : int
        Range of the wedge in stops (``stops + 1`` patches); at least 1.
    max_radiance : float
        Radiance of the brightest patch.
    fill : float
        Fraction of each grid cell (per side) a patch covers.
    surround : float or None
        Radiance between patches (None = the geometric middle of the range).
    """

    def __init__(
        self,
        stops: int = 24,
        *,
        max_radiance: float = 2e5,
        fill: float = 0.7,
        surround: float | None = None,
    ) -> None:
        if int(stops) < 1:
            raise SceneError(f"a wedge needs at least 1 stop, got {stops}")
        if not 0 < fill <= 1:
            raise SceneError(f"patch fill must be within (0, 1], got {fill}")
        self.stops = int(stops)
        self.max_radiance = float(max_radiance)
        self.fill = float(fill)
        self.surround = (
            float(surround) if surround is not None else max_radiance * 2.0 ** (-stops / 2)
        )

    @property
    def patch_radiances(self) -> np.ndarray:
        """(stops + 1,) float64 radiance of each patch, brightest first."""
        return self.max_radiance * 2.0 ** -np.arange(self.stops + 1, dtype=np.float64)

    def default_camera(self, width: int, height: int) -> PinholeCamera:
        """A 50 mm lens at 1 m."""
        return PinholeCamera(width, height, focal_length_mm=50.0, distance_mm=1000.0)

    def grid(self, camera: PinholeCamera) -> tuple[int, int, float, float]:
        """(rows, cols, half width mm, half height mm) of the chart for this camera."""
        n = self.stops + 1
        aspect = camera.width / camera.height
        cols = max(1, math.ceil(math.sqrt(n * aspect)))
        rows = math.ceil(n / cols)
        hw, hh = camera.fov_half_width_mm(camera.distance_mm)
        return rows, cols, hw, hh

    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """Intersect the chart plane, look up the patch."""
        base = RigPose(azimuth_deg=pose.azimuth_deg)
        basis = camera.basis(base)
        c0 = camera.position(base)
        ro = (origins - c0) @ basis.T
        rd = dirs @ basis.T
        depth_plane = camera.distance_mm
        t, x, y = plane_hit(ro, rd, depth_plane)
        rows, cols, hw, hh = self.grid(camera)
        cw, ch = 2 * hw / cols, 2 * hh / rows
        col = np.floor((x + hw) / cw)
        row = np.floor((hh - y) / ch)
        fx = (x + hw) / cw - col
        fy = (hh - y) / ch - row
        m = (1 - self.fill) / 2
        k = row * cols + col
        on = (
            (t > 0)
            & (col >= 0)
            & (col < cols)
            & (row >= 0)
            & (row < rows)
            & (fx >= m)
            & (fx <= 1 - m)
            & (fy >= m)
            & (fy <= 1 - m)
            & (k <= self.stops)
        )
        pid = np.where(on, k, -1).astype(np.int16)
        levels = np.append(self.patch_radiances, self.surround)
        value = levels[np.where(pid >= 0, pid, self.stops + 1)]
        radiance = np.repeat(value[..., None], 3, axis=-1).astype(np.float32)
        depth = np.where(t > 0, depth_plane - ro[..., 2], 0.0).astype(np.float32)
        return Shading(radiance=radiance, depth=depth, layers={"patch_id": pid})

    def patch_boxes_px(self, camera: PinholeCamera, pose: RigPose) -> list[list[float]]:
        """Each patch's (x0, y0, x1, y1) in pixel coordinates at ``pose``."""
        rows, cols, hw, hh = self.grid(camera)
        cw, ch = 2 * hw / cols, 2 * hh / rows
        m = (1 - self.fill) / 2
        base = RigPose(azimuth_deg=pose.azimuth_deg)
        basis = camera.basis(base)
        c0 = camera.position(base)
        boxes = []
        for k in range(self.stops + 1):
            r, c = divmod(k, cols)
            x0 = -hw + (c + m) * cw
            x1 = -hw + (c + 1 - m) * cw
            y0 = hh - (r + m) * ch
            y1 = hh - (r + 1 - m) * ch
            corners = np.array([[x0, y0, camera.distance_mm], [x1, y1, camera.distance_mm]])
            world = c0 + corners @ basis
            px = camera.project(world, pose)
            boxes.append([px[0, 0], px[0, 1], px[1, 0], px[1, 1]])
        return boxes

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Patch radiances (scene-linear, neutral), pixel boxes, surround."""
        return {
            "scene": "Wedge",
            "stops": self.stops,
            "patch_radiance": self.patch_radiances.tolist(),
            "patch_box_px": self.patch_boxes_px(camera, pose),
            "surround_radiance": self.surround,
            "grid_rows_cols": list(self.grid(camera)[:2]),
        }
