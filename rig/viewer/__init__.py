"""``rig view``: a self-contained WebGL2 page that shows a probe lighting two spheres.

The page (:func:`build_viewer`) carries the environment as half-float cube maps, its
irradiance and SH9 coefficients, and the shaders; it renders the environment, a mirror
sphere and a diffuse sphere into float framebuffers, adds bloom from a blur pyramid and
tone-maps with one of four operators. :mod:`rig.viewer.reference` renders the same view
on the CPU with ``pipeline.panorama`` and ``pipeline.tonemap``; the tests hold the two
to each other in headless Chromium.
"""

from rig.viewer.environment import Environment, ViewerInputError, load, prepare
from rig.viewer.page import build_viewer, write_viewer
from rig.viewer.state import OPERATORS, ViewState, default_state

__all__ = [
    "OPERATORS",
    "Environment",
    "ViewState",
    "ViewerInputError",
    "build_viewer",
    "default_state",
    "load",
    "prepare",
    "write_viewer",
]
