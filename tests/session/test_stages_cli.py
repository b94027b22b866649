"""Processing a captured session from the CLI: `rig merge SESSION`, `rig report --process`."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.io import read_image
from rig.devices import connect
from rig.session import start


@pytest.fixture(scope="module")
def bracket_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stages") / "b"
    with connect("sim:", time_scale=0.0, scene_hint="bracket", sim_size=(120, 80)) as (cam, _):
        start(out, {"name": "bracket", "policy": {"times": ["1/2000", "1/250", "1/30"]}}, cam)
    return out


def _rig(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_merge_a_session_uses_its_journal(bracket_session: Path, tmp_path: Path) -> None:
    r = _rig("merge", str(bracket_session), "-o", str(tmp_path / "m.exr"))
    assert r.returncode == 0, r.stderr
    assert "here: merged 3 frames (1/2000, 1/250, 1/30 s)" in r.stdout
    image, _ = read_image(tmp_path / "m.exr")
    assert image.shape[:2] == (80, 120) and np.isfinite(image).all()


def test_a_damaged_frame_is_named_not_decoded(bracket_session: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(bracket_session, copy)
    victim = sorted((copy / "frames" / "here").glob("1.*"))[0]
    victim.write_bytes(victim.read_bytes()[:1000])
    r = _rig("report", str(copy), "--process")
    assert r.returncode == 2
    assert str(victim) in r.stderr and "rig resume" in r.stderr
    assert "Traceback" not in r.stderr
