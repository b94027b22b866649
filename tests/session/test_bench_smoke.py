"""Keep bench/metering.py and bench/session.py alive: run each with --quick."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]


def _run(name: str, *args: str) -> list[str]:
    r = subprocess.run(
        [sys.executable, str(ROOT / "bench" / name), "--quick", *args],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        cwd=ROOT,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout.splitlines()


def test_metering_bench_quick() -> None:
    lines = _run("metering.py")
    rows = [line.split() for line in lines if line.startswith("auto ") and "fewer" not in line]
    assert [int(r[1]) for r in rows] == [8, 14, 20]
    shots = [int(r[4]) for r in rows]
    assert shots == sorted(shots), "a wider scene never needs fewer shots"
    for r in rows:
        true, metered = int(r[1]), float(r[2])
        assert abs(metered - true) < 1.5, r  # metering finds the range
        assert int(r[4]) < int(r[6])  # fewer than the photographer's 2-EV bracket
        assert float(r[7]) >= 0.99  # highlights unclipped
        assert "met" in r


@pytest.mark.slow
def test_session_bench_quick() -> None:
    lines = _run("session.py")
    rows = [line.split() for line in lines if line.startswith(("probe", "lightfield"))]
    assert {r[0] for r in rows} == {"probe", "lightfield"}
    for r in rows:
        ratio, runner_only = (float(t.rstrip("x")) for t in r if t.endswith("x"))
        # correctness, not speed: no run beats the physical lower bound
        assert 1.0 <= runner_only <= ratio, r
