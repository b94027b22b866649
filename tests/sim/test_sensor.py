"""Sensor physics and file formats of the simulated camera, checked against real decoders."""

from __future__ import annotations

import io

import numpy as np
import pytest

from simulators.frames import ExposureSettings
from simulators.scenes import SkyEnvironment
from simulators.sensor import (
    RESPONSES,
    XYZ_FROM_SRGB,
    Sensor,
    SensorError,
    SensorModel,
    frame_rng,
    response_curve,
)
from simulators.shoot import shoot_bracket


@pytest.fixture(scope="module")
def bracket():
    return shoot_bracket(
        SkyEnvironment(sun_azimuth_deg=0, seed=3),
        [1 / 2000, 1 / 250, 1 / 30],
        f_number=8,
        iso=200,
        width=96,
        height=64,
        formats=("dng", "jpeg", "tiff"),
        seed=11,
    )


def test_rawpy_decodes_exact_mosaic_and_metadata(bracket):
    import rawpy

    m = bracket.sensor.model
    for frame in bracket.frames:
        with rawpy.imread(io.BytesIO(frame.dng)) as raw:
            assert np.array_equal(raw.raw_image_visible, frame.raw)
            assert raw.raw_image_visible.dtype == np.uint16
            assert list(raw.black_level_per_channel) == [m.black_level] * 4
            assert raw.white_level == m.white_level
            assert raw.color_desc == b"RGBG"
            assert raw.raw_pattern.tolist() == [[0, 1], [3, 2]]  # RGGB
            wb = np.array(raw.camera_whitebalance[:3])
            np.testing.assert_allclose(wb / wb[1], 1 / m.neutral, rtol=1e-4)
            # LibRaw derives rgb_cam from ColorMatrix1 (dcraw cam_xyz_coeff): check it
            cam_rgb = np.asarray(m.color_matrix) @ XYZ_FROM_SRGB
            cam_rgb /= cam_rgb.sum(axis=1, keepdims=True)
            np.testing.assert_allclose(
                np.asarray(raw.color_matrix)[:3, :3], np.linalg.inv(cam_rgb), atol=2e-3
            )
        # and the tags themselves, as a TIFF reader sees them
        import tifffile

        with tifffile.TiffFile(io.BytesIO(frame.dng)) as tif:
            tags = tif.pages[0].tags
            cm = np.array(tags[50721].value, float).reshape(9, 2)
            np.testing.assert_allclose(
                (cm[:, 0] / cm[:, 1]).reshape(3, 3), m.color_matrix, atol=1e-4
            )
            neutral = np.array(tags[50728].value, float).reshape(3, 2)
            np.testing.assert_allclose(neutral[:, 0] / neutral[:, 1], m.neutral, rtol=1e-4)
            assert tags[50778].value == 21  # D65


def _exif_expect(s: ExposureSettings):
    return pytest.approx(s.exposure_time_s, rel=1e-6), pytest.approx(s.f_number), s.iso


def test_exifread_reports_exposure_in_every_file(bracket):
    exifread = pytest.importorskip("exifread")
    for frame in bracket.frames:
        t, n, iso = _exif_expect(frame.settings)
        for data in (frame.jpeg, frame.dng, frame.tiff):
            tags = exifread.process_file(io.BytesIO(data), details=False)
            exp = tags.get("EXIF ExposureTime") or tags.get("Image ExposureTime")
            fno = tags.get("EXIF FNumber") or tags.get("Image FNumber")
            isov = tags.get("EXIF ISOSpeedRatings") or tags.get("Image ISOSpeedRatings")
            assert exp is not None and fno is not None and isov is not None, sorted(tags)
            assert float(exp.values[0]) == t
            assert float(fno.values[0]) == n
            assert int(isov.values[0]) == iso


def test_openimageio_reports_exposure(bracket, tmp_path):
    import OpenImageIO as oiio  # noqa: N813

    frame = bracket.frames[1]
    t, n, iso = _exif_expect(frame.settings)
    for ext, data in (("jpg", frame.jpeg), ("dng", frame.dng), ("tif", frame.tiff)):
        p = tmp_path / f"f.{ext}"
        p.write_bytes(data)
        inp = oiio.ImageInput.open(str(p))
        assert inp is not None, oiio.geterror()
        spec = inp.spec()
        inp.close()
        assert spec.getattribute("ExposureTime") == t, ext
        assert spec.getattribute("FNumber") == n, ext
        got_iso = spec.getattribute("Exif:PhotographicSensitivity") or spec.getattribute(
            "Exif:ISOSpeedRatings"
        )
        assert int(got_iso) == iso, ext


