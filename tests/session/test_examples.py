"""Every example runs against the simulators: the two user plans and scripted_probe.py.

Small frames and a scaled clock keep them fast; the devices, drivers and runner are
the real ones (no mocks).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rig import devices
from rig.errors import ConfigError
from rig.journal import sha256_file
from rig.session import Session, build_plan, resume, start
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
TURNTABLE = EXAMPLES / "profiles" / "turntable.toml"
SIZE = (160, 120)
SCALE = 0.02


def _verify(out: Path) -> Session:
    session = Session(out)
    assert session.complete
    for frame in session.frames():
        assert frame.files, frame
        for path, digest in zip(frame.files, frame.sha256, strict=True):
            assert sha256_file(path) == digest
    return session


def test_three_view_probe_plan(tmp_path: Path) -> None:
    spec = {
        "name": "python",
        "ref": f"{EXAMPLES / 'plans' / 'three_view_probe.py'}:plan",
        "kwargs": {"times": ["1/500", "1/60"]},
    }
    out = tmp_path / "probe3"
    with devices.connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=SCALE, scene_hint="probe", sim_size=SIZE
    ) as (camera, rig):
        result = start(out, spec, camera, rig)
        assert result.complete and result.shot == 6
        again = resume(out, camera, rig)  # a finished session shoots nothing
    assert again.shot == 0 and again.skipped == 6
    session = _verify(out)
    brackets = session.brackets()
    assert list(brackets) == ["az000", "az120", "az240"]
    for pos, frames in brackets.items():
        assert [str(f.exposure.exposure_time) for f in frames] == ["1/500", "167/10000"]
        assert frames[0].target == {"azimuth": float(pos[2:])}
    # the simulated turntable really went there
    assert [round(t["azimuth"]) for t in session.targets().values()] == [0, 120, 240]


def test_turntable_ring_plan_meters_once(tmp_path: Path) -> None:
    spec = {
        "name": "python",
        "ref": f"{EXAMPLES / 'plans' / 'turntable_ring.py'}:plan",
        "kwargs": {"views": 4, "single": True},
    }
    out = tmp_path / "ring"
    with devices.connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=SCALE, scene_hint="probe", sim_size=SIZE
    ) as (camera, rig):
        result = start(out, spec, camera, rig)
        assert camera.simulator.captured  # real shots on the simulated card
    assert result.complete and result.shot == 4
    session = _verify(out)
    assert len(session.events("metered")) == 1  # metered at the first view only
    brackets = session.brackets()
    assert list(brackets) == ["az000", "az090", "az180", "az270"]
    times = {f.exposure.exposure_time for frames in brackets.values() for f in frames}
    assert len(times) == 1, "every view must be exposed alike"


def test_turntable_ring_refuses_bad_arguments() -> None:
    spec = {
        "name": "python",
        "ref": f"{EXAMPLES / 'plans' / 'turntable_ring.py'}:plan",
        "kwargs": {"views": 0},
    }
    with pytest.raises(ConfigError, match=r"whole number of views >= 1"):
        build_plan(spec)


def test_scripted_probe_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "scripted"
    cmd = [
        sys.executable,
        str(EXAMPLES / "scripted_probe.py"),
        str(out),
        "--sim-size",
        f"{SIZE[0]}x{SIZE[1]}",
        "--time-scale",
        str(SCALE),
        "--azimuths",
        "0,120",
    ]
    first = subprocess.run(
        cmd, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, check=False
    )
    assert first.returncode == 0, first.stdout + first.stderr
    assert "complete=True" in first.stdout
    assert "HASH MISMATCH" not in first.stdout
    assert "az000 (azimuth=0)" in first.stdout and "az120 (azimuth=120)" in first.stdout
    session = _verify(out)
    n = len(session.frames())
    assert n >= 2
    # run again: it resumes, finds everything there and shoots nothing
    second = subprocess.run(
        cmd, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, check=False
    )
    assert second.returncode == 0, second.stdout + second.stderr
    assert f"0 shot, {n} already there" in second.stdout
