"""Frame sources: row-range access to the frames of a bracket.

The merge walks the image in strips of rows and, for each strip, over every frame, so
it needs only one strip of each frame at a time. A source hands out the channels of
a row range as 2-D arrays (views where possible):

* :class:`ArraySource` wraps an in-memory ``H x W x C`` array;
* :class:`MosaicSource` presents a Bayer mosaic as four half-resolution channels, one
  per CFA site (so per-site black/white levels are per-channel look-up tables and a
  shift by one plane pixel keeps the CFA phase);
* :class:`FileSource` streams scanlines from an image file through OpenImageIO, so
  peak memory does not grow with the number (or size) of frames.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol

import numpy as np

from pipeline.io.errors import ImageReadError


class FrameSource(Protocol):
    """Row-range access to one frame."""

    shape: tuple[int, int, int]  # (rows, columns, channels) in merge coordinates
    dtype: np.dtype

    def channels(self, y0: int, y1: int) -> list[np.ndarray]:
        """Rows ``y0:y1`` of every channel, each a 2-D array of shape (y1 - y0, W)."""
        ...


class ArraySource:
    """An in-memory ``H x W`` or ``H x W x C`` frame."""

    def __init__(self, array: np.ndarray) -> None:
        a = np.asarray(array)
        if a.ndim == 2:
            a = a[:, :, None]
        if a.ndim != 3:
            raise ImageReadError(f"a frame must be H x W or H x W x C, not shape {a.shape}")
        self.array = a
        self.shape = (int(a.shape[0]), int(a.shape[1]), int(a.shape[2]))
        self.dtype = a.dtype

    def channels(self, y0: int, y1: int) -> list[np.ndarray]:
        """Channel views of rows ``y0:y1``."""
        rows = self.array[y0:y1]
        return [rows[:, :, c] for c in range(self.shape[2])]

    def block(self, y0: int, y1: int) -> np.ndarray:
        """Rows ``y0:y1`` as one (h, W, C) array (a view)."""
        return self.array[y0:y1]


class MosaicSource:
    """A 2x2 CFA mosaic seen as four half-resolution channels (site order 00, 01, 10, 11)."""

    def __init__(self, mosaic: np.ndarray) -> None:
        m = np.asarray(mosaic)
        if m.ndim != 2:
            raise ImageReadError(f"a raw mosaic must be 2-D, not shape {m.shape}")
        h, w = (m.shape[0] // 2) * 2, (m.shape[1] // 2) * 2
        self.mosaic = m[:h, :w]
        self.shape = (h // 2, w // 2, 4)
        self.dtype = m.dtype

    def channels(self, y0: int, y1: int) -> list[np.ndarray]:
        """Per-site views of plane rows ``y0:y1``."""
        block = self.mosaic[2 * y0 : 2 * y1]
        return [block[sy::2, sx::2] for sy in (0, 1) for sx in (0, 1)]


class FileSource:
    """Scanline streaming from an image file (PNG, JPEG, TIFF, EXR...) via OpenImageIO.

    Rows must be requested in non-decreasing order of ``y0`` (overlaps are served from
    a small buffer); an earlier request reopens the file.
    """

    def __init__(self, path: str | os.PathLike[str], *, native: bool = True) -> None:
        import OpenImageIO as oiio  # noqa: N813 - the library's own short name

        self.path = Path(path)
        self._oiio = oiio
        self._native = native
        self._open()
        spec = self._inp.spec()
        self.shape = (int(spec.height), int(spec.width), int(spec.nchannels))
        fmt = str(spec.format)
        self.dtype = np.dtype(
            {"uint8": np.uint8, "uint16": np.uint16}.get(fmt, np.float32) if native else np.float32
        )
        self._fmt = fmt if (native and fmt in ("uint8", "uint16")) else "float"
        self._buf = np.empty((0, self.shape[1], self.shape[2]), self.dtype)
        self._buf_y0 = 0

    def _open(self) -> None:
        inp = self._oiio.ImageInput.open(str(self.path))
        if inp is None:
            text = "; ".join(p.strip() for p in self._oiio.geterror().splitlines() if p.strip())
            raise ImageReadError(f"{self.path}: cannot open ({text})")
        self._inp = inp
        self._next = 0

    def _read(self, y0: int, y1: int) -> np.ndarray:
        if y0 < self._next:
            self._inp.close()
            self._open()
        if y0 > self._next:
            self._read(self._next, y0)
        rows = self._inp.read_scanlines(0, 0, y0, y1, 0, 0, self.shape[2], self._fmt)
        if rows is None:
            text = "; ".join(p.strip() for p in self._inp.geterror().splitlines() if p.strip())
            raise ImageReadError(
                f"{self.path}: truncated at row {y0} ({text}); copy it again from the card"
            )
        self._next = y1
        rows = np.asarray(rows, dtype=self.dtype)
        return rows.reshape(y1 - y0, self.shape[1], self.shape[2])

    def channels(self, y0: int, y1: int) -> list[np.ndarray]:
        """Channels of rows ``y0:y1``, read forward from the file."""
        rows = self.block(y0, y1)
        return [rows[:, :, c] for c in range(self.shape[2])]

    def block(self, y0: int, y1: int) -> np.ndarray:
        """Rows ``y0:y1`` as one (h, W, C) array, read forward from the file."""
        b0, b1 = self._buf_y0, self._buf_y0 + self._buf.shape[0]
        if not (b0 <= y0 and y1 <= b1):
            if y0 < b0 or y0 >= b1:
                self._buf, self._buf_y0 = self._read(y0, y1), y0
            else:
                self._buf = np.concatenate([self._buf[y0 - b0 :], self._read(b1, y1)])
                self._buf_y0 = y0
        return self._buf[y0 - self._buf_y0 : y1 - self._buf_y0]

    def close(self) -> None:
        """Close the file."""
        self._inp.close()


__all__ = ["ArraySource", "FileSource", "FrameSource", "MosaicSource"]