def test_jpeg_decodes_to_developed_image(bracket):
    import cv2

    frame = bracket.frames[1]
    img = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert img.shape == frame.rgb8.shape
    assert np.abs(img.astype(int) - frame.rgb8.astype(int)).mean() < 3.0  # q95 on noise


def test_same_seed_same_bytes():
    env = SkyEnvironment(seed=1)
    a = shoot_bracket(env, [1 / 100, 1 / 25], width=48, height=32, seed=5)
    b = shoot_bracket(env, [1 / 100, 1 / 25], width=48, height=32, seed=5)
    c = shoot_bracket(env, [1 / 100, 1 / 25], width=48, height=32, seed=6)
    for fa, fb, fc in zip(a.frames, b.frames, c.frames, strict=True):
        assert fa.dng == fb.dng and fa.jpeg == fb.jpeg
        assert not np.array_equal(fa.raw, fc.raw)
    assert not np.array_equal(a.frames[0].raw, a.frames[1].raw)


def _flat(level: float, shape=(64, 64)) -> np.ndarray:
    return np.full((*shape, 3), level, np.float32)


def test_doubling_exposure_doubles_raw_signal():
    sensor = Sensor()
    m = sensor.model
    radiance = _flat(1.0, (128, 128)) * np.array([0.6, 1.0, 0.8], np.float32)
    g = sensor.dn_per_radiance_second(8, 100)
    t1 = 0.3 * (m.white_level - m.black_level) / g
    s1 = ExposureSettings(t1, 8, 100)
    s2 = ExposureSettings(2 * t1, 8, 100)
    r1 = sensor.expose(radiance, s1, frame_rng(0, 0)).astype(float) - m.black_level
    r2 = sensor.expose(radiance, s2, frame_rng(0, 1)).astype(float) - m.black_level
    ratio = r2.mean() / r1.mean()
    assert ratio == pytest.approx(2.0, rel=3e-3)
    # and the mean is the documented model: radiance * t * G per CFA channel
    expect = sensor.mosaic(radiance) * t1 * g
    assert r1.mean() == pytest.approx(expect.mean(), rel=2e-3)


@pytest.mark.parametrize("iso", [100, 800])
def test_photon_transfer_curve_matches_model(iso):
    """Variance against signal follows g S + (g sigma_r)^2 + 1/12 within 5 %."""
    sensor = Sensor()
    m = sensor.model
    g = sensor.dn_per_radiance_second(4, iso)
    clip = m.white_level - m.black_level
    rng = frame_rng(42, iso)
    levels = np.geomspace(0.002, 0.8, 9) * clip
    for k, level in enumerate(levels):
        t = 1 / 100
        radiance = _flat(level / (g * t), (96, 96))
        raw = sensor.expose(radiance, ExposureSettings(t, 4, iso), rng).astype(float)
        sig = raw - m.black_level
        mean = sig.mean()
        # pair differencing of two frames cancels nothing fixed here, but keep the
        # estimator standard: variance of the difference of two frames / 2
        raw2 = sensor.expose(radiance, ExposureSettings(t, 4, iso), frame_rng(43, k))
        var = np.var(raw - raw2.astype(float)) / 2
        model = float(sensor.noise_variance_dn(mean, iso))
        assert mean == pytest.approx(level, rel=0.01)
        assert var == pytest.approx(model, rel=0.05), (iso, level, var, model)


def test_clipping_and_black():
    sensor = Sensor()
    m = sensor.model
    raw = sensor.expose(_flat(1e9, (8, 8)), ExposureSettings(1.0, 2, 100), frame_rng(0, 0))
    assert np.all(raw == m.white_level)
    dark = sensor.expose(_flat(0.0, (64, 64)), ExposureSettings(1e-4, 8, 100), frame_rng(0, 0))
    assert abs(dark.astype(float).mean() - m.black_level) < 0.5
    assert dark.min() < m.black_level < dark.max()  # read noise around black, not clipped


