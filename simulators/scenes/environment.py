"""HDR environments at infinity: an analytic sun-and-sky, or a user's lat-long map.

An environment is a radiance function of direction only, ``L(omega)``, and also a
scene (a camera pointed at it sees the sky). Lat-long convention (``docs/design.md``,
"Lat-long"): ``u = 0.5 + atan2(x, -z) / (2 pi)``, ``v = acos(y) / pi``; pixel ``(i, j)`` of a W x H
map has its centre at ``u = (j + 0.5) / W``, ``v = (i + 0.5) / H``; the image centre is
-Z. Azimuths of the sun are measured from -Z toward +X, so they grow with ``u``.
"""

from __future__ import annotations

import abc
import math
from pathlib import Path

import numpy as np

from simulators.optics import PinholeCamera
from simulators.scenes.base import Scene, SceneError, SceneFileError, Shading, WaveTexture
from simulators.world import RigPose


def latlong_directions(width: int, height: int, rows: tuple[int, int] | None = None) -> np.ndarray:
    """Unit world directions (H, W, 3) float64 at the pixel centres of a lat-long map.

    ``rows = (r0, r1)`` returns only those rows.
    """
    r0, r1 = rows if rows is not None else (0, height)
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(r0, r1) + 0.5) / height
    phi = (u - 0.5) * 2 * np.pi  # atan2(x, -z)
    theta = v * np.pi  # acos(y)
    st = np.sin(theta)[:, None]
    x = st * np.sin(phi)[None, :]
    z = -st * np.cos(phi)[None, :]
    y = np.broadcast_to(np.cos(theta)[:, None], x.shape)
    return np.stack([x, y, z], axis=-1)


