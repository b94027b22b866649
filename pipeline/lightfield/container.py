"""The light-field container: a grid of views with their positions.

Conventions
-----------
``views`` has shape ``(rows, cols, H, W, C)``, float32 linear radiance. ``positions``
has shape ``(rows, cols, 2)``: the offset ``(u, v)`` of each view's centre of projection
along the *image* axes, ``u`` toward increasing column (camera right) and ``v`` toward
increasing row (camera down), in ``units`` (``"mm"``, ``"px"`` or ``"index"``).
Loaders convert from their source's convention: a gantry pose ``(x_mm, y_mm)`` with
``y`` up becomes ``(u, v) = (x_mm, -y_mm)``.

For cameras translated in their image plane (a gantry grid or a rectified array), a
scene point at depth ``Z`` seen at pixel ``p`` from the grid centre ``c`` appears at
``p - alpha (d_v)`` in view ``v``, with ``d_v = pos_v - c`` and ``alpha = f_px / Z``
pixels per unit of offset (``f_px`` the focal length in pixels). ``alpha = 0`` focuses
at infinity. This is the disparity parameterisation of Isaksen, McMillan & Gortler
(2000); Ng (2005) writes the same refocus with ``alpha = F'/F``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.lightfield.errors import LightFieldError, LightFieldOptionError

UNITS = ("mm", "px", "index")


@dataclass(frozen=True)
class CameraGeometry:
    """Pinhole geometry that turns a metric depth into a refocus ``alpha``.

    Parameters
    ----------
    focal_length_mm : float
        Lens focal length (mm).
    pixel_pitch_mm : float
        Pixel size on the sensor (mm per pixel).
    """

    focal_length_mm: float
    pixel_pitch_mm: float

    def __post_init__(self) -> None:
        for name in ("focal_length_mm", "pixel_pitch_mm"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise LightFieldOptionError(f"{name} must be a positive number, got {value!r}")

    @classmethod
    def from_sensor(
        cls, *, focal_length_mm: float, sensor_width_mm: float, width_px: int
    ) -> CameraGeometry:
        """Geometry from the focal length, the sensor width and the image width."""
        if width_px <= 0 or sensor_width_mm <= 0:
            raise LightFieldOptionError("sensor_width_mm and width_px must be positive")
        return cls(float(focal_length_mm), float(sensor_width_mm) / float(width_px))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, ``f / pitch``."""
        return self.focal_length_mm / self.pixel_pitch_mm

    def alpha_for_depth(self, depth_mm: float | np.ndarray) -> np.ndarray:
        """Refocus parameter for a plane at ``depth_mm`` (positions in mm): ``f_px / Z``."""
        z = np.asarray(depth_mm, dtype=np.float64)
        if not np.all(np.isfinite(z)) or np.any(z <= 0):
            raise LightFieldOptionError(f"depths must be positive and finite (mm), got {z}")
        return self.focal_px / z

    def depth_for_alpha(self, alpha: float | np.ndarray) -> np.ndarray:
        """Depth (mm) of the plane in focus at ``alpha``; ``inf`` for ``alpha <= 0``."""
        a = np.asarray(alpha, dtype=np.float64)
        with np.errstate(divide="ignore"):
            return np.where(a > 0, self.focal_px / np.where(a > 0, a, 1.0), np.inf)


