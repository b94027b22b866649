"""Light probes from mirror-ball views: find the ball, unwrap it, fill two or more views.

::

    from pipeline.probe import ProbeView, unwrap_probe
    result = unwrap_probe([ProbeView(a, 0.0, focal_px=f), ProbeView(b, 90.0, focal_px=f)])
    result.radiance, result.confidence, result.report
"""

from pipeline.probe.assemble import ProbeResult, ProbeView, focal_from_distance, unwrap_probe
from pipeline.probe.errors import NoSphereFound, ProbeConfigError
from pipeline.probe.fill import FillOptions, FillResult, merge_views
from pipeline.probe.models import METHODS, BallCamera, SphereFit, choose_model
from pipeline.probe.reflectance import Reflectance, calibrate_scale
from pipeline.probe.sphere import find_sphere, refine_outline, refine_sphere
from pipeline.probe.unwrap import UnwrappedView, unwrap_view

__all__ = [
    "METHODS",
    "BallCamera",
    "FillOptions",
    "FillResult",
    "NoSphereFound",
    "ProbeConfigError",
    "ProbeResult",
    "ProbeView",
    "Reflectance",
    "SphereFit",
    "UnwrappedView",
    "calibrate_scale",
    "choose_model",
    "find_sphere",
    "focal_from_distance",
    "merge_views",
    "refine_outline",
    "refine_sphere",
    "unwrap_probe",
    "unwrap_view",
]
