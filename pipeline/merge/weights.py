"""Per-frame weights and radiance look-up tables.

``hat``: Debevec & Malik 1997 eq. 4, w(z) = min(z - z_min, z_max - z), applied to the
linear estimate X_j = f^-1(z) / t_j.

``noise``: noise-optimal weights, w_j = 1 / var(X_j) (Granados, Ajdin, Wand, Theobalt,
Seidel, Lensch, "Optimal HDR reconstruction with linear digital cameras", CVPR 2010,
eqs. 3-6), with the Poisson-Gaussian sensor model var(s) = a s + b of the linear
signal s. For LDR frames the code z carries noise sigma_z (in code values, grain,
read noise and quantisation) through the slope of the inverse response:
var(X_j) = (f^-1'(z) sigma_z / t_j)^2 + a f^-1(z) / t_j^2, so codes in the toe and
shoulder, where one code spans a wide range of exposures, weigh little. For raw data
the signal is linear and var(X_j) = (a s_j + b) / t_j^2.

Codes at or beyond the clipping points (``dark`` and ``saturated`` fractions of the
code range), and codes the response could not constrain, get zero weight.
"""

from __future__ import annotations

import numpy as np

from pipeline.merge.engine import FrameModel
from pipeline.response.curve import ResponseCurve

#: Weighting schemes by name.
WEIGHTS = ("hat", "noise")

#: Default clipping points, as fractions of the code range.
DARK_FRACTION = 0.01
SATURATED_FRACTION = 0.985


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    k = np.ones(width) / width
    pad = width // 2
    return np.convolve(np.pad(x, (pad, width - 1 - pad), mode="edge"), k, mode="valid")


def ldr_model(
    curve: ResponseCurve,
    time: float,
    *,
    weights: str = "noise",
    sigma_codes: float = 1.0,
    shot: float = 0.0,
    dark: float = DARK_FRACTION,
    saturated: float = SATURATED_FRACTION,
) -> FrameModel:
    """Look-up tables of one LDR frame with exposure ``time`` (seconds).

    Parameters
    ----------
    curve : ResponseCurve
        The inverse response.
    time : float
        Exposure time, seconds.
    weights : str
        ``"hat"`` or ``"noise"``.
    sigma_codes : float
        Noise of a code value, in codes (sets the variance scale).
    shot : float
        Poisson coefficient a in var = a E (relative exposure units); 0 = none.
    dark, saturated : float
        Clipping points as fractions of the code range.
    """
    if weights not in WEIGHTS:
        raise ValueError(f"weights must be one of {WEIGHTS}, not {weights!r}")
    K = curve.code_max + 1
    z = np.arange(K, dtype=np.float64)
    lo = dark * curve.code_max
    hi = saturated * curve.code_max
    value, weight, var, wvar, high, low, weighted = [], [], [], [], [], [], []
    sat_value = []
    smooth = max(1, K // 64)
    for c in range(curve.channels):
        E = curve.lut(c)
        slope = _smooth(np.gradient(E), smooth)
        # A flat stretch (slope 0) would claim a noiseless code; floor the slope at 2%
        # of its median so such codes weigh like the flattest honest part of the curve.
        positive = slope[slope > 0]
        floor = 0.02 * float(np.median(positive)) if positive.size else 1e-12
        slope = np.maximum(slope, max(floor, 1e-12 * max(E.max(), 1e-30)))
        v_e = (slope * sigma_codes) ** 2 + shot * np.maximum(E, 0)
        ok = (z > lo) & (z < hi) & curve.constrained_lut(c)
        if weights == "hat":
            w = np.minimum(z, curve.code_max - z) / (curve.code_max / 2.0)
        else:
            w = time**2 / v_e
        w = np.where(ok, w, 0.0)
        x = E / time
        vx = v_e / time**2
        value.append(x.astype(np.float32))
        weight.append(w.astype(np.float32))
        weighted.append((w * x).astype(np.float32))
        var.append(vx.astype(np.float32))
        wvar.append((w * w * vx).astype(np.float32))
        high.append(z >= hi)
        low.append(z <= lo)
        top = int(np.floor(hi)) - 1 if hi >= 1 else 0
        sat_value.append(E[max(0, min(top, K - 1))] / time)
    return FrameModel(
        time=float(time), value=value, weight=weight, weighted=weighted, wvar=wvar,
        var=var, high=high, low=low, sat_value=np.asarray(sat_value, np.float32),
        noise_weights=weights == "noise",
    )  # fmt: skip


def raw_model(
    time: float,
    black: np.ndarray,
    white: np.ndarray,
    *,
    noise: tuple[float, float],
    weights: str = "noise",
    code_max: int = 65535,
    saturated_margin: float = 0.002,
    dark_sigmas: float = 1.0,
) -> FrameModel:
    """Look-up tables of one raw frame, per CFA site (4 channels).

    Parameters
    ----------
    time : float
        Exposure time, seconds.
    black, white : ndarray
        Per-site black and white levels, codes, shape (4,).
    noise : tuple of float
        (a, b) of var(s) = a s + b, s the signal normalised to white - black = 1.
    weights : str
        ``"hat"`` or ``"noise"``.
    code_max : int
        Largest code in the data (LUT length - 1).
    saturated_margin : float
        Codes within this fraction of white are clipped.
    dark_sigmas : float
        A site reads dark when its signal is below this many read-noise sigmas
        (sqrt(b)); dark codes keep their weight (raw is linear and unbiased).
    """
    if weights not in WEIGHTS:
        raise ValueError(f"weights must be one of {WEIGHTS}, not {weights!r}")
    a, b = noise
    z = np.arange(code_max + 1, dtype=np.float64)
    value, weight, var, wvar, high, low, weighted, sat_value = [], [], [], [], [], [], [], []
    for s in range(4):
        span = max(float(white[s] - black[s]), 1.0)
        sig = (z - black[s]) / span
        hi = 1.0 - saturated_margin
        v_s = a * np.maximum(sig, 0.0) + b
        if weights == "hat":
            w = np.clip(np.minimum(sig, 1.0 - sig) * 2.0, 0.0, None) + 1e-6
        else:
            w = time**2 / v_s
        clipped = sig >= hi
        w = np.where(clipped, 0.0, w)
        x = sig / time
        vx = v_s / time**2
        value.append(x.astype(np.float32))
        weight.append(w.astype(np.float32))
        weighted.append((w * x).astype(np.float32))
        var.append(vx.astype(np.float32))
        wvar.append((w * w * vx).astype(np.float32))
        high.append(clipped)
        low.append(sig <= dark_sigmas * np.sqrt(max(b, 0.0)))
        sat_value.append(hi / time)
    return FrameModel(
        time=float(time), value=value, weight=weight, weighted=weighted, wvar=wvar,
        var=var, high=high, low=low, sat_value=np.asarray(sat_value, np.float32),
        noise_weights=weights == "noise",
    )  # fmt: skip


def float_model(
    time: float, *, white: float = np.inf, noise: tuple[float, float] = (0.0, 1e-6),
    weights: str = "noise",
) -> FrameModel:  # fmt: skip
    """Model of a linear float frame: X = v / t, var(v) = a v + b, clipped at ``white``."""
    if weights not in WEIGHTS:
        raise ValueError(f"weights must be one of {WEIGHTS}, not {weights!r}")
    return FrameModel(
        time=float(time), float_noise=noise, white=white, noise_weights=weights == "noise"
    )


__all__ = [
    "DARK_FRACTION",
    "SATURATED_FRACTION",
    "WEIGHTS",
    "float_model",
    "ldr_model",
    "raw_model",
]
