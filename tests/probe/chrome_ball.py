"""An independent chrome-ball renderer for the ball-finding tests (numpy only).

Written apart from ``simulators`` and ``pipeline`` so the ball fit is checked against
images neither of them made: a pinhole (or orthographic) camera looks at a chrome
sphere in front of a flat backdrop at a finite distance; rays that miss the backdrop
see an analytic environment at infinity. Everything is ray traced per sample:

- camera ray -> sphere (``|o + t v - c| = a``, the nearer root) -> mirror reflection
  ``d = v - 2 (v . n) n`` -> backdrop plane or environment;
- the ball reflects the unpolarised Fresnel reflectance of a conductor (Born & Wolf,
  *Principles of Optics*, sec. 14.2.1, eqs. for ``r_s``, ``r_p`` with complex index), or
  a constant;
- each pixel is the mean of ``ss x ss`` samples spread over its area, and the pixels
  within ``rim_px`` of the outline get ``rim_ss x rim_ss`` samples (the compressed
  reflection near the rim needs them) (a box filter: the ideal
  sensor), then an optional Gaussian lens blur and multiplicative noise.

The ball's outline is known exactly: on the optical axis of a pinhole it is a circle of
radius ``f tan(asin(a / D))`` about the principal point; under an orthographic camera a
circle of radius ``a`` (pixels) about the ball centre. The rim reflects the backdrop:
at grazing incidence the reflected ray leaves along the camera ray, so just inside the
outline the ball shows what lies just outside it (the hard case for an edge finder).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: chromium's complex refractive index at about 650, 550 and 450 nm (rounded values of
#: the Rakic et al. 1998 fit; any metal-like index gives the same hard rim)
CHROMIUM = (complex(3.1, 3.3), complex(2.8, 3.4), complex(2.4, 3.2))


def conductor_reflectance(cos_i: np.ndarray, eta: complex) -> np.ndarray:
    """Unpolarised Fresnel reflectance of a conductor of complex index ``eta``."""
    c = np.clip(cos_i, 0.0, 1.0).astype(np.complex128)
    s2 = 1.0 - c * c
    root = np.sqrt(eta * eta - s2)
    rs = (c - root) / (c + root)
    rp = (eta * eta * c - root) / (eta * eta * c + root)
    return (0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)).real


def studio_environment(d: np.ndarray) -> np.ndarray:
    """A lamp-lit room at infinity: floor, walls, a window and two soft boxes (RGB)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    wall = 30.0 * (1.0 + 0.2 * np.sin(3.0 * x + 1.0) * np.cos(2.0 * z) + 0.15 * y)
    out = np.stack([wall, 0.93 * wall, 0.8 * wall], -1)
    floor = y < -0.3
    wood = 12.0 * (1.0 + 0.25 * np.sin(18.0 * x + 5.0 * z))
    out[floor] = np.stack([wood, 0.7 * wood, 0.5 * wood], -1)[floor]
    window = (x > 0.45) & (x < 0.85) & (y > 0.05) & (y < 0.5)
    out[window] = [900.0, 1000.0, 1200.0]
    for axis, size in (((-0.5, 0.7, 0.5), 0.12), ((0.3, 0.6, 0.74), 0.08)):
        a = np.asarray(axis) / np.linalg.norm(axis)
        out[(d @ a) > math.cos(size)] = [4000.0, 3800.0, 3400.0]
    return out


def outdoor_environment(d: np.ndarray) -> np.ndarray:
    """Clear sky over grass at infinity: horizon gradient, a sun, a darker ground (RGB)."""
    y = d[..., 1]
    el = np.arcsin(np.clip(y, -1.0, 1.0))
    sky = np.stack(
        [
            400.0 + 1500.0 * np.exp(-el / 0.25),
            700.0 + 1500.0 * np.exp(-el / 0.25),
            1500.0 + 1200.0 * np.exp(-el / 0.3),
        ],
        -1,
    )
    ground_l = 150.0 * (1.0 + 0.15 * np.sin(25.0 * d[..., 0]) * np.cos(21.0 * d[..., 2]))
    ground = np.stack([0.6 * ground_l, 0.8 * ground_l, 0.4 * ground_l], -1)
    out = np.where((y >= 0.0)[..., None], sky, ground)
    sun = np.array([0.55, 0.6, 0.58])
    sun /= np.linalg.norm(sun)
    out[(d @ sun) > math.cos(math.radians(0.6))] = [1.5e6, 1.45e6, 1.3e6]
    return out


