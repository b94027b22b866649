"""Camera geometry and the light a lens gathers: a perspective pinhole at the rig pose.

Conventions (``docs/design.md``, "World axes and azimuth"; :mod:`simulators.world`):
world right-handed, +Y up. At azimuth 0 the camera's centre of projection sits at
``(0, 0, distance_mm)`` looking along -Z at the origin, image right = +X, image up =
+Y. Azimuth ``a`` rotates the camera about +Y (counter-clockwise seen from above):
position ``R_y(a) (0, 0, d)`` with
``R_y(a) = [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]]``. The gantry moves the
camera without turning it: ``x_mm`` along image right,
``y_mm`` along image up, ``z_mm`` along the optical axis toward the scene.

Pixel ``(row i, column j)`` has its centre at image coordinates ``(j + 0.5, i + 0.5)``;
the principal point is the image centre ``(W/2, H/2)`` plus an optional offset in
pixels (how :class:`simulators.scenes.Shake` moves the image). The focal length in
pixels is ``f_px = focal_length_mm * width / sensor_width_mm`` (square pixels).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from simulators.world import RigPose


def aperture_factor(f_number: float) -> float:
    """Fraction of scene radiance that reaches the focal plane as irradiance.

    The camera equation for a distant object on axis, ``E = L * (pi / 4) / N^2``
    (e.g. Ray, *Applied Photographic Optics*, ch. 14, lossless lens, no vignetting).

    Parameters
    ----------
    f_number : float
        Aperture f-number ``N``.

    Returns
    -------
    float
        ``pi / (4 N^2)``, irradiance per unit radiance (sr).
    """
    if not f_number > 0:
        raise ValueError(f"f-number must be > 0, got {f_number}")
    return math.pi / (4.0 * f_number * f_number)


@dataclasses.dataclass(frozen=True)
class PinholeCamera:
    """A perspective pinhole camera that the rig carries.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    focal_length_mm : float
        Lens focal length.
    sensor_width_mm : float
        Sensor width (36 for full frame); the height follows the pixel aspect.
    distance_mm : float
        Distance of the centre of projection from the origin at gantry zero.
    supersample : int
        Rays per pixel side (``s * s`` rays averaged per pixel) for antialiasing.
    principal_offset_px : (float, float)
        Shift of the principal point from the image centre, pixels (x right, y down).
    """

    width: int
    height: int
    focal_length_mm: float = 50.0
    sensor_width_mm: float = 36.0
    distance_mm: float = 1000.0
    supersample: int = 1
    principal_offset_px: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not (self.focal_length_mm > 0 and self.sensor_width_mm > 0):
            raise ValueError("focal length and sensor width must be > 0 mm")
        if not self.distance_mm > 0:
            raise ValueError(f"camera distance must be > 0 mm, got {self.distance_mm}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")

    @property
    def focal_px(self) -> float:
        """Focal length in pixels."""
        return self.focal_length_mm * self.width / self.sensor_width_mm

    @property
    def principal_point(self) -> tuple[float, float]:
        """Principal point (x, y) in pixels."""
        return (
            self.width / 2 + self.principal_offset_px[0],
            self.height / 2 + self.principal_offset_px[1],
        )

    def basis(self, pose: RigPose) -> np.ndarray:
        """Rows: image right, image up, forward (unit world vectors) at ``pose``."""
        a = math.radians(pose.azimuth_deg)
        c, s = math.cos(a), math.sin(a)
        right = np.array([c, 0.0, -s])
        up = np.array([0.0, 1.0, 0.0])
        forward = np.array([-s, 0.0, -c])
        return np.stack([right, up, forward])

    def position(self, pose: RigPose) -> np.ndarray:
        """Centre of projection in world mm at ``pose``."""
        right, up, forward = self.basis(pose)
        base = -forward * self.distance_mm
        return base + right * pose.x_mm + up * pose.y_mm + forward * pose.z_mm

    def ray_directions(
        self, pose: RigPose, row0: int, row1: int, *, sub: tuple[int, int] = (0, 0)
    ) -> np.ndarray:
        """Unit world directions (rows ``row0:row1``, all columns, 3) float64.

        ``sub = (sy, sx)`` picks the sub-pixel sample of a ``supersample`` grid
        (stratified at ``(k + 0.5) / s`` inside the pixel).
        """
        s = self.supersample
        cx, cy = self.principal_point
        x = np.arange(self.width, dtype=np.float64) + (sub[1] + 0.5) / s - cx
        y = np.arange(row0, row1, dtype=np.float64) + (sub[0] + 0.5) / s - cy
        right, up, forward = self.basis(pose)
        f = self.focal_px
        d = forward * f + x[None, :, None] * right - y[:, None, None] * up
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return d

    def project(self, points: np.ndarray, pose: RigPose) -> np.ndarray:
        """Pixel coordinates (x, y) of world points (..., 3); NaN behind the camera."""
        right, up, forward = self.basis(pose)
        rel = np.asarray(points, np.float64) - self.position(pose)
        zc = rel @ forward
        cx, cy = self.principal_point
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cx + self.focal_px * (rel @ right) / zc
            v = cy - self.focal_px * (rel @ up) / zc
        out = np.stack([u, v], axis=-1)
        out[zc <= 0] = np.nan
        return out

    def depth_of(self, points: np.ndarray, pose: RigPose) -> np.ndarray:
        """Optical-axis depth (mm) of world points (..., 3)."""
        return (np.asarray(points, np.float64) - self.position(pose)) @ self.basis(pose)[2]

    def fov_half_width_mm(self, depth_mm: float) -> tuple[float, float]:
        """Half width and half height of the view at ``depth_mm`` in front of the camera."""
        hw = depth_mm * (self.width / 2) / self.focal_px
        return hw, hw * self.height / self.width

    def describe(self) -> dict:
        """JSON-ready description (intrinsics in pixels too)."""
        d = dataclasses.asdict(self)
        d["principal_offset_px"] = list(self.principal_offset_px)
        d["focal_px"] = self.focal_px
        d["principal_point_px"] = list(self.principal_point)
        return d
