"""A physically plausible outdoor lat-long built analytically (no simulator code).

No measured outdoor HDR panorama ships with the tests, so this stands in for one:

- clear sky: the Perez all-weather luminance distribution with Preetham, Shirley &
  Smits's turbidity fits for luminance ``Y`` and chromaticity ``x, y`` ("A practical
  analytic model for daylight", SIGGRAPH 1999, appendix A.2 and eqs. for the zenith
  values), converted xyY -> XYZ -> linear sRGB (IEC 61966-2-1 matrix);
- the sun: a disk of 0.266 degrees angular radius with limb darkening, whose direct
  normal illuminance is ``sun_to_sky`` times the sky's horizontal illuminance (about 5
  on a clear day); rendered by area (the pixels around it supersampled 32 x 32);
- a skyline of buildings and trees up to ~14 degrees, and a textured ground of albedo
  (0.05-0.3 by default) lit by sun and sky (Lambertian: ``L = albedo E / pi``); facades facing the
  sun are lit by it.

The ``(width, height)`` map follows the project's lat-long convention (centre -Z, +Y
up, ``u = 0.5 + atan2(x, -z) / 2 pi``, ``v = acos(y) / pi``), written out here.
"""

from __future__ import annotations

import math

import numpy as np

_XYZ_TO_SRGB = np.array(
    [[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]]
)


def _perez(theta: np.ndarray, gamma: np.ndarray, coeffs: tuple[float, ...]) -> np.ndarray:
    a, b, c, d, e = coeffs
    cos_t = np.maximum(np.cos(theta), 0.01)
    return (1.0 + a * np.exp(b / cos_t)) * (1.0 + c * np.exp(d * gamma) + e * np.cos(gamma) ** 2)


def _preetham(turbidity: float) -> tuple[tuple[float, ...], ...]:
    t = turbidity
    big_y = (0.1787 * t - 1.4630, -0.3554 * t + 0.4275, -0.0227 * t + 5.3251,
             0.1206 * t - 2.5771, -0.0670 * t + 0.3703)  # fmt: skip
    x = (-0.0193 * t - 0.2592, -0.0665 * t + 0.0008, -0.0004 * t + 0.2125,
         -0.0641 * t - 0.8989, -0.0033 * t + 0.0452)  # fmt: skip
    y = (-0.0167 * t - 0.2608, -0.0950 * t + 0.0092, -0.0079 * t + 0.2102,
         -0.0441 * t - 1.6537, -0.0109 * t + 0.0529)  # fmt: skip
    return big_y, x, y


def _zenith(turbidity: float, theta_s: float) -> tuple[float, float, float]:
    t, ts = turbidity, theta_s
    chi = (4.0 / 9.0 - t / 120.0) * (math.pi - 2.0 * ts)
    yz = ((4.0453 * t - 4.9710) * math.tan(chi) - 0.2155 * t + 2.4192) * 1000.0  # cd/m^2
    th = np.array([ts**3, ts**2, ts, 1.0])
    tt = np.array([t * t, t, 1.0])
    mx = np.array([[0.00166, -0.00375, 0.00209, 0.0], [-0.02903, 0.06377, -0.03202, 0.00394],
                   [0.11693, -0.21196, 0.06052, 0.25886]])  # fmt: skip
    my = np.array([[0.00275, -0.00610, 0.00317, 0.0], [-0.04214, 0.08970, -0.04153, 0.00516],
                   [0.15346, -0.26756, 0.06670, 0.26688]])  # fmt: skip
    return yz, float(tt @ mx @ th), float(tt @ my @ th)


def _directions(width: int, height: int, ss: int = 1) -> np.ndarray:
    """Directions at ``ss x ss`` sample positions per pixel, ``(height*ss, width*ss, 3)``."""
    u = (np.arange(width * ss) + 0.5) / (width * ss)
    v = (np.arange(height * ss) + 0.5) / (height * ss)
    phi = (u - 0.5) * 2.0 * math.pi
    theta = v * math.pi
    st = np.sin(theta)[:, None]
    return np.stack(
        [st * np.sin(phi)[None, :], np.repeat(np.cos(theta)[:, None], phi.size, 1),
         -st * np.cos(phi)[None, :]], -1,
    )  # fmt: skip


