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


def _sim_motion(*args: str) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "motion", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    line = proc.stdout.readline()
    assert line.startswith("simulated GRBL on "), line + proc.stderr.read()
    return proc, line.split()[-1]


def _rig(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args],
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, cwd=ROOT, check=False,
    )  # fmt: skip


def azimuth(text: str, after: str) -> float:
    import re

    m = re.search(re.escape(after) + r"\s*azimuth=(-?[\d.]+) deg", text)
    assert m, text
    return float(m.group(1))


def _stop(proc: subprocess.Popen, *, kill: bool = False) -> None:
    if kill:
        proc.kill()  # SIGKILL: the board loses power mid-whatever
    else:
        proc.terminate()
    proc.communicate(timeout=SUBPROCESS_TIMEOUT)


@pytest.mark.slow
def test_rig_sim_motion_pty_position_is_true_or_unknown_across_commands(tmp_path) -> None:
    """`rig motion move` then a second `rig motion info`, each its own process, against
    `rig sim motion` on its pty: the position shown is the true one or "unknown", never a
    wrong known one (the old driver said 0 and "known: yes" after every reset-on-open)."""
    import json

    link, state = str(tmp_path / "ttyGRBL"), tmp_path / "state.json"
    sim = ("--profile", TURNTABLE, "--scale", "0.01", "--link", link, "--state", str(state))
    m = ("--motion", link, "--profile", TURNTABLE)
    proc, path = _sim_motion(*sim)
    try:
        assert path == link
        # first open after plugging in: the Arduino resets, nobody knows where the table is
        r = _rig("motion", "move", *m, "--to", "azimuth=90")
        assert r.returncode == 2 and "unknown" in r.stderr and "set-origin" in r.stderr
        r = _rig("motion", "info", *m)
        assert r.returncode == 0, r.stderr
        assert "position:  unknown" in r.stdout and "position known: no" in r.stdout
        # the operator turns the table to 0 and says so; from then on each command finds it
        r = _rig("motion", "set-origin", *m)
        assert r.returncode == 0 and "azimuth=0.000 deg" in r.stdout, r.stderr
        r = _rig("motion", "move", *m, "--to", "azimuth=90")
        assert r.returncode == 0 and "settled at azimuth=90.001 deg" in r.stdout, r.stderr
        r = _rig("motion", "info", *m)
        assert "position:  azimuth=90.001 deg" in r.stdout and "position known: yes" in r.stdout
        r = _rig("motion", "jog", *m, "--by", "azimuth=5")
        assert r.returncode == 0, r.stderr
        assert azimuth(r.stdout, "at") == pytest.approx(95, abs=0.02)  # not 4.995
        r = _rig("motion", "info", *m)
        assert azimuth(r.stdout, "position: ") == pytest.approx(95, abs=0.02)
        assert "position known: yes" in r.stdout
        truth = json.loads(state.read_text())["world"]["azimuth"]
        assert truth == pytest.approx(95.0, abs=0.05)
    finally:
        _stop(proc, kill=True)  # power loss between two commands
    proc, _ = _sim_motion(*sim, "--no-reset")  # a board that does not reset on open
    try:
        assert json.loads(state.read_text())["world"]["azimuth"] == pytest.approx(95, abs=0.05)
        r = _rig("motion", "info", *m)
        # no banner this time, but the controller's mark is gone: unknown, not "0, known"
        assert "position:  unknown" in r.stdout and "has been reset since" in r.stdout
        r = _rig("motion", "move", *m, "--to", "azimuth=0")
        assert r.returncode == 2 and "nothing was sent" in r.stderr
        r = _rig("motion", "set-origin", *m, "--at", "azimuth=95")
        assert r.returncode == 0, r.stderr
        r = _rig("motion", "move", *m, "--to", "azimuth=0")
        assert r.returncode == 0, r.stderr
        assert json.loads(state.read_text())["world"]["azimuth"] == pytest.approx(0, abs=0.05)
    finally:
        _stop(proc)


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
        proc.communicate(timeout=SUBPROCESS_TIMEOUT)
