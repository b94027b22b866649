import numpy as np
import pytest

from pipeline.lightfield import LightFieldError, LightFieldOptionError, linearize, srgb_to_linear


def test_srgb_golden_values():
    codes = np.array([[[0, 10, 128], [255, 64, 200]]], dtype=np.uint8)
    out = linearize(codes, "srgb", code_max=255)
    # IEC 61966-2-1: 10/255 is on the linear toe; 128/255 -> 0.21586; 255 -> 1
    np.testing.assert_allclose(out[0, 0], [0.0, 10 / 255 / 12.92, 0.2158605], atol=1e-6)
    assert out[0, 1, 0] == pytest.approx(1.0)
    assert out.dtype == np.float32
    np.testing.assert_allclose(srgb_to_linear(np.float32(0.5)), 0.2140411, atol=1e-6)


def test_linear_and_16_bit():
    codes = np.array([[[0, 32768, 65535]]], dtype=np.uint16)
    out = linearize(codes, "linear", code_max=65535)
    np.testing.assert_allclose(out[0, 0], [0.0, 32768 / 65535, 1.0], rtol=1e-6)


def test_per_channel_table_8_bit():
    table = np.stack([np.arange(256) * s for s in (1.0, 2.0, 4.0)], axis=1)
    codes = np.full((2, 2, 3), 100, dtype=np.uint8)
    out = linearize(codes, table, code_max=255)
    np.testing.assert_allclose(out[0, 0], [100, 200, 400])


def test_table_on_16_bit_interpolates():
    table = np.linspace(0, 1, 256) ** 2
    codes = np.array([[[0, 65535, 32767]]], dtype=np.uint16)
    out = linearize(codes, table, code_max=65535)
    pos = 32767 * 255 / 65535
    expect = np.interp(pos, np.arange(256), table)
    np.testing.assert_allclose(out[0, 0], [0, 1, expect], rtol=1e-6)


def test_callable_response():
    codes = np.arange(12, dtype=np.uint8).reshape(2, 2, 3)
    out = linearize(codes, lambda v: v**2.2, code_max=255)
    np.testing.assert_allclose(out, (codes / 255.0) ** 2.2, rtol=1e-5)


@pytest.mark.parametrize(
    "table",
    [np.ones(255), np.ones((256, 2)), np.r_[np.arange(255.0), np.nan], np.arange(256.0)[::-1]],
)
def test_bad_tables(table):
    with pytest.raises(LightFieldOptionError):
        linearize(np.zeros((1, 1, 3), np.uint8), table, code_max=255)


def test_bad_name_and_bad_callable():
    codes = np.zeros((1, 1, 3), np.uint8)
    with pytest.raises(LightFieldOptionError, match="unknown response"):
        linearize(codes, "gamma", code_max=255)
    with pytest.raises(LightFieldError, match="shape"):
        linearize(codes, lambda v: v[..., 0], code_max=255)
    with pytest.raises(LightFieldError, match="NaN"):
        linearize(codes, lambda v: np.full_like(v, np.nan), code_max=255)
