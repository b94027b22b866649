"""A vendor module as a later Canon/Nikon/Sony module would look (used by the tests)."""

from __future__ import annotations

from drivers.ptp.codec import DeviceInfo
from drivers.ptp.vendors.generic import GenericVendor


class ExampleVendor(GenericVendor):
    name = "example vendor"


def make(info: DeviceInfo) -> ExampleVendor:
    return ExampleVendor(info)
