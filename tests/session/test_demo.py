"""`rig demo` end to end: capture on the simulated rig, every stage, the report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_rig_demo_runs_every_stage(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "rig.cli.main",
            "demo",
            str(out),
            "--size",
            "320x240",
            "--time-scale",
            "0.05",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    derived = out / "session" / "derived"
    stages = json.loads((derived / "stages.json").read_text())
    assert [s["name"] for s in stages] == ["merge", "probe", "previews", "viewer", "report"]
    probe = next(s for s in stages if s["name"] == "probe")
    assert "median |log2|" in probe["error"]
    for rel in (
        "merged/az000.exr",
        "merged/az090.exr",
        "probe/latlong.exr",
        "probe/cube_cross.exr",
        "probe/angular.exr",
        "probe/irradiance.exr",
        "report.html",
        "viewer.html",
    ):
        assert (derived / rel).is_file(), rel
    assert "report:" in r.stdout and "viewer:" in r.stdout
    assert 'href="viewer.html"' in (derived / "report.html").read_text()
    # a second run reuses its own output directory
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "rig.cli.main",
            "demo",
            str(out),
            "--size",
            "160x120",
            "--time-scale",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert again.returncode == 0, again.stderr
