import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # a subprocess that imports numpy/scipy and runs 4 methods: ~3-15 s
def test_bench_quick_runs_and_prints_one_table():
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "lightfield.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("5x5x64x64x3")]
    names = [ln[21:47].strip() for ln in lines]
    assert names == [
        "naive ndimage.shift loop",
        "shift-add cubic",
        "shift-add quintic",
        "fourier-slice",
    ]
    # the exact-reference PSNR column is real: the Fourier method is near-exact here
    assert float(lines[-1].split()[-2]) > 60
