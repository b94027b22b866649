"""Golden values of the photoreceptor S-curve (Reinhard & Devlin 2005)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.tonemap import tonemap
from pipeline.tonemap.reinhard_devlin2005 import adaptation_sigma, key_exponent, naka_rushton
from tests.support import require_module


def _grey(values) -> np.ndarray:
    v = np.asarray(values, dtype=np.float32).reshape(1, -1, 1)
    return np.repeat(v, 3, axis=2)


@pytest.mark.parametrize(
    ("n", "expected"),
    [
        (1.0, [0.2, 1 / 3, 0.5, 2 / 3, 0.8]),
        (2.0, [1 / 17, 0.2, 0.5, 0.8, 16 / 17]),
        (0.5, [1 / 3, 1 / (1 + np.sqrt(2)), 0.5, np.sqrt(2) / (1 + np.sqrt(2)), 2 / 3]),
    ],
)
def test_s_curve_golden_values(n, expected):
    sigma = 2.0
    img = _grey([0.5, 1.0, 2.0, 4.0, 8.0])  # sigma/4 .. 4 sigma
    out = tonemap(img, "photoreceptor", sigma=sigma, n=n, gamma=1.0, normalize=False)
    np.testing.assert_allclose(out[0, :, 0], expected, atol=1e-6)
    np.testing.assert_array_equal(out[..., 0], out[..., 2])


def test_s_curve_ends():
    v = naka_rushton(np.array([0.0, 1e-30, 1e30, 3e38], np.float32), 1.0, 4.0)
    np.testing.assert_allclose(v, [0.0, 0.0, 1.0, 1.0], atol=1e-7)
    # symmetric in log intensity about sigma: V(s k) + V(s / k) = 1
    k = np.geomspace(1e-3, 1e3, 50).astype(np.float32)
    np.testing.assert_allclose(
        naka_rushton(3 * k, 3.0, 1.7) + naka_rushton(3 / k, 3.0, 1.7), 1, atol=1e-6
    )


def test_adaptation_to_the_log_average():
    # log-average of {1, 4, 2, 2} is 2: with f'=0, m=1 the pixel at 2 sits at V = 1/2
    img = _grey([1.0, 4.0, 2.0, 2.0])
    out = tonemap(img, "photoreceptor", f=0.0, m=1.0, gamma=1.0, normalize=False)
    np.testing.assert_allclose(out[0, :, 1], [1 / 3, 2 / 3, 0.5, 0.5], atol=1e-5)
    # m = 1/2: sigma = sqrt(2)
    out = tonemap(img, "photoreceptor", f=0.0, m=0.5, gamma=1.0, normalize=False)
    np.testing.assert_allclose(out[0, 2, 1], 2 / (2 + np.sqrt(2)), atol=1e-5)
    # f' = ln 2 halves f, so sigma = 1 and the pixel at 1 is at 1/2
    out = tonemap(img, "photoreceptor", f=float(np.log(2.0)), m=1.0, gamma=1.0, normalize=False)
    np.testing.assert_allclose(out[0, 0, 1], 0.5, atol=1e-5)


def test_light_adaptation_a1_adapts_each_pixel_to_itself():
    img = _grey(np.geomspace(1e-3, 1e3, 16))
    out = tonemap(img, "photoreceptor", a=1.0, m=1.0, gamma=1.0, normalize=False)
    np.testing.assert_allclose(out, 0.5, atol=1e-5)


def test_key_exponent_range():
    lum = np.geomspace(1e-3, 1e3, 1000).astype(np.float32)
    m = key_exponent(lum, float(np.exp(np.mean(np.log(lum)))))
    assert 0.3 < m < 1.0
    assert key_exponent(np.ones(10, np.float32), 1.0) == 0.3
    sig = adaptation_sigma(np.ones((2, 2, 3), np.float32), m=1.0)
    np.testing.assert_allclose(sig, 1.0, rtol=1e-5)


def test_matches_colour_hdri_reinhard2004():
    colour_hdri = require_module("colour_hdri", install="pip install colour-hdri")
    rng = np.random.default_rng(4)
    img = np.exp(rng.normal(0, 2, (9, 11, 3))).astype(np.float32)
    for f, m in ((0.0, 0.6), (-2.0, 0.8), (3.0, 0.4)):
        ours = tonemap(img, "photoreceptor", f=f, m=m, gamma=1.0, normalize=False)
        theirs = colour_hdri.tonemapping_operator_Reinhard2004(img.astype(np.float64), f, m)
        np.testing.assert_allclose(ours, theirs, rtol=2e-4, atol=1e-6)
