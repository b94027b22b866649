"""Light fields: load, refocus, synthetic aperture, focal stacks, depth from focus.

::

    from pipeline.lightfield import open_lightfield, refocus, focal_stack, depth_from_focus
    lf = open_lightfield("stanford/lego")             # or from_array(views, positions)
    img = refocus(lf, alpha=0.5, aperture=3.0)        # img.method, img.method_reason
    stack = focal_stack(lf, n=32)
    dff = depth_from_focus(stack)                     # all-in-focus, depth, confidence

Conventions (positions, alpha, depth) are in :mod:`pipeline.lightfield.container`.
"""

from pipeline.lightfield.container import UNITS, CameraGeometry, LightField, from_array
from pipeline.lightfield.depth_from_focus import (
    FOCUS_MEASURES,
    DepthFromFocus,
    depth_from_focus,
    sum_modified_laplacian,
)
from pipeline.lightfield.errors import LightFieldError, LightFieldOptionError, StanfordNameError
from pipeline.lightfield.fourier_slice import fourier_slice_stack
from pipeline.lightfield.linearize import RESPONSES, linearize, srgb_to_linear
from pipeline.lightfield.refocus import (
    METHODS,
    SMALL_JOB,
    FocalStack,
    MethodChoice,
    Refocused,
    choose_method,
    estimate_alpha_range,
    focal_stack,
    refocus,
)
from pipeline.lightfield.shift_add import shift_add_stack
from pipeline.lightfield.sources import (
    SOURCES,
    LightFieldSource,
    StanfordSource,
    open_lightfield,
    register_source,
)
from pipeline.lightfield.stanford import (
    STANFORD_NAME,
    StanfordName,
    is_stanford_folder,
    load_stanford,
    parse_stanford_name,
)

__all__ = [
    "FOCUS_MEASURES",
    "METHODS",
    "RESPONSES",
    "SMALL_JOB",
    "SOURCES",
    "STANFORD_NAME",
    "UNITS",
    "CameraGeometry",
    "DepthFromFocus",
    "FocalStack",
    "LightField",
    "LightFieldError",
    "LightFieldOptionError",
    "LightFieldSource",
    "MethodChoice",
    "Refocused",
    "StanfordName",
    "StanfordNameError",
    "StanfordSource",
    "choose_method",
    "depth_from_focus",
    "estimate_alpha_range",
    "focal_stack",
    "fourier_slice_stack",
    "from_array",
    "is_stanford_folder",
    "linearize",
    "load_stanford",
    "open_lightfield",
    "parse_stanford_name",
    "refocus",
    "register_source",
    "shift_add_stack",
    "srgb_to_linear",
    "sum_modified_laplacian",
]
