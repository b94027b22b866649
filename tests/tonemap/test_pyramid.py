"""The blur pyramid, its bloom and its retinex; the fixed-adaptation Reinhard and the sRGB
linear operator that the real-time viewer uses. Peers: OpenCV's resize and separable
filter compute the same resampling and blur independently."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.tonemap import METHODS, TonemapParameterError, srgb_encode, tonemap
from pipeline.tonemap.common import log_average, luminance
from pipeline.tonemap.pyramid import (
    BINOMIAL5,
    add_pyramid_bloom,
    binomial_blur,
    blur_pyramid,
    collapse,
    default_levels,
    level_sizes,
    resize_bilinear,
    retinex_surround,
    retinex_weights,
)


def _texture(h: int = 48, w: int = 80, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random((h, w, 3)).astype(np.float32), (0, 0), 1.5) + 0.1


@pytest.mark.parametrize(("src", "dst"), [((48, 80), (24, 40)), ((45, 81), (22, 40)),
                                          ((11, 5), (23, 10)), ((7, 9), (7, 4))])  # fmt: skip
def test_resize_bilinear_is_opencvs_linear_resize(src, dst):
    img = np.random.default_rng(1).random((*src, 3)).astype(np.float32)
    ours = resize_bilinear(img, dst)
    peer = cv2.resize(img, (dst[1], dst[0]), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(ours, peer, atol=2e-3)  # OpenCV rounds weights to 11 bits


def test_halving_is_the_two_by_two_box():
    img = _texture(8, 12)
    box = img.reshape(4, 2, 6, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(resize_bilinear(img, (4, 6)), box, atol=1e-6)


def test_binomial_blur_is_the_separable_filter_with_replicated_edges():
    img = _texture()
    peer = cv2.sepFilter2D(img, -1, BINOMIAL5, BINOMIAL5, borderType=cv2.BORDER_REPLICATE)
    np.testing.assert_allclose(binomial_blur(img), peer, atol=1e-5)


def test_level_sizes_and_default_levels():
    assert level_sizes((720, 1280), 3) == [(720, 1280), (360, 640), (180, 320), (90, 160)]
    assert level_sizes((3, 1), 3)[-1] == (1, 1)
    assert default_levels((720, 1280)) == 7 and default_levels((180, 320)) == 5
    assert default_levels((1, 1)) == 4 and default_levels((40000, 40000)) == 10
    w = retinex_weights(7)
    assert w.sum() == pytest.approx(1.0) and list(np.flatnonzero(w)) == [2, 4, 6]
    np.testing.assert_allclose(retinex_weights(7, (0, 1, 3))[[2, 4, 6]], [0, 0.25, 0.75])
    np.testing.assert_allclose(retinex_weights(2, (1, 1, 2)), [0.5, 0.5])  # K - 4, K - 2 meet
    with pytest.raises(TonemapParameterError, match="three surround weights"):
        retinex_weights(7, (0, 0, 0))


def test_constant_planes_collapse_to_the_weighted_sum():
    img = np.full((30, 50), 4.0, np.float32)
    pyr = blur_pyramid(img, 4)
    assert [p.shape for p in pyr] == [(15, 25), (7, 12), (3, 6), (1, 3)]
    for p in pyr:
        np.testing.assert_allclose(p, 4.0, rtol=1e-6)
    w = [0.1, 0.2, 0.3, 0.4]
    np.testing.assert_allclose(collapse(pyr, w, (30, 50)), 4.0, rtol=1e-5)
    np.testing.assert_allclose(collapse(pyr, w, (30, 50), log=True), np.log(4.0), rtol=1e-5)
    with pytest.raises(TonemapParameterError, match="one weight per pyramid level"):
        collapse(pyr, w[:3], (30, 50))


def test_bad_weights_are_parameter_errors():
    img = _texture(16, 16)
    with pytest.raises(TonemapParameterError, match="weights must be numbers"):
        tonemap(img, "retinex-pyramid", weights="abc", levels=4)
    with pytest.raises(TonemapParameterError, match="give 4 weights"):
        tonemap(img, "retinex-pyramid", weights="0.2,0.3", levels=4)
    with pytest.raises(TonemapParameterError, match=">= 0 and not all 0"):
        tonemap(img, "retinex-pyramid", weights=(0, 0, 0, 0), levels=4)
    out = tonemap(img, "retinex-pyramid", weights="0,0.5,0,0.5", levels=4)
    assert out.shape == (16, 16, 3)


def test_bloom_spreads_only_the_energy_above_the_threshold():
    img = np.full((64, 96, 3), 0.5, np.float32)
    assert np.array_equal(add_pyramid_bloom(img, threshold=1.0, strength=0.5), img)
    hot = img.copy()
    hot[30:34, 46:50] = 101.0  # a 4 x 4 light, 100 above the threshold of 1
    out = add_pyramid_bloom(hot, threshold=1.0, strength=0.2, levels=5)
    glow = (out - hot)[..., 1]
    # the halo carries the share of the energy it was given (blurs and bilinear steps
    # keep the mean; a little leaves through the borders)
    excess = 16 * 100.0 * 101.0 / 101.0
    assert glow.sum() == pytest.approx(0.2 * excess, rel=0.08)
    # and it falls off with distance from the light
    row = glow[32]
    assert row[48] > row[60] > row[80] > 0


def test_pyramid_retinex_is_a_registered_operator_that_ignores_exposure():
    assert METHODS["retinex-pyramid"] is not None
    img = _texture(64, 96)
    a = tonemap(img, "retinex-pyramid")
    b = tonemap(img * 1e3, "retinex-pyramid")
    np.testing.assert_allclose(a, b, atol=1e-4)
    uniform = tonemap(np.full((16, 16, 3), 7.0, np.float32), "retinex-pyramid", offset=0.3)
    np.testing.assert_allclose(uniform, 0.3, atol=1e-5)  # R = 0 shows the offset


def test_pyramid_retinex_removes_smooth_illumination():
    refl = _texture(64, 256, seed=3)[..., 1]
    illum = np.exp(np.linspace(0, np.log(1e3), 256, dtype=np.float32))[None, :]  # 10 stops
    lit = np.repeat((refl * illum)[..., None], 3, axis=2)
    out = tonemap(lit, "retinex-pyramid", white=float(lit.max()), gain=0.5)
    left, right = out[:, 10:40, 1].mean(), out[:, -40:-10, 1].mean()
    # a log display of the same gain keeps the whole ramp; the retinex removes most of it
    log_disp = 0.5 * np.log(lit[..., 1])
    ramp = log_disp[:, -40:-10].mean() - log_disp[:, 10:40].mean()
    assert ramp > 2.0
    assert abs(right - left) < 0.1 * ramp


def test_retinex_surround_of_a_clamped_sun():
    img = np.full((32, 64, 3), 0.25, np.float32)
    img[10:12, 30:32] = 1e6
    s = retinex_surround(img, white=1.0, levels=4)
    # values above white count as white: the surround far from the sun stays near log 0.25
    assert abs(float(s[28, 2]) - np.log(0.25)) < 0.05
    assert np.isfinite(s).all()


def test_reinhard_with_a_fixed_log_average():
    img = _texture() * 8.0
    auto = tonemap(img, "reinhard-global", l_white=1e6)
    lav = log_average(luminance(img))
    fixed = tonemap(img, "reinhard-global", l_white=1e6, log_average=lav)
    np.testing.assert_allclose(auto, fixed, atol=1e-6)
    # a fixed adaptation makes twice the light look brighter (the automatic one does not)
    brighter = tonemap(img * 2, "reinhard-global", l_white=1e6, log_average=lav)
    assert brighter.mean() > fixed.mean() + 0.02
    np.testing.assert_allclose(tonemap(img * 2, "reinhard-global", l_white=1e6), auto, atol=1e-5)
    with pytest.raises(TonemapParameterError):
        tonemap(img, "reinhard-global", log_average=0.0)


def test_linear_with_the_srgb_curve():
    img = np.linspace(0, 2, 60, dtype=np.float32).reshape(3, 20)
    out = tonemap(img, "linear", white=1.0, gamma=None)
    np.testing.assert_allclose(out[..., 0], srgb_encode(np.clip(img, 0, 1)), atol=1e-7)
