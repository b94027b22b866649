"""The camera sensor: photons to electrons to raw numbers, and the in-camera JPEG develop.

Raw path (per pixel, channel ``c`` chosen by the Bayer CFA):

1. camera RGB radiance ``L_cam = C L_scene`` with ``C`` the camera-from-scene matrix
   (:attr:`SensorModel.camera_from_scene`, derived from the DNG ColorMatrix1);
2. expected electrons ``mu = L_cam * t * (pi/4) / N^2 * k`` where ``k`` is
   :attr:`SensorModel.electrons_per_unit` (pixel area x quantum efficiency / photon
   energy, lumped; the default puts a sunlit 18 % grey card at ISO 100, f/16, 1/100 s
   near 15 % of full well: the "sunny 16" rule);
3. shot noise ``e ~ Poisson(mu)`` (exact below ``poisson_exact_below_e`` = 1000
   electrons; above, its Gaussian limit ``Normal(mu, mu)``, whose skewness
   ``1/sqrt(mu) < 3 %`` no test can see, drawn together with the read noise);
   a pixel whose well is full (``e >= full_well``) reads exactly ``white`` (the ADC
   range ends below the well's noise);
4. read noise ``n ~ Normal(0, sigma_read)`` electrons;
5. ``DN = round(g (e + n) + black)`` with gain ``g = (white - black) / full_well x
   ISO / base_ISO`` DN per electron, clipped to ``[0, white]`` (14-bit by default).

So the mean raw signal above black, below clipping, is ``L_cam * t * G`` with
``G = k g pi / (4 N^2)`` (:meth:`Sensor.dn_per_radiance_second`), and its variance is
``g * signal + g^2 sigma_read^2 + 1/12`` DN^2 (:meth:`Sensor.noise_variance_dn`), the
photon transfer curve (Janesick, *Photon Transfer*, SPIE Press 2007: in electrons the
shot-noise variance equals the signal; read and quantisation noise add).

JPEG path (:meth:`Sensor.develop`): black subtraction and scaling to the clip level,
bilinear demosaic, white balance by the as-shot neutral (highlights clipped to white
after balancing), camera-to-sRGB matrix ``C^-1 diag(neutral)``, a response curve
(:data:`RESPONSES`), 8-bit quantisation. For a neutral or any unclipped colour the
developed linear value before the curve is ``L_scene * t * G / (white - black)``, which
is what :meth:`Sensor.response_curve` inverts.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from rig.errors import ConfigError
from simulators.frames import ExposureSettings
from simulators.optics import aperture_factor

#: Canon EOS 5D Mark II ColorMatrix (XYZ -> camera, D65), Adobe DNG Converter / dcraw
#: ``adobe_coeff`` table, x 1/10000
CANON_5D2_COLOR_MATRIX = (
    (0.4716, 0.0603, -0.0830),
    (-0.7798, 1.5474, 0.2480),
    (-0.1496, 0.1937, 0.6651),
)
#: linear sRGB (Rec. 709, D65) -> CIE XYZ, IEC 61966-2-1
XYZ_FROM_SRGB = np.array(
    [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ]
)
#: CFA patterns: channel index (0 R, 1 G, 2 B) at (row % 2, col % 2)
CFA_PATTERNS = {
    "RGGB": ((0, 1), (1, 2)),
    "BGGR": ((2, 1), (1, 0)),
    "GRBG": ((1, 0), (2, 1)),
    "GBRG": ((1, 2), (0, 1)),
}


#: OpenCV names Bayer patterns by the second row: our RGGB is its BayerBG (tested)
_OPENCV_BAYER = {
    "RGGB": "COLOR_BayerBG2RGB",
    "BGGR": "COLOR_BayerRG2RGB",
    "GRBG": "COLOR_BayerGB2RGB",
    "GBRG": "COLOR_BayerGR2RGB",
}


class SensorError(ConfigError):
    """Impossible sensor parameters or exposure settings."""


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """Parameters of the simulated sensor (defaults: a 14-bit full-frame DSLR).

    Attributes
    ----------
    full_well_e : float
        Full-well capacity, electrons.
    read_noise_e : float
        Read noise standard deviation, electrons (referred to the input).
    black_level, white_level : int
        Raw offset and clip level, DN.
    cfa : str
        Bayer pattern, one of :data:`CFA_PATTERNS`.
    color_matrix : 3x3 floats
        DNG ColorMatrix1: XYZ (D65) -> camera native RGB, in the DNG normalisation.
    as_shot_neutral : 3 floats or None
        Camera RGB of a white (D65) object, green = 1; None derives it from the matrix.
    electrons_per_unit : float
        Electrons per (radiance unit x second) at the focal plane, before the
        aperture factor ``pi / (4 N^2)``.
    base_iso : int
        ISO at which the full well maps onto the white level.
    poisson_exact_below_e : float
        Mean signal (electrons) under which shot noise is drawn exactly from Poisson;
        above it the Gaussian limit is used (``inf`` = always exact, slower).
    make, model : str
        Written to EXIF and DNG.
    """

    full_well_e: float = 30000.0
    read_noise_e: float = 3.0
    black_level: int = 512
    white_level: int = 16383
    cfa: str = "RGGB"
    color_matrix: tuple[tuple[float, float, float], ...] = CANON_5D2_COLOR_MATRIX
    as_shot_neutral: tuple[float, float, float] | None = None
    electrons_per_unit: float = 25600.0
    base_iso: int = 100
    poisson_exact_below_e: float = 1000.0
    make: str = "hdrig"
    model: str = "Simulated DSLR"

    def __post_init__(self) -> None:
        if self.cfa not in CFA_PATTERNS:
            raise SensorError(f"unknown CFA {self.cfa!r}; expected one of {sorted(CFA_PATTERNS)}")
        if not 0 <= self.black_level < self.white_level <= 65535:
            raise SensorError(
                f"need 0 <= black ({self.black_level}) < white ({self.white_level}) <= 65535"
            )
        if not (self.full_well_e > 0 and self.read_noise_e >= 0 and self.electrons_per_unit > 0):
            raise SensorError("full well and electrons_per_unit must be > 0, read noise >= 0")
        m = np.asarray(self.color_matrix, np.float64)
        if m.shape != (3, 3) or abs(np.linalg.det(m)) < 1e-9:
            raise SensorError("color_matrix must be an invertible 3x3 matrix")

    @property
    def cfa_pattern(self) -> np.ndarray:
        """(2, 2) int array: channel at (row % 2, col % 2)."""
        return np.array(CFA_PATTERNS[self.cfa], np.int64)

    @property
    def camera_from_xyz(self) -> np.ndarray:
        """ColorMatrix1 scaled so that D65 white (Y = 1) gives green = 1."""
        m = np.asarray(self.color_matrix, np.float64)
        white = m @ (XYZ_FROM_SRGB @ np.ones(3))
        return m / white[1]

    @property
    def camera_from_scene(self) -> np.ndarray:
        """Linear sRGB scene radiance -> camera RGB (3x3), white -> neutral."""
        return self.camera_from_xyz @ XYZ_FROM_SRGB

    @property
    def neutral(self) -> np.ndarray:
        """As-shot neutral (camera RGB of white, green = 1), (3,) float64."""
        if self.as_shot_neutral is not None:
            n = np.asarray(self.as_shot_neutral, np.float64)
            return n / n[1]
        return self.camera_from_scene @ np.ones(3)

    def gain_dn_per_e(self, iso: float) -> float:
        """Conversion gain, DN per electron, at ``iso``."""
        return (self.white_level - self.black_level) / self.full_well_e * iso / self.base_iso


# --------------------------------------------------------------------------- responses
def _srgb(x: np.ndarray) -> np.ndarray:
    """The sRGB OETF, IEC 61966-2-1: 12.92 x below 0.0031308, else 1.055 x^(1/2.4) - 0.055."""
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _film(x: np.ndarray) -> np.ndarray:
    """S-shaped film-like curve: ``h(x) / h(1)``, ``h(x) = x^g / (x^g + x0^g)``.

    A log-logistic characteristic curve (toe and shoulder symmetric in log exposure),
    ``g = 1.5``, ``x0 = 0.18`` (mid grey lands near code 138).
    """
    g, x0 = 1.5, 0.18
    xg = np.power(x, g)
    return (xg / (xg + x0**g)) / (1 / (1 + x0**g))


#: per-channel (gamma, wiggle amplitude, wiggle phase) of the measured-looking curve
_MEASURED = ((2.05, 0.035, 0.3), (2.2, 0.03, 0.0), (2.4, 0.04, -0.4))


def _measured(x: np.ndarray) -> np.ndarray:
    """Measured-looking per-channel curve: a gamma with smooth monotone wiggles.

    ``y = x^(1/g_c)``, ``f = y + a_c sin(2 pi y + p_c) - a_c sin(p_c)`` then scaled
    so ``f(1) = 1``; ``a_c < 1 / (2 pi)`` keeps it strictly increasing. Channels
    differ, as a real camera's do (Debevec & Malik 1997, fig. 6).
    """
    out = np.empty((*x.shape[:-1], 3), np.float64)
    for c, (g, a, p) in enumerate(_MEASURED):
        y = np.power(x[..., c], 1 / g)
        f = y + a * np.sin(2 * np.pi * y + p) - a * math.sin(p)
        out[..., c] = f / (1 + a * math.sin(2 * np.pi + p) - a * math.sin(p))
    return out


#: response name -> tone curve on linear (..., 3) values in [0, 1] (1 = raw clip)
RESPONSES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "srgb": _srgb,
    "film": _film,
    "measured": _measured,
}


def apply_response(linear: np.ndarray, name: str) -> np.ndarray:
    """Tone curve ``name`` applied to linear (..., 3) values, clipped to [0, 1] first."""
    fn = RESPONSES.get(name)
    if fn is None:
        raise SensorError(f"unknown response {name!r}; expected one of {sorted(RESPONSES)}")
    return fn(np.clip(linear, 0.0, 1.0))


_LUTS: dict[str, np.ndarray] = {}


def _code_lut(name: str) -> np.ndarray:
    """(65536, 3) uint8: 8-bit code of each 16-bit linear value through curve ``name``."""
    lut = _LUTS.get(name)
    if lut is None:
        x = np.repeat((np.arange(65536) / 65535.0)[:, None], 3, axis=1)
        lut = np.clip(np.rint(apply_response(x, name) * 255.0), 0, 255).astype(np.uint8)
        _LUTS[name] = lut
    return lut


def response_curve(name: str) -> np.ndarray:
    """True camera response as relative linear exposure per 8-bit code value.

    Returns
    -------
    ndarray, (256, 3) float64
        ``X[z, c] = f_c^-1(z / 255)``: the linear value (1.0 = raw clip) whose
        developed code is ``z`` at the centre of its quantisation bin. ``X[0] = 0``,
        ``X[255] = 1``. For sRGB and film all channels are equal.
    """
    grid = np.concatenate([[0.0], np.geomspace(1e-9, 1.0, 200001)])
    f = apply_response(np.repeat(grid[:, None], 3, axis=1), name)
    codes = np.arange(256) / 255.0
    out = np.empty((256, 3), np.float64)
    for c in range(3):
        out[:, c] = np.interp(codes, f[:, c], grid)
    out[0] = 0.0
    out[255] = 1.0
    return out


# --------------------------------------------------------------------------- sensor
class Sensor:
    """Exposes radiance onto a Bayer sensor and develops raw frames in-camera.

    Parameters
    ----------
    model : SensorModel, optional
        Sensor parameters (defaults to :class:`SensorModel()`).
    """

    #: pixels per noise block (keeps int64 Poisson temporaries small)
    BLOCK = 1 << 21

    def __init__(self, model: SensorModel | None = None) -> None:
        self.model = model or SensorModel()

    def dn_per_radiance_second(self, f_number: float, iso: float) -> float:
        """Mean raw DN above black per (camera-RGB radiance unit x second): ``G``."""
        m = self.model
        return m.electrons_per_unit * aperture_factor(f_number) * m.gain_dn_per_e(iso)

    def noise_variance_dn(self, signal_dn: np.ndarray, iso: float) -> np.ndarray:
        """Photon-transfer model: variance (DN^2) of a raw value ``signal_dn`` above black.

        ``var = g S + g^2 sigma_read^2 + 1/12`` (shot, read, quantisation), unclipped.
        """
        g = self.model.gain_dn_per_e(iso)
        return g * np.asarray(signal_dn, np.float64) + (g * self.model.read_noise_e) ** 2 + 1 / 12

    def to_camera_rgb(self, scene_radiance: np.ndarray) -> np.ndarray:
        """Scene-linear RGB (..., 3) -> camera RGB (..., 3) float32 (may go negative)."""
        m = self.model.camera_from_scene.astype(np.float32)
        return np.asarray(scene_radiance, np.float32) @ m.T

    def mosaic(self, camera_rgb: np.ndarray) -> np.ndarray:
        """The CFA sample of each pixel: (H, W) float32 from camera RGB (H, W, 3)."""
        pat = self.model.cfa_pattern
        h, w = camera_rgb.shape[:2]
        out = np.empty((h, w), np.float32)
        for dy in range(2):
            for dx in range(2):
                out[dy::2, dx::2] = camera_rgb[dy::2, dx::2, pat[dy, dx]]
        return out

    def expose(
        self,
        camera_rgb: np.ndarray,
        settings: ExposureSettings,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Integrate camera-RGB radiance for one exposure: the raw Bayer mosaic.

        Parameters
        ----------
        camera_rgb : ndarray, (H, W, 3)
            Camera-RGB radiance at the sensor (:meth:`to_camera_rgb` of a render).
        settings : ExposureSettings
            Exposure time (s), f-number, ISO.
        rng : numpy.random.Generator
            Noise source; derive it from ``(world.seed, frame_index)`` for reproducibility.

        Returns
        -------
        ndarray, (H, W) uint16
            Raw DN including black level, clipped to ``[0, white_level]``. Radiance of
            +inf saturates; NaN raises :class:`SensorError`.
        """
        check_settings(settings)
        img = np.asarray(camera_rgb)
        if img.ndim != 3 or img.shape[2] != 3:
            raise SensorError(f"camera radiance must be (H, W, 3), got {img.shape}")
        m = self.model
        scale = m.electrons_per_unit * aperture_factor(settings.f_number) * settings.exposure_time_s
        g = m.gain_dn_per_e(settings.iso)
        mean_e = self.mosaic(img).ravel()
        if np.isnan(mean_e).any():
            raise SensorError("radiance holds NaN: the scene or its truth is broken")
        out = np.empty(mean_e.shape, np.uint16)
        cap = 4.0 * m.full_well_e  # anything above clips anyway; bounds Poisson cost
        thr = m.poisson_exact_below_e
        read2 = m.read_noise_e**2
        for i0 in range(0, mean_e.size, self.BLOCK):
            mu = np.clip(mean_e[i0 : i0 + self.BLOCK].astype(np.float64) * scale, 0.0, cap)
            z = rng.standard_normal(mu.size)
            # bright pixels: Gaussian limit of Poisson + read noise, one draw, same moments
            e = mu + np.sqrt(mu + read2) * z
            small = np.flatnonzero(mu < thr)
            if small.size:
                e[small] = rng.poisson(mu[small]) + m.read_noise_e * z[small]
            full = e >= m.full_well_e
            dn = np.rint(e * g + m.black_level)
            dn[full] = m.white_level  # a full well reads as the clip level, noise-free
            out[i0 : i0 + self.BLOCK] = np.clip(dn, 0, m.white_level).astype(np.uint16)
        return out.reshape(img.shape[:2])

    # ----------------------------------------------------------------------- develop
    def demosaic(self, raw: np.ndarray) -> np.ndarray:
        """Bilinear demosaic of a raw mosaic into linear camera RGB (H, W, 3) float32.

        OpenCV's bilinear Bayer interpolation on the 16-bit mosaic (each missing sample
        the mean of its nearest same-colour neighbours), then black subtracted and
        divided by ``white - black`` (exact: both steps are linear).
        """
        import cv2

        m = self.model
        mosaic = np.ascontiguousarray(raw, np.uint16)
        if min(mosaic.shape) < 2:
            raise SensorError(f"raw mosaic too small to demosaic: {mosaic.shape}")
        rgb = cv2.cvtColor(mosaic, getattr(cv2, _OPENCV_BAYER[m.cfa]))
        lin = rgb.astype(np.float32)
        lin -= np.float32(m.black_level)
        lin *= np.float32(1.0 / (m.white_level - m.black_level))
        return lin

    def develop_linear(self, raw: np.ndarray) -> np.ndarray:
        """Raw -> linear sRGB (H, W, 3) float32, 1.0 at the raw clip, before the curve."""
        m = self.model
        cam = self.demosaic(raw)
        cam *= (1.0 / m.neutral).astype(np.float32)
        np.maximum(cam, 0.0, out=cam)
        np.minimum(cam, 1.0, out=cam)  # clip after white balance: highlights go white
        srgb_from_wb = np.linalg.inv(m.camera_from_scene) @ np.diag(m.neutral)
        out = cam @ srgb_from_wb.astype(np.float32).T
        np.maximum(out, 0.0, out=out)
        np.minimum(out, 1.0, out=out)
        return out

    def develop(self, raw: np.ndarray, response: str = "srgb") -> np.ndarray:
        """In-camera develop: raw mosaic -> 8-bit RGB (H, W, 3) uint8 through ``response``.

        The curve is applied as a camera does, by a lookup table on the linear value
        quantised to 16 bits: ``code = round(255 f(round(65535 x) / 65535))``.
        """
        lut = _code_lut(response)
        lin = self.develop_linear(raw)
        idx = np.rint(lin * 65535.0).astype(np.uint16)
        out = np.empty(lin.shape, np.uint8)
        for c in range(3):
            out[..., c] = lut[idx[..., c], c]
        return out

    def develop16(self, raw: np.ndarray, response: str = "srgb") -> np.ndarray:
        """Like :meth:`develop` but 16-bit (the TIFF the simulated camera writes)."""
        coded = apply_response(self.develop_linear(raw), response)
        return np.clip(np.rint(coded * 65535.0), 0, 65535).astype(np.uint16)

    @staticmethod
    def response_curve(name: str) -> np.ndarray:
        """True response of ``develop(response=name)``: see :func:`response_curve`."""
        return response_curve(name)


def check_settings(settings: ExposureSettings) -> None:
    """Raise :class:`SensorError` for a non-physical exposure."""
    t, n, iso = settings.exposure_time_s, settings.f_number, settings.iso
    if not (isinstance(t, int | float) and math.isfinite(t) and t > 0):
        raise SensorError(f"exposure time must be a positive number of seconds, got {t!r}")
    if not (math.isfinite(n) and 0.5 <= n <= 128):
        raise SensorError(f"f-number must be within [0.5, 128], got {n!r}")
    if not (iso >= 1 and math.isfinite(iso)):
        raise SensorError(f"ISO must be >= 1, got {iso!r}")


def frame_rng(seed: int, frame_index: int) -> np.random.Generator:
    """The noise generator of shot ``frame_index`` under root ``seed`` (PCG64)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, int(frame_index), 0x5E75])
