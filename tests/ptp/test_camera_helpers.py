"""Camera API helpers: filename sanitising, exposure parsing, vendor dispatch, URLs, CLI."""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import pytest

from drivers.ptp.camera import sanitize_filename
from drivers.ptp.codec import DeviceInfo
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.session import EventQueue
from drivers.ptp.transport import BytesSink, Event
from drivers.ptp.vendors import (
    MODULES,
    GenericVendor,
    effective_vendor_id,
    register,
    vendor_for,
    vendor_name,
)
from drivers.ptp.vendors.generic import (
    format_exposure_time,
    parse_exposure_time,
    parse_f_number,
    parse_iso,
)
from rig.camera_url import open_camera
from rig.cli.camera import parse_times
from rig.errors import ConfigError

FB = "OBJ_00000001.JPG"


@pytest.mark.parametrize(
    ("name", "safe"),
    [
        ("IMG_0001.JPG", "IMG_0001.JPG"),
        ("../../x", "x"),
        ("../../../etc/passwd", "passwd"),
        ("/abs/path/IMG.JPG", "IMG.JPG"),
        ("C:\\DCIM\\100CANON\\IMG_1.CR2", "IMG_1.CR2"),
        ("C:evil.jpg", "evil.jpg"),
        ("IMG\x00../../x", "IMG"),
        ("a\x01b\x1fc.jpg", "a_b_c.jpg"),
        ("..", FB),
        ("", FB),
        ("...hidden", "hidden"),
        ("CON", "_CON"),
        ("nul.jpg", "_nul.jpg"),
        ("COM1.DNG", "_COM1.DNG"),
        ('a<b>c:"d|e?f*.jpg', "a_b_c__d_e_f_.jpg"),
        ("trailing. . ", "trailing"),
        ("???", FB),
    ],
)
def test_sanitize_filename(name: str, safe: str) -> None:
    assert sanitize_filename(name, fallback=FB) == safe


def test_sanitize_filename_limits_length_and_keeps_the_extension() -> None:
    out = sanitize_filename("é" * 300 + ".JPG", fallback=FB)
    assert len(out.encode()) <= 255 and out.endswith(".JPG")


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1/250", Fraction(1, 250)),
        ("1/3", Fraction(1, 3)),
        ("0.5", Fraction(1, 2)),
        ("2", Fraction(2)),
        ("30s", Fraction(30)),
        ('30"', Fraction(30)),
        ("1/250s", Fraction(1, 250)),
        (" 1 / 8000 ", Fraction(1, 8000)),
        ("bulb", "bulb"),
        (Fraction(1, 60), Fraction(1, 60)),
        (0.25, Fraction(1, 4)),
    ],
)
def test_parse_exposure_time(text, value) -> None:
    assert parse_exposure_time(text) == value


@pytest.mark.parametrize("text", ["fast", "1/0", "0", "-1/250", "1//2", "nan"])
def test_parse_exposure_time_rejects(text) -> None:
    with pytest.raises(ConfigError):
        parse_exposure_time(text)


def test_format_exposure_time() -> None:
    # as photographers write them: the marked speed, never "≈1/161"
    assert format_exposure_time(Fraction(40, 10000)) == "1/250"
    assert format_exposure_time(Fraction(167, 10000)) == "1/60"
    assert format_exposure_time(Fraction(62, 10000)) == "1/160"
    assert format_exposure_time(Fraction(31, 10000)) == "1/320"
    assert format_exposure_time(Fraction(300000, 10000)) == '30"'
    assert format_exposure_time(Fraction(3, 10)) == '0.3"'
    assert format_exposure_time(Fraction(8, 10)) == '0.8"'
    assert format_exposure_time(Fraction(2)) == '2"'
    assert format_exposure_time(Fraction(9, 10000)) == "1/1111"  # no mark within 0.07 stop
    assert format_exposure_time("bulb") == "bulb"


def test_parse_f_number_and_iso() -> None:
    assert parse_f_number("f/5.6") == 5.6 and parse_f_number("F8") == 8.0
    assert parse_iso("ISO 400") == 400 and parse_iso("auto") == "auto"
    for bad in ("f/", "-2", "inf"):
        with pytest.raises(ConfigError):
            parse_f_number(bad)
    for bad in ("100.5", "0", "many"):
        with pytest.raises(ConfigError):
            parse_iso(bad)


def _info(vendor_id: int, props=(0x500D, 0x5007), events=(0x4002,)) -> DeviceInfo:
    return DeviceInfo(
        100, vendor_id, 0, "", 0, (0x1001,), events, props, (0x3801,), (0x3801,),
        "Maker", "Model", "1.0", "S1",
    )  # fmt: skip


def test_vendor_dispatch_by_vendor_extension_id() -> None:
    generic = vendor_for(_info(0x0B))
    assert isinstance(generic, GenericVendor)
    assert set(generic.properties) == {"exposure_time", "f_number"}
    assert not generic.reports_capture_complete
    assert vendor_name(0x0B) == "Canon (0x0000000B)"
    register(0x7777, "tests.ptp.vendor_example")
    try:
        v = vendor_for(_info(0x7777))
        assert v.name == "example vendor"
    finally:
        MODULES.pop(0x7777)
    mtp_nikon = dataclasses.replace(_info(0x06), manufacturer="Nikon Corporation")
    assert effective_vendor_id(mtp_nikon) == 0x0A
    assert effective_vendor_id(_info(0x06)) == 0x06


def test_event_queue_returns_everything_queued_once_a_match_arrives() -> None:
    q = EventQueue()
    q.put(Event(0x4002, 1, (5,)))
    assert q.wait({0x400D}, timeout=0.05) == [Event(0x4002, 1, (5,))]  # timeout: what's there
    q.put(Event(0x4006, 0, (0x500D,)))
    q.put(Event(0x400D, 2))
    q.put(Event(0x4002, 3, (6,)))
    assert [e.code for e in q.wait({0x400D}, timeout=1)] == [0x4006, 0x400D, 0x4002]
    assert q.drain() == []
    q.fail(ConnectionError("gone"))
    with pytest.raises(ConnectionError):
        q.wait(timeout=1)


def test_bytes_sink_refuses_a_lying_length() -> None:
    sink = BytesSink(limit=10)
    with pytest.raises(PTPProtocolError):
        sink.start(11)
    sink.start(None)
    sink.write(memoryview(b"12345"))
    with pytest.raises(PTPProtocolError):
        sink.write(memoryview(b"123456"))


@pytest.mark.parametrize("url", ["usb", "http://cam", "sim:foo", "ptpip://", "usb:what"])
def test_bad_camera_urls_are_config_errors(url: str) -> None:
    with pytest.raises(ConfigError):
        open_camera(url)


def test_parse_times() -> None:
    assert parse_times("1/250,1/60, 1/15") == [Fraction(1, 250), Fraction(1, 60), Fraction(1, 15)]
    with pytest.raises(ConfigError):
        parse_times(" , ")
