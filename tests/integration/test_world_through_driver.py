"""The simulated world through the real PTP driver: raw means scale with exposure time.

A bracket is shot on the simulated camera (physically based sky, Bayer sensor, DNG)
through the USB transport, session and camera API, downloaded, and decoded by rawpy.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import rawpy

from rig.devices import connect
from rig.session import Session, start


def test_bracket_raw_means_scale_with_exposure(tmp_path: Path) -> None:
    times = [Fraction(1, 4000), Fraction(1, 1000), Fraction(1, 250)]
    with connect(
        "sim:", time_scale=0.0, scene_hint="bracket", sim_size=(200, 150), sim_format="raw"
    ) as (camera, _):
        spec = {"name": "bracket", "policy": {"times": [str(t) for t in times]}}
        result = start(tmp_path / "b", spec, camera)
        captured = {c.sha256 for c in camera.simulator.captured}
    assert result.complete and result.shot == 3
    frames = Session(tmp_path / "b").brackets()["here"]
    assert [f.exposure.exposure_time for f in frames] == sorted(
        f.exposure.exposure_time for f in frames
    )
    mosaics, applied = [], []
    for f in frames:
        dng = f.file(".dng")
        assert dng is not None and f.sha256[0] in captured  # the simulator's bytes, intact
        with rawpy.imread(str(dng)) as raw:
            black = float(np.mean(raw.black_level_per_channel))
            white = float(raw.white_level)
            mosaics.append(raw.raw_image_visible.astype(np.float64) - black)
        applied.append(float(f.exposure.exposure_time))
    # pixels below clip in every frame
    ok = np.all([m < 0.9 * (white - black) for m in mosaics], axis=0)
    ok &= mosaics[0] > 20  # and above the read noise in the shortest
    assert ok.mean() > 0.2
    means = [m[ok].mean() for m in mosaics]
    for k in (1, 2):
        expected = applied[k] / applied[0]
        assert abs(means[k] / means[0] / expected - 1) < 0.02, (means, applied)
