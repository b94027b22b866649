"""TMQI (Yeganeh & Wang 2013): the formulas of TMQI.m and its behaviour on known cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pipeline.tonemap import TonemapInputError, tonemap
from pipeline.tonemap.quality import (
    _beta_pdf,
    csf,
    local_fidelity,
    statistical_naturalness,
    structural_fidelity,
    tmqi,
)


def _hdr(h: int = 192, w: int = 256) -> np.ndarray:
    rng = np.random.default_rng(0)
    import cv2

    base = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 12)
    base *= 4.0 / base.std()
    detail = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 1.5)
    lum = np.exp(base + 0.6 * detail)
    return (lum[..., None] * np.float32([1.0, 0.9, 0.8])).astype(np.float32)


def test_constants_and_distributions():
    # CSF at 16 cycles/degree, the finest TMQI scale
    assert csf(16.0) == pytest.approx(
        100 * 2.6 * (0.0192 + 0.114 * 16) * np.exp(-((0.114 * 16) ** 1.1))
    )
    for x in (0.1, 0.272, 0.5, 0.9):
        assert _beta_pdf(x, 4.4, 10.1) == pytest.approx(stats.beta.pdf(x, 4.4, 10.1), rel=1e-9)
    assert _beta_pdf(0.0, 4.4, 10.1) == 0.0 and _beta_pdf(1.5, 4.4, 10.1) == 0.0


def test_naturalness_peaks_at_natural_statistics():
    # mean 115.94 and block std at the Beta mode (64.29 * 3.4 / 12.5 = 17.49) gives N = 1
    rng = np.random.default_rng(1)
    img = rng.normal(0, 1, (220, 220))
    blocks = img.reshape(20, 11, 20, 11)
    blocks = (blocks - blocks.mean(axis=(1, 3), keepdims=True)) / blocks.std(
        axis=(1, 3), ddof=1, keepdims=True
    )
    ideal = blocks.reshape(220, 220) * (64.29 * 3.4 / 12.5) + 115.94
    assert statistical_naturalness(ideal) == pytest.approx(1.0, abs=1e-6)
    assert statistical_naturalness(np.full((220, 220), 115.94)) < 1e-30  # no contrast
    assert statistical_naturalness(ideal - 80) < 0.2  # too dark


def test_structural_fidelity_of_an_image_with_itself_is_one():
    import cv2

    rng = np.random.default_rng(2)

    def field(sigma):
        f = cv2.GaussianBlur(rng.normal(0, 1, (256, 256)), (0, 0), sigma)
        return f / f.std()

    # structure at every TMQI scale (white noise would average away at the coarse ones)
    img = 116 + 20 * field(2) + 20 * field(8) + 10 * field(20)
    s, levels = structural_fidelity(img * 1e6, img)
    assert s == pytest.approx(1.0, abs=1e-6)
    assert len(levels) == 5
    # a compressive (exponential) relation keeps most but not all of the structure
    s_exp, _ = structural_fidelity(np.exp(img / 20) * 1e6, img)
    assert 0.6 < s_exp < 0.95
    # inverted structure scores near zero
    assert local_fidelity(img * 1e6, 255 - img, 16.0) < 0.05


def test_good_tone_map_beats_bad_ones():
    hdr = _hdr()
    good = tmqi(hdr, tonemap(hdr, "reinhard-global"))
    clipped = tmqi(hdr, tonemap(hdr, "linear", exposure=6.0))
    black = tmqi(hdr, np.zeros(hdr.shape, np.uint8))
    noise = tmqi(hdr, np.random.default_rng(0).integers(0, 256, hdr.shape, dtype=np.uint8))
    assert good.q > clipped.q and good.q > black.q and good.q > noise.q
    assert 0.0 <= black.q <= 1.0 and 0 <= noise.s <= 1
    # uint8 codes and floats in [0, 1] are the same image
    f = tonemap(hdr, "reinhard-global")
    codes = np.rint(f * 255).astype(np.uint8)
    assert tmqi(hdr, codes).q == pytest.approx(tmqi(hdr, codes / 255.0).q, abs=1e-6)


def test_bad_inputs():
    with pytest.raises(TonemapInputError, match="differ in size"):
        tmqi(np.ones((200, 200, 3)), np.ones((200, 201, 3)))
    with pytest.raises(TonemapInputError, match="at least 176"):
        tmqi(np.ones((100, 300, 3)), np.ones((100, 300, 3)))
    hdr = _hdr()
    hdr[5, 5] = np.nan
    score = tmqi(hdr, tonemap(hdr, "durand"))
    assert np.isfinite(score.q)
