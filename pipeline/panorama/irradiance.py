"""Diffuse irradiance of an environment map: SH9 or brute-force cosine convolution.

``E(n) = integral L(omega) max(0, n . omega) d omega`` (the irradiance a Lambertian
surface with normal ``n`` receives; radiance units times steradians).

Methods (``METHODS``, dispatched by ``method=``):

``"sh9"``
    Ramamoorthi & Hanrahan 2001 (:mod:`pipeline.panorama.ramamoorthi2001`): nine
    coefficients, exact for a constant map, about 1% mean error on typical skies.
``"sh9-lights"``
    Three parts that sum to the map (:func:`split_lights`): its bright sources (sun,
    lamps, windows: pixels of the map reduced to 256 rows above ``LIGHT_THRESHOLD``
    times the solid-angle-weighted median luminance, at most ``MAX_LIGHTS`` of them,
    brightest first), summed exactly pixel by pixel; the rest clipped at their level
    (the ambient), whose SH9 irradiance is exact for its bands ``l <= 2``; and the
    ambient's remainder above band 2 (the map minus its SH9 reconstruction), convolved
    directly on the ambient reduced to ``AMBIENT_ROWS`` rows.
    Nine coefficients cannot hold a sun: its truncated cosine lobe rings by about 6% of
    the sun's irradiance onto the normals that face away from it (Ramamoorthi & Hanrahan
    2001, sec. 3: the clamped cosine's l > 2 terms are not zero), which on a clear sky
    is several times the sky's own irradiance there. Splitting the ambient part from
    dominant lights is the usual cure (Sloan 2008, "Stupid spherical harmonics (SH)
    tricks", GDC, on extracting directional lights); here the lights are the map's own
    pixels, so their part is exact. What nine coefficients miss of the ambient (a sky
    clipped at the light level over a dark ground is a step at the horizon, several
    percent of the irradiance of the normals facing down) is the remainder, smooth
    enough after the lights are out to be summed on a coarse grid. Cost: one product of
    the output normals with ``2 AMBIENT_ROWS^2 + MAX_LIGHTS`` directions.
``"brute-force"``
    The reference: a direct sum over every source pixel with its exact solid angle,
    ``E(n_j) = sum_i L_i max(0, n_j . omega_i) Omega_i``. Cost ``O(N_out N_in)``: the
    source is first reduced to at most ``max_source`` rows (area filter).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from pipeline.panorama import conventions as cv
from pipeline.panorama import ramamoorthi2001 as rh
from pipeline.panorama.resample import SourceMap, map_solid_angles, resample


def _to_latlong(image: np.ndarray, kind: str, layout: str | None = None) -> np.ndarray:
    if kind == "latlong":
        return np.asarray(image, np.float32)
    src = SourceMap(image, kind, layout=layout)
    w = src.levels[0].size[0]
    eq = {"cube": 2 * w, "angular": w // 2, "ball": w // 2}[kind]
    return resample(src, "latlong", (2 * eq, eq))


def sh9_coefficients(
    image: np.ndarray, kind: str = "latlong", *, layout: str | None = None
) -> np.ndarray:
    """SH9 coefficients ``(9, C)`` of a map (lat-long exact integrals; cube exact texels).

    Disc maps (ball, angular) are resampled to lat-long first.
    """
    if kind == "cube":
        faces = cv.layout_to_faces(np.asarray(image, np.float32), layout)
        if faces.ndim == 3:
            faces = faces[..., None]
        return rh.project_cube(faces)
    img = _to_latlong(image, kind, layout)
    return rh.project_latlong(img)


def brute_force_irradiance(
    image: np.ndarray, normals: np.ndarray, *, max_source: int = 128, chunk: int = 512
) -> np.ndarray:
    """Reference irradiance at ``normals (..., 3)`` by direct cosine convolution of a lat-long.

    The lat-long is area-reduced to at most ``max_source`` rows first; each source pixel
    then counts with its exact solid angle (:func:`conventions.latlong_solid_angles`).
    """
    img = np.asarray(image, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    h, w = img.shape[:2]
    if h > max_source:
        nh = max_source
        img = cv2.resize(img, (2 * nh, nh), interpolation=cv2.INTER_AREA).reshape(nh, 2 * nh, -1)
        h, w = img.shape[:2]
    dirs = cv.latlong_directions(w, h, dtype=np.float64).reshape(-1, 3)
    om = np.broadcast_to(cv.latlong_solid_angles(w, h)[:, None], (h, w)).reshape(-1)
    weighted = img.reshape(-1, img.shape[2]).astype(np.float64) * om[:, None]
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    out = np.empty((n.shape[0], img.shape[2]))
    for i in range(0, n.shape[0], chunk):
        cosines = np.maximum(n[i : i + chunk] @ dirs.T, 0.0)
        out[i : i + chunk] = cosines @ weighted
    return out.reshape(*np.shape(normals)[:-1], img.shape[2]).astype(np.float32)


#: pixels brighter than this many times the map's solid-angle-weighted median luminance
#: count as lights for ``sh9-lights``
LIGHT_THRESHOLD = 5.0
#: ... but no more than this many (the brightest): a bright sky over a dark ground has
#: tens of thousands of pixels above the threshold, and the ambient holds them well
MAX_LIGHTS = 1024
#: rows of the grid the ambient's remainder above SH band 2 is summed on (5.6 degrees)
AMBIENT_ROWS = 32


def _area_reduce(img: np.ndarray, rows: int) -> np.ndarray:
    if img.shape[0] <= rows:
        return img
    out = cv2.resize(img, (2 * rows, rows), interpolation=cv2.INTER_AREA)
    return out.reshape(rows, 2 * rows, -1)


def split_lights(
    image: np.ndarray,
    *,
    threshold: float = LIGHT_THRESHOLD,
    max_rows: int = 256,
    max_lights: int | None = MAX_LIGHTS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split a lat-long into an ambient map and light pixels ``(ambient, dirs, flux)``.

    ``ambient`` is the map with every pixel's luminance clipped at the light level (colour
    kept): ``threshold`` times the weighted median, raised if need be so that at most
    ``max_lights`` pixels of the map area-reduced to ``max_rows`` lie above it; ``flux
    (N, C)`` is what was clipped times each pixel's solid angle, at directions ``dirs (N,
    3)`` of that reduced map. Energy is conserved: ``ambient + lights`` integrate to the
    input.
    """
    img = np.asarray(image, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    h, w = img.shape[:2]
    small = _area_reduce(img, max_rows)
    sh, sw = small.shape[:2]
    om = np.broadcast_to(cv.latlong_solid_angles(sw, sh)[:, None], (sh, sw))
    lum = small.mean(-1)
    order = np.argsort(lum, axis=None)
    cum = np.cumsum(om.reshape(-1)[order])
    median = float(lum.reshape(-1)[order][np.searchsorted(cum, cum[-1] / 2)])
    cap = threshold * max(median, 1e-30)
    if max_lights is not None and lum.size > max_lights:
        cap = max(cap, float(lum.reshape(-1)[order[-max_lights - 1]]))
    scale = np.minimum(1.0, cap / np.maximum(lum, 1e-30))
    excess = small * (1.0 - scale)[..., None]
    hot = (scale < 1.0) & (lum > 0)
    dirs = cv.latlong_directions(sw, sh, dtype=np.float64)[hot]
    flux = excess[hot].astype(np.float64) * om[hot][:, None]
    # clip at full resolution too, with the same cap
    full_lum = img.mean(-1)
    ambient = img * np.minimum(1.0, cap / np.maximum(full_lum, 1e-30))[..., None]
    # what the full-resolution clip removed must equal the flux kept (it differs only by
    # the reduction): rescale the flux so the split conserves energy exactly
    om_full = cv.latlong_solid_angles(w, h)[:, None, None]
    removed = ((img - ambient).astype(np.float64) * om_full).sum(axis=(0, 1))
    kept = flux.sum(axis=0)
    flux = flux * np.where(kept > 0, removed / np.where(kept > 0, kept, 1.0), 0.0)
    return ambient.astype(np.float32), dirs, flux


def _sh9_lights_map(
    image: np.ndarray, kind: str, normals: np.ndarray, layout: str | None
) -> np.ndarray:
    # irradiance is smooth: the map reduced to 256 rows (area, integrals kept) holds all
    # of it that matters, the lights' directions to a third of a degree
    ambient, dirs, flux = split_lights(_area_reduce(_to_latlong(image, kind, layout), 256))
    coeffs = rh.project_latlong(ambient)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    out = rh.irradiance(coeffs, n).astype(np.float64)
    # the ambient above band 2, on a coarse grid, summed with the lights in one product
    coarse = _area_reduce(ambient, AMBIENT_ROWS)
    ch, cw = coarse.shape[:2]
    cdirs = cv.latlong_directions(cw, ch, dtype=np.float64).reshape(-1, 3)
    com = np.broadcast_to(cv.latlong_solid_angles(cw, ch)[:, None], (ch, cw)).reshape(-1)
    rest = coarse.reshape(-1, coarse.shape[2]).astype(np.float64) - rh.sh9_basis(cdirs) @ coeffs
    # float32 products: each term is a few ulps, the sums stay within 1e-6 of float64
    src = np.concatenate([cdirs, dirs]).T.astype(np.float32)
    weights = np.concatenate([rest * com[:, None], flux]).astype(np.float32)
    n32 = n.astype(np.float32)
    for i in range(0, n.shape[0], 1024):
        cosines = np.maximum(n32[i : i + 1024] @ src, 0.0)
        out[i : i + 1024] += cosines @ weights
    return out.reshape(*np.shape(normals)[:-1], -1).astype(np.float32)


def _sh9_map(image: np.ndarray, kind: str, normals: np.ndarray, layout: str | None) -> np.ndarray:
    return rh.irradiance(sh9_coefficients(image, kind, layout=layout), normals)


def _brute_map(image: np.ndarray, kind: str, normals: np.ndarray, layout: str | None) -> np.ndarray:
    return brute_force_irradiance(_to_latlong(image, kind, layout), normals)


METHODS: dict[str, Callable[[np.ndarray, str, np.ndarray, str | None], np.ndarray]] = {
    "sh9": _sh9_map,
    "sh9-lights": _sh9_lights_map,
    "brute-force": _brute_map,
}


def irradiance_map(
    image: np.ndarray,
    kind: str = "latlong",
    *,
    out_kind: str = "latlong",
    size: int | tuple[int, int] = (64, 32),
    method: str = "sh9-lights",
    layout: str | None = None,
    out_layout: str = "faces",
) -> np.ndarray:
    """Diffuse irradiance map of an environment.

    Parameters
    ----------
    image : ndarray
        The environment (radiance, float32).
    kind : str
        Its map kind.
    out_kind : {"latlong", "cube", "angular", "ball"}
        Map kind of the result; each pixel holds ``E(n)`` for the normal ``n`` of its
        direction (irradiance, radiance x sr; a white environment of 1 gives pi).
    size : int or (width, height)
        Result size (irradiance is smooth: small maps lose nothing).
    method : {"sh9-lights", "sh9", "brute-force"}
        See ``METHODS``. The default, ``"sh9-lights"``, stays within 1 % mean / 5 % max
        of brute force on skies with a sun over bright or dark ground and rooms with
        lamps (0.2 % / 1 % typical), where the nine coefficients alone ring (6 to 28 %
        mean, 35 to 300 % max, bench/probe.py), at a few times the cost of SH9.
    layout, out_layout : str
        Cube layouts of input and output.
    """
    if method not in METHODS:
        raise cv.ConventionError(
            f"unknown irradiance method {method!r}; expected one of {list(METHODS)}"
        )
    dirs, valid = cv.map_directions(out_kind, size)
    out = METHODS[method](image, kind, dirs, layout)
    out[~valid] = 0.0
    if out_kind == "cube":
        return cv.faces_to_layout(out, out_layout)
    return out


__all__ = [
    "AMBIENT_ROWS",
    "LIGHT_THRESHOLD",
    "MAX_LIGHTS",
    "METHODS",
    "brute_force_irradiance",
    "irradiance_map",
    "map_solid_angles",
    "sh9_coefficients",
    "split_lights",
]
