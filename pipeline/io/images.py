"""Read and write images through OpenImageIO.

Readers return float32 ``H x W x C`` arrays plus an :class:`ImageMeta`. Integer files
(8- or 16-bit PNG, JPEG, TIFF) are scaled to ``[0, 1]`` (code / (2**bits - 1)); the
original code values are available through :func:`read_codes`, which the response
solvers use. Float files (OpenEXR, Radiance RGBE, float TIFF) are returned as stored.

Writers choose the file format from the extension:

========================  ===============================================
``.exr``                  OpenEXR, half (``half=True``) or float, ZIP (zlib level 1)
``.hdr`` / ``.rgbe``      Radiance RGBE (run-length encoded)
``.tif`` / ``.tiff``      32-bit float TIFF (or 8/16-bit with ``bits=``)
``.png``                  8- or 16-bit (``bits=16``), values clipped to [0, 1]
``.jpg`` / ``.jpeg``      8-bit, values clipped to [0, 1]
========================  ===============================================

Every write goes to a temporary file in the target directory and is renamed into
place, so an interrupted or failed write never destroys an existing file.
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io.errors import (
    HalfOverflowWarning,
    ImageReadError,
    ImageReadWarning,
    ImageWriteError,
)

#: Largest finite float16 value.
HALF_MAX = 65504.0

#: Rec. 709 / sRGB primaries and D65 white: (xr, yr, xg, yg, xb, yb, xw, yw).
REC709_CHROMATICITIES = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)

#: linear Rec. 709 / sRGB (D65) -> CIE XYZ, IEC 61966-2-1:1999
XYZ_FROM_REC709 = np.array(
    [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ]
)

_FLOAT_EXT = {".exr", ".hdr", ".rgbe", ".pic", ".tif", ".tiff", ".pfm"}
_INT_EXT = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".ppm", ".pgm", ".bmp"}
_WRITE_EXT = {".exr", ".hdr", ".rgbe", ".tif", ".tiff", ".png", ".jpg", ".jpeg"}


@dataclass
class ImageMeta:
    """What is known about an image besides its pixels.

    Attributes
    ----------
    exposure_time : float or None
        Shutter time in seconds (EXIF ExposureTime / EXR ``expTime``).
    f_number : float or None
        Aperture as an f-number (EXIF FNumber / EXR ``aperture``).
    iso : float or None
        ISO speed (EXIF PhotographicSensitivity / ISOSpeedRatings / EXR ``isoSpeed``).
    make, model : str or None
        Camera maker and model.
    bits : int
        Bits per stored sample: 8 or 16 for integer files, 16 (half) or 32 (float).
    is_float : bool
        True when the file stores floating-point samples (linear radiance).
    channels : tuple of str
        Channel names as stored (``("R", "G", "B")``, plus e.g. ``"confidence"``).
    chromaticities : tuple of 8 floats or None
        CIE xy of the red, green, blue primaries and white.
    path : str or None
        The file the image came from.
    extra : dict
        Every other attribute the file carries (name -> value).
    """

    exposure_time: float | None = None
    f_number: float | None = None
    iso: float | None = None
    make: str | None = None
    model: str | None = None
    bits: int = 32
    is_float: bool = True
    channels: tuple[str, ...] = ("R", "G", "B")
    chromaticities: tuple[float, ...] | None = None
    path: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def code_max(self) -> int:
        """Largest code value of an integer file (255, 65535); 1 for float files."""
        return 1 if self.is_float else (1 << self.bits) - 1


def _oiio():
    try:
        import OpenImageIO as oiio  # noqa: N813 - the library's own short name
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImageReadError("OpenImageIO is not installed: pip install OpenImageIO") from exc
    return oiio


def _positive(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def _meta_from_spec(spec: Any, path: str) -> ImageMeta:
    fmt = str(spec.format)
    is_float = fmt in ("half", "float", "double")
    if fmt == "half":
        bits = 16
    elif fmt in ("float", "double"):
        bits = 32
    else:
        bits = int(spec.get_int_attribute("oiio:BitsPerSample", 0)) or (
            8 if fmt in ("uint8", "int8") else 16
        )
    extra: dict[str, Any] = {}
    for attrib in spec.extra_attribs:
        try:
            extra[attrib.name] = attrib.value
        except Exception:  # some attribute types have no Python value
            continue
    iso = None
    for key in ("Exif:PhotographicSensitivity", "Exif:ISOSpeedRatings", "isoSpeed"):
        iso = _positive(extra.get(key))
        if iso is not None:
            break
    chroma = extra.get("chromaticities")
    return ImageMeta(
        exposure_time=_positive(extra.get("ExposureTime")),
        f_number=_positive(extra.get("FNumber")),
        iso=iso,
        make=extra.get("Make") or None,
        model=extra.get("Model") or None,
        bits=bits,
        is_float=is_float,
        channels=tuple(spec.channelnames),
        chromaticities=tuple(float(c) for c in chroma) if chroma is not None else None,
        path=path,
        extra=extra,
    )


def _one_line(message: str) -> str:
    """A decoder's message on one line (libpng and libtiff report over several)."""
    parts = [p.strip() for p in str(message).splitlines() if p.strip()]
    return "; ".join(dict.fromkeys(parts))


