"""Errors of the light-probe stage."""

from __future__ import annotations

from rig.errors import ConfigError, DataError


class NoSphereFound(DataError):
    """No mirror ball could be found in a view (or the fit is too poor to trust)."""


class ProbeConfigError(ConfigError):
    """Probe options are inconsistent (azimuth count, camera geometry, overrides)."""


__all__ = ["NoSphereFound", "ProbeConfigError"]
