"""WorldFrameSource: the physically based FrameSource the PTP simulator serves."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from rig.errors import ConfigError
from simulators.camera_source import WorldFrameSource, make_frame_source, make_scene
from simulators.frames import OBJECT_FORMAT, ExposureSettings, FrameSource
from simulators.scenes import SkyEnvironment, Wedge
from simulators.shoot import shoot_bracket
from simulators.truth import read_frame_truth
from simulators.world import World


def _raw_of(f):
    import rawpy

    with rawpy.imread(io.BytesIO(f.data)) as r:
        return r.raw_image_visible.copy(), r.black_level_per_channel[0]


def test_frame_source_files_and_exposure_scaling():
    src = make_frame_source("wedge", width=64, height=48, seed=0)
    fs: FrameSource = src  # static typing of the protocol; the calls below exercise it
    assert callable(fs.capture)
    world = World(seed=7)
    raws = []
    times = [1 / 8000, 1 / 4000, 1 / 2000]
    for k, t in enumerate(times):
        files = src.capture(
            ExposureSettings(t, 8, 100), world, frame_index=k, formats=("dng", "jpeg")
        )
        assert [f.filename for f in files] == [f"IMG_{k + 1:04d}.DNG", f"IMG_{k + 1:04d}.JPG"]
        assert [f.object_format for f in files] == [OBJECT_FORMAT["dng"], OBJECT_FORMAT["jpeg"]]
        assert files[1].thumbnail and files[1].thumbnail[:2] == b"\xff\xd8"
        assert files[0].truth["exposure"]["exposure_time_s"] == t
        raw, black = _raw_of(files[0])
        assert len(files[0].truth["scene"]["patch_radiance"]) == 25
        raws.append(raw.astype(float) - black)
    assert src.renders == 1  # a static scene at one pose is rendered once
    # below clipping in the longest frame, the raw mean scales with exposure time
    ok = raws[2] < 0.9 * (src.sensor.model.white_level - black)
    means = [r[ok].mean() for r in raws]
    assert means[1] / means[0] == pytest.approx(2.0, rel=0.01)
    assert means[2] / means[0] == pytest.approx(4.0, rel=0.01)


def test_frame_source_is_deterministic_and_follows_the_pose():
    src = WorldFrameSource(SkyEnvironment(seed=2), width=48, height=32)
    s = ExposureSettings(1 / 500, 8, 100)
    a = src.capture(s, World(seed=1), frame_index=3, formats=("dng",))
    b = src.capture(s, World(seed=1), frame_index=3, formats=("dng",))
    c = src.capture(s, World(seed=1), frame_index=4, formats=("dng",))
    assert a[0].data == b[0].data and a[0].data != c[0].data
    assert json.loads(json.dumps(a[0].truth)) == a[0].truth  # plain JSON, journal-ready
    assert a[0].thumbnail[:2] == b"\xff\xd8"  # DNG-only shots still answer GetThumb
    world = World(seed=1)
    world.set_axis("azimuth", 90.0)
    d = src.capture(s, world, frame_index=3, formats=("dng",))
    assert d[0].truth["pose"]["azimuth_deg"] == 90.0
    assert _raw_of(d[0])[0].mean() != pytest.approx(_raw_of(a[0])[0].mean(), rel=1e-3)
    # world.scene wins over the source's own scene
    world.scene = Wedge(4)
    e = src.capture(s, world, frame_index=0, formats=("jpeg",))
    assert e[0].truth["scene"]["scene"] == "Wedge"


def test_frame_source_writes_truth_beside_frames(tmp_path):
    src = make_frame_source("probe", width=60, height=40, truth_dir=tmp_path)
    files = src.capture(ExposureSettings(1 / 125, 8, 100), World(), frame_index=0, formats=("dng",))
    rec = read_frame_truth(tmp_path / "IMG_0001.truth.json")
    assert rec["scene"]["scene"] == "ProbeStudio"
    assert rec["arrays"]["radiance"].shape == (40, 60, 3)
    assert rec["arrays"]["sphere_mask"].dtype == bool
    assert rec["arrays"]["response"].shape == (256, 3)
    raw, black = _raw_of(files[0])
    expect = src.sensor.mosaic(rec["arrays"]["radiance"]) * (1 / 125) * rec["raw_gain"] + black
    unclipped = raw < src.sensor.model.white_level
    # truth predicts the raw frame up to noise (mean ratio within 1 %)
    assert raw[unclipped].mean() == pytest.approx(expect[unclipped].mean(), rel=0.01)


def test_shoot_bracket_out_dir_layout(tmp_path):
    b = shoot_bracket(
        SkyEnvironment(seed=4, sun_azimuth_deg=0),
        [1 / 4000, 1 / 1000],
        width=40,
        height=30,
        formats=("dng", "jpeg"),
        response="measured",
        out_dir=tmp_path,
    )
    index = json.loads((tmp_path / "bracket.json").read_text())
    assert index["frames"] == ["frame_000.truth.json", "frame_001.truth.json"]
    for k, frame in enumerate(b.frames):
        rec = read_frame_truth(tmp_path / f"frame_{k:03d}.truth.json")
        assert (tmp_path / rec["files"]["frame"]["dng"]).read_bytes() == frame.dng
        assert (tmp_path / rec["files"]["frame"]["jpeg"]).read_bytes() == frame.jpeg
        np.testing.assert_array_equal(rec["arrays"]["radiance"], b.truth.radiance)
        np.testing.assert_array_equal(rec["arrays"]["response"], b.truth.response)
        assert rec["exposure"]["exposure_time_s"] == frame.settings.exposure_time_s
    # static scene: both frames point at one render
    assert len(list((tmp_path / "truth").glob("radiance_*.npy"))) == 1
    assert not list(tmp_path.glob("**/*.part"))


def test_unknown_scene_and_formats_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown scene"):
        make_scene("teapot")
    with pytest.raises(ConfigError):
        make_frame_source("sky", width=1, height=1)
    src = make_frame_source("sky", width=16, height=16)
    with pytest.raises(ConfigError):
        src.capture(ExposureSettings(0.01, 8, 100), World(), frame_index=0, formats=("png",))
    with pytest.raises(ConfigError):
        WorldFrameSource().capture(
            ExposureSettings(0.01, 8, 100), World(), frame_index=0, formats=("dng",)
        )
    hdr = tmp_path / "env.hdr"
    import OpenImageIO as oiio  # noqa: N813

    out = oiio.ImageOutput.create(str(hdr))
    out.open(str(hdr), oiio.ImageSpec(16, 8, 3, "float"))
    out.write_image(np.full((8, 16, 3), 5.0, np.float32))
    out.close()
    probe = make_scene(str(hdr))
    assert probe.env.image.shape == (8, 16, 3)
