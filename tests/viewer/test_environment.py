"""What ``rig view`` accepts, what it refuses with one line, and the page it writes."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from pipeline.io import write_image
from rig.cli.main import main
from rig.viewer import ViewerInputError, build_viewer, load, prepare
from rig.viewer.environment import HALF_TOP
from tests.viewer.conftest import sky_latlong, write_exr_unchecked


def _scene_json(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="hdrig-scene">(.*?)</script>', page, re.S)
    assert m
    return json.loads(m.group(1))


def test_latlong_becomes_half_float_cube_maps():
    env = prepare(sky_latlong(128), source="sky.exr")
    assert env.faces.shape == (6, 32, 32, 3) and env.irradiance.shape == (6, 32, 32, 3)
    # the stored halves times the scale are exactly what the CPU reference reads
    np.testing.assert_array_equal(env.faces_half.astype(np.float32) * env.scale, env.faces)
    top = float(env.faces_half.astype(np.float32).max())
    assert HALF_TOP / 2 < top <= HALF_TOP
    assert env.notes == []
    assert 0 < env.log_average < env.white


def test_cube_cross_input_and_face_size_cap(tmp_path: Path):
    from pipeline.panorama import convert

    cross = convert(sky_latlong(256), "latlong", "cube", 64, layout="cross-h")
    assert cross.shape[:2] == (192, 256)
    env = prepare(cross, source="cross.exr", max_face=32)
    assert env.face_size == 32
    env = prepare(cross, source="cross.exr")
    assert env.face_size == 64


def test_session_without_probe_is_one_clear_error(tmp_path: Path, capsys):
    session = tmp_path / "s"
    session.mkdir()
    (session / "session.json").write_text("{}")
    with pytest.raises(ViewerInputError, match=r"has no probe .*rig report .* --process"):
        load(session)
    assert main(["view", str(session)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "has no probe" in err and "\n" not in err
    assert not (session / "derived" / "viewer.html").exists()


@pytest.mark.parametrize(
    ("shape", "message"),
    [((200, 300, 3), "must be 2:1"), ((2, 4, 3), "too small"), ((64, 128, 3), "black everywhere")],
)
def test_unusable_images_write_no_page(tmp_path: Path, capsys, shape, message):
    bad = tmp_path / "bad.exr"
    write_image(bad, np.zeros(shape, np.float32) + (0.5 if "black" not in message else 0.0))
    out = tmp_path / "v.html"
    assert main(["view", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err
    assert not out.exists() and not list(tmp_path.glob("*.part"))


def test_not_an_image_and_not_a_session(tmp_path: Path, capsys):
    junk = tmp_path / "probe.exr"
    junk.write_bytes(b"not an exr at all")
    assert main(["view", str(junk)]) == 2
    assert "cannot read it as an HDR image" in capsys.readouterr().err
    assert main(["view", str(tmp_path)]) == 2
    assert "neither an hdrig session" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing.exr")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_nan_and_inf_are_replaced_and_the_page_says_so(tmp_path: Path, capsys):
    img = sky_latlong(128)
    img[5, 7] = np.nan
    img[6, 8, 1] = np.inf
    img[40, 9] = -np.inf
    img[41, 10, 2] = -3.0
    path = write_exr_unchecked(tmp_path / "holes.exr", img)
    env = load(path)
    assert np.isfinite(env.faces).all() and env.faces.min() >= 0
    text = " ".join(env.notes)
    assert "1 NaN texel shown black" in text and "1 +Inf texel" in text
    assert "1 -Inf texel" in text and "negative values clipped" in text
    page_path = tmp_path / "v.html"
    assert main(["view", str(path), "-o", str(page_path)]) == 0
    assert "note: the environment had non-finite values" in capsys.readouterr().err
    assert _scene_json(page_path.read_text())["notes"] == env.notes


def test_page_is_self_contained(sky_exr: Path, tmp_path: Path, capsys):
    out = tmp_path / "sub" / "page.html"
    assert main(["view", str(sky_exr), "-o", str(out)]) == 0
    line = capsys.readouterr().out
    assert line.startswith("viewer: ") and "opens at" in line
    page = out.read_text()
    assert "http://" not in page and "https://" not in page and "fetch(" not in page
    for shader in ("scene", "down", "blur", "combine", "final", "floor", "common", "rect"):
        assert f'id="glsl-{shader}"' in page
    scene = _scene_json(page)
    assert scene["env"]["size"] == 32 and scene["env"]["max_lod"] == 4
    assert len(scene["sh9"]) == 27 and scene["defaults"]["op"] == "reinhard"
    # the default output sits beside the image
    assert main(["view", str(sky_exr)]) == 0
    assert (sky_exr.parent / "sky_viewer.html").exists()
    path, _env = build_viewer(sky_exr, tmp_path / "again.html")
    assert path.read_text() == page  # deterministic


@pytest.mark.parametrize("args", [["--face-size", "4"], ["--port", "70000"]])
def test_bad_options(sky_exr: Path, tmp_path: Path, capsys, args):
    assert main(["view", str(sky_exr), "-o", str(tmp_path / "x.html"), *args]) == 2
    assert capsys.readouterr().err.startswith("error:")


def test_serve_prints_a_local_url_that_serves_the_page(sky_exr: Path, tmp_path: Path):
    out = tmp_path / "served.html"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "view", str(sky_exr), "-o", str(out),
         "--serve", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        url = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and url is None:
            line = proc.stdout.readline()
            if not line:
                break
            m = re.match(r"serving (http://127\.0\.0\.1:\d+/served\.html) ", line)
            url = m.group(1) if m else None
        assert url, proc.stderr.read() if proc.poll() is not None else "no URL printed"
        with urllib.request.urlopen(url, timeout=30) as resp:
            assert resp.status == 200
            assert resp.read() == out.read_bytes()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()


def test_a_file_name_cannot_break_the_page(sky_exr: Path, tmp_path: Path):
    odd = tmp_path / "<!--a<" / "script>&b.exr"  # the path holds "</script>"
    odd.parent.mkdir()
    odd.write_bytes(sky_exr.read_bytes())
    path, _env = build_viewer(odd, tmp_path / "odd.html")
    page = path.read_text()
    assert "<!--a" not in page and "</script>&b" not in page
    assert _scene_json(page)["source"] == str(odd)
    assert "&lt;/script&gt;&amp;b.exr" in page  # the panel's source line, escaped
