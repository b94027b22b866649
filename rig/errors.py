"""The one error hierarchy of hdrig.

Every error hdrig raises derives from :class:`RigError`; each leaf also inherits the
builtin that matches it, so ``except TimeoutError`` and ``except RigError`` both work.
This module imports nothing from the project: it is the only ``rig`` module that
``drivers``, ``pipeline`` and ``simulators`` may import (see the import-linter
contracts in pyproject.toml).

Messages say what happened, to which device, and what the user can do next.
Layers add their own leaves next to the code that raises them (for example
``drivers.ptp.errors``), always deriving from one of the classes here.
"""

from __future__ import annotations


class RigError(Exception):
    """Root of every hdrig error."""


class DeviceError(RigError):
    """A device (camera, motion controller) failed or answered unexpectedly."""


class DeviceNotFound(DeviceError, LookupError):
    """No device matches the URL or selector the user gave."""


class DeviceInUse(DeviceError, PermissionError):
    """Another process holds the device (gvfs, ptpcamerad, another rig)."""


class DeviceBusy(DeviceError, TimeoutError):
    """The device stayed busy past the deadline."""


class DeviceTimeout(DeviceError, TimeoutError):
    """The device did not answer in time."""


class Disconnected(DeviceError, ConnectionError):
    """The link to the device was lost (cable pulled, socket closed, port gone)."""


class ProtocolError(DeviceError, ValueError):
    """Bytes from a device do not follow the protocol (lying length, garbage line)."""


class LimitError(RigError, ValueError):
    """A requested value lies outside what the device or rig profile allows."""


class ConfigError(RigError, ValueError):
    """A plan, profile, list file or option is malformed or impossible."""


class DataError(RigError, ValueError):
    """Input data (a frame, a file, an array) is corrupt or unusable for this stage."""


class StorageError(RigError, OSError):
    """Writing to disk failed (full disk, permissions); what was written is kept."""


__all__ = [
    "ConfigError",
    "DataError",
    "DeviceBusy",
    "DeviceError",
    "DeviceInUse",
    "DeviceNotFound",
    "DeviceTimeout",
    "Disconnected",
    "LimitError",
    "ProtocolError",
    "RigError",
    "StorageError",
]
