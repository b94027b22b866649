"""Keep bench/tonemap.py alive: its --quick mode runs and prints its one table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import SUBPROCESS_TIMEOUT

BENCH = Path(__file__).resolve().parents[2] / "bench" / "tonemap.py"


@pytest.mark.slow
def test_bench_quick_prints_the_table():
    methods = ["reinhard-global", "mertens", "opencv-mertens", "colour-reinhard2004"]
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--quick", "--runs", "1", "--only", *methods],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("method"))
    assert "s/12MP" in lines[header] and "Q room" in lines[header]
    rows = {line.split()[0]: line.split() for line in lines[header + 2 :] if line.strip()}
    assert set(rows) == set(methods)
    for name, cols in rows.items():
        assert "failed:" not in cols, name
        q_room = float(cols[-3])
        assert 0.0 <= q_room <= 1.0
    # ours is robust to NaN/Inf/hot pixels; the peers are not
    assert rows["mertens"][5] == "yes" and rows["opencv-mertens"][5] == "NO"