class LatLongTexture:
    """A lat-long image sampled bilinearly at world directions (OpenCV ``remap``).

    ``u`` wraps around (one wrapped column is padded on each side), ``v`` clamps at the
    poles. A direction at a pixel centre returns that pixel; between centres OpenCV's
    bilinear weights are quantised to 1/32 texel (``INTER_TAB_SIZE``).

    Parameters
    ----------
    image : ndarray, (H, W, C) float32, C <= 4
        Lat-long image in hdrig's convention (``docs/design.md``, "Lat-long").
    """

    #: map width for remap (maps are reshaped to rows of this many samples)
    ROW = 2048

    def __init__(self, image: np.ndarray) -> None:
        img = np.ascontiguousarray(image, np.float32)
        self.height, self.width = img.shape[:2]
        self.padded = np.ascontiguousarray(np.concatenate([img[:, -1:], img, img[:, :1]], axis=1))

    def sample(self, dirs: np.ndarray) -> np.ndarray:
        """Values at unit ``dirs`` (..., 3) -> (..., C) float32."""
        import cv2

        d = np.asarray(dirs, np.float32)
        shape = d.shape[:-1]
        flat = d.reshape(-1, 3)
        n = flat.shape[0]
        h, w = self.height, self.width
        x = np.arctan2(flat[:, 0], -flat[:, 2])
        x *= np.float32(w / (2 * np.pi))
        x += np.float32(w / 2 + 0.5)  # + 1 for the padded column, - 0.5 for centres
        y = np.arccos(np.clip(flat[:, 1], -1, 1))
        y *= np.float32(h / np.pi)
        y -= np.float32(0.5)
        rows = -(-n // self.ROW)
        mx = np.zeros(rows * self.ROW, np.float32)
        my = np.zeros(rows * self.ROW, np.float32)
        mx[:n] = x
        my[:n] = y
        out = cv2.remap(
            self.padded,
            mx.reshape(rows, self.ROW),
            my.reshape(rows, self.ROW),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        channels = self.padded.shape[2] if self.padded.ndim == 3 else 1
        return out.reshape(rows * self.ROW, channels)[:n].reshape(*shape, channels)


def sample_latlong(image: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a lat-long image (H, W, C) at unit ``dirs`` (..., 3)."""
    return LatLongTexture(image).sample(dirs)


def direction_from_angles(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector at ``azimuth`` (from -Z toward +X) and ``elevation`` above the horizon."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(az) * math.cos(el), math.sin(el), -math.cos(az) * math.cos(el)])


#: sky tables shared between equal SkyEnvironments (small LRU, insertion order)
_TABLES: dict[tuple, np.ndarray] = {}
_TEXTURES: dict[tuple, LatLongTexture] = {}


class Environment(Scene):
    """Radiance at infinity as a function of direction; rendered directly it is a sky view."""

    @abc.abstractmethod
    def radiance(self, dirs: np.ndarray) -> np.ndarray:
        """Scene-linear RGB radiance (..., 3) float32 arriving from unit ``dirs`` (..., 3)."""

    def latlong(self, width: int, height: int | None = None) -> np.ndarray:
        """The environment as a lat-long image (H, W, 3) float32 (``height = width / 2``).

        Each pixel is the radiance at its centre direction (point sampled, the truth
        a panorama stage should recover at that resolution).
        """
        height = height or width // 2
        out = np.empty((height, width, 3), np.float32)
        step = max(1, (1 << 20) // width)
        for r0 in range(0, height, step):
            r1 = min(height, r0 + step)
            out[r0:r1] = self.radiance(latlong_directions(width, height, (r0, r1)))
        return out

    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """Rays see the environment directly."""
        return Shading(radiance=self.radiance(dirs))

    def default_camera(self, width: int, height: int) -> PinholeCamera:
        """A 12 mm wide angle (about 113 x 90 degrees on full frame): sky, horizon, ground."""
        return PinholeCamera(width, height, focal_length_mm=12.0, distance_mm=1000.0)

    def ambient(self) -> np.ndarray:
        """Mean radiance over the upper hemisphere (3,) float64, Fibonacci-sampled.

        Used as the diffuse light on objects in the scene (camera body, tripod).
        """
        n = 512
        k = np.arange(n) + 0.5
        y = k / n
        r = np.sqrt(1 - y * y)
        phi = k * math.pi * (3 - math.sqrt(5))
        d = np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=-1)
        return self.radiance(d).astype(np.float64).mean(axis=0)


class SkyEnvironment(Environment):
    """Analytic daylight: sun disk, sky with horizon glow and clouds, textured ground.

    Radiance model (scene-linear RGB, ~cd/m^2), ``s`` the sun direction, ``el`` the
    elevation of the view direction, ``gamma`` its angle from the sun:

    - sky (``y >= 0``): ``L = Lz * blue * (1 + 2 (1 - sin el)^3) * (1 + 3 exp(-gamma/0.15))``
      times a cloud factor ``1 + c * texture`` (a smooth whitening), a crude stand-in for
      Preetham's model that keeps its horizon and circumsolar brightening;
    - ground (``y < 0``): ``L = albedo(omega) * E_g / pi`` with ``E_g`` the ground
      illuminance from sun and sky, albedo a texture clipped to [0.03, 0.35], so
      asphalt-dark patches sit exactly at the darkest value;
    - sun disk: angular radius ``sun_radius_deg``, radiance ``dynamic_range`` times the
      darkest ground radiance (limb darkening ``1 - 0.6 (1 - mu)``).

    Parameters
    ----------
    sun_elevation_deg, sun_azimuth_deg : float
        Sun position (azimuth from -Z toward +X).
    dynamic_range : float
        Sun radiance over the darkest ground radiance (>= 1e6 gives a real HDR scene).
    seed : int
        Seed of the cloud and ground textures.
    sun_radius_deg : float
        Angular radius of the sun disk (0.266 for the real sun).
    cloud_cover : float
        0 (clear) .. 1 (strong cloud modulation).
    zenith_radiance : float
        Sky radiance at the zenith, ~cd/m^2.
    table_width : int
        Width of the lat-long table that defines the smooth sky and ground (0.18 degree
        per texel at 2048); built once per parameter set, on first use, and shared.
    """

    def __init__(
        self,
        sun_elevation_deg: float = 35.0,
        sun_azimuth_deg: float = 120.0,
        dynamic_range: float = 1e6,
        seed: int = 0,
        *,
        sun_radius_deg: float = 0.266,
        cloud_cover: float = 0.5,
        zenith_radiance: float = 3000.0,
        table_width: int = 1024,
    ) -> None:
        if not -5 <= sun_elevation_deg <= 90:
            raise SceneError(f"sun elevation must be in [-5, 90] degrees, got {sun_elevation_deg}")
        if not dynamic_range >= 10:
            raise SceneError(f"dynamic range must be >= 10, got {dynamic_range}")
        if not 0 < sun_radius_deg < 20:
            raise SceneError(f"sun radius must be in (0, 20) degrees, got {sun_radius_deg}")
        self.sun_elevation_deg = float(sun_elevation_deg)
        self.sun_azimuth_deg = float(sun_azimuth_deg)
        self.dynamic_range = float(dynamic_range)
        self.seed = int(seed)
        self.sun_radius_deg = float(sun_radius_deg)
        self.cloud_cover = float(np.clip(cloud_cover, 0, 1))
        self.zenith_radiance = float(zenith_radiance)
        self.sun_direction = direction_from_angles(sun_azimuth_deg, sun_elevation_deg)
        self._clouds = WaveTexture(seed * 2 + 1, dims=3, waves=12, min_period=0.08, max_period=1.5)
        self._ground = WaveTexture(seed * 2 + 2, dims=3, waves=16, min_period=0.05, max_period=1.0)
        self.blue = np.array([0.55, 0.75, 1.0])
        sin_sun = max(0.0, math.sin(math.radians(sun_elevation_deg)))
        # ground illuminance: sun (clear-sky ~1e5 lux at zenith scaled to our units) + sky
        self.ground_illuminance = self.zenith_radiance * (math.pi * 1.5 + 25.0 * sin_sun)
        self.albedo_range = (0.03, 0.35)
        self.min_radiance = self.albedo_range[0] * self.ground_illuminance / math.pi
        self.sun_radiance = self.dynamic_range * self.min_radiance
        self.sun_color = np.array([1.0, 0.96, 0.9])
        self._cos_sun = math.cos(math.radians(self.sun_radius_deg))
        self.table_width = max(64, int(table_width) // 2 * 2)
        self._table: np.ndarray | None = None

    def smooth_radiance(self, dirs: np.ndarray) -> np.ndarray:
        """Sky and ground without the sun disk, evaluated analytically (..., 3) float64."""
        d = np.asarray(dirs, np.float64)
        y = d[..., 1]
        cos_g = np.clip(d @ self.sun_direction, -1.0, 1.0)
        gamma = np.arccos(cos_g)
        sky_shape = (1 + 2 * (1 - np.clip(y, 0, 1)) ** 3) * (1 + 3 * np.exp(-gamma / 0.15))
        cloud = 1 + 1.5 * self.cloud_cover * np.clip(self._clouds.value(d) - 0.45, 0, None)
        sky = (self.zenith_radiance * sky_shape * cloud)[..., None] * (
            self.blue + (1 - self.blue) * np.clip(cloud - 1, 0, 1)[..., None]
        )
        raw = self._ground.value(d * 3.0).astype(np.float64)
        lo, hi = self.albedo_range
        albedo = np.clip(lo + (hi - lo) * (1.6 * raw - 0.35), lo, hi)
        ground = (albedo * self.ground_illuminance / math.pi)[..., None] * np.array(
            [1.0, 0.93, 0.8]
        )
        return np.where((y >= 0)[..., None], sky, ground)

    @property
    def _texture(self) -> LatLongTexture:
        tex = _TEXTURES.get(self._key())
        if tex is None:
            tex = LatLongTexture(self.table)
            _TEXTURES[self._key()] = tex
            while len(_TEXTURES) > 8:
                _TEXTURES.pop(next(iter(_TEXTURES)))
        return tex

    @property
    def table(self) -> np.ndarray:
        """The sky and ground tabulated in lat-long, (table_width / 2, table_width, 3)."""
        if self._table is None:
            key = self._key()
            cached = _TABLES.get(key)
            if cached is not None:
                self._table = cached
                return cached
            w = self.table_width
            h = w // 2
            tab = np.empty((h, w, 3), np.float32)
            rows = max(1, (1 << 18) // w)
            for r0 in range(0, h, rows):
                r1 = min(h, r0 + rows)
                tab[r0:r1] = self.smooth_radiance(latlong_directions(w, h, (r0, r1)))
            tab.setflags(write=False)
            self._table = tab
            _TABLES[key] = tab
            while len(_TABLES) > 8:
                _TABLES.pop(next(iter(_TABLES)))
        return self._table

    def _key(self) -> tuple:
        return (
            self.sun_elevation_deg,
            self.sun_azimuth_deg,
            self.dynamic_range,
            self.seed,
            self.cloud_cover,
            self.zenith_radiance,
            self.table_width,
        )

    def radiance(self, dirs: np.ndarray) -> np.ndarray:
        """Scene-linear RGB radiance (..., 3) float32 from unit ``dirs`` (..., 3).

        The smooth sky and ground are the bilinear interpolation of :attr:`table`
        (which *defines* them: the truth and every render read the same table); the
        sun disk is analytic, so it stays sharp at any resolution.
        """
        d = np.asarray(dirs)
        out = self._texture.sample(d)
        cos_g = d @ self.sun_direction
        inside = cos_g > self._cos_sun
        if np.any(inside):
            gamma = np.arccos(np.clip(cos_g[inside], -1.0, 1.0))
            mu = np.sqrt(np.clip(1 - (gamma / math.radians(self.sun_radius_deg)) ** 2, 0, 1))
            out[inside] = (self.sun_radiance * (1 - 0.6 * (1 - mu)))[:, None] * self.sun_color
        return out

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Sun position and the radiance range."""
        return {
            "scene": "SkyEnvironment",
            "sun_direction": self.sun_direction.tolist(),
            "sun_elevation_deg": self.sun_elevation_deg,
            "sun_azimuth_deg": self.sun_azimuth_deg,
            "sun_radius_deg": self.sun_radius_deg,
            "sun_radiance": self.sun_radiance,
            "min_radiance": self.min_radiance,
            "dynamic_range": self.dynamic_range,
            "seed": self.seed,
        }


class EnvironmentMap(Environment):
    """A lat-long radiance image (any size), sampled bilinearly with wrap in ``u``.

    Parameters
    ----------
    image : ndarray, (H, W, 3) or (H, W)
        Lat-long radiance in hdrig's convention (``docs/design.md``, "Lat-long": centre = -Z).
    name : str
        Where it came from (shown in the truth).
    """

    def __init__(self, image: np.ndarray, *, name: str = "array") -> None:
        img = np.asarray(image, np.float32)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] < 3 or img.shape[0] < 2 or img.shape[1] < 2:
            raise SceneFileError(
                f"environment {name!r}: expected an (H, W, 3) lat-long image, got {img.shape}"
            )
        img = img[..., :3]
        if not np.all(np.isfinite(img)):
            raise SceneFileError(f"environment {name!r} holds NaN or Inf pixels")
        self.image = np.ascontiguousarray(np.maximum(img, 0))
        self.name = name
        self._texture = LatLongTexture(self.image)

    @classmethod
    def from_file(cls, path: str | Path) -> EnvironmentMap:
        """Read a lat-long ``.hdr``/``.exr`` (or any float image) with OpenImageIO."""
        import OpenImageIO as oiio  # noqa: N813 - the library's usual alias

        p = Path(path)
        if not p.is_file():
            raise SceneFileError(f"environment map {p} does not exist")
        inp = oiio.ImageInput.open(str(p))
        if inp is None:
            raise SceneFileError(f"cannot read environment map {p}: {oiio.geterror()}")
        try:
            pixels = inp.read_image("float")
        finally:
            inp.close()
        if pixels is None or pixels.ndim != 3:
            raise SceneFileError(f"cannot decode environment map {p}")
        h, w = pixels.shape[:2]
        if abs(w - 2 * h) > 1:
            raise SceneFileError(
                f"environment map {p} is {w}x{h}; a lat-long map is twice as wide as high"
            )
        return cls(pixels, name=str(p))

    def radiance(self, dirs: np.ndarray) -> np.ndarray:
        """Bilinear lookup at unit ``dirs`` (..., 3) -> (..., 3) float32."""
        return self._texture.sample(dirs)

    def latlong(self, width: int, height: int | None = None) -> np.ndarray:
        """The map itself at its own size, else resampled (see :meth:`Environment.latlong`)."""
        height = height or width // 2
        if (height, width) == self.image.shape[:2]:
            return self.image.copy()
        return super().latlong(width, height)

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Source and range of the map."""
        return {
            "scene": "EnvironmentMap",
            "source": self.name,
            "size": [int(self.image.shape[1]), int(self.image.shape[0])],
            "max_radiance": float(self.image.max()),
            "min_radiance": float(self.image.min()),
        }
