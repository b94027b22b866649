"""Multiscale retinex (Rahman et al. 1996) and bloom above a threshold."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.tonemap import add_bloom, tonemap
from pipeline.tonemap.rahman1996 import multiscale, single_scale


def _texture(h: int = 64, w: int = 96) -> np.ndarray:
    rng = np.random.default_rng(0)
    import cv2

    return 0.2 + 0.6 * cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.0)


def test_single_scale_is_log_ratio_to_the_surround():
    plane = np.full((20, 20), 4.0, np.float32)
    np.testing.assert_allclose(single_scale(np.log(plane), plane, 5.0), 0.0, atol=1e-5)
    plane[10, 10] = 8.0
    r = single_scale(np.log(plane), plane, 5.0)
    assert r[10, 10] == pytest.approx(np.log(2.0), abs=0.05)  # twice its surround


def test_retinex_is_invariant_to_exposure():
    img = np.repeat(_texture()[..., None], 3, axis=2)
    a = tonemap(img, "retinex")
    b = tonemap(img * 1e4, "retinex")
    np.testing.assert_allclose(a, b, atol=2e-4)


def test_retinex_removes_smooth_illumination():
    refl = _texture()
    w = refl.shape[1]
    illum = np.exp(np.linspace(0, np.log(1e4), w, dtype=np.float32))[None, :]  # 13 stops
    lit = np.repeat((refl * illum)[..., None], 3, axis=2)
    plain = np.repeat(refl[..., None], 3, axis=2)
    out_lit = tonemap(lit, "retinex", reference_size=None, surrounds=(2.0, 5.0, 10.0))
    out_plain = tonemap(plain, "retinex", reference_size=None, surrounds=(2.0, 5.0, 10.0))
    # the retinex values of the lit and the plain scene agree away from the borders
    r_lit = multiscale(refl * illum, (2.0, 5.0, 10.0))[:, 10:-10]
    r_plain = multiscale(refl, (2.0, 5.0, 10.0))[:, 10:-10]
    assert np.corrcoef(r_lit.ravel(), r_plain.ravel())[0, 1] > 0.98
    # the displayed reflectance pattern survives the 13-stop ramp (stretch clips tails)
    c = np.corrcoef(out_lit[..., 1].ravel(), out_plain[..., 1].ravel())[0, 1]
    assert c > 0.7
    # and the two ends of the ramp end up at similar brightness (the ramp is gone)
    left, right = out_lit[:, 5:25, 1].mean(), out_lit[:, -25:-5, 1].mean()
    assert abs(left - right) < 0.25


def test_retinex_modes_and_colour():
    img = _texture()[..., None] * np.float32([1.0, 0.5, 0.25])
    out = tonemap(img, "retinex")
    assert (out[..., 0] >= out[..., 2] - 1e-6).all()  # hue order kept in luminance mode
    chan = tonemap(img, "retinex", mode="channels")
    assert chan.shape == img.shape
    r = multiscale(_texture(), (3.0, 9.0))
    assert r.dtype == np.float32 and np.isfinite(r).all()


def test_bloom_adds_the_energy_above_the_threshold():
    img = np.full((81, 81, 3), 1.0, np.float32)
    img[38:43, 38:43] = 1000.0  # a 5 x 5 light
    out = add_bloom(img, threshold=10.0, strength=0.1, radius=0.05)
    added = (out - img).sum()
    expected = 0.1 * 25 * (1000.0 - 10.0) * 3
    assert added == pytest.approx(expected, rel=0.02)
    # the glow falls off with distance and nothing below threshold elsewhere changes much
    glow = (out - img)[..., 1]
    assert glow[40, 45] > glow[40, 55] > glow[40, 70] >= 0


def test_bloom_threshold_above_everything_is_identity():
    img = _texture()[..., None].repeat(3, axis=2)
    np.testing.assert_array_equal(add_bloom(img, threshold=10.0), img)


def test_bloom_ignores_a_lone_hot_pixel_but_not_a_light():
    img = np.full((41, 41, 3), 1.0, np.float32)
    img[20, 20] = 1e6
    np.testing.assert_allclose(add_bloom(img, threshold=10.0)[:19], 1.0)
    kept = add_bloom(img, threshold=10.0, reject_hot_pixels=False)
    assert kept[15, 20, 0] > 1.5
    out = tonemap(img, "bloom", threshold=10.0, then="linear")
    assert np.isfinite(out).all()
