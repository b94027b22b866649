"""The viewer's frame rendered on the CPU with ``pipeline.panorama`` and ``pipeline.tonemap``.

The page's shaders and this module follow one definition of the frame:

1. **Scene** (radiance, scene units). Each pixel's ray (:meth:`ViewState.rays`) meets the
   nearest of two spheres, or nothing.

   * Nothing: the environment in the ray's direction.
   * The mirror sphere at ``p`` with world-space normal ``n = (p - c) / r``: the ray
     ``r = d - 2 (d . n) n`` reflected there sees the diffuse sphere if it meets it,
     else the environment; times Schlick's ``F = F0 + (1 - F0)(1 - cos)^5`` when Fresnel
     is on (else 1, a perfect mirror).
   * The diffuse sphere: ``albedo E(n) / pi`` with ``E`` the irradiance map read at the
     normal (bilinear), or the SH9 irradiance (Ramamoorthi & Hanrahan 2001, eq. 13).

   The environment is read from its cube map by :meth:`pipeline.panorama.SourceMap.read`
   with trilinear mip-mapping: the footprint of a background pixel is the view's centre
   pixel angle ``a``, that of a reflection ``a sqrt((1 + 2 t / (r c)) (1 + 2 t / r))``
   (the spread of the reflected rays off a sphere of radius ``r`` at distance ``t``,
   incidence cosine ``c``: geometric mean of the two axes). The shader computes the
   same level of detail, ``log2(footprint / texel) - 0.5``, and reads ``textureLod``.
2. **Exposure**: times ``2^ev``, clipped at :data:`HALF_MAX` (the page's RGBA16F buffers).
3. **Bloom** (:func:`pipeline.tonemap.pyramid.add_pyramid_bloom`): the energy above
   ``2^threshold`` spread by the blur pyramid of :mod:`pipeline.tonemap.pyramid`, equal
   weights over its levels, times ``bloom``.
4. **Tone mapping** of the result, by the pipeline's operators with the look's fixed
   parameters (no statistic of the frame, so nothing pumps as the camera moves):
   ``linear`` :func:`~pipeline.tonemap.linear.tonemap_linear` (white 1, sRGB curve);
   ``scurve`` :func:`~pipeline.tonemap.reinhard_devlin2005.tonemap_photoreceptor` with
   ``sigma``, ``n`` and no normalisation; ``reinhard``
   :func:`~pipeline.tonemap.reinhard2002.tonemap_reinhard_global` with key and log-average
   1 (the exposure is the key) and ``L_white``; ``retinex``
   :func:`~pipeline.tonemap.pyramid.retinex_display` with the surround of the scene
   before bloom (:func:`~pipeline.tonemap.pyramid.retinex_surround`, the same pyramid).
5. **Display**: sRGB-encoded, 8-bit codes (:func:`pipeline.tonemap.to_srgb8`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.viewer.environment import Environment
from rig.viewer.state import HALF_MAX, ViewState

#: region codes of :attr:`Frame.regions`
BACKGROUND, MIRROR, MATTE = 0, 1, 2
#: rays start this far off a surface (scene units), in the shader too
EPSILON = 1e-4


@dataclass
class Frame:
    """A CPU-rendered frame: what the page would show, and what each pixel sees."""

    display: np.ndarray  # (H, W, 3) uint8 sRGB
    scene: np.ndarray  # (H, W, 3) float32, exposure-scaled radiance before bloom
    regions: np.ndarray  # (H, W) uint8: BACKGROUND, MIRROR, MATTE


class _Maps:
    """The environment's cube maps, ready to read (built once per environment)."""

    def __init__(self, env: Environment) -> None:
        from pipeline.panorama import SourceMap

        self.env = SourceMap(env.faces, "cube")
        self.irradiance = SourceMap(env.irradiance, "cube", levels=1)
        self.sh9 = env.sh9

    @property
    def max_lod(self) -> int:
        """Finest-to-coarsest mip levels the environment offers, minus one."""
        return len(self.env.levels) - 1


_CACHE: dict[int, tuple[Environment, _Maps]] = {}


def maps_for(env: Environment) -> _Maps:
    """The readable maps of ``env`` (cached for the last environment)."""
    hit = _CACHE.get(id(env))
    if hit is not None and hit[0] is env:
        return hit[1]
    _CACHE.clear()
    maps = _Maps(env)
    _CACHE[id(env)] = (env, maps)
    return maps


def hit_sphere(origin: np.ndarray, d: np.ndarray, sphere: tuple[float, ...]) -> np.ndarray:
    """Distance along unit rays ``d`` to a sphere ``(x, y, z, r)``; ``inf`` for a miss.

    The nearer root beyond :data:`EPSILON`, else the farther one (a ray from inside).
    """
    c = np.asarray(sphere[:3], np.float64)
    oc = np.asarray(origin, np.float64) - c
    b = np.einsum("...i,...i->...", oc, d) if oc.ndim > 1 else d @ oc
    cc = (np.einsum("...i,...i->...", oc, oc) if oc.ndim > 1 else oc @ oc) - sphere[3] ** 2
    h = b * b - cc
    ok = h >= 0
    root = np.sqrt(np.where(ok, h, 0.0))
    t0, t1 = -b - root, -b + root
    t = np.where(t0 > EPSILON, t0, np.where(t1 > EPSILON, t1, np.inf))
    return np.where(ok, t, np.inf)


def _diffuse(maps: _Maps, state: ViewState, normals: np.ndarray) -> np.ndarray:
    from pipeline.panorama.ramamoorthi2001 import irradiance

    if normals.shape[0] == 0:
        return np.zeros((0, 3), np.float64)
    if state.irradiance == "sh9":
        e = np.asarray(irradiance(maps.sh9, normals), np.float64)
    else:
        e = np.asarray(maps.irradiance.read(normals.astype(np.float32)), np.float64)
    return np.maximum(e, 0.0) * (state.albedo / np.pi)