def _open_input(path: Path):
    oiio = _oiio()
    if not path.is_file():
        raise ImageReadError(f"{path}: no such image file")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        message = oiio.geterror() or "unknown format"
        return None, message
    return inp, ""


#: decoder messages that mean pixels are missing (libjpeg fills them with grey, libpng and
#: libtiff stop early): the image is refused rather than merged with invented data
_TRUNCATED = ("premature end", "truncat", "unexpected end", "read error", "short read")


def _check_decoder_complaints(path: Path, message: str) -> None:
    """Refuse a truncated image; warn about a decodable one the decoder complained of."""
    text = _one_line(message)
    if not text:
        return
    if any(key in text.lower() for key in _TRUNCATED):
        raise ImageReadError(
            f"{path}: the file is truncated ({text}); copy it again from the card or camera"
        )
    warnings.warn(f"{path}: the decoder reported: {text}", ImageReadWarning, stacklevel=3)


def _read_raw_pixels(path: Path, fmt: str) -> tuple[np.ndarray, ImageMeta]:
    """Read the first subimage at its native or requested sample format."""
    if path.suffix.lower() in (".hdr", ".rgbe", ".pic"):
        from pipeline.io.radiance import needs_repair, read_repaired

        if needs_repair(path):
            return read_repaired(path, _read_raw_pixels, fmt)
    inp, message = _open_input(path)
    if inp is None:
        raise ImageReadError(f"{path}: cannot open as an image ({_one_line(message)})")
    try:
        spec = inp.spec()
        meta = _meta_from_spec(spec, str(path))
        pixels = inp.read_image(0, 0, 0, spec.nchannels, fmt)
        if pixels is None:
            text = _one_line(inp.geterror())
            if any(key in text.lower() for key in (*_TRUNCATED, "end of file")):
                raise ImageReadError(
                    f"{path}: the file is truncated ({text}); copy it again from the card or camera"
                )
            raise ImageReadError(f"{path}: corrupt image ({text})")
        _check_decoder_complaints(path, inp.geterror())
    finally:
        inp.close()
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    return pixels, meta


def read_image(path: str | os.PathLike[str]) -> tuple[np.ndarray, ImageMeta]:
    """Read an image file as float32 ``H x W x C``.

    Parameters
    ----------
    path : path-like
        Any format OpenImageIO reads (EXR, HDR, TIFF, PNG, JPEG, PPM, ...). Radiance
        files with CRLF line ends or junk before ``#?RADIANCE`` are repaired on the fly.

    Returns
    -------
    image : ndarray, float32, shape (H, W, C)
        Linear values for float files; ``code / code_max`` in [0, 1] for integer files.
    meta : ImageMeta
        Exposure, camera and format metadata.

    Raises
    ------
    ImageReadError
        If the file is missing, not an image, or truncated.
    """
    path = Path(path)
    pixels, meta = _read_raw_pixels(path, "float")
    image = np.ascontiguousarray(pixels, dtype=np.float32)
    return image, meta


def read_meta(path: str | os.PathLike[str]) -> ImageMeta:
    """An image's metadata from its header, without decoding its pixels.

    Raises
    ------
    ImageReadError
        If the file is missing or not an image.
    """
    path = Path(path)
    inp, message = _open_input(path)
    if inp is None:
        raise ImageReadError(f"{path}: cannot open as an image ({_one_line(message)})")
    try:
        return _meta_from_spec(inp.spec(), str(path))
    finally:
        inp.close()


