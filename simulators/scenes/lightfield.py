"""Light-field scene: textured planes at known depths, seen by a camera the gantry moves.

Planes are fronto-parallel to the camera at gantry zero: plane ``k`` holds the points at
optical-axis depth ``depth_mm`` from the centre of projection of the camera at
``(azimuth, x = y = z = 0)``. The gantry translates the camera (``x_mm``, ``y_mm``,
``z_mm``) without turning it, so a point at depth ``Z`` shifts by ``f_px * dx / Z``
pixels when the camera moves ``dx``: the disparity that shift-and-add refocusing
undoes. Each plane is a rectangle (the last is unbounded: the background) painted
with a seeded texture in millimetres (a checker of ``checker_mm`` squares blended
with band-limited noise), lit uniformly; the background may carry small bright lamps
for HDR light fields.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from simulators.optics import PinholeCamera
from simulators.scenes.base import Scene, SceneError, Shading, WaveTexture, plane_hit
from simulators.world import RigPose


@dataclasses.dataclass(frozen=True)
class Plane:
    """One textured plane.

    Attributes
    ----------
    depth_mm : float
        Optical-axis depth from the camera at gantry zero.
    texture_seed : int
        Texture seed.
    centre_mm : (float, float) or None
        Centre in the plane (x right, y up), mm; None = automatic layout.
    half_size_mm : (float, float) or None
        Half width and half height, mm; None = automatic (the last plane is unbounded).
    radiance : float
        Radiance of a white point of the texture.
    checker_mm : float or None
        Checker square size, mm (None = automatic: 1/12 of the view width at the plane).
    """

    depth_mm: float
    texture_seed: int = 0
    centre_mm: tuple[float, float] | None = None
    half_size_mm: tuple[float, float] | None = None
    radiance: float = 1000.0
    checker_mm: float | None = None


class LightFieldScene(Scene):
    """Textured planes at known depths (see module docstring).

    Parameters
    ----------
    planes : sequence of Plane or (depth_mm, texture_seed) tuples
        Front to back order does not matter; they are sorted by depth. The deepest is
        the unbounded background unless it gives ``half_size_mm``.
    lamps : int
        Number of small bright lamps on the background (``lamp_radiance`` each).
    lamp_radiance : float
        Radiance of the lamps (default 200 x the plane white).
    """

    def __init__(
        self,
        planes: Sequence[Plane | tuple[float, int]] = ((600.0, 1), (1000.0, 2), (2000.0, 3)),
        *,
        lamps: int = 3,
        lamp_radiance: float = 2e5,
    ) -> None:
        ps = [p if isinstance(p, Plane) else Plane(float(p[0]), int(p[1])) for p in planes]
        if not ps:
            raise SceneError("a light-field scene needs at least one plane")
        for p in ps:
            if not p.depth_mm > 0:
                raise SceneError(f"plane depth must be > 0 mm, got {p.depth_mm}")
        self.planes = sorted(ps, key=lambda p: p.depth_mm)
        self.lamps = int(lamps)
        self.lamp_radiance = float(lamp_radiance)
        self._tex = [
            WaveTexture(p.texture_seed, dims=2, waves=10, min_period=4.0, max_period=120.0)
            for p in self.planes
        ]

    def default_camera(self, width: int, height: int) -> PinholeCamera:
        """A 35 mm lens at 1 m from the origin (the gantry origin)."""
        return PinholeCamera(width, height, focal_length_mm=35.0, distance_mm=1000.0)

    def layout(self, camera: PinholeCamera) -> list[dict]:
        """Resolved plane rectangles: depth, centre, half size (inf = unbounded), checker."""
        out = []
        n = len(self.planes)
        for k, p in enumerate(self.planes):
            hw, hh = camera.fov_half_width_mm(p.depth_mm)
            last = k == n - 1
            if p.half_size_mm is not None:
                half = p.half_size_mm
            elif last:
                half = (math.inf, math.inf)
            else:
                half = (0.38 * hw, 0.45 * hh)
            if p.centre_mm is not None:
                centre = p.centre_mm
            elif last:
                centre = (0.0, 0.0)
            else:
                side = (-1) ** k
                centre = (side * 0.45 * hw * (1 - k / max(1, n)), 0.1 * hh * side)
            checker = p.checker_mm or 2 * hw / 12
            out.append(
                {
                    "depth_mm": p.depth_mm,
                    "centre_mm": list(centre),
                    "half_size_mm": list(half),
                    "checker_mm": checker,
                    "radiance": p.radiance,
                    "texture_seed": p.texture_seed,
                }
            )
        return out

    def _lamps(self, camera: PinholeCamera, back: dict) -> np.ndarray:
        """Lamp centres (n, 2) mm on the background plane and their radius."""
        hw, hh = camera.fov_half_width_mm(back["depth_mm"])
        rng = np.random.default_rng([0x1A3F, back["texture_seed"]])
        xy = rng.uniform(-0.8, 0.8, (self.lamps, 2)) * np.array([hw, hh])
        return xy, 0.008 * hw

    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """Nearest plane along each ray, its texture."""
        base_pose = RigPose(azimuth_deg=pose.azimuth_deg)
        basis = camera.basis(base_pose)
        c0 = camera.position(base_pose)
        # gantry-frame coordinates (x right, y up, z forward); float32 is ample for mm
        ro = ((origins - c0) @ basis.T).astype(np.float32)
        rd = (dirs @ basis.T).astype(np.float32)
        shape = dirs.shape[:-1]
        best = np.full(shape, np.inf)
        radiance = np.zeros((*shape, 3), np.float32)
        plane_id = np.full(shape, -1, np.int16)
        lay = self.layout(camera)
        for k, (p, tex) in enumerate(zip(lay, self._tex, strict=True)):
            t, x, y = plane_hit(ro, rd, p["depth_mm"])
            cx, cy = p["centre_mm"]
            hx, hy = p["half_size_mm"]
            inside = (t > 0) & (np.abs(x - cx) <= hx) & (np.abs(y - cy) <= hy) & (t < best)
            if not np.any(inside):
                continue
            xi, yi = x[inside], y[inside]
            uv = np.stack([xi, yi], axis=-1)
            noise = tex.value(uv)
            sq = p["checker_mm"]
            check = ((np.floor(xi / sq) + np.floor(yi / sq)) % 2).astype(np.float32)
            albedo = np.clip(0.08 + 0.55 * noise + 0.35 * check * (0.4 + 0.6 * noise), 0.02, 1.0)
            tint = np.array([1.0, 0.9 + 0.1 * (k % 2), 0.8 + 0.2 * (k % 3) / 2], np.float32)
            col = (p["radiance"] * albedo)[:, None] * tint
            if k == len(lay) - 1 and self.lamps:
                centres, rad = self._lamps(camera, p)
                dist2 = (xi[:, None] - centres[:, 0]) ** 2 + (yi[:, None] - centres[:, 1]) ** 2
                lit = np.any(dist2 <= rad * rad, axis=1)
                col[lit] = self.lamp_radiance
            radiance[inside] = col
            best = np.where(inside, t, best)
            plane_id[inside] = k
        # optical-axis depth from the translated camera (gantry z moves it toward the planes)
        depth = np.where(plane_id >= 0, _plane_depth(lay, plane_id) - ro[..., 2], 0.0)
        return Shading(
            radiance=radiance, depth=depth.astype(np.float32), layers={"plane_id": plane_id}
        )

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Plane layout, depths, disparity per mm of gantry travel, lamps."""
        lay = self.layout(camera)
        truth = {
            "scene": "LightFieldScene",
            "planes": lay,
            "gantry_mm": [pose.x_mm, pose.y_mm, pose.z_mm],
            # image shift per mm of camera travel for a point at each plane's depth
            "disparity_px_per_mm": [camera.focal_px / (p["depth_mm"] - pose.z_mm) for p in lay],
        }
        if self.lamps:
            centres, rad = self._lamps(camera, lay[-1])
            truth["lamps_mm"] = centres.tolist()
            truth["lamp_radius_mm"] = rad
            truth["lamp_radiance"] = self.lamp_radiance
        return truth


def _plane_depth(layout: list[dict], plane_id: np.ndarray) -> np.ndarray:
    depths = np.array([p["depth_mm"] for p in layout], np.float64)
    return depths[np.maximum(plane_id, 0)]
