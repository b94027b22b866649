"""Live view through each vendor module, the MJPEG server on 127.0.0.1 and frame-check.

The driver's live-view paths (Canon EOS GetViewFinderData, Nikon StartLiveView /
GetLiveViewImg, Sony object 0xFFFFC002) run against the vendor personalities over
simulated USB and PTP/IP; a standard body says plainly that it has none. The MJPEG
stream is read back with urllib as a browser would, part by part.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from drivers.ptp.camera import Camera
from drivers.ptp.ptpip import PtpIpTransport
from drivers.ptp.session import Timeouts
from drivers.ptp.usb import UsbTransport
from drivers.ptp.vendors.generic import LiveViewUnsupported
from rig.cli.main import main
from rig.liveview import BOUNDARY, LiveView, MjpegServer
from simulators.clock import Clock
from simulators.ptp import PtpIpServer
from simulators.ptp.pattern import TestPatternSource
from simulators.ptp.personalities import make_camera

FAST = Timeouts(open=5.0, operation=5.0, capture=10.0, busy=5.0)


def _open(sim, kind: str, stack: list) -> Camera:
    if kind == "usb":
        t = UsbTransport.open("", backend=sim.usb_backend(), reconnect_wait=1.0)
    else:
        srv = PtpIpServer(sim, host="127.0.0.1", port=0).start()
        stack.append(srv)
        t = PtpIpTransport(*srv.address, connect_timeout=5.0)
    return Camera.open(t, timeouts=FAST)


def _decode(jpeg: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None, "not a JPEG"
    return img


@pytest.mark.parametrize("kind", ["usb", "ptpip"])
@pytest.mark.parametrize("vendor", ["canon-eos", "nikon", "sony"])
def test_live_view_frames_through_each_vendor(vendor: str, kind: str) -> None:
    sim = make_camera(vendor, clock=Clock(0.0), frame_source=TestPatternSource(160, 120))
    stack: list = []
    try:
        with _open(sim, kind, stack) as cam:
            assert cam.capabilities()["liveview"]
            cam.liveview_start()
            frames = [cam.liveview_frame() for _ in range(3)]
            cam.liveview_stop()
    finally:
        for s in stack:
            s.stop()
    for jpeg in frames:
        assert jpeg[:2] == b"\xff\xd8" and jpeg[-2:] == b"\xff\xd9"
        assert _decode(jpeg).shape == (120, 160, 3)
    ops = {op for op, _ in sim.log}
    expected = {"canon-eos": {0x9153, 0x9110}, "nikon": {0x9201, 0x9203, 0x9202},
                "sony": {0x1009}}[vendor]  # fmt: skip
    assert expected <= ops
    assert sim.frame_count == 0 and not sim.captured  # live view stores nothing


def test_eos_live_view_switches_the_evf_to_the_pc_and_back() -> None:
    sim = make_camera("canon-eos", clock=Clock(0.0), frame_source=TestPatternSource(64, 48))
    with _open(sim, "usb", []) as cam:
        assert sim.vendor_value(0xD1B0) == 1  # TFT only
        cam.liveview_start()
        assert sim.vendor_value(0xD1B0) & 2 and sim.vendor_value(0xD1B1) == 1
        cam.liveview_frame()
        cam.liveview_stop()
        assert sim.vendor_value(0xD1B0) == 1


def test_standard_body_says_plainly_it_has_no_live_view() -> None:
    sim = make_camera("generic", clock=Clock(0.0))
    with _open(sim, "usb", []) as cam:
        assert not cam.capabilities()["liveview"]
        with pytest.raises(LiveViewUnsupported, match="not available over standard PTP"):
            cam.liveview_start()


def test_mjpeg_stream_on_localhost_serves_jpeg_parts() -> None:
    sim = make_camera("nikon", clock=Clock(0.0), frame_source=TestPatternSource(96, 64))
    with _open(sim, "usb", []) as cam:
        live = LiveView(cam, fps=50).start()
        server = MjpegServer(live).start()
        try:
            assert server.server_address[0] == "127.0.0.1"
            page = urllib.request.urlopen(server.url, timeout=5).read().decode()
            assert "/stream.mjpg" in page
            frame = urllib.request.urlopen(server.url + "frame.jpg", timeout=5).read()
            assert _decode(frame).shape == (64, 96, 3)
            with urllib.request.urlopen(server.url + "stream.mjpg", timeout=5) as resp:
                ctype = resp.headers["Content-Type"]
                assert ctype == f"multipart/x-mixed-replace; boundary={BOUNDARY}"
                parts = []
                while len(parts) < 3:
                    line = resp.readline()
                    if line.strip() == f"--{BOUNDARY}".encode():
                        headers = {}
                        while (h := resp.readline().strip()) != b"":
                            k, v = h.decode().split(":", 1)
                            headers[k.lower()] = v.strip()
                        assert headers["content-type"] == "image/jpeg"
                        parts.append(resp.read(int(headers["content-length"])))
            for p in parts:
                assert _decode(p).shape == (64, 96, 3)
            with pytest.raises(urllib.error.HTTPError):
                urllib.request.urlopen(server.url + "nothing", timeout=5)
        finally:
            server.stop()
            live.stop()
    assert live.frames >= 3


def test_liveview_command_saves_frames_and_refuses_a_standard_body(tmp_path, capsys):
    out = tmp_path / "lv"
    args = ["camera", "liveview", "--camera", "sim:sony", "--frames", "3", "--fps", "50"]
    assert main([*args, "--save", str(out)]) == 0
    assert capsys.readouterr().out.startswith("http://127.0.0.1:")
    saved = sorted(out.glob("lv_*.jpg"))
    assert len(saved) >= 3 and all(_decode(p.read_bytes()) is not None for p in saved)
    assert main(["camera", "liveview", "--camera", "sim:", "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert "live view is not available over standard PTP" in err and "Traceback" not in err
    assert main(["camera", "liveview", "--camera", "sim:sony", "--fps", "0"]) == 2


# --------------------------------------------------------------------------- frame check


@pytest.fixture
def probe_camera():
    """A simulated EOS body looking at the probe scene, served on PTP/IP."""
    from rig.devices import simulated_world

    world, frames = simulated_world("probe", time_scale=0, width=480, height=320)
    sim = make_camera("canon-eos", world=world, frame_source=frames)
    with PtpIpServer(sim, host="127.0.0.1", port=0) as srv:
        yield sim, srv


@pytest.mark.slow
def test_frame_check_of_the_probe_scene_is_go(probe_camera, capsys, tmp_path) -> None:
    _, srv = probe_camera
    url = f"ptpip://127.0.0.1:{srv.port}"
    saved = tmp_path / "checked.jpg"
    rc = main(["camera", "frame-check", "--camera", url, "--probe", "--json", "--save", str(saved)])
    report = json.loads(capsys.readouterr().out)
    assert rc == 0 and report["go"] and report["found"]
    # the simulator's ball: centred in the 480 x 320 view, 83 % of the height across
    assert report["cx"] == pytest.approx(240, abs=2) and report["cy"] == pytest.approx(160, abs=2)
    assert report["diameter"] == pytest.approx(267, rel=0.03)
    assert report["margin_px"] == pytest.approx(160 - 267 / 2, abs=3)
    assert report["edge_width_px"] <= 3.0
    assert _decode(saved.read_bytes()).shape == (320, 480, 3)
    assert main(["camera", "frame-check", "--camera", url, "--probe"]) == 0
    out = capsys.readouterr().out
    for word in ("ball centre", "diameter", "margin", "focus", "GO"):
        assert word in out


def test_frame_check_without_a_ball_is_no_go(capsys) -> None:
    assert main(["camera", "frame-check", "--camera", "sim:canon-eos", "--probe"]) == 1
    out = capsys.readouterr().out
    assert "NO-GO" in out and "no mirror ball found" in out
    # the ball check is the one check there is: without --probe it runs all the same
    assert main(["camera", "frame-check", "--camera", "sim:canon-eos"]) == 1
    assert "no mirror ball found" in capsys.readouterr().out


@pytest.mark.slow
def test_capture_probe_check_frame_runs_before_anything_moves(tmp_path, capsys) -> None:
    from tests.cli_qa.test_cli_qa import TURNTABLE

    base = ["capture", "probe", "--motion", "sim://grbl", "--profile", TURNTABLE, "--times",
            "1/250", "--azimuths", "0", "--time-scale", "0", "--check-frame"]  # fmt: skip
    good = tmp_path / "good"
    assert main([*base[:2], str(good), *base[2:], "--camera", "sim:nikon"]) == 0
    assert "\nGO\n" in capsys.readouterr().err  # the capture console writes to stderr
    assert (good / "session.json").exists()
    bad = tmp_path / "bad"
    assert main([*base[:2], str(bad), *base[2:], "--camera", "sim:"]) == 2
    assert "live view is not available" in capsys.readouterr().err
    assert not bad.exists()


def test_nikon_names_why_it_refuses_live_view() -> None:
    sim = make_camera("nikon", clock=Clock(0.0), frame_source=TestPatternSource(64, 48))
    sim.turn_dial(0xD1A4, (1 << 22) | (1 << 18))  # mirror up, card protected
    with (
        _open(sim, "usb", []) as cam,
        pytest.raises(LiveViewUnsupported, match="card protected; mirror up"),
    ):
        cam.liveview_start()
