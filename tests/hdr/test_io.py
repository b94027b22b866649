import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.io import (
    ExposureListError,
    HalfOverflowWarning,
    ImageMeta,
    ImageReadError,
    ImageWriteError,
    match_exposure_list,
    parse_time,
    parse_times,
    read_codes,
    read_exposure_list,
    read_image,
    read_raw,
    resolve_times,
    write_image,
)
from tests.support import shared_dir

MEMORIAL = shared_dir("memorial")


def test_exr_float_round_trip_keeps_metadata_and_confidence(tmp_path):
    img = np.random.default_rng(0).random((6, 9, 3), dtype=np.float32) * 1e4
    conf = np.linspace(0, 1, 54, dtype=np.float32).reshape(6, 9)
    meta = ImageMeta(exposure_time=1 / 250, f_number=8.0, iso=200, make="Sim", model="S1")
    write_image(tmp_path / "a.exr", img, meta=meta, confidence=conf)
    back, m = read_image(tmp_path / "a.exr")
    assert back.shape == (6, 9, 4)
    assert m.channels == ("R", "G", "B", "confidence")
    np.testing.assert_array_equal(back[..., :3], img)
    # the confidence channel is stored as half: a weight in [0, 1] to 1e-3
    np.testing.assert_array_equal(back[..., 3], conf.astype(np.float16).astype(np.float32))
    assert m.exposure_time == pytest.approx(1 / 250)
    assert m.f_number == 8.0
    assert m.iso == 200
    assert (m.make, m.model) == ("Sim", "S1")
    assert m.chromaticities == pytest.approx((0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.329))


def test_half_exr_clamps_beyond_float16_with_a_warning(tmp_path):
    img = np.full((2, 2, 3), 1e6, np.float32)
    img[0, 0] = 1.5
    with pytest.warns(HalfOverflowWarning, match="float16"):
        write_image(tmp_path / "h.exr", img, half=True)
    back, m = read_image(tmp_path / "h.exr")
    assert m.bits == 16
    assert np.isfinite(back).all()
    assert back.max() == 65504.0
    assert back[0, 0, 0] == 1.5
    # Written as float, the same values survive.
    write_image(tmp_path / "f.exr", img)
    assert read_image(tmp_path / "f.exr")[0].max() == 1e6


def test_writer_refuses_nan_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "keep.exr"
    write_image(path, np.ones((2, 2, 3), np.float32))
    before = path.read_bytes()
    bad = np.ones((2, 2, 3), np.float32)
    bad[1, 1, 1] = np.nan
    with pytest.raises(ImageWriteError, match="NaN"):
        write_image(path, bad)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.exr"]


@pytest.mark.parametrize("ext", ["hdr", "tif"])
def test_float_formats_round_trip(tmp_path, ext):
    img = np.random.default_rng(1).random((5, 7, 3), dtype=np.float32) * 100 + 0.01
    write_image(tmp_path / f"a.{ext}", img)
    back, m = read_image(tmp_path / f"a.{ext}")
    assert m.is_float
    if ext == "hdr":  # RGBE: 8-bit mantissas sharing the pixel's largest exponent
        assert np.all(np.abs(back - img) <= 0.01 * img.max(axis=2, keepdims=True))
    else:
        np.testing.assert_array_equal(back, img)


def test_png_16_bit_codes(tmp_path):
    codes = (np.arange(5 * 4 * 3, dtype=np.uint16).reshape(5, 4, 3) * 1000).astype(np.uint16)
    write_image(tmp_path / "a.png", codes, bits=16)
    back, m = read_codes(tmp_path / "a.png")
    assert back.dtype == np.uint16 and m.bits == 16 and m.code_max == 65535
    np.testing.assert_array_equal(back, codes)
    f, _ = read_image(tmp_path / "a.png")
    np.testing.assert_allclose(f, codes / 65535.0, atol=1e-6)