@dataclass
class LightField:
    """A rectilinear grid of views (see the module docstring for the conventions).

    Attributes
    ----------
    views : ndarray, float32, shape (rows, cols, H, W, C)
        Linear radiance. Kept as given when already float32 and C-contiguous (no copy).
    positions : ndarray, float64, shape (rows, cols, 2)
        ``(u, v)`` centre-of-projection offsets along the image column / row axes.
    units : {"mm", "px", "index"}
        Units of ``positions``; metric depth needs ``"mm"`` and ``geometry``.
    geometry : CameraGeometry or None
        Camera focal length and pixel pitch, when known.
    source : str
        Where the views came from (a folder, ``"array"``).
    meta : dict
        Loader-specific details (file names, grid indices from the names, ...).
    """

    views: np.ndarray
    positions: np.ndarray
    units: str = "index"
    geometry: CameraGeometry | None = None
    source: str = "array"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        views = self.views
        if not isinstance(views, np.ndarray) or views.dtype != np.float32:
            views = np.asarray(views, dtype=np.float32)
        if views.ndim == 4:  # (rows, cols, H, W): one channel
            views = views[..., None]
        if views.ndim != 5 or min(views.shape) == 0:
            raise LightFieldError(
                f"views must have shape (rows, cols, H, W, C); got {np.shape(self.views)}"
            )
        if not views.flags.c_contiguous:
            views = np.ascontiguousarray(views)
        # one view at a time: a boolean copy of a 17 x 17 x 1024^2 x 3 field is 0.9 GB
        bad = np.array(
            [
                [not np.isfinite(views[r, c]).all() for c in range(views.shape[1])]
                for r in range(views.shape[0])
            ]
        )
        if bad.any():
            where = [tuple(int(i) for i in ix) for ix in np.argwhere(bad)[:5]]
            raise LightFieldError(
                f"{int(bad.sum())} view(s) hold NaN or Inf samples (first at grid index "
                f"{where}); repair or drop them before building the light field"
            )
        pos = np.asarray(self.positions, dtype=np.float64)
        if pos.shape != (*views.shape[:2], 2):
            raise LightFieldError(
                f"positions must have shape {(*views.shape[:2], 2)}; got {pos.shape}"
            )
        if not np.isfinite(pos).all():
            raise LightFieldError("view positions hold NaN or Inf")
        if self.units not in UNITS:
            raise LightFieldOptionError(f"units must be one of {UNITS}, got {self.units!r}")
        self.views = views
        self.positions = pos

    # ------------------------------------------------------------------ shape
    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the view grid."""
        return self.views.shape[0], self.views.shape[1]

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(H, W, C)`` of each view."""
        return self.views.shape[2], self.views.shape[3], self.views.shape[4]

    @property
    def center(self) -> np.ndarray:
        """Mean view position ``(u, v)``: the viewpoint the refocused image is seen from."""
        return self.positions.reshape(-1, 2).mean(axis=0)

    @property
    def offsets(self) -> np.ndarray:
        """``positions - center``, shape (rows, cols, 2)."""
        return self.positions - self.center

    @property
    def spacing(self) -> float:
        """Median distance between neighbouring views (position units); 1 for one view."""
        steps = []
        if self.views.shape[1] > 1:
            steps.append(np.linalg.norm(np.diff(self.positions, axis=1), axis=-1).ravel())
        if self.views.shape[0] > 1:
            steps.append(np.linalg.norm(np.diff(self.positions, axis=0), axis=-1).ravel())
        if not steps:
            return 1.0
        s = float(np.median(np.concatenate(steps)))
        return s if s > 0 else 1.0

    # ------------------------------------------------------------------ depth <-> alpha
    def alpha_for_depth(self, depth_mm: float | np.ndarray) -> np.ndarray:
        """Refocus ``alpha`` for a metric depth; needs mm positions and a geometry."""
        if self.geometry is None or self.units != "mm":
            raise LightFieldOptionError(
                "metric depth needs the camera geometry (focal length and pixel pitch) and "
                f"view positions in mm; this light field has units {self.units!r} and "
                f"{'a' if self.geometry else 'no'} geometry: refocus with alpha instead"
            )
        return self.geometry.alpha_for_depth(depth_mm)

    def depth_for_alpha(self, alpha: float | np.ndarray) -> np.ndarray | None:
        """Metric depth (mm) for ``alpha``, or None without geometry / mm positions."""
        if self.geometry is None or self.units != "mm":
            return None
        return self.geometry.depth_for_alpha(alpha)

    # ------------------------------------------------------------------ aperture
    def aperture_weights(
        self,
        aperture: float | np.ndarray | None = None,
        *,
        center: tuple[float, float] | None = None,
    ) -> np.ndarray:
        """Per-view weights of a synthetic aperture, shape (rows, cols), summing to 1.

        Parameters
        ----------
        aperture : float, ndarray or None
            None: every view (the full aperture). A float: a circular aperture of that
            radius (position units) about ``center``; views on the rim are included.
            An array of shape (rows, cols): a mask or non-negative weights.
        center : (u, v), optional
            Aperture centre; defaults to :attr:`center`.
        """
        rows, cols = self.grid_shape
        if aperture is None:
            w = np.ones((rows, cols))
        elif np.ndim(aperture) == 0:
            radius = float(aperture)  # type: ignore[arg-type]
            if not np.isfinite(radius) or radius < 0:
                raise LightFieldOptionError(f"aperture radius must be >= 0, got {aperture!r}")
            c = self.center if center is None else np.asarray(center, dtype=np.float64)
            dist = np.linalg.norm(self.positions - c, axis=-1)
            w = (dist <= radius * (1 + 1e-9) + 1e-12).astype(np.float64)
            if not w.any():
                raise LightFieldOptionError(
                    f"aperture radius {radius:g} {self.units} holds no view; the nearest view "
                    f"is {dist.min():.4g} {self.units} from the centre"
                )
        else:
            w = np.asarray(aperture, dtype=np.float64)
            if w.shape != (rows, cols):
                raise LightFieldOptionError(
                    f"an aperture mask must have the grid shape {(rows, cols)}; got {w.shape}"
                )
            if not np.isfinite(w).all() or np.any(w < 0) or not w.any():
                raise LightFieldOptionError(
                    "an aperture mask needs finite, non-negative weights with at least one > 0"
                )
        return w / w.sum()

    def subset(self, rows: slice | None = None, cols: slice | None = None) -> LightField:
        """A view of part of the grid (no pixel copy)."""
        rs = rows or slice(None)
        cs = cols or slice(None)
        return dataclasses.replace(self, views=self.views[rs, cs], positions=self.positions[rs, cs])


def from_array(
    views: np.ndarray,
    positions: np.ndarray | None = None,
    *,
    spacing: float = 1.0,
    units: str = "index",
    geometry: CameraGeometry | None = None,
) -> LightField:
    """Build a :class:`LightField` from an in-memory array.

    Parameters
    ----------
    views : array, shape (rows, cols, H, W, C) or (rows, cols, H, W)
        Linear radiance (converted to float32 once if needed).
    positions : array, shape (rows, cols, 2), optional
        ``(u, v)`` view offsets; by default a regular grid ``(col, row) * spacing``.
    spacing : float
        Grid step used when ``positions`` is None.
    units : {"mm", "px", "index"}
        Units of the positions.
    geometry : CameraGeometry, optional
        Needed for refocusing at a metric depth.
    """
    arr = np.asarray(views)
    if arr.ndim not in (4, 5):
        raise LightFieldError(f"views must be (rows, cols, H, W[, C]); got shape {arr.shape}")
    if positions is None:
        rows, cols = arr.shape[:2]
        rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        positions = np.stack([cc, rr], axis=-1).astype(np.float64) * float(spacing)
    return LightField(views=arr, positions=positions, units=units, geometry=geometry)


__all__ = ["UNITS", "CameraGeometry", "LightField", "from_array"]
