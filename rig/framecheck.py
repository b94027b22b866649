"""Frame check for a light probe: is the mirror ball framed, large and sharp enough.

``rig camera frame-check --probe`` (and ``rig capture probe --check-frame``) take one
live-view frame, find the ball with :func:`pipeline.probe.sphere.find_sphere` and
report, with a go / no-go:

centre, diameter
    of the fitted outline, in frame pixels and as fractions of the frame;
margin
    the smallest gap between the ball's outline and the frame edge, in pixels and as a
    fraction of the frame's shorter side (a ball that touches the edge cannot be
    unwrapped fully);
focus
    the width of the ball's outline: on rays across it, the full width at half maximum
    of the radial slope of log luminance, scaled so that a step edge blurred by a
    Gaussian of sigma ``s`` measures ``sqrt(2 pi) s`` = 2.5 ``s`` (pixels), whatever the
    contrast, so one threshold fits every scene; a sharp live-view outline measures
    1-2.5 px. The variance of the Laplacian over the ball (Pech-Pacheco et al. 2000,
    "Diatom autofocusing in brightfield microscopy: a comparative study") is reported
    alongside; it depends on the scene, so it is shown, not judged.

Thresholds (:class:`Limits`): margin at least 2 % of the shorter side, diameter at
least 20 % of it, outline width at most 3 px (a Gaussian blur of sigma 1.2 px).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from rig.errors import DataError

#: rays across the outline used for the focus measure
N_RAYS = 96


@dataclasses.dataclass(frozen=True)
class Limits:
    """Go / no-go thresholds of a frame check."""

    #: smallest margin, as a fraction of the frame's shorter side
    min_margin: float = 0.02
    #: smallest ball diameter, as a fraction of the frame's shorter side
    min_diameter: float = 0.20
    #: widest outline (pixels) that counts as in focus
    max_edge_width: float = 3.0


@dataclasses.dataclass
class FrameCheck:
    """What a frame check found.

    Attributes
    ----------
    width, height : int
        Frame size in pixels.
    found : bool
        Whether a ball was found.
    cx, cy, diameter : float
        Ball centre and diameter in pixels (NaN when not found).
    margin_px, margin_fraction : float
        Smallest gap from outline to frame edge (negative: the ball is cut off).
    edge_width_px : float
        Focus measure: width of the outline in pixels (smaller is sharper).
    laplacian_var : float
        Variance of the Laplacian of log luminance over the ball (scene dependent).
    go : bool
        Whether every check passed.
    reasons : list of str
        One line per failed check, saying what to do.
    """

    width: int
    height: int
    found: bool = False
    cx: float = math.nan
    cy: float = math.nan
    diameter: float = math.nan
    margin_px: float = math.nan
    margin_fraction: float = math.nan
    edge_width_px: float = math.nan
    laplacian_var: float = math.nan
    go: bool = False
    reasons: list[str] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (NaN as None)."""
        out = dataclasses.asdict(self)
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}


def decode_jpeg(jpeg: bytes) -> np.ndarray:
    """A JPEG as linear float32 RGB (the sRGB curve undone), shape (H, W, 3)."""
    import cv2

    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError(f"the live-view frame ({len(jpeg)} bytes) is not a JPEG")
    v = img[..., ::-1].astype(np.float32) / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _fwhm(g: np.ndarray, step: float) -> float:
    """Full width at half maximum (pixels) of the peak of ``g`` (linear interpolation)."""
    k = int(np.argmax(g))
    half = 0.5 * g[k]
    if k == 0 or k == len(g) - 1 or not half > 0:
        return math.nan
    left = k
    while left > 0 and g[left - 1] >= half:
        left -= 1
    right = k
    while right < len(g) - 1 and g[right + 1] >= half:
        right += 1
    if left == 0 or right == len(g) - 1:
        return math.nan  # the peak runs out of the window: no edge here
    a = left - (g[left] - half) / max(g[left] - g[left - 1], 1e-12)
    b = right + (g[right] - half) / max(g[right] - g[right + 1], 1e-12)
    return float((b - a) * step)


