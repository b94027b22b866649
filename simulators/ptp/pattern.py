"""A deterministic test pattern scaled by exposure: the default frame source.

The "scene" is a fixed radiance map (relative units): the lower half a horizontal ramp
spanning 16 stops (radiance 2^-8 ... 2^8, log-spaced along x), the upper half a 6 x 4
grid of colour patches (reflectance 0.03 ... 0.9 under unit light) shifted sideways
with the rig azimuth, so a turntable move shows in the frame. The sensor is ideal and
linear (a protocol test needs determinism, not noise):

    H = clip(L * t * (S / 100) / N^2 * K, 0, 1),   K = 0.18 * 8^2 * 125 = 1440

so radiance 1 at 1/125 s, f/8, ISO 100 records mid-grey 0.18 (t seconds, S ISO, N the
f-number: the usual photographic exposure equation). The JPEG holds the sRGB-encoded
H (IEC 61966-2-1 transfer function) at 8 bits; a burned-in stripe (not scaled by the
exposure) encodes the frame index in binary so every frame's bytes differ. The JPEG
carries an EXIF APP1 (CIPA DC-008 / Exif 2.3) with Make, Model, ExposureTime as the
exact rational of the camera's code, FNumber and ISOSpeedRatings; ``exifread`` reads
it. The optional raw file is a DNG 1.4 (linear RGGB Bayer CFA, 16-bit, white level
65535) holding H before encoding, written with tifffile.

Same inputs give the same bytes: there is no clock, no randomness, no date in the file.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from simulators.frames import OBJECT_FORMAT, ExposureSettings, SimFile
from simulators.world import World

#: exposure constant K of the module docstring
CALIBRATION_K = 0.18 * 8**2 * 125


def radiance_map(width: int, height: int, azimuth_deg: float = 0.0) -> np.ndarray:
    """The pattern's scene radiance, float64 HxWx3 (relative units)."""
    x = (np.arange(width) + 0.5) / width
    y = (np.arange(height) + 0.5) / height
    ramp = np.exp2(-8.0 + 16.0 * x)  # 16 stops across the width
    out = np.empty((height, width, 3), dtype=np.float64)
    lower = y >= 0.5
    out[lower] = ramp[None, :, None]
    # colour patches: 6 columns x 4 rows, shifted by azimuth (one turn = full width)
    shift = (azimuth_deg / 360.0) % 1.0
    col = np.floor(((x + shift) % 1.0) * 6).astype(int)
    row = np.floor(np.clip(y / 0.5, 0, 0.999) * 4).astype(int)
    k = row[:, None] * 6 + col[None, :]  # patch index 0..23
    base = 0.03 + (0.9 - 0.03) * ((k * 7) % 24) / 23.0  # reflectance, scrambled order
    tint = np.stack(
        [
            1.0 - 0.5 * ((k % 3) == 1),
            1.0 - 0.5 * ((k % 3) == 2),
            1.0 - 0.5 * ((k % 3) == 0),
        ],
        axis=-1,
    )
    out[~lower] = (base[..., None] * tint)[~lower]
    return out


