"""Mirror-ball camera models: where each ball pixel looks in the world, and back.

Two published models (``METHODS``), both radially symmetric about the line from the
camera to the ball centre, so each reduces to a curve ``theta(alpha)`` between a ray's
angle ``alpha`` off that line and the reflected direction's angle ``theta`` from the
direction back toward the camera:

``"orthographic"``
    The camera is at infinity (Debevec 1998, "Rendering synthetic objects into real
    scenes"): a ball pixel at normalised radius ``rho`` reflects ``theta = 2 asin(rho)``.
``"perspective"``
    A pinhole at finite distance ``D`` from a ball of radius ``a``; the ball's angular
    radius ``alpha_max = asin(a / D)`` follows from its radius in pixels and the focal
    length in pixels, so neither ``a`` nor ``D`` is needed. A ray at ``alpha`` hits the
    sphere at ``t = D cos(alpha) - sqrt(a^2 - D^2 sin^2(alpha))``, the normal is
    ``n = (t r - C) / a`` and the reflected direction ``d = r - 2 (r . n) n``
    (mirror reflection). The rim reflects ``theta = pi - alpha_max``: a cone of half
    angle ``alpha_max`` behind the ball is never seen (the tangent rays from the pinhole
    touch the sphere at ``sin(alpha_max) = a / D``).

``choose_model`` keeps the orthographic model when it departs from the perspective one
by less than a tolerance over the part of the ball that is used, and says which.

Pixel coordinates are continuous (pixel ``(col, row)`` has its centre at ``col + 0.5``,
``row + 0.5``), the same as the simulator's projection. Camera coordinates: ``x`` right,
``y`` up, ``z`` backward (the camera looks along ``-z``); at azimuth 0 they are the
world axes, and a camera at azimuth ``a`` is turned by ``rotation_y(a)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Final

import numpy as np

from pipeline.panorama.conventions import rotation_y
from pipeline.probe.errors import ProbeConfigError

METHODS: Final[tuple[str, ...]] = ("orthographic", "perspective")


@dataclass(frozen=True)
class SphereFit:
    """A ball's outline in an image (continuous pixel coordinates).

    Attributes
    ----------
    cx, cy : float
        Centre, pixels (x right, y down; pixel centres at ``i + 0.5``).
    radius : float
        Radius, pixels.
    rms_px : float
        RMS distance of the inlier edge points from the circle, pixels (0 when given).
    inlier_fraction : float
        Fraction of the edge rays that agree with the circle (1 when given).
    contrast : float
        Median edge strength (log2 stops per pixel) of the inlier edge points.
    prominence : float
        Median ratio of the edge strength on the circle to the gradient elsewhere on
        the same ray (a real outline: tens; texture or noise: about 2).
    source : str
        ``"auto"`` (found) or ``"manual"`` (given by the user).
    blur_px : float
        Gaussian blur of the outline beyond the pixel's own box, pixels, as the
        edge-profile fit found it (0 when given or when that fit did not run).
    """

    cx: float
    cy: float
    radius: float
    rms_px: float = 0.0
    inlier_fraction: float = 1.0
    contrast: float = 0.0
    prominence: float = 0.0
    source: str = "manual"
    blur_px: float = 0.0

    def as_dict(self) -> dict[str, float | str]:
        """JSON-ready form."""
        return {
            "cx": self.cx,
            "cy": self.cy,
            "radius": self.radius,
            "rms_px": self.rms_px,
            "inlier_fraction": self.inlier_fraction,
            "contrast": self.contrast,
            "prominence": self.prominence,
            "source": self.source,
            "blur_px": self.blur_px,
        }


@dataclass(frozen=True)
class BallCamera:
    """Geometry of one view of the ball: outline, intrinsics, model and azimuth.

    Parameters
    ----------
    fit : SphereFit
        The ball's outline.
    width, height : int
        Image size, pixels.
    focal_px : float or None
        Focal length in pixels (``focal_mm * width / sensor_width_mm``); None when
        unknown (then only the orthographic model is possible).
    principal : (float, float) or None
        Principal point, pixels; the image centre by default.
    model : {"orthographic", "perspective"}
    azimuth_deg : float
        Rig azimuth of the view (camera on ``rotation_y(azimuth) @ +Z``).
    """

    fit: SphereFit
    width: int
    height: int
    focal_px: float | None = None
    principal: tuple[float, float] | None = None
    model: str = "perspective"
    azimuth_deg: float = 0.0
    _table: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.model not in METHODS:
            raise ProbeConfigError(f"unknown ball model {self.model!r}; expected one of {METHODS}")
        if self.model == "perspective" and not self.focal_px:
            raise ProbeConfigError(
                "the perspective ball model needs the focal length (give --focal-length-mm "
                "and --sensor-width-mm) or use the orthographic model"
            )
        if not self.fit.radius > 0:
            raise ProbeConfigError(f"ball radius must be > 0 px, got {self.fit.radius}")
        if self.focal_px is not None and self.alpha_max >= math.radians(60):
            raise ProbeConfigError(
                f"the ball spans {math.degrees(self.alpha_max):.0f} degrees of the view; "
                "check the focal length and sensor width"
            )
        object.__setattr__(self, "_table", _theta_table(self.alpha_max, self.model))

    # -- frames
    @property
    def pp(self) -> tuple[float, float]:
        """Principal point, pixels."""
        return self.principal or (self.width / 2.0, self.height / 2.0)

    def ray(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Unit camera-frame rays through continuous pixel coordinates."""
        f = self.focal_px or 1.0
        px, py = self.pp
        r = np.stack([np.asarray(x) - px, py - np.asarray(y), np.full(np.shape(x), -f)], -1)
        return r / np.linalg.norm(r, axis=-1, keepdims=True)

    @property
    def axis(self) -> np.ndarray:
        """Unit camera-frame direction from the camera to the ball centre."""
        if self.focal_px is None:
            return np.array([0.0, 0.0, -1.0])
        return self.ray(np.array(self.fit.cx), np.array(self.fit.cy))

    @property
    def alpha_max(self) -> float:
        """Angular radius of the ball seen from the camera, radians (0 if focal unknown)."""
        if self.focal_px is None:
            return 0.0
        c = self.axis
        ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        rays = self.ray(
            self.fit.cx + self.fit.radius * np.cos(ang),
            self.fit.cy + self.fit.radius * np.sin(ang),
        )
        return float(np.mean(np.arccos(np.clip(rays @ c, -1, 1))))

    @property
    def basis(self) -> np.ndarray:
        """Rows X_b, Y_b, Z_b of the ball frame in camera coordinates (Z_b toward camera)."""
        zb = -self.axis
        xb = np.array([1.0, 0.0, 0.0]) - zb[0] * zb
        xb /= np.linalg.norm(xb)
        yb = np.cross(zb, xb)
        return np.stack([xb, yb, zb])

    @property
    def world_from_camera(self) -> np.ndarray:
        """Rotation camera -> world at this view's azimuth."""
        return rotation_y(self.azimuth_deg)

    @property
    def theta_max(self) -> float:
        """Largest reflected angle from the camera direction the ball shows, radians."""
        return float(self._table[1][-1])

    def with_azimuth(self, azimuth_deg: float) -> BallCamera:
        """The same view at another azimuth."""
        return replace(self, azimuth_deg=azimuth_deg)

    def with_model(self, model: str) -> BallCamera:
        """The same view under another model."""
        return replace(self, model=model)

    # -- mapping
    def pixel_to_world(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World directions seen at continuous pixel coordinates, and "on the ball" mask."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        B = self.basis
        if self.model == "orthographic":
            a = (x - self.fit.cx) / self.fit.radius
            b = -(y - self.fit.cy) / self.fit.radius
            r2 = a * a + b * b
            on = r2 <= 1.0
            nz = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
            db = np.stack([2 * nz * a, 2 * nz * b, 2 * nz * nz - 1], -1)
        else:
            r = self.ray(x, y) @ B.T  # in the ball frame; the ball centre is along -Z_b
            cos_a = np.clip(-r[..., 2], -1.0, 1.0)
            alpha = np.arccos(cos_a)
            on = alpha <= self.alpha_max
            theta = np.interp(alpha, self._table[0], self._table[1])
            phi = np.arctan2(r[..., 1], r[..., 0])
            st = np.sin(theta)
            db = np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], -1)
        d_cam = db @ B
        return d_cam @ self.world_from_camera.T, on

    def world_to_pixel(
        self, d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous pixel coordinates where world directions ``d (..., 3)`` show on the ball.

        Returns
        -------
        x, y : ndarray
            Pixel coordinates.
        theta : ndarray
            Angle of each direction from this view's camera direction, radians.
        cos_i : ndarray
            Cosine of the angle of incidence on the ball (1 at the centre, 0 at the rim),
            what the Fresnel reflectance depends on.
        """
        d = np.asarray(d, np.float64)
        db = (d @ self.world_from_camera) @ self.basis.T
        theta = np.arccos(np.clip(db[..., 2], -1.0, 1.0))
        phi = np.arctan2(db[..., 1], db[..., 0])
        alpha_t, theta_t, cosi_t = self._table
        cos_i = np.interp(theta, theta_t, cosi_t)
        if self.model == "orthographic":
            rho = np.sin(theta * 0.5) * self.fit.radius
            x = self.fit.cx + rho * np.cos(phi)
            y = self.fit.cy - rho * np.sin(phi)
            return x, y, theta, cos_i
        alpha = np.interp(theta, theta_t, alpha_t)
        sa = np.sin(alpha)
        rb = np.stack([sa * np.cos(phi), sa * np.sin(phi), -np.cos(alpha)], -1)
        rc = rb @ self.basis
        f = self.focal_px
        px, py = self.pp
        w = np.maximum(-rc[..., 2], 1e-9)
        return px + f * rc[..., 0] / w, py - f * rc[..., 1] / w, theta, cos_i

    def image_radius_px(self, theta: np.ndarray) -> np.ndarray:
        """Distance from the ball centre (pixels) at which angle ``theta`` shows (centred ball)."""
        alpha_t, theta_t, _ = self._table
        if self.model == "orthographic":
            return np.sin(np.asarray(theta) * 0.5) * self.fit.radius
        alpha = np.interp(theta, theta_t, alpha_t)
        return self.focal_px * np.tan(alpha)

    def describe(self) -> dict[str, object]:
        """JSON-ready description."""
        return {
            "model": self.model,
            "azimuth_deg": self.azimuth_deg,
            "focal_px": self.focal_px,
            "alpha_max_deg": math.degrees(self.alpha_max),
            "blind_cone_half_angle_deg": 180.0 - math.degrees(self.theta_max),
            "sphere": self.fit.as_dict(),
        }


def _theta_table(alpha_max: float, model: str, n: int = 4097) -> tuple[np.ndarray, ...]:
    """``(alpha, theta, cos_i)`` sampled from the centre to the rim (theta increasing).

    Orthographic: alpha is the normalised image radius ``rho``'s angle stand-in
    (``rho`` itself), ``theta = 2 asin(rho)``, ``cos_i = sqrt(1 - rho^2)``.
    """
    if model == "orthographic" or alpha_max <= 0:
        rho = np.sin(np.linspace(0.0, np.pi / 2, n))  # dense near the rim
        theta = 2.0 * np.arcsin(np.clip(rho, 0, 1))
        return rho, theta, np.sqrt(np.clip(1.0 - rho * rho, 0.0, 1.0))
    # perspective: ball of radius 1 at distance D on -z, rays in the x-z plane
    D = 1.0 / math.sin(alpha_max)
    # sample alpha so that the rim (where theta races) is dense
    alpha = alpha_max * np.sin(np.linspace(0.0, np.pi / 2, n))
    r = np.stack([np.sin(alpha), np.zeros_like(alpha), -np.cos(alpha)], -1)
    disc = np.clip(1.0 - D * D * np.sin(alpha) ** 2, 0.0, None)
    t = D * np.cos(alpha) - np.sqrt(disc)
    P = t[:, None] * r
    nrm = P - np.array([0.0, 0.0, -D])
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    rn = np.sum(r * nrm, -1)
    d = r - 2.0 * rn[:, None] * nrm
    theta = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
    cos_i = np.clip(-rn, 0.0, 1.0)
    theta = np.maximum.accumulate(theta)  # guard monotonicity against rounding
    return alpha, theta, cos_i


def model_discrepancy_deg(camera: BallCamera, theta_use_deg: float = 160.0) -> float:
    """Largest angle (degrees) between the two models' directions up to ``theta_use``.

    Both models are evaluated at the same pixels (radii 0..the ball's outline) and
    compared where the perspective direction lies within ``theta_use`` of the camera.
    """
    if camera.focal_px is None:
        return float("nan")
    persp = camera.with_model("perspective")
    theta_p = np.linspace(0.0, min(math.radians(theta_use_deg), persp.theta_max), 512)
    # pixel radius of each perspective angle, then the orthographic angle at that radius
    rad_px = persp.image_radius_px(theta_p)
    # for an off-centre ball the outline radius in pixels is the fit radius
    rho = np.clip(rad_px / (camera.focal_px * math.tan(persp.alpha_max)), 0.0, 1.0)
    theta_o = 2.0 * np.arcsin(rho)
    return float(np.degrees(np.max(np.abs(theta_o - theta_p))))


def choose_model(
    camera: BallCamera, *, tolerance_deg: float, theta_use_deg: float = 160.0
) -> tuple[BallCamera, float]:
    """Keep the simpler orthographic model when it is within ``tolerance_deg``; say which.

    Returns the camera under the chosen model and the measured discrepancy (degrees;
    NaN when the focal length is unknown and the orthographic model is the only one).
    """
    err = model_discrepancy_deg(camera, theta_use_deg)
    if camera.focal_px is None:
        return camera.with_model("orthographic"), err
    return camera.with_model("orthographic" if err <= tolerance_deg else "perspective"), err


__all__ = [
    "METHODS",
    "BallCamera",
    "SphereFit",
    "choose_model",
    "model_discrepancy_deg",
]
