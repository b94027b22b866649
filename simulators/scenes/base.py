"""What every simulated scene shares: the render result, the chunked ray loop, textures.

A scene turns camera rays into radiance. :meth:`Scene.render` asks the camera for the
rays of a block of rows at a time (so a 24 MP frame never holds more than about a
million rays in float64), lets the scene shade them, and averages the sub-pixel samples
when the camera supersamples. Scenes implement :meth:`Scene.shade`.

Radiance units: relative scene-linear RGB (Rec. 709 primaries, D65 white), scaled so
that one unit is about one candela per square metre for a neutral surface; the
sensor model (:mod:`simulators.sensor`) turns it into camera RGB and electrons.
"""

from __future__ import annotations

import abc
import concurrent.futures
import dataclasses
import os
from typing import Any

import numpy as np

from rig.errors import ConfigError, DataError
from simulators.optics import PinholeCamera
from simulators.world import RigPose

#: rays shaded per block (float64 working arrays stay near 100 MB)
BLOCK_RAYS = 1 << 20


class SceneError(ConfigError):
    """A scene was given impossible parameters (negative radius, no planes...)."""


class SceneFileError(DataError):
    """An environment map file is missing, unreadable or not a lat-long image."""


@dataclasses.dataclass
class Shading:
    """What a scene returns for a block of rays.

    Attributes
    ----------
    radiance : ndarray, (..., 3) float32
        Scene-linear RGB radiance arriving along each ray.
    depth : ndarray, (...) float32 or None
        Distance along the camera's optical axis to the first surface, mm; 0 where the
        ray reaches the environment at infinity.
    layers : dict of str to ndarray
        Per-ray truth channels (masks, ids, reflectance), any dtype, shape (...) or (..., C).
    """

    radiance: np.ndarray
    depth: np.ndarray | None = None
    layers: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class Render:
    """One rendered view and its ground truth.

    Attributes
    ----------
    radiance : ndarray, (H, W, 3) float32
        Scene-linear RGB radiance reaching each pixel (mean over its sub-pixel rays).
        :class:`simulators.sensor.Sensor` converts it to camera RGB.
    depth : ndarray, (H, W) float32 or None
        Optical-axis depth in mm of the surface seen at the pixel centre; 0 means the
        environment at infinity. None for scenes without geometry (a bare sky).
    truth : dict
        JSON-ready scene facts (sphere centre and radius in pixels, patch radiances,
        plane depths, camera pose...).
    layers : dict of str to ndarray
        Per-pixel truth images (``sphere_mask``, ``plane_id``, ``patch_id``, ...),
        sampled at the pixel centre.
    """

    radiance: np.ndarray
    depth: np.ndarray | None
    truth: dict[str, Any]
    layers: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


