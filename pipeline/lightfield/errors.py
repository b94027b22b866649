"""Errors raised by the light-field stage (leaves of :mod:`rig.errors`)."""

from __future__ import annotations

from rig.errors import ConfigError, DataError


class LightFieldError(DataError):
    """Input views, positions or files cannot form a usable light field."""


class StanfordNameError(LightFieldError):
    """A file name does not follow the Stanford Light Field Archive pattern."""


class LightFieldOptionError(ConfigError):
    """A refocus, aperture or focal-stack option is malformed or impossible."""


__all__ = ["LightFieldError", "LightFieldOptionError", "StanfordNameError"]