class OutdoorSky:
    """The radiance of a clear day outdoors (linear sRGB, ~cd/m^2), by direction.

    Parameters
    ----------
    sun_elevation_deg, sun_azimuth_deg : float
        Sun position; azimuth from -Z toward +X.
    turbidity : float
        Preetham's turbidity (2 clear .. 10 hazy).
    sun_to_sky : float
        Direct normal illuminance of the sun over the sky's horizontal illuminance.
    ground_albedo : (float, float)
        Range of the ground's albedo (grass and asphalt 0.05-0.25, fresh snow 0.8).
    seed : int
        Skyline and ground texture.
    """

    def __init__(
        self,
        sun_elevation_deg: float = 40.0,
        sun_azimuth_deg: float = 130.0,
        *,
        turbidity: float = 2.5,
        sun_to_sky: float = 5.0,
        ground_albedo: tuple[float, float] = (0.05, 0.3),
        seed: int = 0,
    ) -> None:
        self.albedo = ground_albedo
        el, az = math.radians(sun_elevation_deg), math.radians(sun_azimuth_deg)
        ce = math.cos(el)
        self.sun = np.array([ce * math.sin(az), math.sin(el), -ce * math.cos(az)])
        self.theta_s = math.pi / 2 - el
        self.turbidity = turbidity
        self.coeffs = _preetham(turbidity)
        self.zenith = _zenith(turbidity, self.theta_s)
        rng = np.random.default_rng(seed)
        # skyline: buildings (flat tops) and trees (round tops) by azimuth, degrees
        self._sky_az = np.sort(rng.uniform(-180.0, 180.0, 40))
        self._sky_h = rng.uniform(0.0, 14.0, 40) * (rng.random(40) < 0.7)
        self._tex = rng.normal(size=(4, 3))
        # the sky's horizontal illuminance, by quadrature, sets the sun's radiance
        d = _directions(256, 128).reshape(-1, 3)
        om = _solid_angles(256, 128).reshape(-1)
        up = d[:, 1] > 0
        e_sky = float(np.sum(self._sky_rgb(d[up]).mean(-1) * d[up, 1] * om[up]))
        self.sun_radius = math.radians(0.266)
        disk = 2.0 * math.pi * (1.0 - math.cos(self.sun_radius))
        # limb darkening 1 - 0.6 (1 - mu) keeps 80 % of the flat disk's flux
        self.sun_radiance = sun_to_sky * e_sky / (0.8 * disk)
        self.e_ground = sun_to_sky * e_sky * math.sin(el) + e_sky

    def _sky_rgb(self, d: np.ndarray) -> np.ndarray:
        theta = np.arccos(np.clip(d[..., 1], -1.0, 1.0))
        gamma = np.arccos(np.clip(d @ self.sun, -1.0, 1.0))
        out = []
        for k, zen in enumerate(self.zenith):
            ratio = _perez(theta, gamma, self.coeffs[k]) / _perez(
                np.array(0.0), np.array(self.theta_s), self.coeffs[k]
            )
            out.append(zen * ratio)
        big_y, x, y = out
        big_x = x / y * big_y
        big_z = (1.0 - x - y) / y * big_y
        rgb = np.stack([big_x, big_y, big_z], -1) @ _XYZ_TO_SRGB.T
        return np.maximum(rgb, 0.0)

    def _skyline_deg(self, az_deg: np.ndarray) -> np.ndarray:
        i = np.searchsorted(self._sky_az, az_deg) % self._sky_az.size
        return self._sky_h[i]

    def radiance(self, d: np.ndarray) -> np.ndarray:
        """Radiance at unit directions ``d (..., 3)``, RGB float64."""
        d = np.asarray(d, np.float64)
        x, y, z = d[..., 0], d[..., 1], d[..., 2]
        el = np.degrees(np.arcsin(np.clip(y, -1.0, 1.0)))
        az = np.degrees(np.arctan2(x, -z))
        out = self._sky_rgb(d)
        mu = np.cos(np.arccos(np.clip(d @ self.sun, -1.0, 1.0)) / self.sun_radius * (math.pi / 2))
        on_sun = (d @ self.sun) > math.cos(self.sun_radius)
        limb = 1.0 - 0.6 * (1.0 - np.clip(mu, 0.0, 1.0))
        disk = (self.sun_radiance * limb)[..., None] * np.array([1.0, 0.97, 0.9])
        out = np.where(on_sun[..., None], disk, out)
        # ground: albedo texture lit by sun and sky
        t = self._tex
        tex = 0.5 + 0.25 * np.sin(t[0, 0] * 40 * x + t[0, 1] * 37 * z) * np.cos(t[1, 0] * 29 * z)
        lo, hi = self.albedo
        albedo = lo + (hi - lo) * np.clip(tex + 0.1 * np.sin(90 * x * z), 0.0, 1.0)
        ground = (albedo * self.e_ground / math.pi)[..., None] * np.array([0.9, 1.0, 0.7])
        out = np.where((y < 0)[..., None], ground, out)
        # skyline: facades lit by the sky, and by the sun when they face it
        sky_h = self._skyline_deg(az)
        facing = np.clip(np.cos(np.radians(az) - math.atan2(self.sun[0], -self.sun[2])), 0.0, 1.0)
        facade = 0.15 * (0.3 * self.e_ground + 0.7 * facing * self.e_ground) / math.pi
        lit = facade[..., None] * np.array([1.0, 0.95, 0.85])
        out = np.where(((y >= 0) & (el < sky_h))[..., None], lit, out)
        return out

    def latlong(self, width: int, height: int) -> np.ndarray:
        """The map, area-integrated (2 x 2 samples, 32 x 32 in the pixels at the sun)."""
        hi = self.radiance(_directions(width, height, 2)).reshape(height, 2, width, 2, 3)
        img = hi.mean(axis=(1, 3))
        d = _directions(width, height)
        near = np.nonzero((d @ self.sun) > math.cos(self.sun_radius + 2.5 * math.pi / height))
        ss = 32
        for r, c in zip(*near, strict=True):
            u = (c + (np.arange(ss) + 0.5) / ss) / width
            v = (r + (np.arange(ss) + 0.5) / ss) / height
            phi, theta = (u - 0.5) * 2 * math.pi, v * math.pi
            st = np.sin(theta)[:, None]
            dd = np.stack([st * np.sin(phi)[None], np.repeat(np.cos(theta)[:, None], ss, 1),
                           -st * np.cos(phi)[None]], -1)  # fmt: skip
            # weight the samples by sin(theta): the pixel's solid angle is not uniform
            wgt = np.repeat(np.sin(theta)[:, None], ss, 1)
            img[r, c] = np.sum(self.radiance(dd) * wgt[..., None], axis=(0, 1)) / wgt.sum()
        return img.astype(np.float32)


def _solid_angles(width: int, height: int) -> np.ndarray:
    te = np.linspace(0.0, math.pi, height + 1)
    band = (np.cos(te[:-1]) - np.cos(te[1:])) * (2.0 * math.pi / width)
    return np.broadcast_to(band[:, None], (height, width))
