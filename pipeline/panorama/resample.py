"""Resampling between lat-long, cube, angular and mirror-ball maps.

Every conversion is "pull": the target's pixel centres are turned into world
directions (:mod:`pipeline.panorama.conventions`), each direction into source pixel
coordinates, and the source is read by bilinear interpolation with :func:`cv2.remap`
(float32, HDR values untouched). Seams never see a border: each source level is padded
by one pixel taken from across the seam (lat-long columns wrap, the rows beyond a pole
are the pole rows turned by 180 degrees, cube faces get their neighbours' texels, disc
maps are extended radially past the rim).

Area filtering when shrinking is trilinear mip-mapping (Williams 1983, "Pyramidal
parametrics"): the source is reduced by halves with :data:`cv2.INTER_AREA` (an exact box
filter for halving), and each target pixel reads the two levels around
``lod = log2(footprint_target / footprint_source) - 0.5`` and blends them, where a
footprint is a pixel's largest angular extent at that place on the sphere. The bias of
one half level keeps plain bilinear reads (whose tent already spans two texels) until a
target pixel covers more than sqrt(2) source pixels, so same-size conversions stay sharp.

The remap maps of the last ``PLAN_CACHE_SIZE`` conversions (keyed by source kind and
level sizes, target kind and size, filter) are kept, as py360convert keeps its grids:
converting many maps of one size pays the direction arithmetic once.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.panorama import conventions as cv
from pipeline.panorama.conventions import ConventionError

#: lod bias (levels): bilinear reads are used until a target pixel spans sqrt(2) texels
LOD_BIAS = 0.5
#: ball footprints near the rim are clamped at this cos(theta / 2)
_BALL_RIM_COS = 0.02


def _as_hwc(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.float32:
        image = image.astype(np.float32)
    if not np.all(np.isfinite(image)):
        image = np.nan_to_num(image, nan=0.0, posinf=0.0, neginf=0.0)
    return image


def remap(image: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear read of ``image`` at index coordinates ``(col, row)`` (border replicated).

    ``col`` and ``row`` may have any shape; the result has that shape plus the channels.
    Maps larger than OpenCV's 32767-element limit per side are split into chunks.
    """
    shape = np.shape(col)
    chans = image.shape[2:] if image.ndim == 3 else ()
    if len(shape) == 2 and max(shape) < 32767:
        out = cv2.remap(
            image,
            np.ascontiguousarray(col, dtype=np.float32),
            np.ascontiguousarray(row, dtype=np.float32),
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return out.reshape(*shape, *chans)
    mx = np.ascontiguousarray(np.reshape(col, (-1,)), dtype=np.float32)
    my = np.ascontiguousarray(np.reshape(row, (-1,)), dtype=np.float32)
    n = mx.size
    # remap wants 2-D maps; lay the points out as rows of at most 4096
    width = 4096 if n >= 4096 else max(n, 1)
    rows = -(-n // width)
    pad = rows * width - n
    if pad:
        mx = np.concatenate([mx, np.zeros(pad, np.float32)])
        my = np.concatenate([my, np.zeros(pad, np.float32)])
    out = cv2.remap(
        image,
        mx.reshape(rows, width),
        my.reshape(rows, width),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    out = out.reshape(rows * width, *chans)[:n]
    return out.reshape(*shape, *chans)


# ----------------------------------------------------------------------------- footprints
def footprint(kind: str, size: int, coords: tuple[np.ndarray, ...]) -> np.ndarray:
    """Largest angular extent (radians) of a map pixel at normalised map coordinates.

    ``coords`` are ``(u, v)`` for lat-long (``size`` = height, width = 2 height assumed
    for the azimuthal term via ``2 pi sin(theta) / W`` with ``W = 2 H``), ``(s, t)`` for
    a cube face, ``(a, b)`` for a disc map.
    """
    if kind == "latlong":
        # pi / H along v; the azimuthal extent is smaller except near the equator, never
        # larger: use the constant, which is the map's true (isotropic) resolution
        return np.full(np.shape(coords[0]), np.pi / size, np.float32)
    if kind == "cube":
        sc = 2.0 * coords[0] - 1.0
        tc = 2.0 * coords[1] - 1.0
        return ((2.0 / size) / (1.0 + sc * sc + tc * tc) ** 0.75).astype(np.float32)
    if kind == "angular":
        return np.full(np.shape(coords[0]), 2.0 * np.pi / size, np.float32)
    if kind == "ball":
        r2 = np.minimum(coords[0] ** 2 + coords[1] ** 2, 1.0)
        c = np.maximum(np.sqrt(1.0 - r2), _BALL_RIM_COS)  # cos(theta/2) = sqrt(1 - r^2)
        return ((4.0 / size) / c).astype(np.float32)
    raise ConventionError(f"unknown map kind {kind!r}; expected one of {cv.MAP_KINDS}")


# ----------------------------------------------------------------------------- source maps
@dataclass
class _Level:
    image: np.ndarray  # padded by one pixel (cube: six padded faces stacked vertically)
    size: tuple[int, int]  # (width, height) of the unpadded level (cube: (N, N))


class SourceMap:
    """A map ready to be read in any direction: padded mip levels of one image.

    Parameters
    ----------
    image : ndarray
        Lat-long ``(H, W, C)``, cube faces ``(6, N, N, C)`` or a cube layout image, or an
        ``S x S`` disc map (ball or angular).
    kind : {"latlong", "cube", "angular", "ball"}
    layout : str, optional
        Cube layout of ``image`` when it is not already ``(6, N, N, C)``.
    levels : int
        Most mip levels to build (1 = no area filtering).
    """

    def __init__(
        self, image: np.ndarray, kind: str, *, layout: str | None = None, levels: int = 16
    ) -> None:
        if kind not in cv.MAP_KINDS:
            raise ConventionError(f"unknown map kind {kind!r}; expected one of {cv.MAP_KINDS}")
        self.kind = kind
        image = _as_hwc(image)
        if kind == "cube":
            image = cv.layout_to_faces(image, layout)
            if image.ndim == 3:
                image = image[..., None]
        elif image.ndim == 2:
            image = image[..., None]
        if kind in ("ball", "angular"):
            if image.shape[0] != image.shape[1]:
                raise ConventionError(
                    f"a {kind} map must be square, got {image.shape[1]}x{image.shape[0]}"
                )
            image = _extend_disc(image)
        self.channels = image.shape[-1]
        self.levels: list[_Level] = []
        cur = image
        for k in range(max(1, levels)):
            self.levels.append(self._pad(cur))
            w, h = self.levels[-1].size
            if min(w, h) <= 2 or k == levels - 1:
                break
            cur = self._halve(cur)

    # -- building
    def _halve(self, img: np.ndarray) -> np.ndarray:
        def half(a: np.ndarray) -> np.ndarray:
            h, w = a.shape[:2]
            out = cv2.resize(a, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA)
            return out.reshape(out.shape[0], out.shape[1], -1)

        if self.kind == "cube":
            return np.stack([half(f) for f in img])
        return half(img)

    def _pad(self, img: np.ndarray) -> _Level:
        if self.kind == "latlong":
            h, w = img.shape[:2]
            p = np.empty((h + 2, w + 2, img.shape[2]), np.float32)
            p[1:-1, 1:-1] = img
            p[1:-1, 0] = img[:, -1]
            p[1:-1, -1] = img[:, 0]
            # across a pole: the same row seen from the other side (azimuth + 180)
            top = np.roll(img[0], w // 2, axis=0)
            bot = np.roll(img[-1], w // 2, axis=0)
            p[0, 1:-1], p[-1, 1:-1] = top, bot
            p[0, 0], p[0, -1], p[-1, 0], p[-1, -1] = top[-1], top[0], bot[-1], bot[0]
            return _Level(p, (w, h))
        if self.kind == "cube":
            n = img.shape[1]
            atlas = np.concatenate(
                [cv2.copyMakeBorder(f, 1, 1, 1, 1, cv2.BORDER_REPLICATE).reshape(
                    n + 2, n + 2, -1) for f in img]
            )  # fmt: skip
            # texel centres of the one-pixel ring around each face, on its plane extended
            idx = np.arange(-1, n + 1)
            ring = np.zeros((n + 2, n + 2), bool)
            ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
            rr, cc = np.nonzero(ring)
            s = (idx[cc] + 0.5) / n
            t = (idx[rr] + 0.5) / n
            for k in range(6):
                d = cv.cube_to_dir(np.full(s.shape, k), s, t)
                face, s2, t2 = cv.dir_to_cube(d)
                # clamp inside the neighbour face so the read never touches its own ring
                col = np.clip(s2 * n - 0.5, 0, n - 1) + 1
                row = np.clip(t2 * n - 0.5, 0, n - 1) + 1 + face * (n + 2)
                vals = remap(atlas, col, row)
                atlas[rr + k * (n + 2), cc] = vals.reshape(len(rr), -1)
            return _Level(atlas, (n, n))
        s = img.shape[0]
        p = cv2.copyMakeBorder(img, 1, 1, 1, 1, cv2.BORDER_REPLICATE).reshape(s + 2, s + 2, -1)
        return _Level(p, (s, s))

    # -- reading
    def coords(self, dirs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Normalised source coordinates of directions (see :func:`footprint`)."""
        if self.kind == "latlong":
            return cv.dir_to_latlong_uv(dirs)
        if self.kind == "cube":
            face, s, t = cv.dir_to_cube(dirs)
            return s, t, face
        return cv.dir_to_disc_ab(dirs, self.kind)

    def footprint(self, coords: tuple[np.ndarray, ...]) -> np.ndarray:
        """Angular extent of a level-0 source pixel at ``coords``."""
        h = self.levels[0].size[1]
        return footprint(self.kind, h, coords[:2])

    def _level_px(self, level: int, coords: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        lv = self.levels[level]
        w, h = lv.size
        if self.kind == "latlong":
            return coords[0] * w + 0.5, coords[1] * h + 0.5
        if self.kind == "cube":
            s, t, face = coords
            return s * w + 0.5, t * w + 0.5 + face.astype(np.float32) * (w + 2)
        a, b = coords
        return (a + 1.0) * 0.5 * w + 0.5, (1.0 - b) * 0.5 * w + 0.5

    @property
    def key(self) -> tuple:
        """What a read plan depends on: the kind and every level's size."""
        return (self.kind, tuple(lv.size for lv in self.levels))

    def plan(self, dirs: np.ndarray, target_footprint: np.ndarray | None = None) -> list[tuple]:
        """Remap maps for reading ``dirs``: ``[(level, index or None, col, row, weight)]``.

        ``target_footprint`` (radians, shape ``dirs.shape[:-1]``) is the angular extent of
        the pixel each direction stands for; without it every read is bilinear at level 0.
        A plan depends only on :attr:`key` and the directions, so it can be reused for
        every map of the same kind and size.
        """
        if not isinstance(dirs, tuple):
            dirs = np.asarray(dirs, np.float32)
        nlev = len(self.levels)
        if target_footprint is None or nlev == 1:
            return [(0, None, *self._chunked_px(dirs), None)]
        coords = self.coords(dirs)
        lod = None
        if target_footprint is not None and nlev > 1:
            ratio = np.asarray(target_footprint, np.float32) / self.footprint(coords)
            lod = np.log2(np.maximum(ratio, 1e-6)) - LOD_BIAS
            lod = np.clip(lod, 0.0, nlev - 1)
            if not np.any(lod > 0):
                lod = None
        if lod is None:
            col, row = self._level_px(0, coords)
            return [(0, None, col.astype(np.float32), row.astype(np.float32), None)]
        flat = tuple(np.ravel(c) for c in coords)
        lod = np.ravel(lod)
        l0 = np.minimum(np.floor(lod).astype(np.int32), nlev - 1)
        frac = (lod - l0).astype(np.float32)
        out = []
        for level in range(nlev):
            for sel, wgt in ((l0 == level, 1.0 - frac), ((l0 + 1 == level) & (frac > 0), frac)):
                idx = np.flatnonzero(sel)
                if idx.size == 0:
                    continue
                col, row = self._level_px(level, tuple(c[idx] for c in flat))
                out.append((level, idx, col, row, wgt[idx]))
        return out

    def _chunked_px(self, dirs: np.ndarray | tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """Level-0 pixel coordinates of ``dirs``, computed in cache-sized blocks."""
        comps = dirs if isinstance(dirs, tuple) else tuple(dirs[..., i] for i in range(3))
        shape = comps[0].shape
        flat = [np.ravel(c) for c in comps]
        n = flat[0].size
        col = np.empty(n, np.float32)
        row = np.empty(n, np.float32)
        block = 1 << 18
        for i in range(0, n, block):
            part = tuple(np.ascontiguousarray(c[i : i + block]) for c in flat)
            c, r = self._level_px(0, self.coords(part))
            col[i : i + block], row[i : i + block] = c, r
        return col.reshape(shape), row.reshape(shape)

    def apply(self, plan: list[tuple], shape: tuple[int, ...]) -> np.ndarray:
        """Execute a :meth:`plan` for directions of ``shape``."""
        if len(plan) == 1 and plan[0][1] is None:
            _, _, col, row, _ = plan[0]
            return remap(self.levels[0].image, col, row).reshape(*shape, self.channels)
        out = np.zeros((int(np.prod(shape)), self.channels), np.float32)
        for level, idx, col, row, wgt in plan:
            vals = remap(self.levels[level].image, col, row).reshape(-1, self.channels)
            out[idx] += vals * wgt[:, None]
        return out.reshape(*shape, self.channels)

    def read(self, dirs: np.ndarray, target_footprint: np.ndarray | None = None) -> np.ndarray:
        """Values in unit directions ``dirs (..., 3)``; area-filtered by ``target_footprint``."""
        shape = np.shape(dirs[0]) if isinstance(dirs, tuple) else np.shape(dirs)[:-1]
        return self.apply(self.plan(dirs, target_footprint), shape)


def _extend_disc(image: np.ndarray) -> np.ndarray:
    """Copy each disc map's rim outward so bilinear reads at the rim see no black."""
    s = image.shape[0]
    a, b = cv.disc_grid(s)
    r = np.hypot(a, b)
    rim = 1.0 - 1.0 / s
    out = image.copy()
    outside = r > rim
    if not np.any(outside):
        return out
    scale = rim / r[outside]
    col = (a[outside] * scale + 1.0) * 0.5 * s - 0.5
    row = (1.0 - b[outside] * scale) * 0.5 * s - 0.5
    out[outside] = remap(image, col, row).reshape(-1, image.shape[2])
    return out


# ----------------------------------------------------------------------------- targets
def _target_grid(
    kind: str, size: int | tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directions, validity and footprint of every target pixel."""
    if kind == "latlong":
        w, h = size if isinstance(size, tuple) else (2 * size, size)
        d = cv.latlong_directions_planar(w, h)
        u, v = (np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h
        fp = np.broadcast_to(footprint("latlong", h, (u[None, :], v[:, None])), (h, w))
        return d, np.ones((h, w), bool), fp
    if kind == "cube":
        n = size if isinstance(size, int) else size[0]
        d = cv.cube_directions_planar(n)
        f = (np.arange(n) + 0.5) / n
        ss, tt = np.meshgrid(f, f)
        fp = np.broadcast_to(footprint("cube", n, (ss, tt)), (6, n, n))
        return d, np.ones((6, n, n), bool), fp
    if kind in ("ball", "angular"):
        n = size if isinstance(size, int) else size[0]
        d3, valid = cv.disc_directions(n, kind)
        d = tuple(np.ascontiguousarray(d3[..., i]) for i in range(3))
        a, b = cv.disc_grid(n)
        return d, valid, footprint(kind, n, (a, b))
    raise ConventionError(f"unknown map kind {kind!r}; expected one of {cv.MAP_KINDS}")


_PLANS: OrderedDict[tuple, tuple[list[tuple], np.ndarray]] = OrderedDict()
#: conversions whose remap maps are kept (like py360convert's cached grids)
PLAN_CACHE_SIZE = 4


def _plan_for(
    source: SourceMap, kind: str, size: int | tuple[int, int], filter: str
) -> tuple[list[tuple], np.ndarray]:
    key = (source.key, kind, size, filter)
    hit = _PLANS.get(key)
    if hit is not None:
        _PLANS.move_to_end(key)
        return hit
    d, valid, fp = _target_grid(kind, size)
    plan = source.plan(d, fp if filter == "area" else None)
    _PLANS[key] = (plan, valid)
    while len(_PLANS) > PLAN_CACHE_SIZE:
        _PLANS.popitem(last=False)
    return plan, valid


def resample(
    source: SourceMap,
    kind: str,
    size: int | tuple[int, int],
    *,
    filter: str = "area",
    layout: str = "faces",
) -> np.ndarray:
    """Render map ``kind`` of ``size`` from ``source``.

    Parameters
    ----------
    source : SourceMap
        The map to read.
    kind : {"latlong", "cube", "angular", "ball"}
        Map kind to render.
    size : int or (width, height)
        Lat-long ``(W, H)`` or ``H`` (then ``W = 2 H``); cube face size; disc size.
    filter : {"area", "bilinear"}
        ``area`` mip-maps where the target is coarser than the source, ``bilinear``
        always reads level 0.
    layout : str
        Cube output layout (``faces`` gives ``(6, N, N, C)``).

    Returns
    -------
    ndarray, float32
        The map; disc pixels outside the unit circle are 0.
    """
    if filter not in ("area", "bilinear"):
        raise ConventionError(f"unknown filter {filter!r}; expected 'area' or 'bilinear'")
    plan, valid = _plan_for(source, kind, size, filter)
    out = source.apply(plan, valid.shape)
    if kind in ("ball", "angular"):
        out[~valid] = 0.0
    if kind == "cube":
        if layout not in cv.CUBE_LAYOUTS:
            raise ConventionError(
                f"unknown cube layout {layout!r}; expected one of {cv.CUBE_LAYOUTS}"
            )
        return cv.faces_to_layout(out, layout)
    return out


def convert(
    image: np.ndarray,
    src: str,
    dst: str,
    size: int | tuple[int, int] | None = None,
    *,
    src_layout: str | None = None,
    layout: str = "faces",
    filter: str = "area",
) -> np.ndarray:
    """Convert a map between lat-long, cube, angular and mirror-ball forms.

    ``size`` defaults to the resolution that keeps the source's sampling density at
    its best place: lat-long ``H`` = source height (lat-long), ``2 N`` (cube),
    ``S / 2`` (disc); cube ``N = H / 2``; disc ``S = H``. See :func:`resample`.
    """
    source = SourceMap(image, src, layout=src_layout, levels=16 if filter == "area" else 1)
    if size is None:
        size = default_size(source, dst)
    return resample(source, dst, size, filter=filter, layout=layout)


def default_size(source: SourceMap, dst: str) -> int | tuple[int, int]:
    """Target size matching the source's resolution (see :func:`convert`)."""
    w, h = source.levels[0].size
    # the source's height-equivalent lat-long resolution
    eq = {"latlong": h, "cube": 2 * w, "angular": w // 2, "ball": w // 2}[source.kind]
    if dst == "latlong":
        return (2 * eq, eq)
    if dst == "cube":
        return max(1, eq // 2)
    return max(2, eq)


def map_solid_angles(kind: str, size: int | tuple[int, int]) -> np.ndarray:
    """Solid angle of every pixel of a map (steradians), shaped like the map."""
    if kind == "latlong":
        w, h = size if isinstance(size, tuple) else (2 * size, size)
        return np.broadcast_to(cv.latlong_solid_angles(w, h)[:, None], (h, w))
    if kind == "cube":
        n = size if isinstance(size, int) else size[0]
        return np.broadcast_to(cv.cube_solid_angles(n), (6, n, n))
    n = size if isinstance(size, int) else size[0]
    return cv.disc_solid_angles(n, kind)


__all__ = [
    "LOD_BIAS",
    "SourceMap",
    "convert",
    "default_size",
    "footprint",
    "map_solid_angles",
    "remap",
    "resample",
]
