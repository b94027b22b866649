"""`rig lightfield` on a grid session captured from the simulated camera and gantry."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.io import read_image

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "examples" / "profiles" / "gantry_xy.toml"


def _rig(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=200,
        check=False,
    )


@pytest.mark.slow  # a real capture (9 frames) then three rig processes
@pytest.mark.timeout(400)
def test_refocus_and_depth_from_a_captured_grid(tmp_path):
    session = tmp_path / "grid"
    cap = _rig(
        "capture", "lightfield", str(session), "--camera", "sim:", "--motion", "sim://grbl",
        "--profile", str(PROFILE), "--nx", "3", "--ny", "3", "--spacing", "5",
        "--times", "1/50", "--time-scale", "0.01", "--sim-size", "96x64",
    )  # fmt: skip
    assert cap.returncode == 0, cap.stderr
    out = tmp_path / "near.exr"
    ref = _rig("lightfield", "refocus", str(session), "--depth", "600", "-o", str(out))
    assert ref.returncode == 0, ref.stderr
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["method"] == "shift-add" and info["views"] == 9
    assert info["depth_mm"] == pytest.approx(600.0)
    image, meta = read_image(out)
    assert image.shape == (64, 96, 4) and meta.channels[-1] == "confidence"
    assert np.isfinite(image).all()
    depth = tmp_path / "depth.exr"
    dep = _rig("lightfield", "depth", str(session), "--depths", "8", "-o", str(depth))
    assert dep.returncode == 0, dep.stderr
    values, _ = read_image(depth)
    assert json.loads(depth.with_suffix(".json").read_text())["quantity"] == "depth_mm"
    assert np.isfinite(values).all() and values[..., 0].max() > 0
