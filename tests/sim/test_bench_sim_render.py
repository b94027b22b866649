"""The simulator benchmark stays runnable (CI runs its --quick mode)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]


def test_sim_render_bench_quick():
    out = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "sim_render.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        check=True,
        cwd=ROOT,
    ).stdout
    lines = out.strip().splitlines()
    assert lines[0].split()[:2] == ["method", "size"]
    names = " ".join(lines)
    for stage in ("render sky", "render probe", "render lightfield", "render wedge", "LibRaw"):
        assert stage in names
    assert "0 px differ" in names
