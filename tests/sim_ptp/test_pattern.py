import io
from fractions import Fraction

import numpy as np
import pytest

from simulators.clock import Clock
from simulators.frames import ExposureSettings
from simulators.ptp.pattern import TestPatternSource, expose, radiance_map
from simulators.world import World

S = ExposureSettings(1 / 125, 8.0, 100)


def shoot(source, settings=S, index=0, formats=("jpeg",), azimuth=0.0):
    world = World(clock=Clock(0))
    world.set_axis("azimuth", azimuth)
    return source.capture(settings, world, frame_index=index, formats=formats)


def test_same_inputs_same_bytes_and_each_frame_differs():
    src = TestPatternSource(96, 64)
    a, b = shoot(src)[0], shoot(src)[0]
    assert a.data == b.data and a.filename == "IMG_0001.JPG"
    assert shoot(src, index=1)[0].data != a.data
    assert shoot(src, azimuth=90.0)[0].data != a.data


def test_mid_grey_calibration_and_linear_scaling():
    radiance = np.ones((2, 2, 3))
    assert expose(radiance, S) == pytest.approx(0.18)
    doubled = ExposureSettings(2 / 125, 8.0, 100)
    assert expose(radiance, doubled) == pytest.approx(0.36)
    assert expose(radiance, ExposureSettings(1 / 125, 8.0, 200)) == pytest.approx(0.36)
    assert expose(radiance * 1e6, S).max() == 1.0  # clipped, never above full scale


def test_radiance_map_is_finite_positive_and_spans_16_stops():
    lum = radiance_map(256, 64)
    assert np.isfinite(lum).all() and (lum > 0).all()
    ramp = lum[-1, :, 0]
    assert np.log2(ramp.max() / ramp.min()) == pytest.approx(16 * 255 / 256, rel=1e-9)


def test_exif_carries_the_exact_exposure():
    exifread = pytest.importorskip("exifread")
    settings = ExposureSettings(0.0167, 5.6, 400)  # the 1/60 code
    tags = exifread.process_file(io.BytesIO(shoot(TestPatternSource(), settings)[0].data))
    t = tags["EXIF ExposureTime"].values[0]
    assert Fraction(t.num, t.den) == Fraction(167, 10000)
    n = tags["EXIF FNumber"].values[0]
    assert Fraction(n.num, n.den) == Fraction(28, 5)
    assert tags["EXIF ISOSpeedRatings"].values[0] == 400
    assert str(tags["Image Make"]) == "hdrig"


def test_jpeg_decodes_to_the_frame_size():
    import cv2

    f = shoot(TestPatternSource(80, 60))[0]
    img = cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (60, 80, 3)
    assert f.thumbnail is not None and f.thumbnail[:2] == b"\xff\xd8"


def test_dng_holds_the_linear_values():
    rawpy = pytest.importorskip("rawpy")
    src = TestPatternSource(64, 48)
    dng, jpeg = shoot(src, formats=("dng", "jpeg"))
    assert (dng.filename, jpeg.filename) == ("IMG_0001.DNG", "IMG_0001.JPG")
    truth = expose(radiance_map(64, 48), S)
    with rawpy.imread(io.BytesIO(dng.data)) as raw:
        mosaic = raw.raw_image.astype(np.float64) / 65535.0
        assert raw.raw_image.shape == (48, 64)
    np.testing.assert_allclose(mosaic[0::2, 0::2], truth[0::2, 0::2, 0], atol=1 / 65535)
    np.testing.assert_allclose(mosaic[1::2, 1::2], truth[1::2, 1::2, 2], atol=1 / 65535)


def test_bad_requests():
    with pytest.raises(ValueError, match="16x16"):
        TestPatternSource(8, 8)
    with pytest.raises(ValueError, match="tiff"):
        shoot(TestPatternSource(), formats=("tiff",))
