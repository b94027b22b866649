"""``rig camera`` end to end against ``sim:``, and the transfer benchmark's smoke run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli.main import main
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]


def test_rig_camera_commands_against_the_simulated_camera(tmp_path, capsys) -> None:
    assert main(["camera", "info", "--camera", "sim:"]) == 0
    assert "SimCam 1" in capsys.readouterr().out
    assert main(["camera", "props", "-c", "sim:"]) == 0
    out = capsys.readouterr().out
    assert "Exposure time" in out and "f/22" in out and "12800" in out
    assert main(["camera", "set", "-c", "sim:", "-t", "1/250", "--iso", "150"]) == 0
    out = capsys.readouterr().out
    assert "1/250" in out and "ISO 160" in out and "nearest allowed" in out
    rc = main(["camera", "shoot", "-c", "sim:", "--times", "1/250,1/60,1/15", "-o", str(tmp_path)])
    assert rc == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "IMG_0001.JPG",
        "IMG_0002.JPG",
        "IMG_0003.JPG",
    ]
    assert main(["camera", "shoot", "-c", "sim:", "--times", "1/0", "-o", str(tmp_path)]) == 2
    assert "divides by zero" in capsys.readouterr().err
    assert main(["camera", "set", "-c", "sim:"]) == 2
    assert main(["camera", "info", "-c", "bogus:"]) == 2
    assert "not a camera URL" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_ptp_transfer_quick_runs() -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "ptp_transfer.py"), "--quick"],
        check=False,
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert "% link" in proc.stdout and "WRONG" not in proc.stdout
    assert proc.stdout.count(" ok") == 9  # 5 generic rows, then one per vendor path
    for vendor in ("Canon EOS USB", "Canon EOS PTP/IP", "Nikon USB", "Sony USB"):
        assert vendor in proc.stdout
