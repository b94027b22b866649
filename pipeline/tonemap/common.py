"""Shared pieces of the tone-mapping operators.

Input policy, robust statistics, blurs, colour handling and the display encoding.

Input policy (every operator calls :func:`sanitize` first)
-----------------------------------------------------------
* ``H x W`` and ``H x W x 1`` are grey and become three equal channels; ``H x W x 4``
  drops alpha; any other shape is a :class:`TonemapInputError`.
* NaN and ``-Inf`` become 0 (black); ``+Inf`` and anything above :data:`RADIANCE_CEILING`
  become the ceiling (clipped white: an overflow is a very bright value, not a missing one);
  negative values become 0. :func:`invalid_pixels` reports the non-finite pixels so a
  caller can mark them in a preview.
* Statistics use percentiles of a strided subsample (:func:`robust_percentile`), never the
  minimum or maximum, so one hot pixel cannot darken a whole image.

Output convention: every operator returns float32 ``H x W x 3`` in [0, 1], display-referred
and already encoded for an sRGB display (its transfer curve or gamma applied). Turn that
into bytes with :func:`to_srgb8`.
"""

from __future__ import annotations

import math

import numpy as np

from rig.errors import ConfigError, DataError

#: Largest scene value an operator keeps; beyond any sensor, far below float32 overflow.
RADIANCE_CEILING = 1e30

#: Relative values (image / reference) are clamped here so squares stay finite in float32.
RELATIVE_CEILING = 1e15

#: Smallest positive value used in place of 0 inside logarithms and divisions.
TINY = 1e-30

#: Rec. 709 / sRGB luminance weights (ITU-R BT.709, Y row of the RGB->XYZ matrix).
REC709_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)

#: At most this many samples enter a percentile or a mean (strided, deterministic).
STAT_SAMPLES = 1 << 20


class TonemapInputError(DataError):
    """The array handed to a tone-mapping operator is not an image it can map."""


class TonemapParameterError(ConfigError):
    """A tone-mapping operator or parameter is unknown or out of range."""


