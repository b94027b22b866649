"""Real-world PTP leniency: what shipping bodies get wrong, and what the driver does.

- a short ObjectInfo (the fixed part only, or no Keywords string): the file is still
  downloaded, named from its handle and format when the name is missing;
- no ObjectAdded at all (reported for Fujifilm bodies): the shot's files are found by
  polling the object list, with one warning, and none is lost or taken twice; a Nikon
  that never sends ObjectAddedInSDRAM is asked for 0xFFFF0001 once it is ready;
- Fujifilm's own network protocol on port 55740 is refused by name;
- camera-supplied file names lose control and bidirectional-override characters.
"""

from __future__ import annotations

import hashlib
import logging
import time
from pathlib import Path

import pytest

from drivers.ptp.camera import Camera
from drivers.ptp.ptpip import PtpIpTransport, parse_address
from drivers.ptp.session import Timeouts
from drivers.ptp.usb import UsbTransport
from rig.cli.main import main
from rig.errors import ConfigError
from simulators.clock import Clock
from simulators.frames import SimFile
from simulators.ptp import PtpIpServer
from simulators.ptp.personalities import make_camera
from simulators.ptp.responder import SimulatedCamera

FAST = Timeouts(open=5.0, operation=5.0, capture=15.0, busy=5.0)


def _open(sim, kind: str = "usb", stack: list | None = None) -> Camera:
    if kind == "usb":
        t = UsbTransport.open("", backend=sim.usb_backend(), reconnect_wait=1.0)
    else:
        srv = PtpIpServer(sim, host="127.0.0.1", port=0).start()
        assert stack is not None
        stack.append(srv)
        t = PtpIpTransport(*srv.address, connect_timeout=5.0)
    return Camera.open(t, timeouts=FAST)


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.parametrize("kind", ["usb", "ptpip"])
@pytest.mark.parametrize("short", ["fixed", "keywords"])
def test_short_object_info_still_downloads(short: str, kind: str, tmp_path: Path) -> None:
    sim = make_camera("generic", clock=Clock(0.0))
    sim.faults.short_object_info = short
    stack: list = []
    try:
        with _open(sim, kind, stack) as cam:
            files = cam.capture(tmp_path)
    finally:
        for s in stack:
            s.stop()
    (rec,) = sim.captured
    (f,) = files
    assert f.sha256 == rec.sha256 == _sha(f.path)
    if short == "fixed":  # no name on the wire: named from handle and format
        assert f.path.name == f"OBJ_{rec.handle:08X}.JPG"
    else:
        assert f.path.name == rec.filename


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["usb", "ptpip"])
def test_no_object_added_polls_the_handles(kind: str, tmp_path: Path, caplog) -> None:
    sim = make_camera("generic", clock=Clock(0.0))
    sim.faults.no_object_added = True
    sim.turn_dial(0x5004, 7)  # RAW + JPEG: two files per shot
    stack: list = []
    caplog.set_level(logging.WARNING, logger="drivers.ptp.camera")
    try:
        with _open(sim, kind, stack) as cam:
            files = []
            for t in ("1/250", "1/60", "1/15"):
                cam.set("exposure_time", t)
                files += cam.capture(tmp_path)
    finally:
        for s in stack:
            s.stop()
    assert len(files) == len(sim.captured) == 6
    assert {f.sha256 for f in files} == {r.sha256 for r in sim.captured}
    assert len({f.handle for f in files}) == 6  # no file taken twice
    warnings = [r for r in caplog.records if "sent no ObjectAdded" in r.getMessage()]
    assert len(warnings) == 1  # said once, not per shot


def test_nikon_without_object_added_in_sdram_is_asked_directly(tmp_path: Path, caplog) -> None:
    sim = make_camera("nikon", clock=Clock(0.0))
    sim.faults.no_object_added = True
    caplog.set_level(logging.WARNING, logger="drivers.ptp.vendors.nikon")
    with _open(sim) as cam:
        files = cam.capture(tmp_path)
    (rec,) = sim.captured
    assert files[0].sha256 == rec.sha256
    assert any("no ObjectAddedInSDRAM" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("port", [55740, 55741, 55742])
def test_fujifilm_network_ports_are_refused_by_name(port: int, capsys) -> None:
    with pytest.raises(ConfigError, match=f"port {port} is the .* Fujifilm's own network"):
        parse_address(f"192.0.2.7:{port}")
    with pytest.raises(ConfigError, match="Fujifilm"):
        PtpIpTransport("192.0.2.7", port)
    assert main(["camera", "info", "--camera", f"ptpip://192.0.2.7:{port}"]) == 2
    err = capsys.readouterr().err
    assert "Fujifilm" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("name", "saved"),
    [
        ("IMG_\u202eGPJ.exe", "IMG_GPJ.exe"),  # right-to-left override dropped
        ("IMG\u200b_0001.JPG", "IMG_0001.JPG"),  # zero-width space dropped
        ("IMG\x07_0002\x1b.JPG", "IMG__0002_.JPG"),  # C0 controls replaced
        ("IMG\x85_0003\x9b.JPG", "IMG__0003_.JPG"),  # C1 controls replaced
        ("\u2066../../etc/passwd\u2069", "passwd"),  # isolates and the path both go
    ],
)
def test_camera_file_names_lose_control_and_bidi_characters(name, saved, tmp_path) -> None:
    sim = make_camera("generic", clock=Clock(0.0))
    handle = sim.store_file(SimFile(name, b"\xff\xd8 not much of a JPEG \xff\xd9", 0x3801))
    with _open(sim) as cam:
        f = cam.download(handle, tmp_path)
    assert f.path.name == saved and f.path.parent == tmp_path
    assert f.camera_filename == name  # the journal keeps what the camera said


class _LateEvents(SimulatedCamera):
    """A body whose ObjectAdded lags the file on its card by 1.5 s (wall clock)."""

    def deliver(self, tid, files, settings, index):
        stamp = self._now_string()
        added = [self._store(f, settings, index, stamp) for f in files]
        time.sleep(1.5)
        for handle in added:
            self.post_event(0x4002, (handle,), tid)


@pytest.mark.slow
def test_a_late_object_added_is_not_taken_for_none(tmp_path: Path, caplog) -> None:
    """Polling may find the file first; the event that follows proves events work."""
    sim = _LateEvents(clock=Clock(0.0))
    caplog.set_level(logging.WARNING, logger="drivers.ptp.camera")
    with _open(sim) as cam:
        first = cam.capture(tmp_path)
        polls = sum(1 for op, _ in sim.log if op == 0x1007)
        second = cam.capture(tmp_path)
    assert [f.sha256 for f in first + second] == [r.sha256 for r in sim.captured]
    assert not [r for r in caplog.records if "sent no ObjectAdded" in r.getMessage()]
    assert polls >= 2  # the first shot was polled for (snapshot + at least one look)
    assert sum(1 for op, _ in sim.log if op == 0x1007) == polls  # the second was not