class Scene(abc.ABC):
    """Base class: a scene shades rays; :meth:`render` drives the camera over it.

    Subclasses implement :meth:`shade` and may extend :meth:`scene_truth`.
    ``varies_per_frame`` is True for scenes whose render depends on the frame index
    (moving objects, camera shake); static scenes are rendered once per pose.
    """

    varies_per_frame: bool = False

    @abc.abstractmethod
    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """Radiance along rays ``origins + t * dirs`` (mm, unit float64 vectors)."""

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """JSON-ready facts about the scene for this view."""
        return {"scene": type(self).__name__}

    def view_camera(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> PinholeCamera:
        """The camera actually used for frame ``frame_index`` (Shake perturbs it)."""
        return camera

    def render(
        self, camera: PinholeCamera, pose: RigPose | None = None, *, frame_index: int = 0
    ) -> Render:
        """Render the view of ``camera`` at rig ``pose`` for shot ``frame_index``.

        Parameters
        ----------
        camera : PinholeCamera
            Geometry and resolution (``camera.supersample`` rays per pixel side).
        pose : RigPose, optional
            Where the rig put the camera (default: azimuth 0, gantry at origin).
        frame_index : int
            Shot counter; only per-frame scenes (Moving, Shake) look at it.

        Returns
        -------
        Render
        """
        pose = pose or RigPose()
        cam = self.view_camera(camera, pose, frame_index)
        h, w, s = cam.height, cam.width, cam.supersample
        radiance = np.empty((h, w, 3), np.float32)
        depth: np.ndarray | None = None
        layers: dict[str, np.ndarray] = {}
        rows = max(1, BLOCK_RAYS // (w * s * s))
        origin = cam.position(pose)
        centre = (s // 2, s // 2)

        def block(r0: int) -> tuple[int, np.ndarray, Shading]:
            r1 = min(h, r0 + rows)
            acc = np.zeros((r1 - r0, w, 3), np.float64)
            keep: Shading | None = None
            for sy in range(s):
                for sx in range(s):
                    dirs = cam.ray_directions(pose, r0, r1, sub=(sy, sx))
                    out = self.shade(
                        np.broadcast_to(origin, dirs.shape),
                        dirs,
                        camera=cam,
                        pose=pose,
                        frame_index=frame_index,
                    )
                    acc += out.radiance
                    if (sy, sx) == centre:
                        keep = out
            assert keep is not None
            return r0, (acc / (s * s)).astype(np.float32), keep

        def store(r0: int, rad: np.ndarray, out: Shading) -> None:
            nonlocal depth
            r1 = r0 + rad.shape[0]
            radiance[r0:r1] = rad
            if out.depth is not None:
                if depth is None:
                    depth = np.zeros((h, w), np.float32)
                depth[r0:r1] = out.depth
            for name, layer in out.layers.items():
                if name not in layers:
                    layers[name] = np.zeros((h, w, *layer.shape[2:]), layer.dtype)
                layers[name][r0:r1] = layer

        starts = list(range(0, h, rows))
        threads = render_threads() if len(starts) > 1 else 1
        if threads > 1:
            # numpy releases the GIL in its kernels: blocks shade in parallel, no RNG
            # is involved, so the result is identical to the serial loop
            with concurrent.futures.ThreadPoolExecutor(threads) as pool:
                results = pool.map(block, starts)
                for r0, rad, out in results:
                    store(r0, rad, out)
        else:
            for r0 in starts:
                store(*block(r0))
        truth = {
            **self.scene_truth(cam, pose, frame_index),
            "camera": cam.describe(),
            "pose": pose.as_dict(),
            "frame_index": int(frame_index),
        }
        return Render(radiance=radiance, depth=depth, truth=truth, layers=layers)


def plane_hit(ro: np.ndarray, rd: np.ndarray, depth: float) -> tuple[np.ndarray, ...]:
    """Rays (gantry frame: z forward) against the plane ``z = depth``.

    Returns ``t`` (ray distance, -1 where the ray does not go toward the plane) and the
    hit coordinates ``x``, ``y`` (finite everywhere, meaningless where ``t < 0``).
    """
    rz = rd[..., 2]
    ahead = rz > 1e-12
    t = np.where(ahead, (depth - ro[..., 2]) / np.where(ahead, rz, 1), -1)
    t = np.where(t > 0, t, -1)
    x = ro[..., 0] + np.maximum(t, 0) * rd[..., 0]
    y = ro[..., 1] + np.maximum(t, 0) * rd[..., 1]
    return t, x, y


def render_threads() -> int:
    """Worker threads for rendering: ``HDRIG_SIM_THREADS`` or min(2, CPU count)."""
    env = os.environ.get("HDRIG_SIM_THREADS")
    if env and env.isdigit() and int(env) > 0:
        return int(env)
    return max(1, min(2, os.cpu_count() or 1))


class WaveTexture:
    """Smooth band-limited random texture: a seeded sum of plane waves.

    ``value(p) = 0.5 + 0.5 * sum_k a_k sin(2 pi f_k (u_k . p) + phi_k) / sum_k |a_k|``
    lies in [0, 1] for points ``p`` of any dimension; the amplitude of each wave falls
    as ``1/f`` (a pink spectrum, like natural images). Deterministic for a seed.

    Parameters
    ----------
    seed : int
        Texture seed.
    dims : int
        Dimension of the points (2 for planes, 3 for directions).
    waves : int
        Number of plane waves.
    min_period, max_period : float
        Range of wave periods in the units of ``p``.
    """

    def __init__(
        self,
        seed: int,
        *,
        dims: int = 3,
        waves: int = 24,
        min_period: float = 0.05,
        max_period: float = 1.0,
    ) -> None:
        rng = np.random.default_rng([0x7E47, int(seed)])
        axes = rng.normal(size=(waves, dims))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        period = np.exp(rng.uniform(np.log(min_period), np.log(max_period), waves))
        self.k = (axes / period[:, None]) * 2 * np.pi
        self.phase = rng.uniform(0, 2 * np.pi, waves)
        self.amp = period / period.sum()

    def value(self, p: np.ndarray) -> np.ndarray:
        """Texture value in [0, 1] at points ``p`` (..., dims); float32.

        Evaluated in float32 (phases stay accurate to ~1e-3 rad for coordinates up to
        ~10^4 periods), all waves at once: one matrix product, one ``sin``.
        """
        pts = np.asarray(p, np.float32)
        flat = pts.reshape(-1, pts.shape[-1])
        k = self.k.astype(np.float32)
        ph = self.phase.astype(np.float32)
        amp = self.amp.astype(np.float32)
        out = np.empty(flat.shape[0], np.float32)
        step = 1 << 18
        for i0 in range(0, flat.shape[0], step):
            blk = flat[i0 : i0 + step]
            arg = blk[:, :1] * k[:, 0] + ph  # broadcasting beats a skinny matmul here
            for j in range(1, k.shape[1]):
                arg += blk[:, j : j + 1] * k[:, j]
            np.sin(arg, out=arg)
            out[i0 : i0 + step] = arg @ amp
        out *= 0.5
        out += 0.5
        return out.reshape(pts.shape[:-1])
