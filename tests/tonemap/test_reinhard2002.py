"""Photographic tone reproduction (Reinhard et al. 2002): the curve, the key, dodging."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.tonemap import srgb_decode, tonemap
from pipeline.tonemap.reinhard2002 import global_curve, local_adaptation, scaled_luminance


def test_global_curve_golden():
    lum = np.array([0.0, 1.0, 3.0, 10.0], np.float32)
    # L_white -> infinity: L / (1 + L)
    np.testing.assert_allclose(global_curve(lum, 1e6), [0, 0.5, 0.75, 10 / 11], atol=1e-6)
    # L = L_white maps exactly to 1
    np.testing.assert_allclose(global_curve(np.float32([3.0]), 3.0), [1.0], atol=1e-6)
    np.testing.assert_allclose(global_curve(np.float32([1.0]), 2.0), [1.25 / 2], atol=1e-6)


def test_key_maps_the_log_average_to_a():
    rng = np.random.default_rng(0)
    lum = np.exp(rng.normal(3, 2, (50, 50))).astype(np.float32)
    scaled = scaled_luminance(lum, 0.18)
    assert np.exp(np.mean(np.log(scaled))) == pytest.approx(0.18, rel=1e-3)


@pytest.mark.parametrize("value", [1e-6, 1.0, 5e4])
def test_uniform_image_shows_the_key_whatever_its_units(value):
    img = np.full((8, 8, 3), value, np.float32)
    for method in ("reinhard-global", "reinhard-local"):
        out = srgb_decode(tonemap(img, method, key=0.18))
        expected = 0.18 / 1.18 if method == "reinhard-local" else None
        if method == "reinhard-global":
            # L_white is the 99.9th percentile = 0.18 itself: that pixel maps to white
            expected = 1.0
        np.testing.assert_allclose(out, expected, atol=2e-3)
    out = srgb_decode(tonemap(img, "reinhard-global", key=0.18, l_white=1e6))
    np.testing.assert_allclose(out, 0.18 / 1.18, atol=2e-3)


def test_hot_pixel_does_not_set_the_white_point():
    img = np.full((40, 40, 3), 1.0, np.float32)
    img[:20] = 0.1
    ref = tonemap(img, "reinhard-global")
    img[5, 5] = 1e9
    hot = tonemap(img, "reinhard-global")
    mask = np.ones((40, 40), bool)
    mask[5, 5] = False
    assert np.abs(ref - hot)[mask].max() < 0.01
    assert hot[5, 5].min() >= 1 - 1e-6


def test_local_scale_selection_stops_at_edges():
    # bright square on a dark field: next to the edge the surround must stay local
    lum = np.full((64, 64), 0.05, np.float32)
    lum[:, 32:] = 5.0
    v1 = local_adaptation(lum, key=0.18, phi=8.0, eps=0.05, num_scales=8)
    # a dark pixel 2 px from the edge adapts to about its own level, not the bright side
    assert v1[32, 29] < 0.2
    # far from any edge the surround equals the (flat) local value
    assert v1[32, 5] == pytest.approx(0.05, rel=0.02)
    assert v1[32, 60] == pytest.approx(5.0, rel=0.02)


def test_local_operator_dodges_dark_regions_more_than_global():
    rng = np.random.default_rng(2)
    tex = (1 + 0.3 * rng.standard_normal((64, 64))).clip(0.1).astype(np.float32)
    lum = tex * np.where(np.arange(64) < 32, 0.01, 100.0)[None, :].astype(np.float32)
    img = np.repeat(lum[..., None], 3, axis=2)
    g = srgb_decode(tonemap(img, "reinhard-global"))[..., 1]
    loc = srgb_decode(tonemap(img, "reinhard-local"))[..., 1]
    # texture contrast inside the bright half: local keeps more of it
    assert np.std(loc[:, 40:60]) > np.std(g[:, 40:60])