def sanitize(image: np.ndarray) -> np.ndarray:
    """Return ``image`` as clean float32 ``H x W x 3`` scene-linear values.

    Parameters
    ----------
    image : array_like, shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
        Linear scene values in any real dtype.

    Returns
    -------
    ndarray, float32, shape (H, W, 3)
        Finite values in [0, :data:`RADIANCE_CEILING`] (see the module policy).

    Raises
    ------
    TonemapInputError
        If the array is empty, not real-valued, or not an image shape.
    """
    arr = np.asarray(image)
    if arr.dtype.kind not in "biuf":
        raise TonemapInputError(f"expected a real-valued image, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 3, 4):
        raise TonemapInputError(
            f"expected an H x W, H x W x 1, H x W x 3 or H x W x 4 image, got shape {arr.shape}"
        )
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise TonemapInputError(f"the image is empty (shape {arr.shape})")
    if arr.shape[2] == 4:
        arr = arr[:, :, :3]
    if arr.dtype.kind == "f" and arr.dtype.itemsize > 4:
        # clip in the wide type first: float64 values beyond float32 must not become Inf
        arr = np.fmin(np.fmax(arr, 0.0), RADIANCE_CEILING)
    elif arr.dtype.kind != "f" or arr.dtype.itemsize < 4:
        arr = arr.astype(np.float32)
    # fmax/fmin return the non-NaN operand: NaN -> 0, -Inf -> 0, +Inf -> the ceiling,
    # in two passes and one new array
    out = np.fmax(arr, np.float32(0.0), dtype=np.float32)
    np.fmin(out, np.float32(RADIANCE_CEILING), out=out)
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return np.ascontiguousarray(out)


def invalid_pixels(image: np.ndarray) -> np.ndarray:
    """Return the ``H x W`` mask of pixels with a NaN or Inf sample (mapped by policy)."""
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.dtype.kind != "f":
        return np.zeros(arr.shape[:2], dtype=bool)
    return ~np.isfinite(arr).all(axis=2)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` (float32, ``H x W``)."""
    if (
        rgb.ndim == 3
        and rgb.shape[2] == 3
        and rgb.dtype == np.float32
        and rgb.flags.c_contiguous
        and rgb.shape[1] < 32768  # OpenCV's image width limit
    ):
        import cv2

        return cv2.transform(rgb, REC709_LUMA.reshape(1, 3)).reshape(rgb.shape[:2])
    return np.einsum("...c,c->...", rgb, REC709_LUMA, dtype=np.float32)


def _subsample(values: np.ndarray) -> np.ndarray:
    flat = np.asarray(values).reshape(-1)
    if flat.size > STAT_SAMPLES:
        flat = flat[:: math.ceil(flat.size / STAT_SAMPLES)]
    return flat


def sample_mean(values: np.ndarray, axis_last: bool = False) -> float | np.ndarray:
    """Mean of a strided subsample of at most 2**20 values, accumulated in float64.

    With ``axis_last=True``, one mean per channel of an ``... x C`` array (rows sampled).
    """
    arr = np.asarray(values)
    if axis_last:
        rows = arr.reshape(-1, arr.shape[-1])
        if rows.shape[0] > STAT_SAMPLES:
            rows = rows[:: math.ceil(rows.shape[0] / STAT_SAMPLES)]
        return rows.mean(axis=0, dtype=np.float64)
    return float(_subsample(arr).mean(dtype=np.float64))


def robust_percentile(values: np.ndarray, q: float | tuple[float, ...]) -> float | np.ndarray:
    """Percentile(s) ``q`` (0..100) of a strided subsample of at most 2**20 values.

    The subsample is deterministic (every k-th value), so results are reproducible.
    """
    return np.percentile(_subsample(values).astype(np.float64), q)


def log_average(values: np.ndarray, *, delta: float | None = None) -> float:
    """Geometric mean ``exp(mean(log(delta + L)))`` (Reinhard et al. 2002, eq. 1).

    Parameters
    ----------
    values : ndarray
        Non-negative luminance.
    delta : float, optional
        The small offset that keeps ``log`` finite at black pixels. Default: 1e-6 times
        the 99th percentile, so the result does not depend on the units of the image.

    Returns
    -------
    float
        The log-average, > 0 (1.0 for an all-black image).
    """
    flat = _subsample(values).astype(np.float64)
    if delta is None:
        hi = float(np.percentile(flat, 99.0))
        delta = max(hi * 1e-6, TINY)
    if not np.any(flat > 0):
        return 1.0
    return float(np.exp(np.mean(np.log(flat + delta))))


def reference_white(lum: np.ndarray, percentile: float = 99.0) -> float:
    """Robust white point: the ``percentile`` of luminance, or 1.0 for a black image."""
    white = float(robust_percentile(lum, percentile))
    if not white > 0:
        positive = lum[lum > 0]
        white = float(positive.max()) if positive.size else 1.0
    return white


def relative(values: np.ndarray, reference: float) -> np.ndarray:
    """``values / reference`` clamped to [0, :data:`RELATIVE_CEILING`] (float32)."""
    ref = reference if reference > 0 else 1.0
    out = np.asarray(values, dtype=np.float32) / np.float32(ref)
    return np.clip(out, 0.0, RELATIVE_CEILING, out=out)


def safe_log2(values: np.ndarray, floor: float) -> np.ndarray:
    """``log2(max(values, floor))`` as float32; ``floor`` > 0 keeps black finite."""
    return np.log2(np.maximum(values, np.float32(max(floor, TINY))), dtype=np.float32)


def gaussian_blur(plane: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur with standard deviation ``sigma`` pixels (float32, 2-D or H x W x 3).

    Small sigmas go straight to OpenCV's separable filter. For sigma > 8 px the image is
    area-averaged by ``k = sigma // 4``, blurred with ``sqrt(sigma^2 - (k^2 - 1)/12) / k``
    (the box of the area average already contributes variance ``(k^2 - 1)/12``) and
    resized back bilinearly: the kernel cost no longer grows with sigma, and the result
    differs from the exact blur by well under 1 % on smooth content. Borders reflect.
    """
    import cv2

    src = np.ascontiguousarray(plane, dtype=np.float32)
    if sigma <= 0:
        return src.copy()
    h, w = src.shape[:2]
    if sigma <= 8.0 or min(h, w) < 8:
        return cv2.GaussianBlur(src, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)
    k = int(sigma // 4)
    small = cv2.resize(
        src, (max(1, math.ceil(w / k)), max(1, math.ceil(h / k))), interpolation=cv2.INTER_AREA
    )
    s_small = math.sqrt(max(sigma * sigma - (k * k - 1) / 12.0, 1.0)) / k
    small = cv2.GaussianBlur(small, (0, 0), sigmaX=s_small, borderType=cv2.BORDER_REFLECT)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def recolor(
    rgb: np.ndarray, lum_in: np.ndarray, lum_out: np.ndarray, saturation: float = 1.0
) -> np.ndarray:
    """Carry colour from ``rgb`` onto new luminance: ``C_out = (C_in / L_in)^s L_out``.

    Schlick 1994 / Reinhard et al. 2002 colour handling; ``s`` < 1 desaturates. Pixels
    with no luminance (black) come out grey at ``lum_out``.
    """
    black = lum_in <= TINY
    if saturation == 1.0:
        # C_in * (L_out / L_in): one 2-D ratio instead of three channel ratios
        scale = lum_out / np.maximum(lum_in, np.float32(TINY))
        out = rgb * scale[..., None]
        if black.any():
            out[black] = lum_out[black][:, None]
        return out.astype(np.float32, copy=False)
    # C / L <= 1 / min(weight) for non-negative C, so the ratio stays bounded
    ratio = rgb / np.maximum(lum_in, np.float32(TINY))[..., None]
    ratio[black] = 1.0
    ratio = np.power(ratio, np.float32(saturation), dtype=np.float32)
    return (ratio * lum_out[..., None]).astype(np.float32, copy=False)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Encode display-linear values with the sRGB transfer function (IEC 61966-2-1).

    ``12.92 x`` below 0.0031308, else ``1.055 x^(1/2.4) - 0.055``. Input is clipped to
    [0, 1]; float32 out.
    """
    x = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    out = np.power(x, np.float32(1 / 2.4))
    out *= np.float32(1.055)
    out -= np.float32(0.055)
    toe = x <= np.float32(0.0031308)
    out[toe] = x[toe] * np.float32(12.92)
    return out


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """Inverse of :func:`srgb_encode` (IEC 61966-2-1), float32 in [0, 1]."""
    v = np.clip(np.asarray(encoded, dtype=np.float32), 0.0, 1.0)
    return np.where(v <= 0.04045, v / 12.92, np.power((v + 0.055) / 1.055, np.float32(2.4))).astype(
        np.float32
    )


def encode(display_linear: np.ndarray, gamma: float | None) -> np.ndarray:
    """Clip display-linear values to [0, 1] and apply the output transfer.

    ``gamma=None`` is the sRGB curve; a number ``g`` is the power ``x^(1/g)``; 1 is none.
    """
    if gamma is None:
        return srgb_encode(display_linear)
    check_positive("gamma", gamma)
    x = np.clip(np.asarray(display_linear, dtype=np.float32), 0.0, 1.0)
    if gamma == 1.0:
        return x
    return np.power(x, np.float32(1.0 / gamma), dtype=np.float32)


def to_srgb8(display: np.ndarray, *, encoded: bool = True) -> np.ndarray:
    """Quantise an operator's output to 8-bit sRGB codes (``uint8``, round to nearest).

    Parameters
    ----------
    display : ndarray, values in [0, 1]
        Operator output. NaN becomes 0, values outside [0, 1] are clipped.
    encoded : bool
        True (default): the values are already encoded (every operator's output).
        False: they are display-linear and the sRGB curve is applied first.
    """
    x = np.nan_to_num(np.asarray(display, dtype=np.float32), nan=0.0, posinf=1.0, neginf=0.0)
    x = srgb_encode(x) if not encoded else np.clip(x, 0.0, 1.0)
    return np.rint(x * 255.0).astype(np.uint8)


_SRGB8_LUT_BITS = 16
_SRGB8_LUT: np.ndarray | None = None


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Display-linear values straight to 8-bit sRGB codes through a 65536-entry table.

    Equals ``to_srgb8(x, encoded=False)`` within one code (only where a value falls within
    1/65535 of a rounding boundary), at a fraction of the cost: no power per sample.
    Input must be finite (NaN maps to 0); values are clipped to [0, 1].
    """
    global _SRGB8_LUT  # built once, on first use
    n = (1 << _SRGB8_LUT_BITS) - 1
    if _SRGB8_LUT is None:
        _SRGB8_LUT = to_srgb8(np.arange(n + 1, dtype=np.float64) / n, encoded=False)
    x = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    idx = (x * np.float32(n) + np.float32(0.5)).astype(np.uint16)
    return _SRGB8_LUT[idx]


def check_positive(name: str, value: float) -> float:
    """Return ``float(value)`` or raise :class:`TonemapParameterError` unless finite > 0."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise TonemapParameterError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def check_range(name: str, value: float, lo: float, hi: float) -> float:
    """Return ``float(value)`` or raise :class:`TonemapParameterError` unless in [lo, hi]."""
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise TonemapParameterError(f"{name} must lie in [{lo}, {hi}], got {value!r}")
    return v