def _radiance_bytes(tmp_path: Path) -> tuple[bytes, np.ndarray]:
    img = np.random.default_rng(2).random((4, 6, 3), dtype=np.float32) + 0.5
    write_image(tmp_path / "src.hdr", img)
    return (tmp_path / "src.hdr").read_bytes(), img


def test_radiance_with_crlf_header_and_a_line_before_magic(tmp_path):
    data, img = _radiance_bytes(tmp_path)
    head, _, rest = data.partition(b"\n\n")
    res, _, pixels = rest.partition(b"\n")
    fixed = b"garbage line from a mailer\r\n" + head.replace(b"\n", b"\r\n") + b"\r\n\r\n"
    (tmp_path / "bad.hdr").write_bytes(fixed + res + b"\r\n" + pixels)
    back, meta = read_image(tmp_path / "bad.hdr")
    assert meta.extra["hdrig:repaired_header"] is True
    assert np.all(np.abs(back - img) <= 0.01 * img.max(axis=2, keepdims=True))


def test_not_an_image_is_a_clear_error(tmp_path):
    (tmp_path / "x.hdr").write_bytes(b"hello")
    with pytest.raises(ImageReadError, match="RADIANCE"):
        read_image(tmp_path / "x.hdr")
    with pytest.raises(ImageReadError, match="no such"):
        read_image(tmp_path / "missing.png")


def test_memorial_list_file_real_format():
    entries = read_exposure_list(MEMORIAL / "memorial.hdr_image_list.txt")
    assert len(entries) == 16
    assert entries[0] == ("memorial0061.ppm", 32.0)
    assert entries[-1] == ("memorial0076.ppm", 1 / 1024)
    # The list names .ppm, the files are .png: matched by stem.
    frames = sorted(MEMORIAL.glob("*.png"))
    times = match_exposure_list(entries, frames)
    assert times[6] == 0.5


def test_list_file_grammar(tmp_path):
    p = tmp_path / "list.txt"
    p.write_text('# Number of Images\n#3\n\na b.jpg 1/250  # trailing\nc.jpg 0.5\nd.jpg 2"\n')
    assert read_exposure_list(p) == [("a b.jpg", 0.004), ("c.jpg", 0.5), ("d.jpg", 2.0)]
    p.write_text("# Number of Images\n#4\na.jpg 1/250\n")
    with pytest.raises(ExposureListError, match="header says 4"):
        read_exposure_list(p)
    p.write_text("a.jpg 1/0\n")
    with pytest.raises(ExposureListError, match=r"list.txt:1"):
        read_exposure_list(p)


def test_times_strings_and_resolution(tmp_path):
    assert parse_times("1/250, 1/60 1/15") == pytest.approx([0.004, 1 / 60, 1 / 15])
    assert parse_time("2s") == 2.0
    for bad in ["", "-1", "abc", "nan", "1/0"]:
        with pytest.raises(ExposureListError):
            parse_times(bad)
    frames = ["a.jpg", "b.jpg"]
    with pytest.raises(ExposureListError, match="3 exposure times given for 2 frames"):
        resolve_times(frames, "1,2,3", [None, None])
    with pytest.raises(ExposureListError, match="no exposure time in the metadata"):
        resolve_times(frames, None, [0.1, None])
    assert resolve_times(frames, None, [0.1, 0.2]) == [0.1, 0.2]


def test_raw_from_simulator_dng(sky_bracket):
    frame = sky_bracket.frames[0]
    raw = read_raw(frame.dng)
    np.testing.assert_array_equal(raw.mosaic, frame.raw)
    model = sky_bracket.sensor.model
    assert np.all(raw.black_level == model.black_level)
    assert np.all(raw.white_level == model.white_level)
    assert sorted(raw.cfa.ravel().tolist()) == [0, 1, 1, 2]
    assert raw.wb_multipliers[1] == 1.0
    with pytest.raises(ImageReadError):
        read_raw(b"not a raw file")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert raw.site_map(raw.black_level).shape == raw.shape
