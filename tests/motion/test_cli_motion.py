"""``rig motion`` and ``rig sim motion`` end to end."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.cli.main import main
from rig.cli.motion import parse_axes
from rig.errors import ConfigError
from rig.motion_url import make_simulator
from rig.profile import load_profile
from simulators.clock import Clock
from simulators.grbl import PtyPort
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = str(ROOT / "examples" / "profiles" / "turntable.toml")
GANTRY = str(ROOT / "examples" / "profiles" / "gantry_xy.toml")


def test_parse_axes() -> None:
    assert parse_axes("azimuth=90") == {"azimuth": 90.0}
    assert parse_axes("x=10, y=-2.5") == {"x": 10.0, "y": -2.5}
    for bad in ("", "x", "x=ten", "=3"):
        with pytest.raises(ConfigError):
            parse_axes(bad)


def test_move_and_jog_on_sim_scheme(capsys) -> None:
    url = "sim://grbl?scale=0.01"
    assert (
        main(["motion", "move", "--motion", url, "--profile", TURNTABLE, "--to", "azimuth=90"]) == 0
    )
    assert "settled at azimuth=90.001 deg" in capsys.readouterr().out  # 44.444 steps/deg
    assert (
        main(["motion", "jog", "--motion", url, "--profile", TURNTABLE, "--by", "azimuth=5"]) == 0
    )
    assert "azimuth=4.995 deg" in capsys.readouterr().out


def test_gantry_needs_homing_then_moves(capsys) -> None:
    url = "sim://grbl?scale=0.01"
    args = ["motion", "move", "--motion", url, "--profile", GANTRY, "--to", "x=10,y=20"]
    assert main(args) == 2
    assert "locked" in capsys.readouterr().err
    assert main([*args, "--home"]) == 0
    assert "settled at x=10.000 mm, y=20.000 mm" in capsys.readouterr().out
    assert main(["motion", "info", "--motion", url, "--profile", GANTRY]) == 0
    out = capsys.readouterr().out
    assert "Grbl 1.1h" in out and "'$H'|'$X' to unlock" in out


def test_out_of_limits_never_opens_the_port(tmp_path, capsys) -> None:
    sim = make_simulator(load_profile(TURNTABLE), clock=Clock(0.01), boot_delay=0.0)
    pty = PtyPort(sim)
    try:
        args = [
            "motion",
            "move",
            "--motion",
            pty.path,
            "--profile",
            TURNTABLE,
            "--to",
            "azimuth=400",
        ]
        assert main(args) == 2
        assert "soft limits" in capsys.readouterr().err
        time.sleep(0.05)
        assert sim.lines_received == [] and sim._send is None  # never even attached
    finally:
        pty.close()
        sim.close()


def test_rig_sim_motion_serves_a_pty(tmp_path) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "motion", "--profile", TURNTABLE,
         "--scale", "0.01"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert line.startswith("simulated GRBL on /dev/pts/"), line
        path = line.split()[-1]
        r = subprocess.run(
            [sys.executable, "-m", "rig.cli.main", "motion", "move", "--motion", path,
             "--profile", TURNTABLE, "--to", "azimuth=-90"],
            capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, cwd=ROOT, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert "settled at azimuth=-90.001 deg" in r.stdout
    finally:
        proc.terminate()
        proc.communicate(timeout=10)


def test_rig_sim_motion_socket(tmp_path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "motion", "--socket",
         f"127.0.0.1:{port}", "--scale", "0.01", "--no-reset"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert line.strip() == f"simulated GRBL on socket://127.0.0.1:{port}"
        from drivers.motion import SerialLink
        from drivers.motion.grbl import GrblController

        c = GrblController(SerialLink(f"socket://127.0.0.1:{port}"), banner_timeout=0.2)
        info = c.connect()
        assert not info.reset_on_open and info.version.startswith("1.1h")
        c.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
