"""Panoramas: map conventions, resampling between map kinds, diffuse irradiance.

::

    from pipeline.panorama import convert, irradiance_map, sh9_coefficients
    cube = convert(latlong, "latlong", "cube", 1024, layout="cross-h")
"""

from pipeline.panorama.conventions import (
    CUBE_FACE_FILES,
    CUBE_FACES,
    CUBE_LAYOUTS,
    MAP_KINDS,
    ConventionError,
    faces_to_layout,
    layout_to_faces,
    map_directions,
)
from pipeline.panorama.irradiance import (
    METHODS,
    brute_force_irradiance,
    irradiance_map,
    sh9_coefficients,
)
from pipeline.panorama.resample import SourceMap, convert, map_solid_angles, remap

__all__ = [
    "CUBE_FACES",
    "CUBE_FACE_FILES",
    "CUBE_LAYOUTS",
    "MAP_KINDS",
    "METHODS",
    "ConventionError",
    "SourceMap",
    "brute_force_irradiance",
    "convert",
    "faces_to_layout",
    "irradiance_map",
    "layout_to_faces",
    "map_directions",
    "map_solid_angles",
    "remap",
    "sh9_coefficients",
]
