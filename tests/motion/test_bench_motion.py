"""Keep bench/motion_settle.py alive: run it with --quick."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]


def test_motion_settle_bench_quick() -> None:
    r = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "motion_settle.py"), "--quick"],
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = {line[:26].strip(): line.split() for line in r.stdout.splitlines()[3:]}
    assert set(rows) >= {"ok of move line", "hdrig poll=0.2", "hdrig poll=0.2 predicted"}
    # the naive method reports early; this driver never does
    assert int(rows["ok of move line"][-2]) > 0
    for name, cols in rows.items():
        if name.startswith("hdrig"):
            assert int(cols[-2]) == 0, name
