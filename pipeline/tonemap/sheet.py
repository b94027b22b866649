"""Contact sheet: one image tone-mapped by every operator at a few parameter settings.

Each row is one operator, each column one setting; every thumbnail carries a label with
the operator name and the parameters that differ from its defaults. The sheet is an
8-bit sRGB array; writing it is the caller's business.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pipeline.tonemap.common import TonemapParameterError, sanitize, to_srgb8

#: (operator, parameters) in sheet order: rows by operator, columns by setting.
SHEET_VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("linear", {"exposure": -2.0}),
    ("linear", {}),
    ("linear", {"exposure": 2.0}),
    ("log", {"contrast": 1e2}),
    ("log", {}),
    ("log", {"contrast": 1e6}),
    ("sqrt", {"exposure": -1.0}),
    ("sqrt", {}),
    ("sqrt", {"exposure": 1.0}),
    ("photoreceptor", {"f": -2.0}),
    ("photoreceptor", {}),
    ("photoreceptor", {"f": 2.0}),
    ("reinhard-global", {"key": 0.09}),
    ("reinhard-global", {}),
    ("reinhard-global", {"key": 0.36}),
    ("reinhard-local", {"key": 0.09}),
    ("reinhard-local", {}),
    ("reinhard-local", {"key": 0.36}),
    ("durand", {"target_contrast": 3.0}),
    ("durand", {}),
    ("durand", {"target_contrast": 10.0}),
    ("retinex", {}),
    ("retinex", {"mode": "channels"}),
    ("retinex", {"low": 0.1, "high": 99.9}),
    ("mertens", {"step_ev": 1.0}),
    ("mertens", {}),
    ("mertens", {"step_ev": 3.0}),
    ("bloom", {"strength": 0.01}),
    ("bloom", {}),
    ("bloom", {"strength": 0.2}),
)

_LABEL_HEIGHT = 22


def label_for(method: str, params: dict[str, Any]) -> str:
    """``"durand target_contrast=3"``; ``"durand (defaults)"`` without parameters."""
    if not params:
        return f"{method} (defaults)"
    return (
        method
        + " "
        + " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
    )


def _draw_label(tile: np.ndarray, text: str) -> None:
    import cv2

    width = tile.shape[1]
    scale = 0.45
    (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    if tw > width - 8:
        scale *= (width - 8) / tw
    cv2.putText(
        tile,
        text,
        (4, tile.shape[0] - 7),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (235, 235, 235),
        1,
        cv2.LINE_AA,
    )


def contact_sheet(
    image: np.ndarray,
    variants: tuple[tuple[str, dict[str, Any]], ...] = SHEET_VARIANTS,
    *,
    thumb_width: int = 320,
    columns: int = 3,
) -> np.ndarray:
    """Render the contact sheet of ``image`` (scene-linear) as uint8 sRGB ``H x W x 3``.

    Parameters
    ----------
    image : ndarray
        HDR radiance (any shape :func:`sanitize` accepts).
    variants : tuple of (operator, params)
        What to show, row-major.
    thumb_width : int
        Width of each thumbnail in pixels; the image is area-downsampled to it first, so
        operators with sizes in pixels see the thumbnail, not the full frame.
    columns : int
        Thumbnails per row.
    """
    import cv2

    from pipeline.tonemap import tonemap

    if thumb_width < 16 or columns < 1:
        raise TonemapParameterError(
            f"thumb_width must be >= 16 and columns >= 1, got {thumb_width}, {columns}"
        )
    rgb = sanitize(image)
    h, w = rgb.shape[:2]
    th = max(1, round(h * thumb_width / w))
    thumb = cv2.resize(rgb, (thumb_width, th), interpolation=cv2.INTER_AREA)
    rows = math.ceil(len(variants) / columns)
    cell_h = th + _LABEL_HEIGHT
    sheet = np.full((rows * cell_h, columns * thumb_width, 3), 24, dtype=np.uint8)
    for i, (method, params) in enumerate(variants):
        r, c = divmod(i, columns)
        tile = np.full((cell_h, thumb_width, 3), 24, dtype=np.uint8)
        tile[:th] = to_srgb8(tonemap(thumb, method, **params))
        _draw_label(tile, label_for(method, params))
        sheet[r * cell_h : (r + 1) * cell_h, c * thumb_width : (c + 1) * thumb_width] = tile
    return sheet
