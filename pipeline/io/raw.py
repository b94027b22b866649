"""Read camera raw files (DNG, CR2, NEF, ARW, ...) through rawpy (LibRaw).

A :class:`RawFrame` keeps the sensor mosaic as stored (no demosaic, no white balance,
no black subtraction) with what a linear merge needs: the CFA layout, per-channel
black and white levels, white-balance multipliers and the camera's colour matrix.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io.errors import ImageReadError
from pipeline.io.images import XYZ_FROM_REC709

#: File extensions read as raw.
RAW_EXTENSIONS = frozenset(
    {".dng", ".cr2", ".cr3", ".nef", ".nrw", ".arw", ".srf", ".sr2", ".raf", ".orf", ".rw2",
     ".pef", ".srw", ".raw", ".3fr", ".iiq", ".erf", ".kdc", ".mrw"}
)  # fmt: skip


@dataclass
class RawFrame:
    """One raw exposure.

    Attributes
    ----------
    mosaic : ndarray, uint16, shape (H, W)
        Visible sensor area, code values as stored.
    cfa : ndarray, int, shape (2, 2)
        Colour index (0 R, 1 G, 2 B, 3 second G folded to 1 here) of each 2x2 site.
    black_level : ndarray, float64, shape (2, 2)
        Black level of each CFA site, in codes.
    white_level : ndarray, float64, shape (2, 2)
        Saturation level of each CFA site, in codes.
    wb_multipliers : ndarray, float64, shape (3,)
        As-shot white balance (R, G, B), normalised so that G = 1.
    color_matrix : ndarray, float64, shape (3, 3)
        Camera RGB -> XYZ(D65)... as LibRaw reports ``rgb_xyz_matrix`` (XYZ -> camera),
        kept verbatim; identity when the file carries none.
    exposure_time, f_number, iso : float or None
        From the file's EXIF (LibRaw ``imgother``).
    make, model : str or None
    path : str or None
    """

    mosaic: np.ndarray
    cfa: np.ndarray
    black_level: np.ndarray
    white_level: np.ndarray
    wb_multipliers: np.ndarray
    color_matrix: np.ndarray
    exposure_time: float | None = None
    f_number: float | None = None
    iso: float | None = None
    make: str | None = None
    model: str | None = None
    path: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """Mosaic height and width in pixels."""
        return (int(self.mosaic.shape[0]), int(self.mosaic.shape[1]))

    def site_map(self, values: np.ndarray) -> np.ndarray:
        """Tile a (2, 2) per-site array over the mosaic (a broadcastable H x W view)."""
        h, w = self.shape
        reps = (h // 2 + 1, w // 2 + 1)
        return np.tile(np.asarray(values), reps)[:h, :w]


def is_raw(path: str | os.PathLike[str]) -> bool:
    """True when the file extension is a camera raw format."""
    return Path(path).suffix.lower() in RAW_EXTENSIONS


def _xyz_to_camera(raw) -> np.ndarray:
    """XYZ (D65) -> camera matrix of a raw file.

    LibRaw's ``rgb_xyz_matrix``, or for files where it is empty (LibRaw leaves it so
    for DNGs) the inverse of its camera -> sRGB matrix ``color_matrix`` taken back
    through sRGB -> XYZ (equal up to the row scaling that
    :func:`pipeline.merge.colour.rec709_from_camera` normalises anyway). The identity
    when the file has neither: colour stays in camera RGB.
    """
    cm = np.asarray(raw.rgb_xyz_matrix, dtype=np.float64)[:3, :3]
    if np.any(cm) and np.all(np.isfinite(cm)):
        return cm
    rgb_cam = np.asarray(raw.color_matrix, dtype=np.float64)[:3, :3]
    if np.all(np.isfinite(rgb_cam)) and abs(np.linalg.det(rgb_cam)) > 1e-9:
        return np.linalg.inv(rgb_cam) @ np.linalg.inv(XYZ_FROM_REC709)
    return np.eye(3)


def _positive(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def read_raw(path: str | os.PathLike[str] | bytes) -> RawFrame:
    """Read a raw file (or raw bytes) without demosaicing.

    Raises
    ------
    ImageReadError
        If LibRaw cannot decode the file, or the sensor is not a 2x2 Bayer layout.
    """
    try:
        import rawpy
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImageReadError("rawpy is not installed: pip install rawpy") from exc
    label = "<bytes>" if isinstance(path, bytes | bytearray) else str(path)
    try:
        if isinstance(path, bytes | bytearray):
            import io

            raw = rawpy.imread(io.BytesIO(bytes(path)))
        else:
            if not Path(path).is_file():
                raise ImageReadError(f"{path}: no such raw file")
            raw = rawpy.imread(str(path))
    except (rawpy.LibRawError, OSError, ValueError) as exc:
        raise ImageReadError(f"{label}: cannot decode raw file ({exc})") from exc
    with raw:
        pattern = np.asarray(raw.raw_pattern)
        if pattern is None or pattern.shape != (2, 2):
            raise ImageReadError(f"{label}: only 2x2 Bayer sensors are supported")
        desc = raw.color_desc.decode("ascii", "replace")
        # Map LibRaw colour indices to R=0, G=1, B=2 using the colour description.
        to_rgb = np.array([{"R": 0, "G": 1, "B": 2}.get(c, 1) for c in desc[:4]] + [1] * 4)
        cfa = to_rgb[pattern]
        black = np.asarray(raw.black_level_per_channel, dtype=np.float64)[pattern]
        white_pc = raw.camera_white_level_per_channel
        if white_pc is not None and any(white_pc):
            white = np.asarray(white_pc, dtype=np.float64)[pattern]
        else:
            white = np.full((2, 2), float(raw.white_level))
        mosaic = np.array(raw.raw_image_visible, dtype=np.uint16, copy=True)
        wb = np.asarray(raw.camera_whitebalance, dtype=np.float64)[:3]
        if not np.all(np.isfinite(wb)) or wb[1] <= 0 or np.any(wb <= 0):
            wb = np.asarray(raw.daylight_whitebalance, dtype=np.float64)[:3]
        if not np.all(np.isfinite(wb)) or np.any(wb <= 0):
            wb = np.ones(3)
        wb = wb / wb[1]
        cm = _xyz_to_camera(raw)
        other = getattr(raw, "other", None)
        exposure = (
            _positive(getattr(other, "shutter_speed", getattr(other, "shutter", None)))
            if other is not None
            else None
        )
        f_number = _positive(getattr(other, "aperture", None)) if other is not None else None
        iso = _positive(getattr(other, "iso_speed", None)) if other is not None else None
    return RawFrame(
        mosaic=mosaic,
        cfa=cfa,
        black_level=black,
        white_level=white,
        wb_multipliers=wb,
        color_matrix=cm,
        exposure_time=exposure,
        f_number=f_number,
        iso=iso,
        path=None if isinstance(path, bytes | bytearray) else str(path),
        extra={"color_desc": desc},
    )


__all__ = ["RAW_EXTENSIONS", "RawFrame", "is_raw", "read_raw"]
