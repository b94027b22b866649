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


@pytest.mark.parametrize("name", ["out.png", "out.jpg", "out.jpeg", "out.webp"])
def test_rig_merge_refuses_outputs_that_cannot_hold_hdr(small_memorial, tmp_path, capsys, name):
    """One line naming the formats, before any frame is read; nothing is written."""
    frames, listfile = small_memorial
    out = tmp_path / name
    rc = main(["merge", *map(str, frames), "--times", str(listfile), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert ".exr" in err and ".hdr" in err and "--preview" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".out*"))


def test_rig_merge_preview_is_tone_mapped_beside_the_hdr(small_memorial, tmp_path, capsys):
    frames, listfile = small_memorial
    out, shown = tmp_path / "m.exr", tmp_path / "m.jpg"
    rc = main(["merge", *map(str, frames), "--times", str(listfile), "-o", str(out),
               "--preview", str(shown)])  # fmt: skip
    assert rc == 0
    hdr, _ = read_image(out)
    img, meta = read_image(shown)
    assert meta.bits == 8 and img.shape[:2] == hdr.shape[:2]
    # a display image: not a clip of the radiance (most pixels would be 0 or 1 then)
    assert np.mean((img <= 0.0) | (img >= 1.0)) < 0.2
    assert "preview (tone-mapped" in capsys.readouterr().out
    rc = main(["merge", *map(str, frames), "--times", str(listfile), "-o", str(out),
               "--preview", str(tmp_path / "p.exr")])  # fmt: skip
    assert rc == 2 and "display image" in capsys.readouterr().err


def test_a_failed_merge_leaves_an_existing_output_as_it_was(small_memorial, tmp_path, capsys):
    frames, _ = small_memorial
    out = tmp_path / "keep.exr"
    write_image(out, np.full((4, 4, 3), 7.0, np.float32))
    before = out.read_bytes()
    odd = tmp_path / "odd.png"
    write_image(odd, np.zeros((10, 10, 3), np.float32))
    rc = main(["merge", str(frames[0]), str(odd), "--times", "1/4,1/8", "-o", str(out)])
    assert rc == 2 and out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_bad_inputs_give_one_clean_line(small_memorial, tmp_path, capsys):
    """Missing, truncated and non-image inputs; an unwritable output directory."""
    frames, listfile = small_memorial
    truncated = tmp_path / "cut.png"
    truncated.write_bytes(frames[0].read_bytes()[:300])
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    cases = [
        ([str(tmp_path / "missing.png"), str(frames[1])], "no such file"),
        ([str(truncated), *map(str, frames[1:])], "cut.png"),
        ([str(text), *map(str, frames[1:])], "notes.png"),
    ]
    for args, needle in cases:
        rc = main(["merge", *args, "--times", str(listfile), "-o", str(tmp_path / "x.exr")])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and "Traceback" not in err, (needle, err)
        assert len(err.strip().splitlines()) <= 2, err
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc = main(["merge", *map(str, frames), "--times", str(listfile),
               "-o", str(blocker / "x.exr")])  # fmt: skip
    assert rc == 2 and "not a directory" in capsys.readouterr().err


def test_a_degenerate_bracket_says_which_response_ran(tmp_path, capsys):
    rng = np.random.default_rng(0)
    patches = rng.integers(0, 4, (40, 50))
    paths = []
    for j in range(3):
        p = tmp_path / f"f{j}.png"
        write_image(p, np.repeat((90 + patches + j)[..., None], 3, 2).astype(np.uint8))
        paths.append(str(p))
    rc = main(["merge", *paths, "--times", "1/100,1/50,1/25", "-o", str(tmp_path / "m.exr")])
    captured = capsys.readouterr()
    assert rc == 0 and "(srgb," in captured.out
    assert "warning: response:" in captured.err and "sRGB" in captured.err


def test_pano_convert_refuses_to_clip_an_hdr_map(tmp_path, capsys):
    latlong = np.full((32, 64, 3), 0.2, np.float32)
    latlong[4:8, 10:20] = 50.0  # a sun
    src = tmp_path / "env.exr"
    write_image(src, latlong)
    rc = main(["pano", "convert", str(src), str(tmp_path / "env.png"), "--to", "angular"])
    err = capsys.readouterr().err
    assert rc == 2 and "would clip" in err and ".exr" in err and "Traceback" not in err
    assert not (tmp_path / "env.png").exists()
    ldr = tmp_path / "ldr.png"
    write_image(ldr, np.clip(latlong, 0, 1))
    assert main(["pano", "convert", str(ldr), str(tmp_path / "ldr_ball.png"), "--to",
                 "angular"]) == 0  # fmt: skip
