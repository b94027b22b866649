"""Linearise LDR code values with a known camera response.

A light field is stored as float32 linear radiance. Integer images (8- or 16-bit PNG,
JPEG, TIFF) are first mapped through the camera response ``f^-1``: the caller names a
curve it knows (``"srgb"``, ``"linear"``), passes a callable, or passes a table of 256
relative linear exposures per code value (one column per channel or one for all), as
recovered by a response-calibration stage (Debevec & Malik 1997).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias

import numpy as np

from pipeline.lightfield.errors import LightFieldError, LightFieldOptionError

#: a response: a curve name, a callable on normalised codes in [0, 1], or a (256,) /
#: (256, C) table of linear values per 8-bit code
Response: TypeAlias = str | Callable[[np.ndarray], np.ndarray] | np.ndarray

RESPONSES = ("srgb", "linear")


def srgb_to_linear(values: np.ndarray) -> np.ndarray:
    """Inverse sRGB transfer function (IEC 61966-2-1).

    ``L = V / 12.92`` for ``V <= 0.04045``, else ``((V + 0.055) / 1.055) ** 2.4``.
    """
    v = np.asarray(values, dtype=np.float32)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _table(response: np.ndarray, channels: int) -> np.ndarray:
    table = np.asarray(response, dtype=np.float64)
    if table.ndim == 1:
        table = table[:, None]
    if table.ndim != 2 or table.shape[0] != 256 or table.shape[1] not in (1, channels):
        raise LightFieldOptionError(
            f"a response table must have shape (256,) or (256, {channels}); "
            f"got {np.asarray(response).shape}"
        )
    if not np.isfinite(table).all():
        raise LightFieldOptionError("the response table holds NaN or Inf")
    if np.any(np.diff(table, axis=0) < 0):
        raise LightFieldOptionError("the response table must be non-decreasing in the code")
    return table


def linearize(codes: np.ndarray, response: Response, *, code_max: int) -> np.ndarray:
    """Map integer code values to float32 linear values with a known response.

    Parameters
    ----------
    codes : ndarray, shape (H, W, C)
        Stored code values (uint8 / uint16, or integers held in floats).
    response : str, callable or ndarray
        ``"srgb"`` (IEC 61966-2-1), ``"linear"`` (``code / code_max``), a callable taking
        normalised codes ``code / code_max`` in [0, 1], or a table of 256 linear values
        per 8-bit code, shape (256,) or (256, C). A table applied to 16-bit codes is
        interpolated linearly at ``code * 255 / code_max``.
    code_max : int
        Largest code (255 for 8-bit, 65535 for 16-bit).

    Returns
    -------
    ndarray, float32, shape (H, W, C)
        Linear values; never NaN or Inf.

    Raises
    ------
    LightFieldOptionError
        For an unknown curve name or a malformed table.
    LightFieldError
        When a callable response returns a wrong shape or non-finite values.
    """
    codes = np.asarray(codes)
    if isinstance(response, str):
        norm = codes.astype(np.float32) / np.float32(code_max)
        if response == "srgb":
            return srgb_to_linear(norm)
        if response == "linear":
            return norm
        raise LightFieldOptionError(
            f"unknown response {response!r}; use one of {RESPONSES}, a callable or a "
            "256-entry table"
        )
    if callable(response):
        norm = codes.astype(np.float32) / np.float32(code_max)
        out = np.asarray(response(norm), dtype=np.float32)
        if out.shape != codes.shape:
            raise LightFieldError(
                f"the response callable returned shape {out.shape} for input {codes.shape}"
            )
        if not np.isfinite(out).all():
            raise LightFieldError("the response callable returned NaN or Inf")
        return out
    channels = codes.shape[-1] if codes.ndim == 3 else 1
    table = _table(response, channels)
    if code_max == 255:
        idx = np.clip(codes, 0, 255).astype(np.intp)
        if table.shape[1] == 1:
            return table[idx, 0].astype(np.float32)
        return (
            np.take_along_axis(table, idx.reshape(-1, channels), axis=0)
            .reshape(codes.shape)
            .astype(np.float32)
        )
    pos = codes.astype(np.float64) * (255.0 / code_max)
    grid = np.arange(256, dtype=np.float64)
    out = np.empty(codes.shape, dtype=np.float32)
    for ch in range(channels):
        column = table[:, ch if table.shape[1] > 1 else 0]
        out[..., ch] = np.interp(pos[..., ch], grid, column)
    return out


__all__ = ["RESPONSES", "Response", "linearize", "srgb_to_linear"]
