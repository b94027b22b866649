"""What the viewer shows: camera, spheres, exposure, bloom and tone-mapping settings.

One :class:`ViewState` is the whole look. The page keeps the same fields (same names,
same units) in its URL hash, so a look can be shared as a link, and the CPU reference
(:mod:`rig.viewer.reference`) renders from the same record.

Camera: at ``pos``, turned by ``yaw`` about +Y (counter-clockwise seen from above, as the
rig's azimuth) and then by ``pitch`` about its own x axis (positive looks up); at yaw 0
and pitch 0 it looks along -Z with +Y up. ``fov`` is the vertical field of view. The
ray through the centre of pixel ``(col, row)`` (row 0 at the top) of a ``W x H`` view is

    d = normalise(x right + y up - back),
    x = (2 (col + 0.5) / W - 1) tan(fov / 2) W / H,   y = (1 - 2 (row + 0.5) / H) tan(fov / 2)

with ``(right, up, back)`` the columns of ``R_y(yaw) R_x(pitch)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from rig.errors import ConfigError

if TYPE_CHECKING:
    from rig.viewer.environment import Environment

#: operator names, in key order: V, B, N, M
OPERATORS: tuple[str, ...] = ("linear", "scurve", "retinex", "reinhard")
#: the key that picks each operator
OPERATOR_KEYS: dict[str, str] = {"linear": "V", "scurve": "B", "retinex": "N", "reinhard": "M"}
#: largest value the page's half-float buffers hold (exposure-scaled radiance)
HALF_MAX = 65504.0
#: an 18% grey card: the diffuse sphere's albedo and the level incident metering aims at
GREY_CARD = 0.18


@dataclass
class ViewState:
    """One look: where the camera is, where the spheres are, how the HDR is shown.

    Attributes
    ----------
    pos : (x, y, z)
        Camera position (scene units; the spheres have radius 0.5 by default).
    yaw, pitch, fov : float
        Camera turn about +Y, tilt, vertical field of view (degrees).
    ev : float
        Exposure: scene radiance times ``2^ev`` is display-linear (1 = display white).
    op : str
        Tone-mapping operator, one of :data:`OPERATORS`.
    threshold : float
        Bloom threshold in stops above display white (luminance ``2^threshold``).
    bloom : float
        Bloom strength: the share of the energy above the threshold spread into the halo
        (0 turns bloom off).
    sigma, n : float
        S-curve ``V = I^n / (I^n + sigma^n)`` per channel (display-linear ``I``).
    gain, offset : float
        Retinex display ``D = clip(gain R + offset, 0, 1)``.
    surrounds : (fine, middle, coarse)
        Weights of the retinex's three surrounds (pyramid levels ``K - 4, K - 2, K``;
        normalised to sum 1).
    white : float
        Reinhard's ``L_white`` (display-linear luminance that maps to white).
    albedo : float
        Diffuse sphere reflectance.
    fresnel : bool
        Schlick's Fresnel on the mirror sphere (else a perfect mirror, reflectance 1).
    f0 : float
        Mirror reflectance at normal incidence when ``fresnel`` is on.
    irradiance : str
        ``"cube"`` (the pipeline's irradiance map) or ``"sh9"`` (nine coefficients).
    mirror, matte : (x, y, z, radius)
        The two spheres.
    """

    pos: tuple[float, float, float] = (0.0, 0.0, 3.2)
    yaw: float = 0.0
    pitch: float = 0.0
    fov: float = 50.0
    ev: float = 0.0
    op: str = "reinhard"
    threshold: float = 0.0
    bloom: float = 0.1
    sigma: float = 0.6
    n: float = 1.5
    gain: float = 0.5
    offset: float = 0.6
    surrounds: tuple[float, float, float] = (1.0, 1.0, 1.0)
    white: float = 4.0
    albedo: float = GREY_CARD
    fresnel: bool = False
    f0: float = 0.6
    irradiance: str = "cube"
    mirror: tuple[float, float, float, float] = (-0.6, 0.0, 0.0, 0.5)
    matte: tuple[float, float, float, float] = (0.6, 0.0, 0.0, 0.5)
    _extra: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Raise :class:`ConfigError` for a setting the renderer cannot honour."""
        if self.op not in OPERATORS:
            raise ConfigError(f"unknown operator {self.op!r}; choose from {', '.join(OPERATORS)}")
        if self.irradiance not in ("cube", "sh9"):
            raise ConfigError(f"irradiance must be 'cube' or 'sh9', got {self.irradiance!r}")
        for name in ("yaw", "pitch", "fov", "ev", "threshold", "bloom", "sigma", "n", "gain",
                     "offset", "white", "albedo", "f0"):  # fmt: skip
            if not math.isfinite(float(getattr(self, name))):
                raise ConfigError(f"{name} must be a finite number, got {getattr(self, name)!r}")
        if not 1.0 <= self.fov <= 170.0:
            raise ConfigError(f"fov must lie in [1, 170] degrees, got {self.fov}")
        for name in ("sigma", "n", "white"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.bloom < 0:
            raise ConfigError(f"bloom must be >= 0, got {self.bloom}")
        w = self.surrounds
        if len(w) != 3 or not all(math.isfinite(v) and v >= 0 for v in w) or not sum(w) > 0:
            raise ConfigError(f"surrounds must be three weights >= 0, not all 0; got {w}")
        for name in ("mirror", "matte"):
            s = getattr(self, name)
            if len(s) != 4 or not s[3] > 0:
                raise ConfigError(f"{name} must be (x, y, z, radius > 0), got {s}")

    def replace(self, **changes: Any) -> ViewState:
        """A copy with some fields changed (tuples accept lists)."""
        data = self.as_json()
        data.update(changes)
        return ViewState.from_json(data)

    def as_json(self) -> dict[str, Any]:
        """The record as the page keeps it (lists for tuples)."""
        d = asdict(self)
        d.pop("_extra", None)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ViewState:
        """Build from :meth:`as_json` (unknown keys are refused)."""
        names = {f.name for f in fields(cls) if not f.name.startswith("_")}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown view settings {', '.join(unknown)}")
        kw = {k: tuple(float(x) for x in v) if isinstance(v, list | tuple) else v
              for k, v in data.items()}  # fmt: skip
        return cls(**kw)

    # -- camera
    def basis(self) -> np.ndarray:
        """``3 x 3`` camera rotation: columns right, up, back (world space)."""
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
        rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
        return ry @ rx

    def rays(self, width: int, height: int) -> np.ndarray:
        """Unit ray directions ``(H, W, 3)`` (float64) through every pixel centre, row 0 at top."""
        t = math.tan(math.radians(self.fov) / 2.0)
        x = (2.0 * (np.arange(width) + 0.5) / width - 1.0) * t * width / height
        y = (1.0 - 2.0 * (np.arange(height) + 0.5) / height) * t
        b = self.basis()
        d = x[None, :, None] * b[:, 0] + y[:, None, None] * b[:, 1] - b[:, 2]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def pixel_angle(self, height: int) -> float:
        """Angular size of a pixel at the centre of the view (radians)."""
        return 2.0 * math.tan(math.radians(self.fov) / 2.0) / height


def incident_ev(env: Environment, albedo: float = GREY_CARD) -> float:
    """Exposure that shows the diffuse sphere's camera-facing side at 18 %.

    Incident-light metering toward the default camera (+Z): ``2^ev albedo E(+Z) / pi =
    0.18``, with ``E`` the environment's irradiance (SH9 coefficients of the map).
    """
    from pipeline.panorama.ramamoorthi2001 import irradiance
    from pipeline.tonemap.common import REC709_LUMA

    e = np.asarray(irradiance(env.sh9, np.array([0.0, 0.0, 1.0])), np.float64).reshape(-1)
    lum = float(e[:3] @ REC709_LUMA.astype(np.float64)) if e.size >= 3 else float(e[0])
    if not lum > 0:
        # light only from behind the default camera: meter on the mean radiance instead
        lum = max(env.log_average * math.pi, 1e-30)
    return math.log2(GREY_CARD * math.pi / (albedo * lum))


def default_state(env: Environment) -> ViewState:
    """The look a new page opens with: incident metering, Reinhard white at the map's p99.9."""
    ev = round(incident_ev(env) * 3.0) / 3.0  # whole thirds of a stop, as cameras step
    white = max(1.0, env.white * 2.0**ev)
    return ViewState(ev=ev, white=float(f"{white:.4g}"))
