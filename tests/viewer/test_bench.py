"""Keep bench/viewer.py alive: a tiny run prints both tables and the goal line."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import require_module, require_tool

BENCH = Path(__file__).resolve().parents[2] / "bench" / "viewer.py"


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.timeout(300)
def test_bench_prints_its_tables(sky_exr):
    chromium = require_tool("chromium", install="apt-get install chromium")
    chromedriver = require_tool("chromedriver", install="apt-get install chromium-driver")
    require_module("selenium", install="pip install selenium")
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--quick", "--size", "160x90", "--frames", "2", "--reps",
         "1", "--source", str(sky_exr), "--chromium", chromium, "--chromedriver", chromedriver],
        capture_output=True, text=True, timeout=280, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    rows = {}
    for line in out.splitlines():
        m = re.match(
            r"^(floor|cube|viewer .+?)\s{2,}(\d+\.\d+)\s+(\d+\.\d+)\s+(\d+\.\d+)(.*)$", line
        )
        if m:
            rows[m.group(1).strip()] = [float(v) for v in m.group(5).split() if v != "-"]
    assert {"floor", "cube", "viewer reinhard", "viewer retinex", "viewer reinhard 16F"} <= set(
        rows
    )
    labels = (
        "viewer linear",
        "viewer scurve",
        "viewer retinex",
        "viewer reinhard",
        "viewer reinhard 16F",
    )  # the RGBA16F fallback holds the floors too
    for label in labels:
        bg, mirror, diffuse, _cpu_s = rows[label]
        assert bg >= 40 and mirror >= 40 and diffuse >= 35, (label, rows[label])
    assert re.search(r"^goal: .* (MET|MISSED) \(\d+\.\d+x\)$", out, re.M)
    assert "scene" in out and "pyramid" in out and "final" in out
