"""Ball reflectance: what fraction of the environment's radiance the ball reflects.

A chrome ball is not a perfect mirror: it reflects about 55-65% at normal incidence and
all of it at grazing incidence. Two models:

- a scalar ``R(i) = s`` (the ball's measured mean reflectance);
- the unpolarised Fresnel reflectance of a conductor of complex index ``eta = n + i k``
  (Born & Wolf, *Principles of Optics*, sec. 14.2; the same equations as PBRT's
  ``FrComplex``): with ``c = cos(i)`` and ``w = sqrt(eta^2 - 1 + c^2)``,
  ``r_s = (c - w) / (c + w)``, ``r_p = (eta^2 c - w) / (eta^2 c + w)`` and
  ``R = (|r_s|^2 + |r_p|^2) / 2``; times an optional scale ``s``.

:func:`calibrate_scale` fits ``s`` from a patch of known radiance seen in the ball
(a grey card, or the sky seen directly by the same camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.probe.errors import ProbeConfigError

#: complex refractive index of chromium at R, G, B (Rakic et al. 1998, "Optical properties
#: of metallic films for vertical-cavity optoelectronic devices", via refractiveindex.info)
CHROME_ETA: tuple[complex, ...] = (complex(3.2, 3.3), complex(2.9, 3.3), complex(2.3, 3.1))


@dataclass(frozen=True)
class Reflectance:
    """Ball reflectance as a function of the angle of incidence.

    Parameters
    ----------
    scale : float
        Scalar reflectance (``fresnel=False``) or a factor on the Fresnel curve.
    eta : tuple of complex or None
        Complex refractive index per channel (one value for all channels, or one per
        channel) for the Fresnel curve; None for a scalar reflectance.
    """

    scale: float = 1.0
    eta: tuple[complex, ...] | None = CHROME_ETA

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ProbeConfigError(f"ball reflectance scale must be > 0, got {self.scale}")

    @classmethod
    def scalar(cls, value: float) -> Reflectance:
        """A constant reflectance ``value`` (e.g. 0.6 for a typical chrome ball)."""
        return cls(scale=float(value), eta=None)

    @classmethod
    def fresnel(
        cls, eta: complex | tuple[complex, ...] = CHROME_ETA, scale: float = 1.0
    ) -> Reflectance:
        """The Fresnel curve of a conductor (default chrome, per channel)."""
        etas = (eta,) if isinstance(eta, complex | float | int) else tuple(eta)
        return cls(scale=float(scale), eta=tuple(complex(e) for e in etas))

    def __call__(self, cos_i: np.ndarray) -> np.ndarray:
        """Reflectance at incidence cosines ``cos_i``: shape ``(..., 1)`` or ``(..., C)``."""
        c = np.clip(np.asarray(cos_i, np.float32), 0.0, 1.0)
        if self.eta is None:
            return np.full((*c.shape, 1), self.scale, np.float32)
        # the curve is smooth: a 4097-entry table read linearly is exact to ~1e-7
        grid = np.linspace(0.0, 1.0, 4097)
        table = self.scale * fresnel_conductor(grid[:, None], np.asarray(self.eta, np.complex128))
        return np.stack(
            [np.interp(c, grid, table[:, j]).astype(np.float32) for j in range(table.shape[1])],
            axis=-1,
        )

    def describe(self) -> dict[str, object]:
        """JSON-ready description."""
        if self.eta is None:
            return {"model": "scalar", "scale": self.scale}
        return {
            "model": "fresnel",
            "eta": [[e.real, e.imag] for e in self.eta],
            "scale": self.scale,
            "normal_incidence": self(np.array(1.0)).tolist(),
        }


def fresnel_conductor(cos_i: np.ndarray, eta: complex | np.ndarray) -> np.ndarray:
    """Unpolarised Fresnel reflectance of a conductor (module docstring equations).

    ``cos_i`` and ``eta`` broadcast against each other.
    """
    c = np.clip(np.asarray(cos_i, np.float64), 0.0, 1.0).astype(np.complex128)
    e2 = np.asarray(eta, np.complex128) ** 2
    w = np.sqrt(e2 - 1.0 + c * c)
    rs = (c - w) / (c + w)
    rp = (e2 * c - w) / (e2 * c + w)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


def calibrate_scale(
    measured: np.ndarray, known: np.ndarray, cos_i: np.ndarray, model: Reflectance
) -> Reflectance:
    """Fit the scale of ``model`` so that ``measured = scale * R(cos_i) * known``.

    ``measured`` are ball pixel values (any shape, channels last or not), ``known`` the
    true radiance of the same directions; the fit is the median ratio, robust to a few
    stray pixels.
    """
    m = np.asarray(measured, np.float64)
    k = np.asarray(known, np.float64)
    shape = Reflectance(1.0, model.eta)(cos_i).astype(np.float64)
    if m.ndim == shape.ndim - 1:
        m, k = m[..., None], k[..., None]
    ok = (k > 0) & np.isfinite(m) & (m > 0)
    if not np.any(ok):
        raise ProbeConfigError("reflectance calibration: no usable pixels in the patch")
    ratio = (m / (np.where(k > 0, k, 1.0) * shape))[ok]
    return Reflectance(scale=float(np.median(ratio)), eta=model.eta)


__all__ = ["CHROME_ETA", "Reflectance", "calibrate_scale", "fresnel_conductor"]
