"""Per-frame variation for deghosting and alignment tests: a moving object, camera shake.

``Moving`` puts a textured disc in front of any scene; between shots it travels a fixed
step, so frame ``k`` sees it at ``start + k * velocity`` (fractions of the view at the
disc's depth). ``Shake`` moves the image of any scene by a small random sub-pixel
translation per shot, drawn from ``(seed, frame_index)``: the principal point shifts by
``(dx, dy)``, exactly what a small camera rotation does to a distant scene. Both put
the per-frame displacement in the truth.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from simulators.optics import PinholeCamera
from simulators.scenes.base import Scene, SceneError, Shading, WaveTexture, plane_hit
from simulators.world import RigPose


class Moving(Scene):
    """A disc that moves between exposures, in front of ``scene``.

    Parameters
    ----------
    scene : Scene
        What is behind the disc.
    start : (float, float)
        Disc centre at frame 0, as fractions of the half view (x right, y up) at its depth.
    velocity : (float, float)
        Displacement per frame in the same units.
    radius : float
        Disc radius as a fraction of the half view width.
    depth_fraction : float
        Disc depth as a fraction of the camera distance (0 < f < 1).
    radiance : float
        Radiance of the disc's white (it is textured).
    seed : int
        Texture seed.
    """

    varies_per_frame = True

    def __init__(
        self,
        scene: Scene,
        *,
        start: tuple[float, float] = (-0.5, 0.0),
        velocity: tuple[float, float] = (0.12, 0.02),
        radius: float = 0.15,
        depth_fraction: float = 0.5,
        radiance: float = 3000.0,
        seed: int = 0,
    ) -> None:
        if not 0 < depth_fraction < 1:
            raise SceneError(f"depth_fraction must be within (0, 1), got {depth_fraction}")
        if not radius > 0:
            raise SceneError(f"disc radius must be > 0, got {radius}")
        self.scene = scene
        self.start = tuple(map(float, start))
        self.velocity = tuple(map(float, velocity))
        self.radius = float(radius)
        self.depth_fraction = float(depth_fraction)
        self.radiance_white = float(radiance)
        self._tex = WaveTexture(seed, dims=2, waves=12, min_period=0.05, max_period=0.6)

    def default_camera(self, width: int, height: int) -> PinholeCamera:
        """The inner scene's default camera."""
        maker = getattr(self.scene, "default_camera", None)
        return maker(width, height) if callable(maker) else PinholeCamera(width, height)

    def view_camera(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> PinholeCamera:
        """Whatever the inner scene does to the camera (Shake inside Moving)."""
        return self.scene.view_camera(camera, pose, frame_index)

    def disc(self, camera: PinholeCamera, frame_index: int) -> tuple[float, float, float, float]:
        """(x_mm, y_mm, radius_mm, depth_mm) of the disc at ``frame_index``."""
        depth = self.depth_fraction * camera.distance_mm
        hw, _ = camera.fov_half_width_mm(depth)
        hh = hw * camera.height / camera.width
        x = (self.start[0] + frame_index * self.velocity[0]) * hw
        y = (self.start[1] + frame_index * self.velocity[1]) * hh
        return x, y, self.radius * hw, depth

    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """Inner scene, then the disc on top where the ray meets it first."""
        inner = self.scene.shade(origins, dirs, camera=camera, pose=pose, frame_index=frame_index)
        base = RigPose(azimuth_deg=pose.azimuth_deg)
        basis = camera.basis(base)
        c0 = camera.position(base)
        ro = (origins - c0) @ basis.T
        rd = dirs @ basis.T
        x0, y0, r, depth = self.disc(camera, frame_index)
        t, x, y = plane_hit(ro, rd, depth)
        x = x - x0
        y = y - y0
        on = (t > 0) & (x * x + y * y <= r * r)
        if inner.depth is not None:
            on &= (inner.depth <= 0) | (inner.depth > depth - ro[..., 2])
        radiance = inner.radiance.copy()
        if np.any(on):
            uv = np.stack([x[on], y[on]], axis=-1) / r
            value = 0.15 + 0.85 * self._tex.value(uv)
            radiance[on] = (self.radiance_white * value)[:, None] * np.array(
                [0.9, 0.35, 0.25], np.float32
            )
        out_depth = None
        if inner.depth is not None:
            out_depth = np.where(on, depth - ro[..., 2], inner.depth).astype(np.float32)
        layers = {**inner.layers, "object_mask": on}
        return Shading(radiance=radiance, depth=out_depth, layers=layers)

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Inner truth plus the disc's position (mm and pixels) at this frame."""
        x, y, r, depth = self.disc(camera, frame_index)
        base = RigPose(azimuth_deg=pose.azimuth_deg)
        basis = camera.basis(base)
        world = camera.position(base) + np.array([x, y, depth]) @ basis
        return {
            **self.scene.scene_truth(camera, pose, frame_index),
            "moving": {
                "centre_mm": [x, y],
                "depth_mm": depth,
                "radius_mm": r,
                "centre_px": camera.project(world, pose).tolist(),
                "radius_px": camera.focal_px * r / (depth - pose.z_mm),
                "frame_index": int(frame_index),
            },
        }


class Shake(Scene):
    """Random sub-pixel image translation per shot on top of ``scene``.

    Parameters
    ----------
    scene : Scene
        The scene being shaken.
    sigma_px : float
        Standard deviation of each of ``dx``, ``dy`` in pixels.
    seed : int
        Seed; the shift of frame ``k`` comes from ``(seed, k)``.
    reference_frame : int or None
        A frame index that stays unshaken (the alignment reference); None = all shake.
    """

    varies_per_frame = True

    def __init__(
        self,
        scene: Scene,
        sigma_px: float = 0.5,
        *,
        seed: int = 0,
        reference_frame: int | None = 0,
    ) -> None:
        if not sigma_px >= 0:
            raise SceneError(f"sigma_px must be >= 0, got {sigma_px}")
        self.scene = scene
        self.sigma_px = float(sigma_px)
        self.seed = int(seed)
        self.reference_frame = reference_frame

    def shift_px(self, frame_index: int) -> tuple[float, float]:
        """Image translation (dx right, dy down) of frame ``frame_index``, pixels."""
        if self.reference_frame is not None and frame_index == self.reference_frame:
            return 0.0, 0.0
        rng = np.random.default_rng([0x54A4E, self.seed, int(frame_index)])
        dx, dy = rng.normal(0.0, self.sigma_px, 2)
        return float(dx), float(dy)

    def default_camera(self, width: int, height: int) -> PinholeCamera:
        """The inner scene's default camera."""
        maker = getattr(self.scene, "default_camera", None)
        return maker(width, height) if callable(maker) else PinholeCamera(width, height)

    def view_camera(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> PinholeCamera:
        """The camera with its principal point moved by this frame's shake."""
        inner = self.scene.view_camera(camera, pose, frame_index)
        dx, dy = self.shift_px(frame_index)
        ox, oy = inner.principal_offset_px
        return dataclasses.replace(inner, principal_offset_px=(ox + dx, oy + dy))

    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """The inner scene seen through the shifted camera."""
        return self.scene.shade(origins, dirs, camera=camera, pose=pose, frame_index=frame_index)

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Inner truth plus this frame's shift."""
        dx, dy = self.shift_px(frame_index)
        return {
            **self.scene.scene_truth(camera, pose, frame_index),
            "shake": {"shift_px": [dx, dy], "sigma_px": self.sigma_px, "frame_index": frame_index},
        }
