"""The camera response curve: code value -> relative linear exposure, per channel.

A :class:`ResponseCurve` holds ``exposure[k, c]``: the relative linear exposure
(irradiance x time, arbitrary scale, 1 at the middle code) that produces code value
``codes[k]`` in channel ``c``. This is the inverse camera response ``f^-1`` of
Debevec & Malik 1997 (their ``g = ln f^-1``) and the layout of OpenCV's
``CalibrateDebevec`` output (256 x 1 x 3, linear exposure per code value).

CSV layout (:func:`save_response` / :func:`load_response`): one row per code value,
``code,R,G,B`` (``#`` header lines allowed); a file with only the channel columns
(OpenCV's matrix written with ``np.savetxt``) is read as codes 0..N-1.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import DataError


class ResponseError(DataError):
    """A response curve is unusable (not monotonic, non-finite, wrong size)."""


@dataclass
class ResponseCurve:
    """Inverse camera response sampled at code values.

    Attributes
    ----------
    codes : ndarray, float64, shape (K,)
        Strictly increasing code values (0..255 for 8-bit, a subsampled grid for 16-bit).
    exposure : ndarray, float64, shape (K, C)
        Relative linear exposure per code and channel; non-decreasing, positive.
    code_max : int
        Largest code of the data the curve applies to (255, 65535).
    method : str
        Name of the method that produced it (``"debevec1997"``, ``"linear"``, ...).
    constrained : ndarray of bool, shape (K, C)
        True where data constrained the value; False where it was extrapolated
        (never-observed or clipped codes). Merges give such codes zero weight.
    """

    codes: np.ndarray
    exposure: np.ndarray
    code_max: int = 255
    method: str = "unknown"
    constrained: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.codes = np.asarray(self.codes, dtype=np.float64)
        self.exposure = np.asarray(self.exposure, dtype=np.float64)
        if self.exposure.ndim == 1:
            self.exposure = self.exposure[:, None]
        if self.exposure.shape[0] != self.codes.shape[0] or self.codes.ndim != 1:
            raise ResponseError(
                f"response has {self.codes.shape[0]} codes but {self.exposure.shape[0]} rows"
            )
        if self.codes.size < 2 or np.any(np.diff(self.codes) <= 0):
            raise ResponseError("response code values must be strictly increasing")
        if not np.all(np.isfinite(self.exposure)) or np.any(self.exposure < 0):
            raise ResponseError("response exposures must be finite and non-negative")
        if np.any(np.diff(self.exposure, axis=0) < -1e-9 * self.exposure.max()):
            raise ResponseError(
                "response is not monotonic: exposure must not fall as the code value rises"
            )
        if self.constrained is None:
            self.constrained = np.ones(self.exposure.shape, dtype=bool)

    @property
    def channels(self) -> int:
        """Number of colour channels the curve has."""
        return int(self.exposure.shape[1])

    def lut(self, channel: int) -> np.ndarray:
        """Exposure for every code 0..code_max of one channel (float64, code_max + 1)."""
        c = min(channel, self.channels - 1)
        full = np.arange(self.code_max + 1, dtype=np.float64)
        return np.interp(full, self.codes, self.exposure[:, c])

    def constrained_lut(self, channel: int) -> np.ndarray:
        """Boolean per code 0..code_max: whether data constrained that code."""
        c = min(channel, self.channels - 1)
        full = np.arange(self.code_max + 1, dtype=np.float64)
        idx = np.clip(np.searchsorted(self.codes, full), 0, self.codes.size - 1)
        return self.constrained[idx, c]

    def slope_lut(self, channel: int) -> np.ndarray:
        """D exposure / d code for every code 0..code_max (central differences)."""
        return np.gradient(self.lut(channel))

    def to_codes(self, exposure: np.ndarray, channel: int) -> np.ndarray:
        """Predict (fractional) code values from relative exposures: ``f(E)``.

        Flat stretches of the curve map to their middle code; exposures outside the
        curve clip to the first/last code.
        """
        c = min(channel, self.channels - 1)
        e = self.exposure[:, c]
        # Collapse flat stretches so np.interp sees a strictly increasing abscissa.
        uniq, first = np.unique(e, return_index=True)
        _, last = np.unique(e[::-1], return_index=True)
        last = e.size - 1 - last
        mid = 0.5 * (self.codes[first] + self.codes[last])
        out = np.interp(exposure, uniq, mid)
        # Beyond either end of the curve the code is clipped, not mid-stretch.
        out = np.where(exposure > uniq[-1], self.codes[-1], out)
        return np.where(exposure < uniq[0], self.codes[0], out)


def linear_response(code_max: int = 255, channels: int = 3, black: float = 0.0) -> ResponseCurve:
    """The identity response of linear data (raw, linear TIFF): exposure = code - black."""
    codes = np.arange(code_max + 1, dtype=np.float64)
    exp = np.maximum(codes - black, 0.0) / max(code_max - black, 1.0)
    return ResponseCurve(codes, np.repeat(exp[:, None], channels, 1), code_max, "linear")


def srgb_response(code_max: int = 255, channels: int = 3) -> ResponseCurve:
    """The sRGB decoding curve (IEC 61966-2-1) as an inverse response, 1 at the top code.

    The fallback when a bracket cannot constrain a curve of its own: most cameras'
    JPEGs are close to it, and it is the same in every channel (neutral stays neutral).
    """
    codes = np.arange(code_max + 1, dtype=np.float64)
    v = codes / code_max
    exp = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    return ResponseCurve(codes, np.repeat(exp[:, None], channels, 1), code_max, "srgb")


def save_response(path: str | os.PathLike[str], curve: ResponseCurve) -> Path:
    """Write a curve as CSV: ``code,R,G,B`` rows (see the module docstring)."""
    path = Path(path)
    names = (
        ["R", "G", "B"][: curve.channels]
        if curve.channels <= 3
        else [f"C{i}" for i in range(curve.channels)]
    )
    header = f"hdrig response; method={curve.method}; code_max={curve.code_max}\n" + ",".join(
        ["code", *names]
    )
    data = np.column_stack([curve.codes, curve.exposure])
    tmp = path.with_name(f".{path.name}.tmp")
    np.savetxt(tmp, data, delimiter=",", header=header, fmt=["%d"] + ["%.10g"] * curve.channels)
    os.replace(tmp, path)
    return path


def load_response(path: str | os.PathLike[str]) -> ResponseCurve:
    """Read a CSV curve written by :func:`save_response` or OpenCV-style ``np.savetxt``.

    Raises
    ------
    ResponseError
        If the file is missing, malformed, non-finite or not monotonic.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ResponseError(f"{path}: cannot read response ({exc})") from exc
    code_max = None
    method = "file"
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            for part in s.lstrip("#").split(";"):
                key, _, val = part.strip().partition("=")
                if key == "code_max" and val.isdigit():
                    code_max = int(val)
                if key == "method" and val:
                    method = val
            continue
        try:
            rows.append([float(v) for v in s.replace(",", " ").split()])
        except ValueError:
            raise ResponseError(f"{path}:{lineno}: not a number row: {s!r}") from None
    if not rows or len({len(r) for r in rows}) != 1:
        raise ResponseError(f"{path}: expected rows of equal length (code,R,G,B)")
    data = np.asarray(rows)
    if data.shape[1] in (2, 4):
        codes, exposure = data[:, 0], data[:, 1:]
    else:
        codes, exposure = np.arange(data.shape[0], dtype=np.float64), data
    if code_max is None:
        code_max = 255 if codes[-1] <= 255 else 65535
    try:
        return ResponseCurve(codes, exposure, code_max, method)
    except ResponseError as exc:
        raise ResponseError(f"{path}: {exc}") from None


__all__ = [
    "ResponseCurve",
    "ResponseError",
    "linear_response",
    "load_response",
    "save_response",
    "srgb_response",
]