def smooth_backdrop(xy: np.ndarray) -> np.ndarray:
    """A grey seamless-paper backdrop: a gentle light fall-off and a hint of colour."""
    x, y = xy[..., 0], xy[..., 1]
    lev = 60.0 * (1.0 + 0.25 * np.tanh(0.4 * x) - 0.15 * y / (1.0 + np.abs(y)))
    return np.stack([lev, 0.97 * lev, 0.92 * lev], -1)


def textured_backdrop(xy: np.ndarray) -> np.ndarray:
    """A painted wall: the smooth backdrop with a fine stripe and a blotch pattern."""
    x, y = xy[..., 0], xy[..., 1]
    tex = 1.0 + 0.3 * np.sin(9.0 * x + 3.0 * np.sin(5.0 * y)) * np.cos(7.0 * y)
    return smooth_backdrop(xy) * tex[..., None]


@dataclass(frozen=True)
class ChromeBall:
    """A chrome ball in front of a backdrop, seen by a pinhole or orthographic camera.

    Lengths are in units of the ball radius; pixel quantities in pixels.

    Parameters
    ----------
    width, height : int
        Image size.
    radius_px : float
        Radius of the ball's outline in the image.
    centre_px : (float, float)
        The outline's centre (continuous pixels: pixel ``i`` spans ``[i, i + 1)``). For a
        pinhole this is the principal point, the ball sitting on the optical axis.
    distance : float or None
        Camera to ball centre, in ball radii (None: orthographic camera).
    backdrop_distance : float
        Ball centre to the backdrop plane behind it, in ball radii.
    environment, backdrop : callable
        Radiance of a direction at infinity, and of a point ``(x, y)`` on the backdrop.
    eta : tuple of complex or None
        Complex index per channel for Fresnel reflectance; None for ``reflectance``.
    reflectance : float
        Constant reflectance when ``eta`` is None.
    """

    width: int
    height: int
    radius_px: float
    centre_px: tuple[float, float]
    distance: float | None = 8.0
    backdrop_distance: float = 6.0
    environment: object = studio_environment
    backdrop: object = smooth_backdrop
    eta: tuple[complex, ...] | None = CHROMIUM
    reflectance: float = 0.6

    @property
    def focal_px(self) -> float:
        """Focal length in pixels that gives the outline radius at this distance."""
        if self.distance is None:
            raise ValueError("an orthographic camera has no focal length")
        return self.radius_px / math.tan(math.asin(1.0 / self.distance))

    def _shade(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Radiance at continuous pixel positions ``x, y`` (1-D arrays), RGB float64."""
        cx, cy = self.centre_px
        n = x.size
        if self.distance is None:  # orthographic: parallel rays along -z, 1 px = 1/r
            o = np.stack([(x - cx) / self.radius_px, (cy - y) / self.radius_px,
                          np.full(n, 10.0)], -1)  # fmt: skip
            v = np.tile([0.0, 0.0, -1.0], (n, 1))
        else:
            f = self.focal_px
            o = np.tile([0.0, 0.0, self.distance], (n, 1))
            v = np.stack([(x - cx) / f, (cy - y) / f, -np.ones(n)], -1)
            v /= np.linalg.norm(v, axis=-1, keepdims=True)
        # the sphere is the unit sphere at the origin
        b = np.sum(o * v, -1)
        disc = b * b - (np.sum(o * o, -1) - 1.0)
        hit = disc > 0.0
        t = -b - np.sqrt(np.where(hit, disc, 0.0))
        p = o + t[:, None] * v
        nrm = p  # unit sphere: the normal is the point
        vn = np.sum(v * nrm, -1)
        refl = v - 2.0 * vn[:, None] * nrm
        start = np.where(hit[:, None], p, o)
        ray = np.where(hit[:, None], refl, v)
        out = self._trace(start, ray)
        if self.eta is None:
            fr = np.full((n, 3), self.reflectance)
        else:
            cos_i = np.clip(-vn, 0.0, 1.0)
            fr = np.stack([conductor_reflectance(cos_i, e) for e in self.eta], -1)
        return np.where(hit[:, None], fr * out, out)

    def _trace(self, start: np.ndarray, ray: np.ndarray) -> np.ndarray:
        """The backdrop plane ``z = -backdrop_distance`` where a ray meets it, else the sky."""
        zb = -self.backdrop_distance
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (zb - start[:, 2]) / ray[:, 2]
        meets = (ray[:, 2] < 0.0) & (t > 0.0)
        q = start + np.where(meets, t, 0.0)[:, None] * ray
        return np.where(
            meets[:, None],
            self.backdrop(q[:, :2]),
            self.environment(ray / np.linalg.norm(ray, axis=-1, keepdims=True)),
        )

    def render(
        self,
        *,
        ss: int = 2,
        rim_ss: int = 16,
        rim_px: float = 6.0,
        blur_px: float = 0.0,
        noise: float = 0.0,
        seed: int = 0,
    ) -> np.ndarray:
        """The image, float32 ``(height, width, 3)``.

        Without blur each pixel is the mean of its samples (a box filter: the ideal
        sensor). With ``blur_px`` the scene is sampled ``rim_ss`` times per pixel side
        everywhere, blurred by a Gaussian of ``blur_px`` pixels at that resolution (a lens
        blur before the pixels integrate) and box-reduced; keep such images small.
        """
        h, w = self.height, self.width
        if blur_px > 0:
            from scipy.ndimage import gaussian_filter

            k = rim_ss
            fine = np.empty((h * k, w * k, 3), np.float32)
            xs = (np.arange(w * k) + 0.5) / k
            for r0 in range(0, h * k, 64):
                ys = (np.arange(r0, min(h * k, r0 + 64)) + 0.5) / k
                gx, gy = np.meshgrid(xs, ys)
                fine[r0 : r0 + len(ys)] = self._shade(gx.ravel(), gy.ravel()).reshape(
                    len(ys), w * k, 3
                )
            fine = gaussian_filter(fine, (blur_px * k, blur_px * k, 0), mode="nearest")
            img = fine.reshape(h, k, w, k, 3).mean(axis=(1, 3), dtype=np.float64)
        else:
            img = self._box(ss, rim_ss, rim_px)
        if noise > 0:
            img *= np.random.default_rng(seed).lognormal(0.0, noise, img.shape)
        return img.astype(np.float32)

    def _box(self, ss: int, rim_ss: int, rim_px: float) -> np.ndarray:
        h, w = self.height, self.width
        cx, cy = self.centre_px
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
        dist = np.hypot(xs + 0.5 - cx, ys + 0.5 - cy) - self.radius_px
        offs = (np.arange(ss) + 0.5) / ss
        acc = np.zeros((h * w, 3))
        fx, fy = xs.ravel(), ys.ravel()
        for oy in offs:
            for ox in offs:
                acc += self._shade(fx + ox, fy + oy)
        img = (acc / (ss * ss)).reshape(h, w, 3)
        ry, rx = np.nonzero(np.abs(dist) < rim_px)
        offs = (np.arange(rim_ss) + 0.5) / rim_ss
        acc = np.zeros((ry.size, 3))
        for oy in offs:
            for ox in offs:
                acc += self._shade(rx + ox, ry + oy)
        img[ry, rx] = acc / (rim_ss * rim_ss)
        return img
