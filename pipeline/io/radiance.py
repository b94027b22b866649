"""Repair real-world Radiance RGBE headers before OpenImageIO reads them.

Radiance files found in the wild (Greg Ward's format, *Graphics Gems II*, "Real Pixels")
often break the strict header grammar that readers expect: CRLF line ends written on
Windows, or a stray line (a blank line, a comment, a byte-order mark) before the
``#?RADIANCE`` / ``#?RGBE`` magic. The pixel data after the resolution line
(``-Y H +X W``) is untouched; only the text header is normalised into a temporary file.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.io.errors import ImageReadError

_MAGIC = re.compile(rb"#\?(RADIANCE|RGBE)")
_RESOLUTION = re.compile(rb"[-+][XY] +\d+ +[-+][XY] +\d+")
_HEADER_SCAN = 64 * 1024


def _split_header(data: bytes, path: Path) -> tuple[bytes, bytes]:
    """Return (normalised header ending in the resolution line + LF, pixel bytes)."""
    magic = _MAGIC.search(data[:_HEADER_SCAN])
    if magic is None:
        raise ImageReadError(f"{path}: no '#?RADIANCE' header; not a Radiance RGBE file")
    pos = magic.start()
    lines: list[bytes] = []
    while True:
        end = data.find(b"\n", pos)
        if end < 0 or end - pos > 4096:
            raise ImageReadError(f"{path}: Radiance header has no resolution line")
        line = data[pos:end].rstrip(b"\r")
        pos = end + 1
        if _RESOLUTION.fullmatch(line.strip()):
            lines.append(line.strip())
            break
        lines.append(line)
    # Exactly one blank line separates the variables from the resolution line.
    body = [ln for ln in lines[:-1] if ln.strip()]
    header = b"\n".join([*body, b"", lines[-1]]) + b"\n"
    return header, data[pos:]


def needs_repair(path: Path) -> bool:
    """True when the file's header is not already in the strict form."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEADER_SCAN)
    except OSError as exc:
        raise ImageReadError(f"{path}: cannot read ({exc})") from exc
    if not head.startswith(b"#?"):
        return True
    cut = _RESOLUTION.search(head)
    return cut is None or b"\r" in head[: cut.end() + 2]


def read_repaired(
    path: Path, reader: Callable[[Path, str], tuple[Any, Any]], fmt: str
) -> tuple[Any, Any]:
    """Normalise the header into a temporary file and read that with ``reader``."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ImageReadError(f"{path}: cannot read ({exc})") from exc
    header, pixels = _split_header(data, path)
    fd, tmp = tempfile.mkstemp(suffix=".hdr")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(header + pixels)
        image, meta = reader(Path(tmp), fmt)
    finally:
        os.unlink(tmp)
    meta.path = str(path)
    meta.extra["hdrig:repaired_header"] = True
    return image, meta


__all__ = ["needs_repair", "read_repaired"]
