"""PTP (ISO 15740) cameras over USB and PTP/IP.

Layers, bottom up: the wire codec (:mod:`~drivers.ptp.codec`, :mod:`~drivers.ptp.constants`,
:mod:`~drivers.ptp.ptpip_packets`), the transports behind one seam
(:mod:`~drivers.ptp.transport`: :mod:`~drivers.ptp.usb`, :mod:`~drivers.ptp.ptpip`), the
session (:mod:`~drivers.ptp.session`), vendor extensions (:mod:`~drivers.ptp.vendors`)
and the camera API rig uses (:mod:`~drivers.ptp.camera`). Imports here are lazy so that
the simulator can use the codec without loading pyusb.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Camera": "drivers.ptp.camera",
    "DownloadedFile": "drivers.ptp.camera",
    "PropertyState": "drivers.ptp.camera",
    "SetResult": "drivers.ptp.camera",
    "sanitize_filename": "drivers.ptp.camera",
    "Session": "drivers.ptp.session",
    "Timeouts": "drivers.ptp.session",
    "Event": "drivers.ptp.transport",
    "Transport": "drivers.ptp.transport",
    "UsbTransport": "drivers.ptp.usb",
    "find_cameras": "drivers.ptp.usb",
    "PtpIpTransport": "drivers.ptp.ptpip",
    "parse_exposure_time": "drivers.ptp.vendors.generic",
    "PTPProtocolError": "drivers.ptp.errors",
    "PTPResponseError": "drivers.ptp.errors",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'drivers.ptp' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = sorted(_EXPORTS)  # noqa: PLE0605
