"""Keep bench/process.py alive: run it with --quick and check what it says (not its speed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import SUBPROCESS_TIMEOUT, shared_dir

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # a grid shot, then four runs of each workload and a cluster of its own
def test_process_bench_quick() -> None:
    if not shared_dir("memorial").is_dir():
        pytest.skip("the Memorial Church photographs are not there")
    r = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "process.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=2 * SUBPROCESS_TIMEOUT,  # two clusters start: minutes on a loaded machine
        cwd=ROOT,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    rows = [line.split() for line in lines if line.startswith(("serial", "cluster", "cold"))]
    assert [row[0] for row in rows] == ["serial", "serial-1t", "cluster", "cold"] * 2
    assert all(row[-1] == "yes" for row in rows), "every mode wrote the serial bytes"
    assert any(line.startswith("scheduler overhead:") for line in lines)
    assert any("17 x 17 grid x 5 raw exposures" in line for line in lines)
    assert "Traceback" not in r.stderr
