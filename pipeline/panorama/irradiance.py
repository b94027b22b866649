"""Diffuse irradiance of an environment map: SH9 or brute-force cosine convolution.

``E(n) = integral L(omega) max(0, n . omega) d omega`` (the irradiance a Lambertian
surface with normal ``n`` receives; radiance units times steradians).

Methods (``METHODS``, dispatched by ``method=``):

``"sh9"``
    Ramamoorthi & Hanrahan 2001 (:mod:`pipeline.panorama.ramamoorthi2001`): nine
    coefficients, exact for a constant map, about 1% mean error on typical skies.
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
    image: np.ndarray, normals: np.ndarray, *, max_source: int = 128, chunk: int = 2048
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


def _sh9_map(image: np.ndarray, kind: str, normals: np.ndarray, layout: str | None) -> np.ndarray:
    return rh.irradiance(sh9_coefficients(image, kind, layout=layout), normals)


def _brute_map(image: np.ndarray, kind: str, normals: np.ndarray, layout: str | None) -> np.ndarray:
    return brute_force_irradiance(_to_latlong(image, kind, layout), normals)


METHODS: dict[str, Callable[[np.ndarray, str, np.ndarray, str | None], np.ndarray]] = {
    "sh9": _sh9_map,
    "brute-force": _brute_map,
}


def irradiance_map(
    image: np.ndarray,
    kind: str = "latlong",
    *,
    out_kind: str = "latlong",
    size: int | tuple[int, int] = (64, 32),
    method: str = "sh9",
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
    method : {"sh9", "brute-force"}
        See ``METHODS``.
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
    "METHODS",
    "brute_force_irradiance",
    "irradiance_map",
    "map_solid_angles",
    "sh9_coefficients",
]
