"""gphoto2, a PTP/IP client nobody here wrote, against the simulated camera on loopback.

Runs the real ``gphoto2`` binary (libgphoto2's ptp2 camlib) against a
:class:`simulators.ptp.PtpIpServer` on an ephemeral port. libgphoto2 takes the event
port from the fourth field of ``ptpip:HOST:PORT:EVENTPORT`` (default 15740), so both
are given. HOME points at a temporary directory: gphoto2 keeps a GUID and the last port
in ``~/.gphoto/settings``.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
from pathlib import Path

import pytest

from simulators.clock import Clock
from simulators.ptp import PtpIpServer, SimulatedCamera, TestPatternSource
from simulators.ptp.exposure import shutter_code
from simulators.world import World
from tests.support import SUBPROCESS_TIMEOUT, require_tool

pytestmark = pytest.mark.interop


@pytest.fixture
def gphoto2(tmp_path: Path):
    exe = require_tool("gphoto2", install="apt-get install gphoto2")
    # 640x480: the DNG (600 kB) takes several PTP/IP Data packets
    cam = SimulatedCamera(World(clock=Clock(0.01)), frame_source=TestPatternSource(640, 480))
    home = tmp_path / "home"
    home.mkdir()
    env = {**os.environ, "HOME": str(home), "LANG": "C", "LC_ALL": "C"}
    with PtpIpServer(cam) as srv:
        port = f"ptpip:127.0.0.1:{srv.port}:{srv.port}"

        def run(*args: str) -> str:
            proc = subprocess.run(
                [exe, "--port", port, "--camera", "PTP/IP Camera", *args],
                env=env,
                cwd=home,
                capture_output=True,
                text=True,
                timeout=SUBPROCESS_TIMEOUT,
                check=False,
            )
            assert proc.returncode == 0, (
                f"gphoto2 {' '.join(args)} failed ({proc.returncode}):\n"
                f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
            )
            return proc.stdout

        run.cam = cam  # type: ignore[attr-defined]
        run.home = home  # type: ignore[attr-defined]
        yield run
        cam.wait_idle()


def test_summary_shows_device_info_storage_and_properties(gphoto2) -> None:
    out = gphoto2("--summary")
    assert "Manufacturer: hdrig" in out
    assert "Model: SimCam 1" in out
    assert "Serial Number: SIM0001" in out
    assert "store_00010001" in out
    for code in ("0x500d", "0x500f", "0x5007", "0x5004"):  # property summary lines
        assert f"({code}):(readwrite)" in out


def test_list_config_has_the_exposure_properties(gphoto2) -> None:
    names = set(gphoto2("--list-config").split())
    assert {
        "/main/capturesettings/shutterspeed",
        "/main/capturesettings/f-number",
        "/main/imgsettings/iso",
        "/main/capturesettings/imagequality",
    } <= names
    shutter = gphoto2("--get-config", "shutterspeed")
    choices = re.findall(r"^Choice: \d+ (\S+)$", shutter, flags=re.M)
    assert len(choices) == 55 and len(set(choices)) == 55  # 30 s .. 1/8000 in 1/3 stops
    assert choices[0] == "30.0000s" and choices[-1] == "0.0001s"


def test_set_shutter_speed(gphoto2) -> None:
    gphoto2("--set-config", "shutterspeed=1/250")
    assert gphoto2.cam.property_value(0x500D) == shutter_code("1/250") == 40
    assert gphoto2.cam.settings.exposure_time_s == 0.004
    assert "Current: 0.0040s" in gphoto2("--get-config", "shutterspeed")
    gphoto2("--set-config", "iso=400", "--set-config", "f-number=f/5.6")
    assert gphoto2.cam.property_value(0x500F) == 400
    assert gphoto2.cam.property_value(0x5007) == 560


def test_capture_image_and_download_is_byte_exact(gphoto2) -> None:
    gphoto2("--set-config", "shutterspeed=1/60")
    out = gphoto2("--capture-image-and-download", "--filename", "shot.%C")
    assert "IMG_0001.JPG" in out
    shot = gphoto2.home / "shot.JPG"
    (record,) = gphoto2.cam.captured
    assert record.filename == "IMG_0001.JPG"
    assert record.settings.exposure_time_s == 0.0167  # the 1/60 code (167) exactly
    assert hashlib.sha256(shot.read_bytes()).hexdigest() == record.sha256
    assert shot.stat().st_size == record.size


def test_raw_plus_jpeg_then_get_all_files_is_byte_exact(gphoto2) -> None:
    gphoto2("--set-config-index", "imagequality=2")  # CompressionSetting 7: RAW+JPEG
    assert gphoto2.cam.property_value(0x5004) == 7
    # a generic PTP capture hands back one file (the last ObjectAdded, the JPEG) ...
    out = gphoto2("--capture-image-and-download", "--filename", "pair.%C")
    assert "IMG_0001.JPG" in out
    # ... and the DNG stays on the card, where --get-all-files finds it in DCIM/100HDRIG
    gphoto2("--get-all-files", "--filename", "card_%f.%C")
    records = {r.filename.rsplit(".", 1)[1]: r for r in gphoto2.cam.captured}
    assert set(records) == {"DNG", "JPG"}
    assert records["DNG"].size > 2 * 256 * 1024  # more than two PTP/IP Data packets
    files = {"JPG": gphoto2.home / "pair.JPG", "DNG": gphoto2.home / "card_IMG_0001.DNG"}
    for suffix, record in records.items():
        assert hashlib.sha256(files[suffix].read_bytes()).hexdigest() == record.sha256
