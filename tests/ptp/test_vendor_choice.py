"""Which driver module a body gets, from its DeviceInfo alone, and its RAW format.

The DeviceInfo values are those bodies report (libgphoto2 ``cameras/*.txt`` summaries:
an EOS 5D Mark IV in MTP mode says VendorExtensionID 6 and "Canon Inc."; a Nikon Z f
says 0x0A; Sony Alphas over PTP/IP say the MTP id and "Sony Corporation"; a Fujifilm
X-T4 lists RAF 0xB103 beside UndefinedImage 0x3800).
"""

from __future__ import annotations

import pytest

from drivers.ptp.codec import DeviceInfo
from drivers.ptp.vendors import effective_vendor_id, maker_of, vendor_for
from drivers.ptp.vendors.canon_eos import CanonEosVendor
from drivers.ptp.vendors.generic import GenericVendor
from drivers.ptp.vendors.nikon import NikonVendor
from drivers.ptp.vendors.sony import SonyVendor
from rig.cli.camera import _capabilities, _extension
from rig.errors import LimitError

STD_OPS = (0x1001, 0x1002, 0x1003, 0x1004, 0x1005, 0x1007, 0x1008, 0x1009, 0x100B, 0x1014)
EOS_OPS = (*STD_OPS, 0x9110, 0x9114, 0x9115, 0x9116, 0x9117, 0x9128, 0x9129)


def info(vid: int, maker: str, ops=STD_OPS, capture=(0x3801,), images=(0x3801,)) -> DeviceInfo:
    return DeviceInfo(
        100, vid, 100, "microsoft.com: 1.0", 0, tuple(ops), (0x4002,), (0x5001, 0x500D),
        tuple(capture), tuple(images), maker, "Model", "1.0", "S1",
    )  # fmt: skip


@pytest.mark.parametrize(
    ("vid", "maker", "ops", "cls"),
    [
        (0x06, "Canon Inc.", EOS_OPS, CanonEosVendor),  # MTP mode, Canon Manufacturer
        (0xFFFFFFFF, "Canon.Inc", EOS_OPS, CanonEosVendor),
        (0x0B, "Canon Inc.", (*STD_OPS, 0x9116, 0x910F), CanonEosVendor),  # RemoteRelease
        (0x0A, "Nikon Corporation", (*STD_OPS, 0x90C0, 0x90C8), NikonVendor),
        (0x06, "Nikon Corporation", (*STD_OPS, 0x100E, 0x90C8), NikonVendor),
        (0xFFFFFFFF, "Sony Corporation", (*STD_OPS, 0x9201, 0x9202), SonyVendor),
        (0x11, "Sony", (*STD_OPS, 0x9201, 0x9202, 0x9209), SonyVendor),
    ],
)
def test_vendor_module_from_device_info(vid, maker, ops, cls) -> None:
    v = vendor_for(info(vid, maker, ops))
    assert type(v) is cls and v.unsupported is None


@pytest.mark.parametrize(
    ("vid", "maker", "ops", "said"),
    [
        (0x06, "Canon Inc.", STD_OPS, "Canon PowerShot"),  # no GetEvent: not an EOS
        (0x0A, "Nikon Corporation", STD_OPS, "Nikon capture"),
        (0xFFFFFFFF, "Sony Corporation", STD_OPS, "set the body to PC Remote"),
        (0x06, "FUJIFILM", STD_OPS, "Fujifilm's own exposure properties"),
        (0x0E, "FUJIFILM", STD_OPS, "Fujifilm"),
    ],
)
def test_recognised_but_unsupported_bodies_say_so_in_one_line(vid, maker, ops, said) -> None:
    v = vendor_for(info(vid, maker, ops))
    assert type(v) is GenericVendor
    assert v.maker and said in (v.unsupported or "")
    assert "\n" not in v.unsupported


def test_a_plain_ptp_body_is_generic_without_a_note() -> None:
    v = vendor_for(info(0, "hdrig"))
    assert type(v) is GenericVendor and v.unsupported is None and v.maker == ""


def test_effective_vendor_and_maker() -> None:
    assert effective_vendor_id(info(0x06, "Canon Inc.")) == 0x0B
    assert effective_vendor_id(info(0xFFFFFFFF, "Sony Corporation")) == 0x11
    assert effective_vendor_id(info(0x06, "FUJIFILM")) == 0x0E
    assert effective_vendor_id(info(0x06, "Microsoft")) == 0x06
    assert maker_of(info(0x0A, "")) == "Nikon"
    text = _extension(info(0x06, "Canon Inc."))
    assert "Microsoft (MTP) (0x00000006), read as Canon (0x0000000B)" in text


def test_raw_format_comes_from_the_vendor_never_undefined_image() -> None:
    fuji = info(0x06, "FUJIFILM", capture=(0x3800, 0x3801, 0xB103))
    assert vendor_for(fuji).raw_format(fuji) == 0xB103  # RAF
    jpeg_only = info(0x06, "FUJIFILM", capture=(0x3800, 0x3801))
    with pytest.raises(LimitError, match="no RAW capture format"):
        vendor_for(jpeg_only).raw_format(jpeg_only)
    cr3 = info(0x06, "Canon Inc.", EOS_OPS, images=(0x3801, 0xB103, 0xB108))
    assert vendor_for(cr3).raw_format(cr3) == 0xB108
    cr2 = info(0x06, "Canon Inc.", EOS_OPS, images=(0x3801, 0xB103))
    assert vendor_for(cr2).raw_format(cr2) == 0xB103
    nikon = info(0x0A, "Nikon Corporation", (*STD_OPS, 0x90C0), capture=(0x3801, 0x3000))
    assert vendor_for(nikon).raw_format(nikon) == 0x3000  # NEF is reported as Undefined
    sony = info(0x11, "Sony", (*STD_OPS, 0x9201, 0x9202))
    assert vendor_for(sony).raw_format(sony) == 0xB101  # ARW


def test_capabilities_line() -> None:
    v = vendor_for(info(0x06, "Canon Inc.", EOS_OPS))
    line = _capabilities(v.capabilities())
    assert "exposure_time" in line and "capture" in line and "RAW CR2 (0xB103)" in line
    generic = vendor_for(info(0, "hdrig"))
    assert "no live view" in _capabilities(generic.capabilities())
