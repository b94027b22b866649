"""Vendor extensions, chosen once per camera from its DeviceInfo.

Cameras speak ISO 15740 plus a vendor extension whose opcodes overlap between vendors
(0x9201 is SDIO_Connect to Sony and StartLiveView to Nikon), so the extension is
picked once, from DeviceInfo, and never guessed per call. The choice looks at three
things, as libgphoto2 does (``camlibs/ptp2/library.c`` ``fixup_cached_deviceinfo``):

1. the VendorExtensionID, with the well-known corrections: bodies in MTP mode report
   6 (Microsoft) or the MTP id 0xFFFFFFFF, and the Manufacturer string then names the
   real extension ("Canon" -> 0x0B, "Nikon" -> 0x0A, "Sony Corporation" -> 0x11,
   "FUJIFILM" -> 0x0E);
2. the operations the body lists: a Canon body drives through the EOS module only if
   it lists GetEvent 0x9116 and a release operation (RemoteReleaseOn 0x9128 or
   RemoteRelease 0x910F); a Nikon body through the Nikon module if it lists
   InitiateCaptureRecInSdram 0x90C0 or InitiateCapture with DeviceReady 0x90C8; a Sony
   body through the Sony module if it lists SDIO_Connect 0x9201 and
   GetSDIOGetExtDeviceInfo 0x9202;
3. otherwise the standard module (:mod:`drivers.ptp.vendors.generic`), which says in
   one line when it recognises a maker whose own protocol it does not speak
   (a Fujifilm body, a Canon PowerShot).

A vendor module lives next to this file and exposes ``matches(info) -> bool`` and
``make(info) -> Vendor``; it joins :data:`DRIVERS` with one :func:`register` call.

Vendor extension ids are those of the PIMA/ISO 15740 registry as listed in libgphoto2
``camlibs/ptp2/ptp.h`` (``PTP_VENDOR_*``).
"""

from __future__ import annotations

import dataclasses
import importlib

from drivers.ptp.codec import DeviceInfo
from drivers.ptp.vendors.generic import (
    GenericVendor,
    LiveViewUnsupported,
    PropertySpec,
    Vendor,
)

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
    0xFFFFFFFF: "MTP",
}

NIKON, CANON, FUJI, SONY = 0x0A, 0x0B, 0x0E, 0x11
_MICROSOFT, _MTP = 0x06, 0xFFFFFFFF

#: Manufacturer substring -> (vendor id, maker name), the libgphoto2 fix-up table
_MAKERS: tuple[tuple[str, int, str], ...] = (
    ("canon", CANON, "Canon"),
    ("nikon", NIKON, "Nikon"),
    ("sony", SONY, "Sony"),
    ("fujifilm", FUJI, "Fujifilm"),
)
_MAKER_BY_ID = {vid: name for _, vid, name in _MAKERS}


@dataclasses.dataclass(frozen=True)
class Driver:
    """A registered vendor module: which vendor id it serves and its module path."""

    vendor_id: int
    module: str


#: registered vendor modules, tried in order (each module's ``matches(info)`` decides)
DRIVERS: list[Driver] = []
#: VendorExtensionID -> module, for modules registered by id alone (tests, plugins)
MODULES: dict[int, str] = {}


def vendor_name(vendor_extension_id: int) -> str:
    """Human name of a VendorExtensionID, e.g. ``Canon (0x0000000B)``."""
    name = VENDOR_NAMES.get(vendor_extension_id, "unknown")
    return f"{name} (0x{vendor_extension_id:08X})"


def register(vendor_extension_id: int, module: str) -> None:
    """Route every body of ``vendor_extension_id`` to ``module`` (imported on first use).

    The module exposes ``make(info)``; it is used for every body with that effective
    VendorExtensionID. Built-in modules register through :data:`DRIVERS` instead, so
    their ``matches(info)`` can also look at the operations the body lists.
    """
    MODULES[vendor_extension_id] = module


def maker_of(info: DeviceInfo) -> str:
    """The maker named by the Manufacturer string (``Canon``), or ``""``."""
    maker = info.manufacturer.strip().lower()
    for needle, _, name in _MAKERS:
        if needle in maker:
            return name
    return _MAKER_BY_ID.get(info.vendor_extension_id, "")


def effective_vendor_id(info: DeviceInfo) -> int:
    """VendorExtensionID, with an MTP-mode body mapped to its maker's extension.

    libgphoto2 ``fixup_cached_deviceinfo``: Microsoft (6) or MTP (0xFFFFFFFF) with a
    Canon, Nikon, Sony or FUJIFILM Manufacturer is that maker's extension.
    """
    vid = info.vendor_extension_id
    if vid in (_MICROSOFT, _MTP):
        maker = info.manufacturer.strip().lower()
        for needle, real, _ in _MAKERS:
            if needle in maker:
                return real
    return vid


def _unsupported_note(info: DeviceInfo, vid: int) -> tuple[str, str | None]:
    maker = _MAKER_BY_ID.get(vid) or maker_of(info)
    if not maker:
        return "", None
    what = {
        "Canon": "Canon PowerShot remote capture (the EOS module needs GetEvent 0x9116 "
        "and RemoteReleaseOn 0x9128 or RemoteRelease 0x910F)",
        "Nikon": "Nikon capture (the Nikon module needs InitiateCaptureRecInSdram 0x90C0 "
        "or InitiateCapture with DeviceReady 0x90C8)",
        "Sony": "Sony PC-remote control (the Sony module needs SDIO_Connect 0x9201 and "
        "GetSDIOGetExtDeviceInfo 0x9202; set the body to PC Remote)",
        "Fujifilm": "Fujifilm's own exposure properties (0xD0xx/0xD1xx) and capture sequence",
    }.get(maker, f"{maker}'s own protocol")
    return maker, (
        f"{maker} body recognised, but hdrig does not drive {what}; only standard PTP "
        "settings and InitiateCapture are used"
    )


def vendor_for(info: DeviceInfo) -> Vendor:
    """The vendor extension for a camera, from its DeviceInfo (see the module doc)."""
    vid = effective_vendor_id(info)
    module = MODULES.get(vid)
    if module is not None:
        return importlib.import_module(module).make(info)
    for driver in DRIVERS:
        if driver.vendor_id != vid:
            continue
        mod = importlib.import_module(driver.module)
        if mod.matches(info):
            return mod.make(info)
    maker, note = _unsupported_note(info, vid)
    return GenericVendor(info, maker=maker, unsupported=note)


def _register_builtin(vendor_id: int, module: str) -> None:
    DRIVERS.append(Driver(vendor_id, module))


_register_builtin(CANON, "drivers.ptp.vendors.canon_eos")
_register_builtin(NIKON, "drivers.ptp.vendors.nikon")
_register_builtin(SONY, "drivers.ptp.vendors.sony")


__all__ = [
    "CANON",
    "DRIVERS",
    "FUJI",
    "MODULES",
    "NIKON",
    "SONY",
    "VENDOR_NAMES",
    "GenericVendor",
    "LiveViewUnsupported",
    "PropertySpec",
    "Vendor",
    "effective_vendor_id",
    "maker_of",
    "register",
    "vendor_for",
    "vendor_name",
]
