"""DNG files of simulated raw frames, written with tifffile, read back by LibRaw.

One IFD holds the uncompressed 16-bit CFA mosaic (Adobe DNG Specification 1.4):
NewSubfileType 0, PhotometricInterpretation 32803 (CFA), CFARepeatPatternDim (2, 2),
CFAPattern (e.g. 0 1 1 2 for RGGB), CFAPlaneColor 0 1 2, CFALayout 1, DNGVersion
1.4, UniqueCameraModel, BlackLevelRepeatDim (1, 1), BlackLevel, WhiteLevel,
ColorMatrix1 (XYZ -> camera, SRATIONAL x 9), CalibrationIlluminant1 21 (D65),
AsShotNeutral, plus the TIFF/EP exposure tags ExposureTime 33434, FNumber 33437 and
ISOSpeedRatings 34855 in the same IFD (TIFF/EP and DNG allow EXIF tags in IFD0), so
LibRaw, OpenImageIO and exifread all report the exposure.
"""

from __future__ import annotations

import io

import numpy as np

from simulators.frames import ExposureSettings
from simulators.jpeg import rational
from simulators.sensor import SensorError, SensorModel

DNG_VERSION = (1, 4, 0, 0)
_D65 = 21


def _srational(v: float) -> tuple[int, int]:
    return round(v * 10000), 10000


def dng_tags(model: SensorModel, settings: ExposureSettings) -> list[tuple]:
    """The tifffile ``extratags`` of a simulator DNG (code, dtype, count, value, once)."""
    pat = model.cfa_pattern.ravel().tolist()
    cm: list[int] = []
    for row in model.color_matrix:
        for v in row:
            cm.extend(_srational(float(v)))
    neutral = []
    for v in model.neutral:
        neutral.extend(rational(float(v), max_denominator=100000))
    t = rational(settings.exposure_time_s)
    n = rational(settings.f_number, max_denominator=1000)
    camera = f"{model.make} {model.model}"
    return [
        (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, "B", 4, tuple(pat), True),  # CFAPattern
        (33434, "2I", 1, t, True),  # ExposureTime
        (33437, "2I", 1, n, True),  # FNumber
        (34855, "H", 1, min(65535, int(settings.iso)), True),  # ISOSpeedRatings
        (50706, "B", 4, DNG_VERSION, True),  # DNGVersion
        (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (50708, "s", 0, camera, True),  # UniqueCameraModel
        (50710, "B", 3, (0, 1, 2), True),  # CFAPlaneColor
        (50711, "H", 1, 1, True),  # CFALayout: rectangular
        (50713, "H", 2, (1, 1), True),  # BlackLevelRepeatDim
        (50714, "I", 1, int(model.black_level), True),  # BlackLevel
        (50717, "I", 1, int(model.white_level), True),  # WhiteLevel
        (50721, "2i", 9, tuple(cm), True),  # ColorMatrix1
        (50728, "2I", 3, tuple(neutral), True),  # AsShotNeutral
        (50778, "H", 1, _D65, True),  # CalibrationIlluminant1
        (271, "s", 0, model.make, True),  # Make
        (272, "s", 0, model.model, True),  # Model
    ]


def encode_dng(raw: np.ndarray, model: SensorModel, settings: ExposureSettings) -> bytes:
    """DNG bytes of one raw mosaic (H, W) uint16.

    Parameters
    ----------
    raw : ndarray, (H, W) uint16
        Mosaic exactly as the sensor produced it (black level included).
    model : SensorModel
        Levels, CFA, colour matrix and neutral to record.
    settings : ExposureSettings
        Exposure to record in the EXIF tags.
    """
    import tifffile

    mosaic = np.ascontiguousarray(raw, dtype=np.uint16)
    if mosaic.ndim != 2:
        raise SensorError(f"raw mosaic must be 2-D, got shape {mosaic.shape}")
    buf = io.BytesIO()
    with tifffile.TiffWriter(buf, bigtiff=False) as tif:
        tif.write(
            mosaic,
            photometric=tifffile.PHOTOMETRIC.CFA,
            subfiletype=0,
            software="hdrig simulator",
            extratags=dng_tags(model, settings),
            metadata=None,
            rowsperstrip=mosaic.shape[0],
        )
    return buf.getvalue()
