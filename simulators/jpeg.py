"""JPEG files as a camera writes them: baseline JPEG with an EXIF APP1 segment.

The EXIF block is written by hand (CIPA DC-008-2016, Exif 2.31): the "Exif" marker and two NULs, a
little-endian TIFF header, IFD0 (Make, Model, Orientation, Software, DateTime,
ExifIFDPointer) and the Exif IFD (ExposureTime, FNumber, PhotographicSensitivity,
ExifVersion, DateTimeOriginal, SensitivityType). It replaces the JFIF APP0 segment so
the APP1 directly follows SOI, as the Exif standard requires.
"""

from __future__ import annotations

import struct
from fractions import Fraction

import numpy as np

from simulators.frames import ExposureSettings

_ASCII, _SHORT, _LONG, _RATIONAL, _UNDEFINED = 2, 3, 4, 5, 7
_SIZES = {_ASCII: 1, _SHORT: 2, _LONG: 4, _RATIONAL: 8, _UNDEFINED: 1}


def rational(value: float, *, max_denominator: int = 1_000_000) -> tuple[int, int]:
    """Closest u32 rational to ``value`` (exposure 1/8000 stays exactly 1/8000)."""
    f = Fraction(value).limit_denominator(max_denominator)
    num, den = f.numerator, f.denominator
    while num > 0xFFFFFFFF or den > 0xFFFFFFFF:
        num, den = num // 2, max(1, den // 2)
    return num, den


def _ifd(entries: list[tuple[int, int, object]], start: int) -> tuple[bytes, int]:
    """Serialise one IFD at file offset ``start``; returns bytes and the next-IFD slot."""
    entries = sorted(entries, key=lambda e: e[0])
    n = len(entries)
    head = struct.pack("<H", n)
    data_off = start + 2 + 12 * n + 4
    body = b""
    extra = b""
    for tag, typ, value in entries:
        if typ == _ASCII:
            payload = value.encode("ascii", "replace") + b"\0"  # type: ignore[union-attr]
            count = len(payload)
        elif typ == _UNDEFINED:
            payload = bytes(value)  # type: ignore[arg-type]
            count = len(payload)
        elif typ == _SHORT:
            vals = value if isinstance(value, tuple | list) else (value,)
            payload = struct.pack(f"<{len(vals)}H", *vals)
            count = len(vals)
        elif typ == _LONG:
            vals = value if isinstance(value, tuple | list) else (value,)
            payload = struct.pack(f"<{len(vals)}I", *vals)
            count = len(vals)
        else:  # rational: list of (num, den)
            pairs = value  # type: ignore[assignment]
            payload = b"".join(struct.pack("<II", *p) for p in pairs)  # type: ignore[union-attr]
            count = len(pairs)  # type: ignore[arg-type]
        if len(payload) <= 4:
            body += struct.pack("<HHI", tag, typ, count) + payload.ljust(4, b"\0")
        else:
            off = data_off + len(extra)
            body += struct.pack("<HHII", tag, typ, count, off)
            extra += payload + (b"\0" if len(payload) % 2 else b"")
    return head + body + struct.pack("<I", 0) + extra, start + 2 + 12 * n


def exif_block(
    settings: ExposureSettings,
    *,
    make: str,
    model: str,
    datetime: str = "2026:01:01 12:00:00",
    software: str = "hdrig simulator",
) -> bytes:
    """The TIFF-structured EXIF payload (without the six-byte Exif marker)."""
    ifd0_entries: list[tuple[int, int, object]] = [
        (0x010F, _ASCII, make),
        (0x0110, _ASCII, model),
        (0x0112, _SHORT, 1),
        (0x0131, _ASCII, software),
        (0x0132, _ASCII, datetime),
        (0x8769, _LONG, 0),  # patched below
    ]
    ifd0, _ = _ifd(ifd0_entries, 8)
    exif_start = 8 + len(ifd0)
    ifd0_entries[-1] = (0x8769, _LONG, exif_start)
    ifd0, _ = _ifd(ifd0_entries, 8)
    exif_entries: list[tuple[int, int, object]] = [
        (0x829A, _RATIONAL, [rational(settings.exposure_time_s)]),
        (0x829D, _RATIONAL, [rational(settings.f_number, max_denominator=1000)]),
        (0x8827, _SHORT, min(65535, int(settings.iso))),
        (0x8830, _SHORT, 3),  # SensitivityType: ISO speed
        (0x9000, _UNDEFINED, b"0231"),
        (0x9003, _ASCII, datetime),
    ]
    exif, _ = _ifd(exif_entries, exif_start)
    return b"II*\0" + struct.pack("<I", 8) + ifd0 + exif


def insert_exif(jpeg: bytes, exif: bytes) -> bytes:
    """Put an APP1 Exif segment right after SOI, dropping a JFIF APP0 if present."""
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG stream (no SOI marker)")
    rest = jpeg[2:]
    if rest[:2] == b"\xff\xe0":
        (length,) = struct.unpack(">H", rest[2:4])
        rest = rest[2 + length :]
    payload = b"Exif\0\0" + exif
    if len(payload) + 2 > 0xFFFF:
        raise ValueError("EXIF block too large for one APP1 segment")
    return b"\xff\xd8" + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + rest


def encode_jpeg(
    rgb8: np.ndarray,
    settings: ExposureSettings,
    *,
    make: str,
    model: str,
    quality: int = 95,
) -> bytes:
    """Baseline JPEG of 8-bit RGB (H, W, 3) with EXIF exposure metadata."""
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    # full-resolution chroma (4:4:4) as high-quality camera JPEGs use
    params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb8[..., ::-1]), params)
    if not ok:
        raise ValueError("OpenCV failed to encode the JPEG")
    return insert_exif(buf.tobytes(), exif_block(settings, make=make, model=model))


def thumbnail(rgb8: np.ndarray, *, width: int = 160) -> bytes:
    """A small baseline JPEG (no EXIF) for PTP GetThumb."""
    import cv2

    h, w = rgb8.shape[:2]
    tw = max(1, min(width, w))
    th = max(1, round(h * tw / w))
    small = cv2.resize(np.ascontiguousarray(rgb8), (tw, th), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])
    if not ok:
        raise ValueError("OpenCV failed to encode the thumbnail")
    return buf.tobytes()