def read_codes(path: str | os.PathLike[str]) -> tuple[np.ndarray, ImageMeta]:
    """Read an integer image as its stored code values (uint8 or uint16, ``H x W x C``).

    Raises
    ------
    ImageReadError
        If the file stores floating-point samples (it has no code values) or cannot be read.
    """
    path = Path(path)
    inp, message = _open_input(path)
    if inp is None:
        raise ImageReadError(f"{path}: cannot open as an image ({_one_line(message)})")
    inp.close()
    pixels, meta = _read_raw_pixels(path, "")
    if meta.is_float:
        raise ImageReadError(f"{path}: stores float samples, not code values")
    if pixels.dtype not in (np.uint8, np.uint16):
        pixels = pixels.astype(np.uint16 if meta.bits > 8 else np.uint8)
    if 8 < meta.bits < 16 and pixels.dtype == np.uint16 and int(pixels.max()) > meta.code_max:
        # OIIO may rescale e.g. 12-bit TIFF to the full uint16 range; undo it.
        scale = meta.code_max / 65535.0
        pixels = np.rint(pixels.astype(np.float64) * scale).astype(np.uint16)
    return np.ascontiguousarray(pixels), meta


# ----------------------------------------------------------------------------- writing


def _check_finite(image: np.ndarray, path: Path) -> None:
    if not np.isfinite(image).all():
        bad = int(np.count_nonzero(~np.isfinite(image)))
        raise ImageWriteError(
            f"{path}: refusing to write {bad} NaN/Inf samples; the stage that produced "
            "this image must resolve them (see its mask)"
        )


