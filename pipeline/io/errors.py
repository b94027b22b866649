"""Errors raised while reading and writing images and exposure lists."""

from __future__ import annotations

from rig.errors import ConfigError, DataError, StorageError


class ImageReadError(DataError):
    """A file cannot be read as an image (missing, truncated, unknown format)."""


class ImageWriteError(StorageError):
    """An image could not be written; any previous file at the path is untouched."""


class ExposureListError(ConfigError):
    """An exposure list (file or ``--times``) is malformed or does not match the frames."""


class ImageReadWarning(UserWarning):
    """The decoder complained about an image it could still decode (named in the text)."""


class HalfOverflowWarning(RuntimeWarning):
    """Values beyond the float16 range were clamped while writing a half-float file."""


__all__ = [
    "ExposureListError",
    "HalfOverflowWarning",
    "ImageReadError",
    "ImageReadWarning",
    "ImageWriteError",
]
