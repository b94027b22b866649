"""Damaged input files: refused by name with a clear error, nothing written."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.io import ImageReadError, read_codes, read_image, write_image
from rig.cli.main import main


def _frames(tmp_path, n=3):
    rng = np.random.default_rng(0)
    base = rng.uniform(0.05, 0.9, (48, 64, 3)).astype(np.float32)
    paths = []
    for i in range(n):
        p = tmp_path / f"f{i}.jpg"
        codes = np.clip(255 * (base * 2.0 ** (i - 1)) ** (1 / 2.2), 0, 255).astype(np.uint8)
        write_image(p, codes)
        paths.append(p)
    return paths


def _truncate(path, keep=0.5):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


@pytest.mark.parametrize("reader", [read_image, read_codes])
def test_truncated_jpeg_is_refused(tmp_path, reader):
    (p,) = _frames(tmp_path, 1)
    reader(p)  # whole: fine
    _truncate(p)
    with pytest.raises(ImageReadError, match=r"f0\.jpg: the file is truncated"):
        reader(p)


def test_truncated_png_is_refused(tmp_path):
    p = tmp_path / "a.png"
    write_image(p, np.full((64, 64, 3), 120, np.uint8))
    _truncate(p, 0.6)
    with pytest.raises(ImageReadError, match=r"a\.png"):
        read_image(p)


def test_rig_merge_refuses_a_truncated_frame_and_writes_nothing(tmp_path, capsys):
    frames = _frames(tmp_path)
    _truncate(frames[1])
    out = tmp_path / "m.exr"
    rc = main(["merge", *map(str, frames), "--times", "1/60,1/30,1/15", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "f1.jpg" in err and "truncated" in err and "Traceback" not in err
    assert not out.exists()