def edge_width(logl: np.ndarray, cx: float, cy: float, r: float) -> float:
    """Median outline width in pixels on rays across the outline (see the module doc).

    On each ray the radial slope of log luminance peaks at the outline; its full width
    at half maximum times ``sqrt(2 pi) / 2.355`` is the width a blurred step of the same
    sigma measures as step / slope, without the broad Fresnel ramp inside a ball
    (which would widen a step / slope ratio) counting.
    """
    import cv2

    h, w = logl.shape
    half = max(4.0, min(10.0, 0.15 * r))
    step = 0.25
    radii = np.arange(r - half, r + half + step / 2, step)
    ang = np.linspace(0.0, 2 * np.pi, N_RAYS, endpoint=False)
    xs = cx + radii[None, :] * np.cos(ang)[:, None] - 0.5
    ys = cy + radii[None, :] * np.sin(ang)[:, None] - 0.5
    ok = ((xs >= 0) & (xs <= w - 1) & (ys >= 0) & (ys <= h - 1)).all(axis=1)
    if not ok.any():
        return math.nan
    prof = cv2.remap(logl, xs.astype(np.float32), ys.astype(np.float32), cv2.INTER_LINEAR)
    quarter = max(1, len(radii) // 4)
    jump = np.abs(prof[:, -quarter:].mean(axis=1) - prof[:, :quarter].mean(axis=1))
    g = np.abs(np.gradient(prof, step, axis=1))
    widths = np.array([_fwhm(g[i], step) if ok[i] and jump[i] > 0.5 else math.nan
                       for i in range(N_RAYS)])  # fmt: skip
    widths = widths[np.isfinite(widths)]
    if len(widths) < N_RAYS // 6:  # half a stop on a sixth of the rays at least
        return math.nan
    return float(np.median(widths) * math.sqrt(2 * math.pi) / 2.3548)


def check_frame(image: np.ndarray | bytes, limits: Limits | None = None) -> FrameCheck:
    """Check one frame (a JPEG, or a linear RGB array) for a probe capture."""
    import cv2

    from pipeline.probe.errors import NoSphereFound
    from pipeline.probe.sphere import find_sphere, log_luminance

    limits = limits or Limits()
    img = decode_jpeg(image) if isinstance(image, bytes | bytearray) else np.asarray(image)
    h, w = img.shape[:2]
    out = FrameCheck(width=int(w), height=int(h))
    side = min(h, w)
    try:
        fit = find_sphere(img)
    except NoSphereFound as exc:
        # a defocused outline can defeat the finder at full size; at half size the
        # blur is halved (the outline is then measured at full size all the same)
        fit = None
        if min(h, w) >= 64:
            small = cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
            try:
                half = find_sphere(small)
                sx, sy = w / (w // 2), h / (h // 2)
                fit = dataclasses.replace(
                    half, cx=half.cx * sx, cy=half.cy * sy, radius=half.radius * (sx + sy) / 2
                )
            except NoSphereFound:
                fit = None
        if fit is None:
            why = str(exc).split("; give the ball by hand", 1)[0]
            out.reasons.append(
                f"{why}; point the camera at the ball, fill more of the frame and check the focus"
            )
            return out
    out.found = True
    out.cx, out.cy, out.diameter = fit.cx, fit.cy, 2 * fit.radius
    out.margin_px = min(fit.cx - fit.radius, fit.cy - fit.radius,
                        w - fit.cx - fit.radius, h - fit.cy - fit.radius)  # fmt: skip
    out.margin_fraction = out.margin_px / side
    logl = log_luminance(img)
    out.edge_width_px = edge_width(logl, fit.cx, fit.cy, fit.radius)
    yy, xx = np.mgrid[0:h, 0:w]
    disc = (xx + 0.5 - fit.cx) ** 2 + (yy + 0.5 - fit.cy) ** 2 < (0.9 * fit.radius) ** 2
    lap = cv2.Laplacian(logl, cv2.CV_32F)
    out.laplacian_var = float(lap[disc].var()) if disc.any() else math.nan
    if out.margin_fraction < limits.min_margin:
        where = "is cut off by" if out.margin_px < 0 else "nearly touches"
        out.reasons.append(
            f"the ball {where} the frame edge (margin {out.margin_px:.0f} px, need "
            f"{limits.min_margin * side:.0f}); centre it or zoom out a little"
        )
    if out.diameter < limits.min_diameter * side:
        out.reasons.append(
            f"the ball is small ({out.diameter:.0f} px across, {out.diameter / side:.0%} of "
            f"the frame height; need {limits.min_diameter:.0%}); zoom in or move closer"
        )
    if not math.isfinite(out.edge_width_px):
        out.reasons.append(
            "the ball's outline has too little contrast to judge focus; light the "
            "backdrop or check by eye"
        )
    elif out.edge_width_px > limits.max_edge_width:
        out.reasons.append(
            f"the ball is out of focus (outline {out.edge_width_px:.1f} px wide, need "
            f"<= {limits.max_edge_width:g}); focus on the ball's rim, then switch to MF"
        )
    out.go = not out.reasons
    return out


def check_camera(camera: Any, limits: Limits | None = None) -> tuple[FrameCheck, bytes]:
    """Grab one live-view frame from a driver camera and check it; (report, JPEG)."""
    camera.liveview_start()
    try:
        jpeg = camera.liveview_frame()
    finally:
        camera.liveview_stop()
    return check_frame(jpeg, limits), jpeg


def format_report(report: FrameCheck) -> list[str]:
    """Lines for the terminal: the figures, then GO or NO-GO with the reasons."""
    lines = [f"frame {report.width} x {report.height} px"]
    if report.found:
        side = min(report.width, report.height)
        lines += [
            f"ball centre   ({report.cx:.1f}, {report.cy:.1f}) px",
            f"diameter      {report.diameter:.1f} px ({report.diameter / side:.0%} of the "
            "shorter side)",
            f"margin        {report.margin_px:.1f} px ({report.margin_fraction:.1%})",
            f"focus         outline {report.edge_width_px:.2f} px wide; Laplacian "
            f"variance {report.laplacian_var:.3g}",
        ]
    lines.append("GO" if report.go else "NO-GO")
    lines += [f"  - {r}" for r in report.reasons]
    return lines


__all__ = ["FrameCheck", "Limits", "check_camera", "check_frame", "decode_jpeg", "edge_width"]
