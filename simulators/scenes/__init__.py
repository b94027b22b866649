"""Physically based scenes that carry their ground truth (see SIM_WORLD_API.md)."""

from simulators.scenes.base import Render, Scene, SceneError, SceneFileError, Shading
from simulators.scenes.environment import (
    Environment,
    EnvironmentMap,
    SkyEnvironment,
    latlong_directions,
)

__all__ = [
    "Environment",
    "EnvironmentMap",
    "Render",
    "Scene",
    "SceneError",
    "SceneFileError",
    "Shading",
    "SkyEnvironment",
    "latlong_directions",
]
