"""``rig probe unwrap``, ``rig pano convert`` and ``rig pano irradiance`` end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.io import read_image, write_image
from rig.cli.main import main
from tests.probe.simprobe import render_view, stops_error, truth_latlong


@pytest.fixture(scope="module")
def view_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("views")
    a, b = d / "a.exr", d / "b.exr"
    write_image(a, render_view(0.0).image)
    write_image(b, render_view(90.0).image)
    return a, b


def test_probe_unwrap_writes_probe_cube_angular_irradiance(view_files, tmp_path):
    a, b = view_files
    out = tmp_path / "probe.exr"
    rc = main([
        "probe", "unwrap", str(a), str(b), "--azimuths", "0,90",
        "--focal-length-mm", "200", "--sensor-width-mm", "36", "--size", "256x128",
        "-o", str(out), "--cube", str(tmp_path / "cube"), "--cube-size", "32",
        "--angular", str(tmp_path / "ang.exr"), "--irradiance", str(tmp_path / "irr.exr"),
    ])  # fmt: skip
    assert rc == 0
    img, meta = read_image(out)
    assert img.shape == (128, 256, 4)
    assert "confidence" in meta.channels
    assert stops_error(img[..., :3], truth_latlong((256, 128))).mean() < 0.05
    report = json.loads(out.with_suffix(".json").read_text())
    assert [v["model"] for v in report["views"]] == ["perspective", "perspective"]
    assert len(report["sh9"]) == 9
    assert sorted(p.name for p in (tmp_path / "cube").iterdir()) == sorted(
        f"{n}.exr" for n in ("px", "nx", "py", "ny", "pz", "nz")
    )
    assert read_image(tmp_path / "ang.exr")[0].shape[:2] == (128, 128)


def test_probe_unwrap_refuses_bad_input_cleanly(view_files, tmp_path, capsys):
    a, b = view_files
    out = tmp_path / "probe.exr"
    out.write_bytes(b"keep me")
    flat = tmp_path / "flat.exr"
    write_image(flat, np.ones((64, 96, 3), np.float32))
    cases = [
        ([str(a), str(b), "--azimuths", "0"], "2 views but 1 azimuths"),
        ([str(a), str(b)], "one rig azimuth per view"),
        ([str(tmp_path)], "not an hdrig session"),
        ([str(tmp_path / "missing.exr")], "does not exist"),
        ([str(flat)], "no mirror ball"),
        ([str(a), "--model", "fisheye"], "--model"),
        ([str(a), "--ball", "1,2"], "X,Y,R"),
        ([str(a), "--distance-mm", "1000"], "go together"),
        ([str(a), "--reflectance", "3"], "--reflectance"),
    ]
    for args, message in cases:
        rc = main(["probe", "unwrap", *args, "-o", str(out)])
        err = capsys.readouterr().err
        assert rc == 2, args
        assert message in " ".join(err.split()), (args, err)
        assert out.read_bytes() == b"keep me"


def test_pano_convert_and_irradiance(tmp_path, capsys):
    from pipeline.panorama import conventions as cv

    d = cv.latlong_directions(128, 64)
    env = (1.5 + d[..., :3] * 0.5).astype(np.float32)
    src = tmp_path / "env.exr"
    write_image(src, env)
    assert main(["pano", "convert", str(src), str(tmp_path / "cross.exr"), "--to", "cube",
                 "--size", "32"]) == 0  # fmt: skip
    cross, _ = read_image(tmp_path / "cross.exr")
    assert cross.shape[:2] == (96, 128)
    assert main(["pano", "convert", str(tmp_path / "cross.exr"), str(tmp_path / "back.exr"),
                 "--to", "latlong"]) == 0  # fmt: skip
    back, _ = read_image(tmp_path / "back.exr")
    assert back.shape[:2] == (64, 128)
    assert np.abs(back - env).max() < 0.02
    assert main(["pano", "convert", str(src), str(tmp_path / "faces"), "--to", "cube",
                 "--layout", "faces", "--size", "16"]) == 0  # fmt: skip
    assert main(["pano", "convert", str(tmp_path / "faces"), str(tmp_path / "ball.exr"),
                 "--to", "ball", "--size", "64"]) == 0  # fmt: skip
    assert main(["pano", "convert", str(tmp_path / "ball.exr"), str(tmp_path / "ang.exr"),
                 "--from", "ball", "--to", "angular"]) == 0  # fmt: skip
    # a square map needs to be told what it is
    assert main(["pano", "convert", str(tmp_path / "ball.exr"), str(tmp_path / "x.exr"),
                 "--to", "latlong"]) == 2  # fmt: skip
    assert "--from ball" in " ".join(capsys.readouterr().err.split())
    ones = tmp_path / "ones.exr"
    write_image(ones, np.ones((32, 64, 3), np.float32))
    sh = tmp_path / "sh.json"
    assert main(["pano", "irradiance", str(ones), "-o", str(tmp_path / "irr.exr"),
                 "--sh", str(sh)]) == 0  # fmt: skip
    irr, _ = read_image(tmp_path / "irr.exr")
    assert np.abs(irr - np.pi).max() < 1e-4  # white furnace through the CLI
    assert json.loads(sh.read_text())["order"][0] == "L00"
    assert main(["pano", "irradiance", str(ones), "-o", str(tmp_path / "i.exr"),
                 "--method", "sh3"]) == 2  # fmt: skip


@pytest.mark.slow
def test_probe_unwrap_reads_a_capture_session(tmp_path, capsys):
    """A simulated probe session: merge stage first, azimuths from the journal."""
    from rig.demo import capture

    session = tmp_path / "session"
    capture(session, on_event=None, time_scale=0.01, size=(320, 240))
    out = tmp_path / "probe.exr"
    assert main(["probe", "unwrap", str(session), "-o", str(out), "--size", "256x128"]) == 0
    assert (session / "derived" / "merged").is_dir()
    report = json.loads(out.with_suffix(".json").read_text())
    assert [v["nominal_azimuth_deg"] for v in report["views"]] == [0.0, 90.0]
    assert [v["model"] for v in report["views"]] == ["perspective", "perspective"]
    img, _ = read_image(out)
    assert np.isfinite(img).all()
    assert main(["probe", "unwrap", str(session), "--azimuths", "0,90", "-o", str(out)]) == 2
    assert "drop --azimuths" in capsys.readouterr().err