def _as_hwc(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise ImageWriteError(f"expected an H x W x C image, got shape {image.shape}")
    return image


def _channel_names(nchannels: int) -> list[str]:
    return {1: ["Y"], 2: ["Y", "A"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}.get(
        nchannels, [f"C{i}" for i in range(nchannels)]
    )


def _file_mode() -> int:
    """Mode for new files: what ``open()`` would give under the process umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_image(
    path: str | os.PathLike[str],
    image: np.ndarray,
    *,
    meta: ImageMeta | None = None,
    half: bool = False,
    confidence: np.ndarray | None = None,
    bits: int | None = None,
    quality: int = 95,
) -> Path:
    """Write an image, choosing the format by extension (see the module table).

    Parameters
    ----------
    path : path-like
        Target file; its extension selects the format.
    image : ndarray, shape (H, W) or (H, W, C)
        Linear float values (HDR formats) or values in [0, 1] (PNG/JPEG/integer TIFF).
        Integer arrays are taken as code values of their dtype's range.
    meta : ImageMeta, optional
        Exposure time, f-number, ISO, make/model and chromaticities to record
        (EXR ``expTime``/``aperture``/``isoSpeed``/``chromaticities``; EXIF otherwise).
        Rec. 709 chromaticities are written to EXR when none are given.
    half : bool
        EXR only: store half floats. Finite values beyond +-65504 are clamped with a
        :class:`HalfOverflowWarning` (half would turn them into Inf).
    confidence : ndarray, shape (H, W), optional
        EXR (and float TIFF) only: appended as an extra channel named ``confidence``
        (stored as half in a float EXR: a weight in [0, 1] needs no more).
    bits : {8, 16, 32}, optional
        Sample size for PNG (8/16) and TIFF (8/16/32); default 8 for PNG/JPEG, 32 TIFF.
    quality : int
        JPEG quality, 1..100.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ImageWriteError
        On an unknown extension, a bad shape, NaN/Inf samples, or a failed write
        (an existing file at ``path`` is left as it was).
    """
    oiio = _oiio()
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in _WRITE_EXT:
        raise ImageWriteError(
            f"{path}: unknown image extension {ext!r}; use one of {sorted(_WRITE_EXT)}"
        )
    image = _as_hwc(image)
    integer_input = np.issubdtype(image.dtype, np.integer)
    if integer_input:
        code_max = float(np.iinfo(image.dtype).max)
        pixels = image.astype(np.float32) / code_max
    else:
        pixels = image.astype(np.float32, copy=False)
    _check_finite(pixels, path)
    names = _channel_names(pixels.shape[2])
    if confidence is not None:
        if ext not in (".exr", ".tif", ".tiff"):
            raise ImageWriteError(f"{path}: a confidence channel needs EXR or TIFF output")
        conf = np.asarray(confidence, dtype=np.float32)
        if conf.shape != pixels.shape[:2]:
            raise ImageWriteError(
                f"{path}: confidence shape {conf.shape} does not match image {pixels.shape[:2]}"
            )
        _check_finite(conf, path)
        pixels = np.concatenate([pixels, conf[:, :, None]], axis=2)
        names = [*names, "confidence"]

    if ext == ".exr":
        fmt = "half" if half else "float"
        if half:
            over = np.abs(pixels) > HALF_MAX
            if over.any():
                warnings.warn(
                    f"{path}: {int(over.sum())} samples beyond the float16 range "
                    f"(max |v| = {float(np.abs(pixels).max()):.4g}) clamped to +-{HALF_MAX}; "
                    "write with half=False to keep them",
                    HalfOverflowWarning,
                    stacklevel=2,
                )
                pixels = np.clip(pixels, -HALF_MAX, HALF_MAX)
    elif ext in (".hdr", ".rgbe"):
        fmt = "float"
        if pixels.shape[2] not in (1, 3):
            raise ImageWriteError(f"{path}: Radiance RGBE stores 1 or 3 channels, not {len(names)}")
        if (pixels < 0).any():
            warnings.warn(
                f"{path}: negative values clamped to 0 (RGBE cannot store them)",
                RuntimeWarning,
                stacklevel=2,
            )
            pixels = np.maximum(pixels, 0.0)
    elif ext in (".tif", ".tiff"):
        fmt = {None: "float", 32: "float", 16: "uint16", 8: "uint8"}.get(bits)
        if fmt is None:
            raise ImageWriteError(f"{path}: TIFF bits must be 8, 16 or 32, not {bits}")
    elif ext == ".png":
        fmt = {None: "uint8", 8: "uint8", 16: "uint16"}.get(bits)
        if fmt is None:
            raise ImageWriteError(f"{path}: PNG bits must be 8 or 16, not {bits}")
    else:  # JPEG
        if bits not in (None, 8):
            raise ImageWriteError(f"{path}: JPEG stores 8 bits only")
        fmt = "uint8"
    if fmt in ("uint8", "uint16"):
        pixels = np.clip(pixels, 0.0, 1.0)

    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], fmt)
    spec.channelnames = tuple(names)
    if "A" in names:
        spec.alpha_channel = names.index("A")
    if ext == ".exr":
        # zlib level 1: files 1% larger than level 6, written about twice as fast
        spec.attribute("compression", "zip:1")
        # an empty DateTime keeps OpenImageIO from stamping the write time: the same
        # pixels and metadata give the same bytes (reruns and workers agree bit for bit)
        spec.attribute("DateTime", "")
        if confidence is not None and fmt == "float":  # a weight in [0, 1]: half is plenty
            spec.channelformats = tuple([oiio.FLOAT] * (len(names) - 1) + [oiio.HALF])
    if ext in (".jpg", ".jpeg"):
        spec.attribute("Compression", f"jpeg:{int(quality)}")
    _apply_meta(spec, meta, oiio, exr=ext == ".exr")

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=ext, dir=path.parent)
    os.fchmod(fd, _file_mode())  # mkstemp's 0600 would hide outputs from other users
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise ImageWriteError(f"{path}: cannot open for writing ({oiio.geterror().strip()})")
        ok = out.write_image(np.ascontiguousarray(pixels, dtype=np.float32))
        err = out.geterror()
        out.close()
        if not ok:
            raise ImageWriteError(f"{path}: write failed ({err.strip()})")
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise ImageWriteError(f"{path}: write failed ({exc})") from exc
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _apply_meta(spec: Any, meta: ImageMeta | None, oiio: Any, *, exr: bool) -> None:
    chroma = REC709_CHROMATICITIES
    if meta is not None:
        if meta.exposure_time:
            spec.attribute("ExposureTime", float(meta.exposure_time))
        if meta.f_number:
            spec.attribute("FNumber", float(meta.f_number))
        if meta.iso:
            spec.attribute("Exif:ISOSpeedRatings", round(meta.iso))
        if meta.make:
            spec.attribute("Make", str(meta.make))
        if meta.model:
            spec.attribute("Model", str(meta.model))
        if meta.chromaticities is not None:
            chroma = tuple(float(c) for c in meta.chromaticities)
    if exr:
        spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), chroma)


__all__ = [
    "HALF_MAX",
    "REC709_CHROMATICITIES",
    "XYZ_FROM_REC709",
    "ImageMeta",
    "read_codes",
    "read_image",
    "read_meta",
    "write_image",
]