def expose(radiance: np.ndarray, settings: ExposureSettings) -> np.ndarray:
    """Recorded sensor value H in [0, 1] for ``settings`` (module docstring equation)."""
    gain = settings.exposure_time_s * (settings.iso / 100.0) / settings.f_number**2
    return np.clip(radiance * gain * CALIBRATION_K, 0.0, 1.0)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB transfer function, [0, 1] -> [0, 1]."""
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)


def _burn_index(img8: np.ndarray, index: int) -> None:
    """Write ``index`` as 16 black/white cells along the top edge (MSB first)."""
    h, w = img8.shape[:2]
    cell = max(1, w // 16)
    band = max(2, h // 30)
    for bit in range(16):
        on = (index >> (15 - bit)) & 1
        img8[:band, bit * cell : (bit + 1) * cell] = 255 if on else 0


# --------------------------------------------------------------------------- EXIF
_ASCII, _SHORT, _LONG, _RATIONAL, _UNDEFINED = 2, 3, 4, 5, 7


def _ifd(entries: list[tuple[int, int, object]], offset: int) -> tuple[bytes, bytes]:
    """Encode one little-endian IFD placed at ``offset``; returns (ifd, data area)."""
    entries = sorted(entries, key=lambda e: e[0])
    data_at = offset + 2 + 12 * len(entries) + 4
    head, data = [struct.pack("<H", len(entries))], b""
    for tag, typ, value in entries:
        if typ == _ASCII:
            raw = str(value).encode("ascii") + b"\x00"
            count = len(raw)
        elif typ == _SHORT:
            raw, count = struct.pack("<H", int(value)), 1  # type: ignore[call-overload]
        elif typ == _LONG:
            raw, count = struct.pack("<I", int(value)), 1  # type: ignore[call-overload]
        elif typ == _RATIONAL:
            frac = Fraction(value).limit_denominator(0xFFFFFFFF)  # type: ignore[arg-type]
            raw, count = struct.pack("<II", frac.numerator, frac.denominator), 1
        else:
            raw = bytes(value)  # type: ignore[call-overload]
            count = len(raw)
        if len(raw) <= 4:
            head.append(struct.pack("<HHI", tag, typ, count) + raw.ljust(4, b"\x00"))
        else:
            head.append(struct.pack("<HHII", tag, typ, count, data_at + len(data)))
            data += raw + (b"\x00" if len(raw) % 2 else b"")
    head.append(struct.pack("<I", 0))  # no next IFD
    return b"".join(head), data


def exif_app1(settings: ExposureSettings, make: str, model: str) -> bytes:
    """An EXIF APP1 segment with the exposure of the shot (Exif 2.3 tags)."""
    exif_entries: list[tuple[int, int, object]] = [
        (0x829A, _RATIONAL, Fraction(settings.exposure_time_s).limit_denominator(10**6)),
        (0x829D, _RATIONAL, Fraction(settings.f_number).limit_denominator(100)),
        (0x8827, _SHORT, settings.iso),
        (0x9000, _UNDEFINED, b"0230"),
    ]
    # IFD0 first to learn its size, then the Exif IFD after it
    probe, probe_data = _ifd(
        [(0x010F, _ASCII, make), (0x0110, _ASCII, model), (0x0112, _SHORT, 1),
         (0x8769, _LONG, 0)],
        8,
    )  # fmt: skip
    exif_at = 8 + len(probe) + len(probe_data)
    ifd0, ifd0_data = _ifd(
        [(0x010F, _ASCII, make), (0x0110, _ASCII, model), (0x0112, _SHORT, 1),
         (0x8769, _LONG, exif_at)],
        8,
    )  # fmt: skip
    exif, exif_data = _ifd(exif_entries, exif_at)
    tiff = b"II*\x00" + struct.pack("<I", 8) + ifd0 + ifd0_data + exif + exif_data
    body = b"Exif\x00\x00" + tiff
    return b"\xff\xe1" + struct.pack(">H", len(body) + 2) + body


def with_exif(jpeg: bytes, app1: bytes) -> bytes:
    """Insert an APP1 segment right after SOI (where Exif requires it)."""
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG stream (no SOI marker)")
    return jpeg[:2] + app1 + jpeg[2:]


# --------------------------------------------------------------------------- DNG
def dng_bytes(h: np.ndarray, settings: ExposureSettings, make: str, model: str) -> bytes:
    """A DNG 1.4 with a 16-bit RGGB Bayer mosaic of the linear values ``h`` (HxWx3)."""
    import tifffile

    rows, cols = h.shape[:2]
    rows, cols = rows - rows % 2, cols - cols % 2
    mosaic = np.empty((rows, cols), dtype=np.float64)
    mosaic[0::2, 0::2] = h[0:rows:2, 0:cols:2, 0]  # R
    mosaic[0::2, 1::2] = h[0:rows:2, 1:cols:2, 1]  # G
    mosaic[1::2, 0::2] = h[1:rows:2, 0:cols:2, 1]  # G
    mosaic[1::2, 1::2] = h[1:rows:2, 1:cols:2, 2]  # B
    raw = np.round(mosaic * 65535.0).astype("<u2")
    t = Fraction(settings.exposure_time_s).limit_denominator(10**6)
    n = Fraction(settings.f_number).limit_denominator(100)
    identity = (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1)  # 3x3 rationals
    extratags = [
        (50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (50708, "s", 0, f"{make} {model}", True),  # UniqueCameraModel
        (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, "B", 4, (0, 1, 1, 2), True),  # CFAPattern RGGB
        (50710, "B", 3, (0, 1, 2), True),  # CFAPlaneColor
        (50711, "H", 1, 1, True),  # CFALayout rectangular
        (50717, "I", 1, 65535, True),  # WhiteLevel
        (50714, "H", 1, 0, True),  # BlackLevel
        (50721, "2i", 9, identity, True),  # ColorMatrix1 (identity: camera RGB = XYZ)
        (50778, "H", 1, 21, True),  # CalibrationIlluminant1 D65
        (50728, "2I", 3, (1, 1, 1, 1, 1, 1), True),  # AsShotNeutral
        (33434, "2I", 1, (t.numerator, t.denominator), True),  # ExposureTime
        (33437, "2I", 1, (n.numerator, n.denominator), True),  # FNumber
        (34855, "H", 1, settings.iso, True),  # ISOSpeedRatings
        (271, "s", 0, make, True),  # Make
        (272, "s", 0, model, True),  # Model
    ]
    buf = io.BytesIO()
    tifffile.imwrite(
        buf,
        raw,
        photometric=32803,  # CFA
        compression=None,
        subfiletype=0,
        extratags=extratags,
        metadata=None,
    )
    return buf.getvalue()


class TestPatternSource:
    """Frame source that renders :func:`radiance_map` through an ideal linear sensor.

    Parameters
    ----------
    width, height : int
        Frame size in pixels (small by default so protocol tests stay fast).
    quality : int
        JPEG quality (OpenCV ``IMWRITE_JPEG_QUALITY``).
    thumbnail : bool
        Also make a 160-pixel-wide JPEG thumbnail for GetThumb.
    make, model : str
        EXIF Make and Model.
    """

    #: file kinds this source can write
    formats = ("jpeg", "dng")
    __test__ = False  # not a pytest test class despite the name

    def __init__(
        self,
        width: int = 320,
        height: int = 240,
        *,
        quality: int = 92,
        thumbnail: bool = True,
        make: str = "hdrig",
        model: str = "SimCam 1",
    ) -> None:
        if width < 16 or height < 16:
            raise ValueError(f"test pattern needs at least 16x16 pixels, got {width}x{height}")
        self.width, self.height = int(width), int(height)
        self.quality = int(quality)
        self.thumbnail = thumbnail
        self.make, self.model = make, model

    def capture(
        self,
        settings: ExposureSettings,
        world: World,
        *,
        frame_index: int,
        formats: Sequence[str],
    ) -> list[SimFile]:
        """Render one shot: JPEG and/or DNG, named ``IMG_nnnn.JPG``/``.DNG``."""
        import cv2

        unknown = set(formats) - set(self.formats)
        if unknown:
            raise ValueError(f"TestPatternSource cannot write {sorted(unknown)}")
        pose = world.pose
        h = expose(radiance_map(self.width, self.height, pose.azimuth_deg), settings)
        stem = f"IMG_{(frame_index % 9999) + 1:04d}"
        truth = {
            "exposure_time_s": settings.exposure_time_s,
            "f_number": settings.f_number,
            "iso": settings.iso,
            "pose": pose.as_dict(),
            "frame_index": frame_index,
        }
        files: list[SimFile] = []
        if "dng" in formats:
            files.append(
                SimFile(
                    f"{stem}.DNG",
                    dng_bytes(h, settings, self.make, self.model),
                    OBJECT_FORMAT["dng"],
                    truth=dict(truth),
                )
            )
        if "jpeg" in formats:
            img8 = np.round(srgb_encode(h) * 255.0).astype(np.uint8)
            _burn_index(img8, frame_index)
            bgr = np.ascontiguousarray(img8[..., ::-1])
            ok, enc = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:
                raise RuntimeError("OpenCV could not encode the test pattern as JPEG")
            jpeg = with_exif(enc.tobytes(), exif_app1(settings, self.make, self.model))
            thumb = None
            if self.thumbnail:
                tw = 160
                th = max(1, round(self.height * tw / self.width))
                small = cv2.resize(bgr, (tw, th), interpolation=cv2.INTER_AREA)
                ok, tenc = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])
                thumb = tenc.tobytes() if ok else None
            files.append(
                SimFile(f"{stem}.JPG", jpeg, OBJECT_FORMAT["jpeg"], truth=truth, thumbnail=thumb)
            )
        return files


__all__ = [
    "CALIBRATION_K",
    "TestPatternSource",
    "dng_bytes",
    "exif_app1",
    "expose",
    "radiance_map",
    "srgb_encode",
    "with_exif",
]
