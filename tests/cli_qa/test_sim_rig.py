"""``rig sim rig``: one world, a PTP/IP camera and a GRBL pty that move together."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _rig(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args], capture_output=True, text=True,
        timeout=SUBPROCESS_TIMEOUT, check=False, cwd=cwd, env=ENV,
    )  # fmt: skip
    assert r.returncode == 0, f"rig {' '.join(args)}: {r.stderr}"
    return r


def test_builtin_profiles_are_the_examples():
    """``rig sim rig`` serves these by default; the README passes the examples' paths."""
    for name in ("turntable.toml", "gantry_xy.toml"):
        builtin = ROOT / "rig" / "profiles" / name
        assert builtin.read_bytes() == (ROOT / "examples" / "profiles" / name).read_bytes()


@pytest.mark.slow  # a simulator and five rig commands in child processes
def test_the_camera_sees_the_turntable_turn(tmp_path):
    from pipeline.io import read_image

    truth = tmp_path / "truth"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "rig", "--ptpip", "127.0.0.1:0",
         "--time-scale", "0", "--width", "96", "--height", "64", "--truth", str(truth),
         "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=tmp_path,
    )  # fmt: skip
    try:
        where = json.loads(proc.stdout.readline())
        cam, mot, prof = where["camera"], where["motion"], where["profile"]
        assert cam.startswith("ptpip://127.0.0.1:") and mot.startswith("/dev/")
        assert Path(prof).name == "turntable.toml" and where["truth"] == str(truth)
        _rig("motion", "set-origin", "--motion", mot, "--profile", prof)
        _rig("camera", "shoot", "--camera", cam, "--times", "1/250", "-o", str(tmp_path / "a"))
        _rig("motion", "move", "--motion", mot, "--profile", prof, "--to", "azimuth=90")
        _rig("camera", "shoot", "--camera", cam, "--times", "1/250", "-o", str(tmp_path / "b"))
        info = json.loads(_rig("motion", "info", "--motion", mot, "--profile", prof,
                               "--json").stdout)  # fmt: skip
        assert info["position"]["azimuth"] == pytest.approx(90.0, abs=0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
    assert proc.returncode == 0 and "stopping the simulated rig" in err, err
    assert "RAW+JPEG" in err and "export RIG_CAMERA=" in err
    shots = {}
    for d in ("a", "b"):
        files = sorted((tmp_path / d).iterdir())
        assert {f.suffix.lower() for f in files} == {".dng", ".jpg"}  # the body is at RAW+JPEG
        jpg = next(f for f in files if f.suffix.lower() == ".jpg")
        shots[d] = read_image(jpg)[0].astype(np.float64)
        for f in files:  # each downloaded file has its truth, under its sha256
            digest = hashlib.sha256(f.read_bytes()).hexdigest()
            rec = json.loads((truth / "frames" / f"{digest}.json").read_text())
            want = 0.0 if d == "a" else 90.0
            assert rec["truth"]["pose"]["azimuth_deg"] == pytest.approx(want, abs=0.01)
    diff = np.abs(shots["a"] - shots["b"]).mean() / shots["a"].mean()
    assert diff > 0.05, f"the two views are the same picture ({diff:.3f})"
    rig = json.loads((truth / "rig.json").read_text())
    assert rig["scene"] == "probe" and rig["lens"]["sphere_radius_mm"] > 0
    assert np.load(truth / "environment.npy").shape == (512, 1024, 3)


def test_pattern_scene_is_refused(capsys):
    assert main(["sim", "rig", "--scene", "pattern", "--ptpip", "127.0.0.1:0"]) == 2
    assert "rig sim camera serves the pattern" in " ".join(capsys.readouterr().err.split())


def test_truth_must_be_a_new_or_own_directory(capsys, tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "mine.txt").write_text("x")
    for target, words in (("file", "a file is there"), ("busy", "holds other files")):
        code = main(["sim", "rig", "--ptpip", "127.0.0.1:0", "--width", "32", "--height", "32",
                     "--truth", str(tmp_path / target)])  # fmt: skip
        assert code == 2
        assert words in capsys.readouterr().err


def test_port_taken_is_one_line(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code = main(["sim", "rig", "--ptpip", f"127.0.0.1:{port}", "--width", "32",
                     "--height", "32"])  # fmt: skip
    err = " ".join(capsys.readouterr().err.split())
    assert code == 2 and "--ptpip 127.0.0.1:0" in err and "Traceback" not in err
