"""gphoto2 drives the vendor personalities over PTP/IP through its own vendor paths.

libgphoto2 picks its Canon EOS, Nikon or Sony code from DeviceInfo alone (``library.c``
``fixup_cached_deviceinfo`` maps an MTP-mode body with a Canon, Nikon or Sony
Manufacturer to that vendor; ``camera_init`` and ``config.c`` then use the EOS GetEvent,
Nikon SDRAM and Sony SDIO sequences). These tests run the real ``gphoto2`` binary
against each simulated body and check, on the simulator's side, that the vendor
operations were the ones used and that the values and bytes arrived exactly.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path

import pytest

from simulators.clock import Clock
from simulators.ptp import PtpIpServer, TestPatternSource
from simulators.ptp.personalities import make_camera
from simulators.world import World
from tests.support import require_tool

pytestmark = pytest.mark.interop

#: personality -> (summary lines proving the vendor path, property codes, capture ops)
VENDORS = {
    "canon-eos": {
        "summary": ["Vendor Extension ID: 0xb", "Canon EOS Capture"],
        "shutterspeed": (0xD102, 0x78),  # config.c canon_shutterspeed: 0x78 = 1/250
        "aperture": ("aperture=5.6", 0xD101, 0x30),  # canon_aperture: 0x30 = f/5.6
        "iso": (0xD103, 0x58),  # canon_isospeed: 0x58 = 400
        "capture_ops": {0x9116, 0x9128, 0x9129, 0x101B, 0x9117},  # GetEvent ... Complete
    },
    "nikon": {
        "summary": ["Vendor Extension ID: 0xa", "Nikon Capture 1"],
        # _put_ExpTime on 0x500D (0.1 ms units); the body keeps 0xD100 in step
        "shutterspeed": (0x500D, 40),
        # config.c names the Nikon aperture "f-number" (FNumber 0x5007, f x 100)
        "aperture": ("f-number=5.6", 0x5007, 560),
        "iso": (0x500F, 400),
        # InitiateCaptureRecInSdram, DeviceReady, GetObject, DeleteObject
        "capture_ops": {0x90C0, 0x90C8, 0x1009, 0x100B},
    },
    "sony": {
        "summary": ["Vendor Extension ID: 0x11", "Sony Capture"],
        # config.c steps a protocol-200 body (libgphoto2 asks for 0xC8) by notches
        "shutterspeed": (0xD20D, (1 << 16) | 250),
        "aperture": ("f-number=5.6", 0x5007, 560),
        "iso": (0xD21E, 400),
        # SetControlDeviceB presses, GetAllDevicePropData polls, GetObject 0xFFFFC001
        "capture_ops": {0x9201, 0x9207, 0x9209, 0x1009},
    },
}


@pytest.fixture(params=list(VENDORS))
def gphoto2(request: pytest.FixtureRequest, tmp_path: Path):
    exe = require_tool("gphoto2", install="apt-get install gphoto2")
    vendor = request.param
    cam = make_camera(vendor, World(clock=Clock(0.01)), frame_source=TestPatternSource(640, 480))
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
                timeout=90,
                check=False,
            )
            assert proc.returncode == 0, (
                f"gphoto2 {' '.join(args)} against {vendor} failed ({proc.returncode}):\n"
                f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
            )
            return proc.stdout

        run.cam = cam  # type: ignore[attr-defined]
        run.home = home  # type: ignore[attr-defined]
        run.vendor = VENDORS[vendor]  # type: ignore[attr-defined]
        yield run
        cam.wait_idle()


def _value(cam, code: int) -> int:
    return int(cam.vendor_value(code))


def test_summary_takes_the_vendor_path(gphoto2) -> None:
    out = gphoto2("--summary")
    assert f"Manufacturer: {gphoto2.cam.vendor}" in out
    assert f"Model: {gphoto2.cam.model}" in out
    for line in gphoto2.vendor["summary"]:
        assert line in out


def test_set_shutterspeed_aperture_and_iso(gphoto2) -> None:
    v, cam = gphoto2.vendor, gphoto2.cam
    gphoto2("--set-config", "shutterspeed=1/250")
    code, want = v["shutterspeed"]
    assert _value(cam, code) == want
    assert cam.settings.exposure_time_s == pytest.approx(1 / 250)
    setting, code, want = v["aperture"]
    gphoto2("--set-config", setting, "--set-config", "iso=400")
    assert _value(cam, code) == want
    code, want = v["iso"]
    assert _value(cam, code) == want
    assert cam.settings.iso == 400 and cam.settings.f_number == 5.6
    current = gphoto2("--get-config", "shutterspeed")
    assert "Current: 1/250" in current or "Current: 0.0040s" in current


def test_capture_image_and_download_is_byte_exact(gphoto2) -> None:
    cam = gphoto2.cam
    gphoto2("--set-config", "shutterspeed=1/60")
    out = gphoto2("--capture-image-and-download", "--filename", "shot.%C")
    assert "Saving file as shot.jpg" in out
    (record,) = cam.captured
    shot = gphoto2.home / "shot.jpg"
    assert hashlib.sha256(shot.read_bytes()).hexdigest() == record.sha256
    assert shot.stat().st_size == record.size
    assert record.settings.exposure_time_s == pytest.approx(1 / 60)
    assert gphoto2.vendor["capture_ops"] <= {op for op, _ in cam.log}
