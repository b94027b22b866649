"""``rig sim camera`` as a user runs it: a process that serves until Ctrl-C."""

import signal
import subprocess
import sys

import pytest

from drivers.ptp.ptpip_packets import InitCommandAck
from rig.cli.main import main
from tests.sim_ptp.conftest import PtpIpHost
from tests.support import SUBPROCESS_TIMEOUT


def test_serves_until_interrupted_and_prints_its_address():
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "camera", "--ptpip", "127.0.0.1:0",
         "--time-scale", "0", "--width", "64", "--height", "48"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("ptpip://127.0.0.1:"), (url, proc.stderr.read())
        port = int(url.rsplit(":", 1)[1])
        h = PtpIpHost(("127.0.0.1", port))
        assert isinstance(h.ack, InitCommandAck) and h.ack.friendly_name == "SimCam 1"
        h.close()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
        assert proc.returncode == 0, err
        assert f"ptpip:127.0.0.1:{port}:{port}" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_bad_options_are_one_clear_error(capsys):
    assert main(["sim", "camera", "--ptpip", "localhost:http"]) == 2
    assert "port 'http' is not a number" in capsys.readouterr().err
    assert main(["sim", "camera", "--time-scale", "-1"]) == 2
    assert "--time-scale must be >= 0" in capsys.readouterr().err
    assert main(["sim", "camera", "--scene", "no-such-scene", "--ptpip", "127.0.0.1:0"]) == 2
    assert "no-such-scene" in capsys.readouterr().err


def test_other_scenes_come_from_the_camera_source(monkeypatch):
    import pytest

    from rig.cli.simcamera import _frame_source
    from rig.errors import ConfigError

    source = _frame_source("wedge", 64, 48, 3)
    assert callable(source.capture) and "jpeg" in source.formats
    monkeypatch.setitem(sys.modules, "simulators.camera_source", None)
    with pytest.raises(ConfigError, match="use --scene pattern"):
        _frame_source("probe", 64, 48, 0)
    assert _frame_source("pattern", 64, 48, 0).width == 64


def test_vendor_personality_is_served_and_a_bad_one_is_one_line(capsys):
    assert main(["sim", "camera", "--vendor", "leica", "--ptpip", "127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert "unknown camera personality 'leica'" in err and "canon-eos" in err
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "camera", "--ptpip", "127.0.0.1:0",
         "--vendor", "canon-eos", "--time-scale", "0", "--width", "64", "--height", "48"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        url = proc.stdout.readline().strip()
        port = int(url.rsplit(":", 1)[1])
        h = PtpIpHost(("127.0.0.1", port))
        assert h.ack.friendly_name == "Canon EOS 5D Mark IV"
        h.close()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "canon-eos" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sim_urls_name_the_personality():
    import pytest

    from rig.camera_url import open_camera
    from rig.errors import ConfigError

    for url, key in (("sim:", "generic"), ("sim:canon", "canon-eos"), ("sim:sony", "sony")):
        with open_camera(url) as cam:
            assert cam.vendor.key == key
    with pytest.raises(ConfigError, match="unknown simulated camera 'pentax'"):
        open_camera("sim:pentax")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stops_cleanly_when_started_with_sigint_ignored(sig):
    """As a shell script's `rig sim camera &` starts it: SIGINT ignored, then kill -INT."""

    command = [sys.executable, "-m", "rig.cli.main", "sim", "camera", "--ptpip", "127.0.0.1:0",
               "--time-scale", "0", "--width", "64", "--height", "48"]  # fmt: skip
    # SIG_IGN survives exec, as it does from a shell to its background job
    shim = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    shim += "os.execv(sys.argv[1], sys.argv[1:])"
    proc = subprocess.Popen(
        [sys.executable, "-c", shim, *command],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("ptpip://127.0.0.1:")
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
        assert proc.returncode == 0, err
        assert "stopping the simulated camera" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
