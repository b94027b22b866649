"""Vendor extensions, chosen by DeviceInfo's VendorExtensionID.

Cameras speak ISO 15740 plus a vendor extension whose opcodes overlap between vendors
(0x9201 is one thing to Sony and another to Nikon), so the extension is picked once,
from the ``vendor_extension_id`` of the DeviceInfo dataset, and never guessed per call.
A vendor module lives next to this file (``canon.py``, ``nikon.py``, ``sony.py`` in
later work) and exposes ``make(info) -> Vendor``; it joins :data:`MODULES` with one
line. Everything else falls back to :mod:`drivers.ptp.vendors.generic`, the standard
properties and InitiateCapture.

Vendor extension ids are those of the PIMA/ISO 15740 registry as listed in libgphoto2
``camlibs/ptp2/ptp.h`` (``PTP_VENDOR_*``).
"""

from __future__ import annotations

import importlib

from drivers.ptp.codec import DeviceInfo
from drivers.ptp.vendors.generic import GenericVendor, PropertySpec, Vendor

#: VendorExtensionID -> vendor name (libgphoto2 ptp.h PTP_VENDOR_*)
VENDOR_NAMES: dict[int, str] = {
    0x00: "none (standard PTP)",
    0x01: "Eastman Kodak",
    0x02: "Seiko Epson",
    0x03: "Agilent",
    0x04: "Polaroid",
    0x05: "Agfa-Gevaert",
    0x06: "Microsoft (MTP)",
    0x07: "Equinox",
    0x08: "ViewQuest",
    0x09: "STMicroelectronics",
    0x0A: "Nikon",
    0x0B: "Canon",
    0x0C: "FotoNation",
    0x0D: "Pentax",
    0x0E: "Fuji",
    0x11: "Sony",
    0x12: "NDD Medical Technologies",
    0x1A: "Samsung",
    0x1B: "Parrot",
    0x1C: "Panasonic",
}

#: VendorExtensionID -> module implementing ``make(info) -> Vendor``
MODULES: dict[int, str] = {}


def vendor_name(vendor_extension_id: int) -> str:
    """Human name of a VendorExtensionID, e.g. ``Canon (0x0000000B)``."""
    name = VENDOR_NAMES.get(vendor_extension_id, "unknown")
    return f"{name} (0x{vendor_extension_id:08X})"


def register(vendor_extension_id: int, module: str) -> None:
    """Route devices with ``vendor_extension_id`` to ``module`` (imported on first use)."""
    MODULES[vendor_extension_id] = module


#: bodies in MTP mode report Microsoft (6); the manufacturer names the real extension
#: (libgphoto2 ``camera_init`` applies the same fix-up)
_MTP_MANUFACTURERS = {"nikon": 0x0A, "canon": 0x0B, "sony": 0x11, "fujifilm": 0x0E}


def effective_vendor_id(info: DeviceInfo) -> int:
    """VendorExtensionID, with an MTP-mode body mapped to its maker's extension."""
    vid = info.vendor_extension_id
    if vid == 0x06:
        maker = info.manufacturer.strip().lower()
        for name, real in _MTP_MANUFACTURERS.items():
            if maker.startswith(name):
                return real
    return vid


def vendor_for(info: DeviceInfo) -> Vendor:
    """The vendor extension for a camera, from its DeviceInfo."""
    module = MODULES.get(effective_vendor_id(info))
    if module is None:
        return GenericVendor(info)
    return importlib.import_module(module).make(info)


__all__ = [
    "MODULES",
    "VENDOR_NAMES",
    "GenericVendor",
    "PropertySpec",
    "Vendor",
    "effective_vendor_id",
    "register",
    "vendor_for",
    "vendor_name",
]
