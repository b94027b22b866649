"""Unwrap one mirror-ball view into a world-aligned lat-long map.

Every lat-long pixel's direction is turned into the view's ball pixel by the view's
:class:`~pipeline.probe.models.BallCamera` (inverse mapping), read bilinearly from the
photograph, and divided by the ball's reflectance at that pixel's angle of incidence.
When the lat-long is coarser than the ball (the ball is equal-area: each of its pixels
covers ``4 / R^2`` sr, an angular size of ``2 / R``), the photograph is read from a
``cv2.INTER_AREA`` pyramid at ``lod = log2((pi / H) / (2 / R)) - 0.5`` (trilinear), so
a small preview of a big ball does not alias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.panorama.resample import LOD_BIAS, remap
from pipeline.probe.errors import ProbeConfigError
from pipeline.probe.models import BallCamera
from pipeline.probe.reflectance import Reflectance


@dataclass
class UnwrappedView:
    """One view in lat-long form.

    Attributes
    ----------
    radiance : ndarray, (H, W, C) float32
        Environment radiance (reflectance divided out); 0 where not visible.
    theta : ndarray, (H, W) float32
        Angle of each direction from this view's camera direction, radians.
    visible : ndarray, (H, W) bool
        The direction shows on the ball inside the frame.
    camera : BallCamera
        The geometry used (azimuth included).
    """

    radiance: np.ndarray
    theta: np.ndarray
    visible: np.ndarray
    camera: BallCamera


class _BallImage:
    """The ball's part of a view, cropped, with a lazily built INTER_AREA pyramid."""

    def __init__(self, image: np.ndarray, camera: BallCamera) -> None:
        img = np.asarray(image)
        if img.ndim == 2:
            img = img[..., None]
        h, w = img.shape[:2]
        fit = camera.fit
        pad = 0.08 * fit.radius + 4
        x0 = int(max(0, math.floor(fit.cx - fit.radius - pad)))
        y0 = int(max(0, math.floor(fit.cy - fit.radius - pad)))
        x1 = int(min(w, math.ceil(fit.cx + fit.radius + pad)))
        y1 = int(min(h, math.ceil(fit.cy + fit.radius + pad)))
        if x1 - x0 < 4 or y1 - y0 < 4:
            raise ProbeConfigError(
                f"the ball at ({fit.cx:.0f}, {fit.cy:.0f}) r={fit.radius:.0f} px lies "
                f"outside the {w}x{h} view"
            )
        self.offset = (x0, y0)
        self.full = (w, h)
        # only the ball's crop is cleaned (NaN, Inf and negatives to 0) and kept
        crop = np.asarray(img[y0:y1, x0:x1], np.float32)
        crop = np.where(np.isfinite(crop) & (crop > 0), crop, np.float32(0.0))
        self.levels = [np.ascontiguousarray(crop)]

    def level(self, k: int) -> np.ndarray:
        while len(self.levels) <= k:
            prev = self.levels[-1]
            h, w = prev.shape[:2]
            nxt = cv2.resize(prev, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA)
            self.levels.append(nxt.reshape(nxt.shape[0], nxt.shape[1], -1))
        return self.levels[k]

    def read(self, x: np.ndarray, y: np.ndarray, lod: float) -> np.ndarray:
        """Trilinear read at continuous full-frame coordinates ``(x, y)``."""
        lod = max(0.0, lod)
        k0 = math.floor(lod)
        frac = lod - k0
        out = self._read_level(k0, x, y)
        if frac > 1e-3:
            out = out * (1.0 - frac) + self._read_level(k0 + 1, x, y) * frac
        return out

    def _read_level(self, k: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        lv = self.level(k)
        base = self.levels[0]
        sx = lv.shape[1] / base.shape[1]
        sy = lv.shape[0] / base.shape[0]
        col = (x - self.offset[0]) * sx - 0.5
        row = (y - self.offset[1]) * sy - 0.5
        return remap(lv, col, row)


def unwrap_view(
    image: np.ndarray | None,
    camera: BallCamera,
    size: tuple[int, int],
    *,
    reflectance: Reflectance | None = None,
    area_filter: bool = True,
    rows_per_chunk: int = 256,
    ball: _BallImage | None = None,
) -> UnwrappedView:
    """Lat-long ``size = (W, H)`` map of what one view's ball shows.

    Parameters
    ----------
    image : ndarray, (H, W, C), or None
        The view (linear HDR radiance); None when ``ball`` is given.
    camera : BallCamera
        Its geometry, azimuth included.
    size : (int, int)
        Lat-long width and height.
    reflectance : Reflectance, optional
        Ball reflectance to divide out (default: none, i.e. a perfect mirror).
    area_filter : bool
        Read from the pyramid when the map is coarser than the ball.
    rows_per_chunk : int
        Rows computed at once (bounds memory on big maps).
    ball : optional
        A prepared ball image (reused across calls by :func:`pipeline.probe.unwrap_probe`).
    """
    w, h = size
    if w < 2 or h < 1:
        raise ProbeConfigError(f"lat-long size must be at least 2x1, got {w}x{h}")
    if ball is None:
        if image is None:
            raise ProbeConfigError("unwrap_view needs the view image (or a prepared ball)")
        ball = _BallImage(image, camera)
    chans = ball.levels[0].shape[2]
    lod = math.log2(max((math.pi / h) * camera.fit.radius / 2.0, 1e-9)) - LOD_BIAS
    lod = lod if area_filter else 0.0
    rad = np.zeros((h, w, chans), np.float32)
    theta = np.zeros((h, w), np.float32)
    visible = np.zeros((h, w), bool)
    fw, fh = ball.full
    tmax = camera.theta_max
    for r0 in range(0, h, rows_per_chunk):
        r1 = min(h, r0 + rows_per_chunk)
        d = _rows_directions(w, h, r0, r1)
        x, y, th, cos_i = camera.world_to_pixel(d)
        vis = (th < tmax - 1e-6) & (x >= 0) & (x <= fw) & (y >= 0) & (y <= fh)
        vals = ball.read(x, y, lod)
        if reflectance is not None:
            vals = vals / np.maximum(reflectance(cos_i), 1e-3)
        rad[r0:r1] = np.where(vis[..., None], vals, 0.0)
        theta[r0:r1] = th
        visible[r0:r1] = vis
    return UnwrappedView(rad, theta, visible, camera)


def _rows_directions(w: int, h: int, r0: int, r1: int) -> np.ndarray:
    u = (np.arange(w, dtype=np.float64) + 0.5) / w
    v = (np.arange(r0, r1, dtype=np.float64) + 0.5) / h
    phi = (u - 0.5) * 2 * np.pi
    th = v * np.pi
    st = np.sin(th)[:, None]
    return np.stack(
        [st * np.sin(phi)[None, :], np.broadcast_to(np.cos(th)[:, None], (r1 - r0, w)),
         -st * np.cos(phi)[None, :]], axis=-1
    )  # fmt: skip


__all__ = ["UnwrappedView", "unwrap_view"]
