"""Simulated probe sessions for the probe tests: ray-traced views plus their truth.

The views come from :class:`simulators.scenes.ProbeStudio` (perspective camera, Fresnel
chrome ball, visible camera and tripod); the truth is the environment's own radiance.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from pipeline.panorama import conventions as cv
from pipeline.panorama.conventions import rotation_y


@dataclass
class SimView:
    image: np.ndarray
    azimuth_deg: float
    focal_px: float
    truth: dict
    rig_dirs: np.ndarray  # (N, 3) world directions where the ball shows the rig


@functools.cache
def sky():
    from simulators.scenes import SkyEnvironment

    return SkyEnvironment(sun_elevation_deg=35, sun_azimuth_deg=120, seed=0)


@functools.cache
def render_view(azimuth_deg: float, width: int = 320, height: int = 240, ss: int = 2) -> SimView:
    from simulators.optics import PinholeCamera
    from simulators.scenes import ProbeStudio
    from simulators.world import RigPose

    studio = ProbeStudio(sky())
    cam = PinholeCamera(width, height, focal_length_mm=200.0, distance_mm=1000.0, supersample=ss)
    r = studio.render(cam, RigPose(azimuth_deg=azimuth_deg))
    rig = r.layers["rig_mask"] & r.layers["sphere_mask"]
    return SimView(r.radiance, azimuth_deg, cam.focal_px, r.truth, r.layers["reflected_dir"][rig])


def truth_latlong(size: tuple[int, int]) -> np.ndarray:
    """The environment's radiance, 4 x 4 supersampled per lat-long pixel (area truth)."""
    w, h = size
    k = 4
    d = cv.latlong_directions(w * k, h * k)
    hi = sky().radiance(d)
    return hi.reshape(h, k, w, k, 3).mean(axis=(1, 3))


def stops_error(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """|log2(est / truth)| of the channel-mean luminance."""
    a = np.maximum(est.mean(-1), 1e-9)
    b = np.maximum(truth.mean(-1), 1e-9)
    return np.abs(np.log2(a / b))


def zones(size: tuple[int, int], view: SimView, *, cam_deg: float = 20.0, rim_deg: float = 150.0):
    """(camera zone, rim zone) masks of one view on a lat-long of ``size``.

    Camera zone: within ``cam_deg`` of the view's camera direction, plus every direction
    where the ray-traced ball showed the rig (camera, lens, tripod), dilated one pixel.
    Rim zone: beyond ``rim_deg`` from the camera direction (smeared rim and blind cone).
    """
    import cv2

    w, h = size
    d = cv.latlong_directions(w, h).astype(np.float64)
    axis = rotation_y(view.azimuth_deg) @ np.array([0.0, 0.0, 1.0])
    theta = np.degrees(np.arccos(np.clip(d @ axis, -1, 1)))
    rig = np.zeros((h, w), np.uint8)
    if len(view.rig_dirs):
        col, row = cv.dir_to_latlong_px(view.rig_dirs.astype(np.float64), w, h)
        c = np.clip(np.round(col).astype(int), 0, w - 1)
        r = np.clip(np.round(row).astype(int), 0, h - 1)
        rig[r, c] = 1
        rig = cv2.dilate(rig, np.ones((3, 3), np.uint8))
    return (theta < cam_deg) | (rig > 0), theta > rim_deg


def blind_cone_deg(view: SimView) -> float:
    t = view.truth
    return math.degrees(math.asin(t["sphere_radius_mm"] / t["camera_distance_mm"]))


def room_latlong(width: int = 512) -> np.ndarray:
    """A measured-looking interior: textured walls, floor and ceiling, a mullioned window,
    a sunlit floor patch and two small ceiling lamps (range about 1e4:1)."""
    h = width // 2
    d = cv.latlong_directions(width, h).astype(np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    az = np.degrees(np.arctan2(x, -z))
    el = np.degrees(np.arcsin(np.clip(y, -1, 1)))
    tex = 1 + 0.25 * np.sin(9 * x + 2) * np.cos(7 * z) + 0.1 * np.sin(31 * y + 13 * x)
    wall = 40.0 * tex
    out = np.stack([wall * 1.0, wall * 0.95, wall * 0.85], -1)
    floor = y < -0.35
    wood = 25.0 * (1 + 0.3 * np.sin(40 * x)) * (1 + 0.1 * np.cos(5 * z))
    out[floor] = np.stack([wood * 1.0, wood * 0.7, wood * 0.45], -1)[floor]
    ceil = y > 0.6
    out[ceil] = 70.0
    window = (az > -35) & (az < 5) & (el > 5) & (el < 40)
    mullion = (np.abs(((az + 35) % 10) - 5) < 0.6) | (np.abs(((el - 5) % 12) - 6) < 0.6)
    sky = np.stack([2000.0 * (1 + 0.5 * (el - 5) / 35), 2600.0 + 0 * el, 3600.0 + 0 * el], -1)
    out[window & ~mullion] = sky[window & ~mullion]
    out[window & mullion] = 15.0
    patch = floor & (az > 20) & (az < 60) & (el < -50) & (el > -75)
    out[patch] = [1800.0, 1500.0, 1100.0]
    for raw in (np.array([0.3, 0.93, 0.2]), np.array([-0.4, 0.9, -0.17])):
        lamp = raw / np.linalg.norm(raw)
        on = d @ lamp > np.cos(np.radians(2.0))
        out[on] = [2.0e5, 1.8e5, 1.4e5]
    return out.astype(np.float32)
