"""Keep bench/probe.py alive: its quick mode runs and prints its one table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_bench_quick_runs():
    out = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "probe.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    ).stdout
    assert "py360convert e2c" in out
    assert "hdrig probe: 2 views" in out
    assert "white furnace" in out
    assert "nan" not in out.split("----")[-1].lower().replace("-", "")
