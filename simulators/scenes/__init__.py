"""Physically based scenes that carry their ground truth (see SIM_WORLD_API.md).

Every scene renders scene-linear sRGB radiance through a
:class:`simulators.optics.PinholeCamera` at a :class:`simulators.world.RigPose`;
:class:`simulators.sensor.Sensor` turns it into raw frames.
"""

from simulators.scenes.base import Render, Scene, SceneError, SceneFileError, Shading
from simulators.scenes.environment import (
    Environment,
    EnvironmentMap,
    SkyEnvironment,
    latlong_directions,
)
from simulators.scenes.lightfield import LightFieldScene, Plane
from simulators.scenes.probe import ProbeStudio, conductor_fresnel
from simulators.scenes.variation import Moving, Shake
from simulators.scenes.wedge import Wedge

__all__ = [
    "Environment",
    "EnvironmentMap",
    "LightFieldScene",
    "Moving",
    "Plane",
    "ProbeStudio",
    "Render",
    "Scene",
    "SceneError",
    "SceneFileError",
    "Shading",
    "Shake",
    "SkyEnvironment",
    "Wedge",
    "conductor_fresnel",
    "latlong_directions",
]
