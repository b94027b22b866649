"""Resampling between lat-long, cube, angular and mirror-ball maps.

Every conversion is "pull": the target's pixel centres are turned into world
directions (:mod:`pipeline.panorama.conventions`), each direction into source pixel
coordinates, and the source is read by bilinear interpolation with :func:`cv2.remap`
(float32 maps and values, HDR values untouched; OpenCV 5 interpolates float maps
exactly, where fixed-point ``CV_16SC2`` maps would snap reads to 1/32 pixel). Seams never
see a border: a read behaves as if each source level were padded by one pixel taken
from across the seam (lat-long columns wrap, the rows beyond a pole are the pole rows
turned by 180 degrees, cube faces get their neighbours' texels, disc maps are extended
radially past the rim). The padding is never built: the source is read in place (all
channels in one remap), and the few reads whose texels cross a seam, a pole or a rim
are recomputed from a sparse matrix of texel weights kept with the plan.

Area filtering when shrinking is trilinear mip-mapping (Williams 1983, "Pyramidal
parametrics"): the source is reduced by halves with :data:`cv2.INTER_AREA` (an exact box
filter for halving), and each target pixel reads the two levels around
``lod = log2(footprint_target / footprint_source) - 0.5`` and blends them, where a
footprint is a pixel's largest angular extent at that place on the sphere. The bias of
one half level keeps plain bilinear reads (whose tent already spans two texels) until a
target pixel covers more than sqrt(2) source pixels, so same-size conversions stay sharp.
Levels are only built when a plan reads them. When most target pixels read one level
alone (a mild shrink, such as a cube's face corners seen at the lat-long's resolution),
the plan reads every pixel at that level in one remap and patches the few that blend
with the next level, instead of scattering every pixel.

The read plans (remap maps and fix-ups) of the last :data:`PLAN_CACHE_SIZE` conversions,
at most :data:`PLAN_CACHE_BYTES` of them, are kept, keyed by source kind and level
sizes, target kind and size, and filter, as py360convert keeps its grids: converting
many maps of one size pays the direction arithmetic once. A bilinear plan costs 8 bytes
per target pixel (a 4096 x 2048 lat-long 64 MiB, six 1024^2 faces 48 MiB).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from scipy import sparse

from pipeline.panorama import conventions as cv
from pipeline.panorama.conventions import ConventionError

#: lod bias (levels): bilinear reads are used until a target pixel spans sqrt(2) texels
LOD_BIAS = 0.5
#: a plan reads every direction at one level first, then patches the rest, when more
#: than this share of the directions read that level alone
BASE_LEVEL_SHARE = 0.5
#: ball footprints near the rim are clamped at this cos(theta / 2)
_BALL_RIM_COS = 0.02


def _as_hwc(image: np.ndarray) -> np.ndarray:
    """``image`` as contiguous float32 with NaN and infinities replaced by 0 (no copy if clean).

    One summing pass decides: a sum is finite when every term is, unless finite HDR
    values overflow it, and only then are the texels tested one by one.
    """
    image = np.ascontiguousarray(image, dtype=np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(image, axis=None)
    if not np.isfinite(total) and not np.all(np.isfinite(image)):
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
class _Level:
    """One mip level: its size now, its texels when first read (see :meth:`SourceMap.base`)."""

    __slots__ = ("base", "size")

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = size  # (width, height) of the level (cube: (N, N))
        self.base: np.ndarray | None = None


class SourceMap:
    """A map ready to be read in any direction: lazily built mip levels of one image.

    Parameters
    ----------
    image : ndarray
        Lat-long ``(H, W, C)``, cube faces ``(6, N, N, C)`` or a cube layout image, or an
        ``S x S`` disc map (ball or angular).
    kind : {"latlong", "cube", "angular", "ball"}
    layout : str, optional
        Cube layout of ``image`` when it is not already ``(6, N, N, C)``.
    levels : int
        Most mip levels to offer (1 = no area filtering). Levels are computed on first
        read, so a conversion that never shrinks never builds them.

    Notes
    -----
    Level 0 is the image itself, not a copy (float32, contiguous, non-finite values
    replaced by 0): a lat-long as ``(H, W, C)``, six faces stacked as ``(6 N, N, C)``
    (three or two faces per column past OpenCV's 32767-row limit), a disc map as
    ``(S, S, C)``. Reads across a seam, over a pole or past a disc's rim are the few
    pixels a plan lists as *fix-ups*: a sparse matrix of texel weights that reproduces
    the one-pixel seam padding described in the module notes without building it.
    """

    def __init__(
        self, image: np.ndarray, kind: str, *, layout: str | None = None, levels: int = 16
    ) -> None:
        if kind not in cv.MAP_KINDS:
            raise ConventionError(f"unknown map kind {kind!r}; expected one of {cv.MAP_KINDS}")
        self.kind = kind
        image = np.asarray(image)
        if kind == "cube":
            image = cv.layout_to_faces(image, layout)
            if image.ndim == 3:
                image = image[..., None]
        elif image.ndim == 2:
            image = image[..., None]
        if kind in ("ball", "angular") and image.shape[0] != image.shape[1]:
            raise ConventionError(
                f"a {kind} map must be square, got {image.shape[1]}x{image.shape[0]}"
            )
        image = _as_hwc(image)
        self.channels = image.shape[-1]
        if kind == "cube":
            _face_grid(image.shape[1])  # refuses faces OpenCV cannot read
        # level sizes as successive halvings (cv2.resize to w // 2, h // 2)
        w, h = image.shape[1], image.shape[0]
        if kind == "cube":
            h = w
        sizes = [(w, h)]
        while len(sizes) < max(1, levels) and min(w, h) > 2:
            w, h = max(1, w // 2), max(1, h // 2)
            sizes.append((w, h))
        self.levels = [_Level(sz) for sz in sizes]
        self.levels[0].base = self._layout_faces(image) if kind == "cube" else image
        self._extended: np.ndarray | None = None

    # -- building
    def _layout_faces(self, faces: np.ndarray) -> np.ndarray:
        """Six faces ``(6, N, N, C)`` as one image with ``R`` faces per column."""
        per_col = _face_grid(faces.shape[1])
        if per_col == 6:
            return faces.reshape(6 * faces.shape[1], faces.shape[2], faces.shape[3])
        n, c = faces.shape[1], faces.shape[3]
        out = np.empty((per_col * n, (6 // per_col) * n, c), np.float32)
        for k in range(6):
            r0, c0 = (k % per_col) * n, (k // per_col) * n
            out[r0 : r0 + n, c0 : c0 + n] = faces[k]
        return out

    def _faces(self, base: np.ndarray, n: int) -> np.ndarray:
        per_col = _face_grid(n)
        if per_col == 6:
            return base.reshape(6, n, n, -1)
        return np.stack(
            [base[(k % per_col) * n : (k % per_col + 1) * n, (k // per_col) * n :][:, :n]
             for k in range(6)]
        )  # fmt: skip

    def base(self, level: int) -> np.ndarray:
        """Texels of a mip level (built from the level above on first use)."""
        lv = self.levels[level]
        if lv.base is None:
            prev = self._extended_disc() if level == 1 and self.kind in _DISCS else None
            if prev is None:
                prev = self.base(level - 1)
            w, h = lv.size
            if self.kind == "cube":
                pn = self.levels[level - 1].size[0]
                if pn == 2 * w and _face_grid(pn) == 6:
                    # stacked faces halve as one image: no 2 x 2 box crosses a face edge
                    lv.base = _halve(prev, (w, 6 * w))
                else:
                    faces = self._faces(prev, pn)
                    lv.base = self._layout_faces(np.stack([_halve(f, (w, w)) for f in faces]))
            else:
                lv.base = _halve(prev, (w, h))
        return lv.base

    def _extended_disc(self) -> np.ndarray:
        """Level 0 of a disc map with its rim copied outward (what level 1 is halved from)."""
        if self._extended is None:
            self._extended = _extend_disc(self.levels[0].base)
        return self._extended

    # -- reading
    def coords(self, dirs: np.ndarray | tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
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

    @property
    def key(self) -> tuple:
        """What a read plan depends on: the kind and every level's size."""
        return (self.kind, tuple(lv.size for lv in self.levels))

    def _px(self, level: int, coords: tuple[np.ndarray, ...]) -> tuple:
        """Index coordinates of flat ``coords`` at ``level``.

        Returns ``(gcol, grow, face, col, row, fix)``: coordinates in the level's image
        (cube: faces stacked), the face and in-face coordinates, and which reads cross a
        seam, a pole or a disc's rim (``None``: none can).
        """
        w, h = self.levels[level].size
        face = None
        if self.kind == "latlong":
            col = coords[0] * np.float32(w) - np.float32(0.5)
            row = coords[1] * np.float32(h) - np.float32(0.5)
            fix = (col < 0) | (col > w - 1) | (row < 0) | (row > h - 1)
            return col, row, face, col, row, fix
        if self.kind == "cube":
            s, t, face = coords
            col = s * np.float32(w) - np.float32(0.5)
            row = t * np.float32(w) - np.float32(0.5)
            fix = (col < 0) | (col > w - 1) | (row < 0) | (row > w - 1)
            per_col = _face_grid(w)
            grow = row + ((face % per_col) * w).astype(np.float32)
            gcol = col + ((face // per_col) * w).astype(np.float32) if per_col < 6 else col
            return gcol, grow, face, col, row, fix
        a, b = coords[0], coords[1]
        col = (a + np.float32(1.0)) * np.float32(0.5 * w) - np.float32(0.5)
        row = (np.float32(1.0) - b) * np.float32(0.5 * w) - np.float32(0.5)
        fix = _disc_needs_fix(a, b, col, row, w) if level == 0 else None
        return col, row, face, col, row, fix

    def _read_plan(self, level: int, coords: tuple[np.ndarray, ...]) -> _Read:
        """Remap map and seam fix-ups for reading flat ``coords`` at ``level``."""
        gcol, grow, face, col, row, fix = self._px(level, coords)
        mapping = _pack_map(gcol, grow)
        if fix is None or not np.any(fix):
            return _Read(mapping, col.size, None, None)
        idx = np.flatnonzero(fix)
        fc = None if face is None else face[idx]
        matrix = self._fix_matrix(level, fc, col[idx], row[idx])
        return _Read(mapping, col.size, idx, matrix)

    def _read_plan_blocks(self, blocks, count: int) -> _Read:
        """:meth:`_read_plan` at level 0 for directions given block by block.

        ``blocks`` yields ``(start, (x, y, z))``; each block is turned into map
        coordinates and written into the packed map at once, so no full-size direction
        or coordinate array is ever allocated.
        """
        mapping = _empty_map(count)
        flat = mapping.reshape(-1, 2)
        fixes = []
        for start, comps in blocks:
            gcol, grow, face, col, row, fix = self._px(0, self.coords(comps))
            stop = start + col.size
            flat[start:stop, 0] = gcol
            flat[start:stop, 1] = grow
            if fix is not None:
                sel = np.flatnonzero(fix)
                if sel.size:
                    fixes.append((sel + start, None if face is None else face[sel], col[sel],
                                  row[sel]))  # fmt: skip
        if not fixes:
            return _Read(mapping, count, None, None)
        idx = np.concatenate([f[0] for f in fixes])
        fc = None if fixes[0][1] is None else np.concatenate([f[1] for f in fixes])
        col = np.concatenate([f[2] for f in fixes])
        row = np.concatenate([f[3] for f in fixes])
        return _Read(mapping, count, idx, self._fix_matrix(0, fc, col, row))

    def _fix_matrix(
        self, level: int, face: np.ndarray | None, col: np.ndarray, row: np.ndarray
    ) -> sparse.csr_matrix:
        """Sparse ``(points, texels)`` bilinear weights of reads that cross a seam.

        A read at index coordinates ``(col, row)`` blends the texels ``x0, x0 + 1`` and
        ``y0, y0 + 1`` around it; a texel beyond the level's edge is resolved to the
        texels it stands for (:meth:`_ring_taps`): the seam padding, never built.
        """
        w, h = self.levels[level].size
        n = col.size
        x = np.asarray(col, np.float64)
        y = np.asarray(row, np.float64)
        if self.kind in _DISCS:
            x, y = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
        else:
            x, y = np.clip(x, -1, w), np.clip(y, -1, h)
        x0, y0 = np.floor(x), np.floor(y)
        ax, ay = x - x0, y - y0
        x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
        rows, cols, vals = [], [], []
        pts = np.arange(n)
        for dy, wy in ((0, 1.0 - ay), (1, ay)):
            for dx, wx in ((0, 1.0 - ax), (1, ax)):
                idx4, w4 = self._ring_taps(level, face, x0 + dx, y0 + dy)
                rows.append(np.repeat(pts, 4))
                cols.append(idx4.ravel())
                vals.append((w4 * (wx * wy)[:, None]).ravel())
        data = np.concatenate(vals)
        keep = data != 0
        base_rows, base_cols = self.base(level).shape[:2]
        return sparse.csr_matrix(
            (
                data[keep].astype(np.float32),
                (np.concatenate(rows)[keep], np.concatenate(cols)[keep]),
            ),
            shape=(n, base_rows * base_cols),
        )

    def _ring_taps(
        self, level: int, face: np.ndarray | None, tx: np.ndarray, ty: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flat texel indices and weights ``(n, 4)`` standing for texels ``(tx, ty)``.

        Inside the level a texel is itself. Lat-long: columns wrap; the row above the
        top is the top row turned by 180 degrees of azimuth (likewise at the bottom).
        Cube: a texel beyond a face's edge lies on that face's plane extended; its
        direction is read bilinearly on the face it lands on (clamped inside it). Disc:
        indices are clamped (edge replicated); texels past the rim take the value at
        the rim on their radius (:func:`_extend_disc`), on level 0 only.
        """
        w, h = self.levels[level].size
        n = tx.size
        idx = np.zeros((n, 4), np.int64)
        wgt = np.zeros((n, 4), np.float64)
        wgt[:, 0] = 1.0
        if self.kind == "latlong":
            over = (ty < 0) | (ty > h - 1)
            c = np.where(over, tx - w // 2, tx) % w
            r = np.clip(ty, 0, h - 1)
            idx[:, 0] = r * w + c
            return idx, wgt
        if self.kind == "cube":
            per_col = _face_grid(w)
            bw = (6 // per_col) * w
            inside = (tx >= 0) & (tx <= w - 1) & (ty >= 0) & (ty <= w - 1)
            f = face.astype(np.int64)
            idx[:, 0] = ((f % per_col) * w + np.clip(ty, 0, w - 1)) * bw + (
                (f // per_col) * w + np.clip(tx, 0, w - 1)
            )
            out = np.flatnonzero(~inside)
            if out.size:
                d = cv.cube_to_dir(f[out], (tx[out] + 0.5) / w, (ty[out] + 0.5) / w)
                f2, s2, t2 = cv.dir_to_cube(d)
                cx = np.clip(s2 * w - 0.5, 0, w - 1)
                cy = np.clip(t2 * w - 0.5, 0, w - 1)
                idx[out], wgt[out] = _bilinear_taps(
                    cx, cy, w, w, lambda r, c: ((f2[:, None] % per_col) * w + r) * bw
                    + (f2[:, None] // per_col) * w + c
                )  # fmt: skip
            return idx, wgt
        # disc maps: replicate, then the rim extension
        c, r = np.clip(tx, 0, w - 1), np.clip(ty, 0, w - 1)
        idx[:, 0] = r * w + c
        if level == 0:
            a = 2.0 * (c + 0.5) / w - 1.0
            b = 1.0 - 2.0 * (r + 0.5) / w
            rad = np.hypot(a, b)
            rim = 1.0 - 1.0 / w
            out = np.flatnonzero(rad > rim)
            if out.size:
                scale = rim / rad[out]
                cx = np.clip((a[out] * scale + 1.0) * 0.5 * w - 0.5, 0, w - 1)
                cy = np.clip((1.0 - b[out] * scale) * 0.5 * w - 0.5, 0, w - 1)
                idx[out], wgt[out] = _bilinear_taps(cx, cy, w, w, lambda rr, cc: rr * w + cc)
        return idx, wgt

    def plan(
        self,
        dirs: np.ndarray | tuple[np.ndarray, ...],
        target_footprint: np.ndarray | None = None,
    ) -> list[tuple]:
        """Remap maps for reading ``dirs``: ``[(level, index or None, read, weight)]``.

        ``target_footprint`` (radians, shape ``dirs.shape[:-1]``) is the angular extent of
        the pixel each direction stands for; without it every read is bilinear at level 0.
        A plan depends only on :attr:`key` and the directions, so it can be reused for
        every map of the same kind and size.

        Each step (:class:`_Step`) reads one level at ``index``: ``"set"`` (every
        direction, index None) writes the output, ``"add"`` adds the values times the
        weight, ``"mix"`` blends them in with the weight, ``"clear"`` zeroes. When most
        directions read one level alone (a mild shrink: only some target pixels reach
        past level 0), the plan reads *every* direction at that level first and patches
        the others: one full remap and a small scatter cost far less than scattering
        every pixel.
        """
        comps = dirs if isinstance(dirs, tuple) else tuple(
            np.asarray(dirs, np.float32)[..., i] for i in range(3)
        )  # fmt: skip
        coords = self._flat_coords(comps)
        nlev = len(self.levels)
        lod = None
        if target_footprint is not None and nlev > 1:
            fp = np.broadcast_to(np.asarray(target_footprint, np.float32), comps[0].shape)
            ratio = fp.reshape(-1) / self.footprint(coords)
            lod = np.log2(np.maximum(ratio, 1e-6)) - LOD_BIAS
            lod = np.clip(lod, 0.0, nlev - 1)
            if not np.any(lod > 0):
                lod = None
        if lod is None:
            return [_Step(0, None, self._read_plan(0, coords), None, "set")]
        l0 = np.minimum(np.floor(lod).astype(np.int32), nlev - 1)
        frac = (lod - l0).astype(np.float32)
        out = []
        # the level most directions read alone, if that is most of them
        pure = frac == 0
        counts = np.bincount(l0[pure], minlength=nlev)
        base = int(np.argmax(counts))
        if counts[base] <= BASE_LEVEL_SHARE * lod.size:
            for level in range(nlev):
                for sel, wgt in ((l0 == level, 1.0 - frac), ((l0 + 1 == level) & (frac > 0), frac)):
                    idx = np.flatnonzero(sel)
                    if idx.size:
                        read = self._read_plan(level, tuple(c[idx] for c in coords))
                        out.append(_Step(level, idx, read, wgt[idx], "add"))
            return out
        out.append(_Step(base, None, self._read_plan(base, coords), None, "set"))
        # blends of the base level with the next: mixed into what the base read gave
        blend = np.flatnonzero((l0 == base) & ~pure)
        if blend.size:
            read = self._read_plan(base + 1, tuple(c[blend] for c in coords))
            out.append(_Step(base + 1, blend, read, frac[blend], "mix"))
        # the others read other levels only: cleared, then summed
        other = np.flatnonzero(l0 != base)
        if other.size:
            out.append(_Step(-1, other, None, None, "clear"))
        for level in range(nlev):
            for sel, wgt in (
                ((l0 == level) & (l0 != base), 1.0 - frac),
                (
                    (l0 + 1 == level) & (l0 != base) & ~pure,
                    frac,
                ),
            ):
                idx = np.flatnonzero(sel)
                if idx.size:
                    read = self._read_plan(level, tuple(c[idx] for c in coords))
                    out.append(_Step(level, idx, read, wgt[idx], "add"))
        return out

    def _flat_coords(self, comps: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """:meth:`coords` of planar directions, flat, computed in cache-sized blocks."""
        flat = [np.ravel(c) for c in comps]
        n = flat[0].size
        first = self.coords(tuple(np.ascontiguousarray(c[:1]) for c in flat))
        out = tuple(np.empty(n, c.dtype if c.dtype != np.float64 else np.float32) for c in first)
        block = 1 << 18
        for i in range(0, n, block):
            part = tuple(np.ascontiguousarray(c[i : i + block]) for c in flat)
            for dst, src in zip(out, self.coords(part), strict=True):
                dst[i : i + block] = src
        return out

    def apply(self, plan: list[tuple], shape: tuple[int, ...]) -> np.ndarray:
        """Execute a :meth:`plan` for directions of ``shape``."""
        first = plan[0]
        if first.mode == "set":
            out = self._execute(first.level, first.read)
            rest = plan[1:]
        else:
            out = np.zeros((int(np.prod(shape)), self.channels), np.float32)
            rest = plan
        rows = _rows_view(out)
        for step in rest:
            if step.mode == "clear":
                rows[step.index] = np.zeros(1, rows.dtype)
                continue
            vals = self._execute(step.level, step.read)
            w = step.weight[:, None]
            cur = np.take(out, step.index, axis=0)
            if step.mode == "mix":
                cur += (vals - cur) * w
            else:
                cur += vals * w
            rows[step.index] = _rows_view(cur)
        return out.reshape(*shape, self.channels)

    def _execute(self, level: int, read: _Read) -> np.ndarray:
        """Values ``(points, C)`` of one level read: one remap, then the seam fix-ups."""
        base = self.base(level)
        out = _remap_packed(base, read.mapping, read.count, self.channels)
        if read.fix_index is not None:
            out[read.fix_index] = read.fix_matrix @ base.reshape(-1, self.channels)
        return out

    def read(self, dirs: np.ndarray, target_footprint: np.ndarray | None = None) -> np.ndarray:
        """Values in unit directions ``dirs (..., 3)``; area-filtered by ``target_footprint``."""
        shape = np.shape(dirs[0]) if isinstance(dirs, tuple) else np.shape(dirs)[:-1]
        return self.apply(self.plan(dirs, target_footprint), shape)


_DISCS = ("ball", "angular")
#: OpenCV's remap reads images and maps of fewer than 32767 rows and columns
_SHRT = 32767


def _face_grid(n: int) -> int:
    """Faces per column of the stacked cube image (6 when that fits OpenCV)."""
    for per_col in (6, 3, 2):
        if per_col * n < _SHRT and (6 // per_col) * n < _SHRT:
            return per_col
    most = (_SHRT - 1) // 2
    raise ConventionError(f"cube faces of {n} texels exceed the {most} OpenCV can read")


class _Step(NamedTuple):
    """One read of a plan (see :meth:`SourceMap.plan`)."""

    level: int
    index: np.ndarray | None
    read: _Read | None
    weight: np.ndarray | None
    mode: str  # "set", "add", "mix" or "clear"


def _rows_view(a: np.ndarray) -> np.ndarray:
    """A contiguous ``(n, C)`` float32 array as ``n`` opaque rows: one-step row scatters.

    numpy scatters whole rows of a 1-D void array about three times faster than rows of
    a 2-D array.
    """
    a = np.ascontiguousarray(a)
    return a.view(np.dtype((np.void, a.shape[1] * a.itemsize))).reshape(-1)


@dataclass(frozen=True)
class _Read:
    """One remap over a level: packed ``(rows, width, 2)`` map, point count, fix-ups."""

    mapping: np.ndarray
    count: int
    fix_index: np.ndarray | None
    fix_matrix: sparse.csr_matrix | None

    @property
    def nbytes(self) -> int:
        m = self.fix_matrix
        extra = 0 if m is None else m.data.nbytes + m.indices.nbytes + m.indptr.nbytes
        if self.fix_index is not None:
            extra += self.fix_index.nbytes
        return self.mapping.nbytes + extra


def _empty_map(n: int) -> np.ndarray:
    """An interleaved ``CV_32FC2`` remap map ``(rows, 4096, 2)`` for ``n`` points.

    The tail of the last row reads texel 0 and is cut off by :func:`_remap_packed`.
    """
    width = 4096 if n >= 4096 else max(n, 1)
    rows = -(-n // width)
    out = np.empty((rows, width, 2), np.float32)
    out.reshape(-1, 2)[n:] = 0.0
    return out


def _pack_map(col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Flat coordinates as one :func:`_empty_map` map."""
    out = _empty_map(col.size)
    flat = out.reshape(-1, 2)
    flat[: col.size, 0] = col
    flat[: col.size, 1] = row
    return out


def _remap_packed(image: np.ndarray, mapping: np.ndarray, n: int, channels: int) -> np.ndarray:
    """Bilinear read of ``image`` through a :func:`_pack_map` map: ``(n, channels)``."""
    step = _SHRT - 1
    parts = [
        cv2.remap(
            image,
            mapping[i : i + step],
            None,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).reshape(-1, channels)
        for i in range(0, mapping.shape[0], step)
    ]
    out = parts[0] if len(parts) == 1 else np.concatenate(parts)
    return out[:n]


def _bilinear_taps(
    x: np.ndarray, y: np.ndarray, w: int, h: int, flat
) -> tuple[np.ndarray, np.ndarray]:
    """Four texel indices ``flat(row, col)`` and weights of bilinear reads at ``(x, y)``.

    ``x`` and ``y`` are index coordinates already inside ``[0, w - 1] x [0, h - 1]``.
    """
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 1)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 1)
    ax, ay = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    r = np.stack([y0, y0, y1, y1], 1)
    c = np.stack([x0, x1, x0, x1], 1)
    wgt = np.stack([(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay], 1)
    return flat(r, c), wgt


def _disc_needs_fix(
    a: np.ndarray, b: np.ndarray, col: np.ndarray, row: np.ndarray, s: int
) -> np.ndarray:
    """Reads of a disc map whose texels reach past the rim (they see the rim extension)."""
    rim = 1.0 - 1.0 / s
    near = np.flatnonzero(a * a + b * b > np.float32((rim - 3.0 / s) ** 2 if s > 3 else 0.0))
    fix = np.zeros(a.shape, bool)
    if near.size == 0:
        return fix
    x0 = np.clip(np.floor(col[near]), 0, s - 1)
    y0 = np.clip(np.floor(row[near]), 0, s - 1)
    hit = np.zeros(near.size, bool)
    for dx in (0, 1):
        for dy in (0, 1):
            tx = np.minimum(x0 + dx, s - 1)
            ty = np.minimum(y0 + dy, s - 1)
            ta = 2.0 * (tx + 0.5) / s - 1.0
            tb = 1.0 - 2.0 * (ty + 0.5) / s
            hit |= ta * ta + tb * tb > rim * rim
    fix[near[hit]] = True
    return fix


def _halve(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Box-filter reduction to ``size = (w, h)`` (:data:`cv2.INTER_AREA`)."""
    out = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return out.reshape(out.shape[0], out.shape[1], -1)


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
def _target_shape(kind: str, size: int | tuple[int, int]) -> tuple[int, ...]:
    if kind == "latlong":
        w, h = size if isinstance(size, tuple) else (2 * size, size)
        return (h, w)
    n = size if isinstance(size, int) else size[0]
    if kind == "cube":
        return (6, n, n)
    if kind in _DISCS:
        return (n, n)
    raise ConventionError(f"unknown map kind {kind!r}; expected one of {cv.MAP_KINDS}")


def _target_grid(
    kind: str, size: int | tuple[int, int]
) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """Directions (planar), validity and footprint of every target pixel."""
    shape = _target_shape(kind, size)
    if kind == "latlong":
        h, w = shape
        d = cv.latlong_directions_planar(w, h)
        u, v = (np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h
        fp = np.broadcast_to(footprint("latlong", h, (u[None, :], v[:, None])), (h, w))
        return d, np.ones((h, w), bool), fp
    n = shape[-1]
    if kind == "cube":
        d = cv.cube_directions_planar(n)
        f = (np.arange(n) + 0.5) / n
        ss, tt = np.meshgrid(f, f)
        fp = np.broadcast_to(footprint("cube", n, (ss, tt)), (6, n, n))
        return d, np.ones((6, n, n), bool), fp
    d3, valid = cv.disc_directions(n, kind)
    d = tuple(np.ascontiguousarray(d3[..., i]) for i in range(3))
    a, b = cv.disc_grid(n)
    return d, valid, footprint(kind, n, (a, b))


def _target_blocks(kind: str, size: int | tuple[int, int], block: int = 1 << 18):
    """Yield ``(start, (x, y, z))``: float32 directions of consecutive target pixels.

    The same values as :func:`_target_grid`, made a block of rows at a time.
    """
    shape = _target_shape(kind, size)
    width = shape[-1]
    rows = max(1, block // width)
    if kind == "latlong":
        h, w = shape
        phi = ((np.arange(w, dtype=np.float64) + 0.5) / w - 0.5) * (2.0 * np.pi)
        theta = (np.arange(h, dtype=np.float64) + 0.5) / h * np.pi
        st, ct = np.sin(theta).astype(np.float32), np.cos(theta).astype(np.float32)
        sp, cp = np.sin(phi).astype(np.float32), np.cos(phi).astype(np.float32)
        for r0 in range(0, h, rows):
            s_ = st[r0 : r0 + rows, None]
            x = s_ * sp[None, :]
            z = -s_ * cp[None, :]
            y = np.repeat(ct[r0 : r0 + rows, None], w, axis=1)
            yield r0 * w, (x.ravel(), y.ravel(), z.ravel())
    elif kind == "cube":
        n = width
        a, b, one = cv._cube_face_terms(n, np.float32)
        for k in range(6):
            for r0 in range(0, n, rows):
                sa, sb, so = a[r0 : r0 + rows], b[r0 : r0 + rows], one[r0 : r0 + rows]
                x, y, z = (
                    (so, -sb, -sa), (-so, -sb, sa), (sa, so, sb),
                    (sa, -so, -sb), (sa, -sb, so), (-sa, -sb, -so),
                )[k]  # fmt: skip
                yield (k * n + r0) * n, tuple(np.ascontiguousarray(c).ravel() for c in (x, y, z))
    else:
        n = width
        f = 2.0 * (np.arange(n, dtype=np.float64) + 0.5) / n - 1.0
        for r0 in range(0, n, rows):
            aa, bb = np.meshgrid(f, -f[r0 : r0 + rows])
            d, _ = cv.disc_ab_to_dir(aa, bb, kind)
            d = d.astype(np.float32)
            yield r0 * n, tuple(np.ascontiguousarray(d[..., i]).ravel() for i in range(3))


_PLANS: OrderedDict[tuple, tuple[list[tuple], np.ndarray, int]] = OrderedDict()
#: conversions whose remap maps are kept (like py360convert's cached grids)
PLAN_CACHE_SIZE = 4
#: and at most this many bytes of them (a bilinear plan costs 8 bytes per target pixel)
PLAN_CACHE_BYTES = 512 * 2**20


def _plan_nbytes(plan: list[tuple]) -> int:
    total = 0
    for _, idx, read, wgt, _mode in plan:
        total += 0 if read is None else read.nbytes
        total += 0 if idx is None else idx.nbytes
        total += 0 if wgt is None else wgt.nbytes
    return total


def _never_shrinks(source: SourceMap, kind: str, size: int | tuple[int, int]) -> bool:
    """True when no target pixel can reach past level 0 (the area plan is then bilinear).

    Compares the largest target footprint with the smallest source footprint (both from
    :func:`footprint`: lat-long ``pi / H``; cube ``2 / N`` at a face's centre and
    ``2 / (N 3^0.75)`` at its corners; angular ``2 pi / S``; ball ``4 / S`` at the centre
    and ``4 / (S c_min)`` at the rim) against the lod bias.
    """
    h = source.levels[0].size[1]
    smallest = {"latlong": np.pi / h, "cube": 2.0 / (h * 3.0**0.75), "angular": 2.0 * np.pi / h,
                "ball": 4.0 / h}[source.kind]  # fmt: skip
    shape = _target_shape(kind, size)
    n = shape[0] if kind == "latlong" else shape[-1]
    largest = {"latlong": np.pi / n, "cube": 2.0 / n, "angular": 2.0 * np.pi / n,
               "ball": 4.0 / (n * _BALL_RIM_COS)}[kind]  # fmt: skip
    return np.log2(largest / smallest) - LOD_BIAS < -1e-6


def _plan_for(
    source: SourceMap, kind: str, size: int | tuple[int, int], filter: str
) -> tuple[list[tuple], np.ndarray]:
    """The read plan of a conversion, from the cache or computed (and then cached).

    Keyed by the source's kind and level sizes, the target's kind and size, and the
    filter: the least recently used plans go first once more than
    :data:`PLAN_CACHE_SIZE` plans or :data:`PLAN_CACHE_BYTES` are kept.
    """
    key = (source.key, kind, size, filter)
    hit = _PLANS.get(key)
    if hit is not None:
        _PLANS.move_to_end(key)
        return hit[0], hit[1]
    if filter == "area" and len(source.levels) > 1 and not _never_shrinks(source, kind, size):
        d, valid, fp = _target_grid(kind, size)
        plan = source.plan(d, fp)
    else:
        shape = _target_shape(kind, size)
        count = int(np.prod(shape))
        read = source._read_plan_blocks(_target_blocks(kind, size), count)
        plan = [_Step(0, None, read, None, "set")]
        # validity as disc_ab_to_dir decides it
        disc = kind in _DISCS
        valid = np.hypot(*cv.disc_grid(shape[0])) <= 1.0 if disc else np.ones(shape, bool)
    _PLANS[key] = (plan, valid, _plan_nbytes(plan) + valid.nbytes)
    while len(_PLANS) > 1 and (
        len(_PLANS) > PLAN_CACHE_SIZE or sum(v[2] for v in _PLANS.values()) > PLAN_CACHE_BYTES
    ):
        _PLANS.popitem(last=False)
    return plan, valid


def plan_cache_info() -> dict[str, int]:
    """Plans kept and the bytes their maps take (see :data:`PLAN_CACHE_SIZE`)."""
    return {"plans": len(_PLANS), "bytes": sum(v[2] for v in _PLANS.values())}


def clear_plan_cache() -> None:
    """Forget every cached read plan."""
    _PLANS.clear()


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
    "BASE_LEVEL_SHARE",
    "LOD_BIAS",
    "PLAN_CACHE_BYTES",
    "PLAN_CACHE_SIZE",
    "SourceMap",
    "clear_plan_cache",
    "convert",
    "default_size",
    "footprint",
    "map_solid_angles",
    "plan_cache_info",
    "remap",
    "resample",
]