def test_bad_settings_raise_typed_error():
    sensor = Sensor()
    with pytest.raises(SensorError):
        sensor.expose(_flat(1.0), ExposureSettings(-1.0, 8, 100), frame_rng(0, 0))
    with pytest.raises(SensorError):
        sensor.expose(_flat(1.0), ExposureSettings(float("nan"), 8, 100), frame_rng(0, 0))
    with pytest.raises(SensorError):
        SensorModel(cfa="XYZW")
    with pytest.raises(SensorError, match="NaN"):
        sensor.expose(_flat(np.nan), ExposureSettings(0.01, 8, 100), frame_rng(0, 0))
    hot = sensor.expose(_flat(np.inf, (4, 4)), ExposureSettings(0.01, 8, 100), frame_rng(0, 0))
    assert np.all(hot == sensor.model.white_level)
    with pytest.raises(ValueError):
        shoot_bracket(SkyEnvironment(), [], width=8, height=8)
    with pytest.raises(SensorError):
        Sensor().develop(np.zeros((4, 4), np.uint16), response="nope")


@pytest.mark.parametrize("name", sorted(RESPONSES))
def test_response_curve_is_inverse_of_develop_curve(name):
    from simulators.sensor import apply_response

    x = response_curve(name)
    assert x.shape == (256, 3)
    assert np.all(np.diff(x, axis=0) > 0)
    codes = np.rint(apply_response(x, name) * 255)
    assert np.array_equal(codes, np.repeat(np.arange(256)[:, None], 3, axis=1).astype(float))


def test_jpeg_linear_value_follows_truth_for_neutral():
    """The developed value of a neutral patch is f(L t G / clip): the documented truth."""
    from simulators.sensor import apply_response

    sensor = Sensor()
    radiance_scene = _flat(500.0, (64, 64))
    cam = sensor.to_camera_rgb(radiance_scene)
    s = ExposureSettings(1 / 60, 8, 100)
    raw = sensor.expose(cam, s, frame_rng(0, 0))
    rgb8 = sensor.develop(raw, "film").astype(float)
    x = 500.0 * s.exposure_time_s * sensor.dn_per_radiance_second(8, 100)
    x /= sensor.model.white_level - sensor.model.black_level
    expect = apply_response(np.array([[x, x, x]]), "film")[0] * 255
    np.testing.assert_allclose(rgb8[8:-8, 8:-8].mean(axis=(0, 1)), expect, atol=1.0)


@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_demosaic_recovers_flat_colour_for_every_cfa(cfa):
    sensor = Sensor(SensorModel(cfa=cfa, read_noise_e=0.0))
    m = sensor.model
    cam = np.ones((16, 16, 3), np.float32) * np.array([0.2, 0.5, 0.8], np.float32)
    raw = np.empty((16, 16), np.uint16)
    pat = m.cfa_pattern
    clip = m.white_level - m.black_level
    for dy in range(2):
        for dx in range(2):
            raw[dy::2, dx::2] = np.rint(cam[dy::2, dx::2, pat[dy, dx]] * clip + m.black_level)
    np.testing.assert_allclose(sensor.demosaic(raw), cam, atol=1e-4)


def test_in_camera_develop_agrees_with_libraw_develop_of_the_same_dng(bracket):
    """Our JPEG path (WB, matrix, sRGB curve) matches LibRaw's develop of our DNG."""
    import rawpy

    frame = bracket.frames[1]
    ours = bracket.sensor.develop(frame.raw, "srgb").astype(float)
    with rawpy.imread(io.BytesIO(frame.dng)) as rp:
        peer = rp.postprocess(
            use_camera_wb=True,
            no_auto_bright=True,
            output_bps=8,
            gamma=(2.4, 12.92),
            demosaic_algorithm=rawpy.DemosaicAlgorithm.LINEAR,
            user_flip=0,
            highlight_mode=rawpy.HighlightMode.Clip,
            adjust_maximum_thr=0.0,  # LibRaw would take the data maximum as white
        ).astype(float)
    assert peer.shape == ours.shape
    assert np.abs(peer - ours)[2:-2, 2:-2].mean() < 1.0


def test_odd_sized_frame_round_trips_through_rawpy():
    import rawpy

    from simulators.scenes import Wedge

    b = shoot_bracket(Wedge(8), [1 / 100], width=37, height=23, formats=("dng", "jpeg"))
    f = b.frames[0]
    with rawpy.imread(io.BytesIO(f.dng)) as raw:
        assert np.array_equal(raw.raw_image_visible, f.raw)
    assert f.rgb8.shape == (23, 37, 3)