def _env(maps: _Maps, dirs: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    if dirs.shape[0] == 0:
        return np.zeros((0, 3), np.float64)
    return np.asarray(
        maps.env.read(dirs.astype(np.float32), footprint.astype(np.float32)), np.float64
    )


def scene_radiance(env: Environment, state: ViewState, width: int, height: int):
    """Step 1 of the module notes: radiance ``(H, W, 3)`` float64 and the region codes."""
    maps = maps_for(env)
    d = state.rays(width, height).reshape(-1, 3)
    eye = np.asarray(state.pos, np.float64)
    t_mirror = hit_sphere(eye, d, state.mirror)
    t_matte = hit_sphere(eye, d, state.matte)
    regions = np.full(d.shape[0], BACKGROUND, np.uint8)
    regions[(t_mirror < np.inf) & (t_mirror <= t_matte)] = MIRROR
    regions[(t_matte < np.inf) & (t_matte < t_mirror)] = MATTE
    fp_pix = state.pixel_angle(height)
    out = np.zeros((d.shape[0], 3), np.float64)

    bg = regions == BACKGROUND
    out[bg] = _env(maps, d[bg], np.full(int(bg.sum()), fp_pix))

    dm = regions == MATTE
    p = eye + d[dm] * t_matte[dm, None]
    c = np.asarray(state.matte[:3])
    out[dm] = _diffuse(maps, state, (p - c) / state.matte[3])

    mm = np.flatnonzero(regions == MIRROR)
    if mm.size:
        dd = d[mm]
        t = t_mirror[mm]
        r_m = state.mirror[3]
        p = eye + dd * t[:, None]
        n = (p - np.asarray(state.mirror[:3])) / r_m
        cos = np.clip(-np.einsum("ij,ij->i", dd, n), 0.0, 1.0)
        refl = dd + 2.0 * cos[:, None] * n
        refl /= np.linalg.norm(refl, axis=1, keepdims=True)
        t2 = hit_sphere(p + refl * EPSILON, refl, state.matte)
        sees = t2 < np.inf
        col = np.zeros((mm.size, 3), np.float64)
        q = p[sees] + refl[sees] * (EPSILON + t2[sees, None])
        col[sees] = _diffuse(maps, state, (q - np.asarray(state.matte[:3])) / state.matte[3])
        grow = np.sqrt((1.0 + 2.0 * t / (r_m * np.maximum(cos, 1e-3))) * (1.0 + 2.0 * t / r_m))
        col[~sees] = _env(maps, refl[~sees], fp_pix * grow[~sees])
        if state.fresnel:
            f = state.f0 + (1.0 - state.f0) * (1.0 - cos) ** 5
            col *= f[:, None]
        out[mm] = col
    return out.reshape(height, width, 3), regions.reshape(height, width)


def tone_map(scene: np.ndarray, state: ViewState) -> np.ndarray:
    """Steps 3-4 of the module notes on exposure-scaled radiance; sRGB-encoded floats."""
    from pipeline.tonemap.linear import tonemap_linear
    from pipeline.tonemap.pyramid import (
        add_pyramid_bloom,
        default_levels,
        retinex_display,
        retinex_surround,
        retinex_weights,
    )
    from pipeline.tonemap.reinhard2002 import tonemap_reinhard_global
    from pipeline.tonemap.reinhard_devlin2005 import tonemap_photoreceptor

    levels = default_levels(scene.shape)
    glared = add_pyramid_bloom(
        scene, threshold=2.0**state.threshold, strength=state.bloom, levels=levels
    )
    if state.op == "linear":
        return tonemap_linear(glared, white=1.0, gamma=None)
    if state.op == "scurve":
        return tonemap_photoreceptor(glared, sigma=state.sigma, n=state.n, normalize=False)
    if state.op == "reinhard":
        return tonemap_reinhard_global(glared, key=1.0, log_average=1.0, l_white=state.white)
    weights = retinex_weights(levels, state.surrounds)
    surround = retinex_surround(scene, white=1.0, levels=levels, weights=weights)
    return retinex_display(glared, surround, white=1.0, gain=state.gain, offset=state.offset)


def render(env: Environment, state: ViewState, width: int, height: int) -> Frame:
    """The frame the page shows for ``state`` at ``width x height`` (module notes)."""
    from pipeline.tonemap import to_srgb8

    radiance, regions = scene_radiance(env, state, width, height)
    scene = np.minimum(radiance * 2.0**state.ev, HALF_MAX).astype(np.float32)
    display = to_srgb8(tone_map(scene, state))
    return Frame(display=display, scene=scene, regions=regions)


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """PSNR in dB of two 8-bit images over ``mask`` (peak 255); ``inf`` when identical."""
    x = np.asarray(a, np.float64)
    y = np.asarray(b, np.float64)
    diff = (x - y) ** 2
    if mask is not None:
        diff = diff[np.asarray(mask, bool)]
    mse = float(diff.mean()) if diff.size else 0.0
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def interior(regions: np.ndarray, code: int) -> np.ndarray:
    """Pixels of region ``code`` whose 8 neighbours are in it too (silhouettes excluded)."""
    m = regions == code
    out = m.copy()
    out[0, :] = out[-1, :] = False
    out[:, 0] = out[:, -1] = False
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out[1:-1, 1:-1] &= m[1 + dy : m.shape[0] - 1 + dy, 1 + dx : m.shape[1] - 1 + dx]
    return out
