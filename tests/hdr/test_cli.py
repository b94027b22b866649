"""End to end: `rig merge` and `rig response` on files, through the real CLI."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.io import read_image, write_image
from rig.cli.main import main
from tests.support import SUBPROCESS_TIMEOUT, shared_dir

MEMORIAL = shared_dir("memorial")


@pytest.fixture
def small_memorial(tmp_path):
    """Every other Memorial frame, 4x decimated, with the original list file."""
    frames = sorted(MEMORIAL.glob("*.png"))[2:14:2]
    out = []
    for f in frames:
        img, _ = read_image(f)
        p = tmp_path / f.name
        write_image(p, img[::4, ::4])
        out.append(p)
    shutil.copy(MEMORIAL / "memorial.hdr_image_list.txt", tmp_path / "list.txt")
    return out, tmp_path / "list.txt"


def test_rig_merge_writes_exr_with_confidence(small_memorial, tmp_path, capsys):
    frames, listfile = small_memorial
    out = tmp_path / "m.exr"
    rc = main(["merge", *map(str, frames), "--times", str(listfile), "-o", str(out)])
    assert rc == 0
    img, meta = read_image(out)
    assert meta.channels == ("R", "G", "B", "confidence")
    assert np.isfinite(img).all() and (img[..., :3] >= 0).all()
    assert img[..., 3].min() >= 0 and img[..., 3].max() <= 1
    text = capsys.readouterr().out
    assert "merged 6 frames" in text and "alignment:" in text
    # Real film frames: the consistency test must not call the whole frame a ghost.
    flagged = int(text.split("ghost ")[1].split(",")[0])
    assert flagged < 0.1 * img.shape[0] * img.shape[1]


def test_rig_response_then_merge_with_it(small_memorial, tmp_path):
    frames, listfile = small_memorial
    csv, png = tmp_path / "c.csv", tmp_path / "c.png"
    assert main(["response", *map(str, frames), "--times", str(listfile), "-o", str(csv),
                 "--plot", str(png)]) == 0  # fmt: skip
    assert csv.read_text().count("\n") >= 256 and png.stat().st_size > 1000
    out = tmp_path / "h.hdr"
    times = "1/8,1/32,1/128,1/512,1/2048,1/8192"  # wrong on purpose: explicit list wins
    args = ["--weights", "hat", "--align", "off", "--deghost", "off", "-o", str(out)]
    assert main(["merge", *map(str, frames), "--times", times, "--response", str(csv),
                 *args]) == 0  # fmt: skip
    assert read_image(out)[0].shape[2] == 3


def test_cli_errors_are_one_clean_line(small_memorial, tmp_path, capsys):
    frames, _ = small_memorial
    odd = tmp_path / "odd.png"
    write_image(odd, np.zeros((10, 10, 3), np.float32))
    rc = main(["merge", str(frames[0]), str(odd), "--times", "1/4,1/8", "-o",
               str(tmp_path / "x.exr")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "differ in size" in err and "Traceback" not in err
    assert not (tmp_path / "x.exr").exists()
    rc = main(["merge", str(tmp_path), "-o", str(tmp_path / "x.exr")])
    assert rc == 2 and "capture session" in capsys.readouterr().err
    rc = main(["merge", *map(str, frames), "--times", "1/4,1/8", "-o", str(tmp_path / "x.exr")])
    assert rc == 2 and "2 exposure times given for 6 frames" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_quick_runs():
    bench = Path(__file__).resolve().parents[2] / "bench" / "merge.py"
    r = subprocess.run(
        [sys.executable, str(bench), "--quick", "--only", "speed"],
        check=False, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "OpenCV MergeDebevec" in r.stdout and "rawpy decode" in r.stdout
