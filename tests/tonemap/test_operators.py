"""Properties every operator promises: finite [0, 1] output for any input, robustness to
hot pixels, monotone maps where promised, clear errors for bad parameters."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.tonemap import (
    METHODS,
    MONOTONE,
    TonemapParameterError,
    operator_parameters,
    to_srgb8,
    tonemap,
)
from rig.errors import ConfigError


def f32(*values: float) -> list[float]:
    """The float32 nearest each value, as Python floats (hypothesis requires elements of a
    float32 array to be exactly representable)."""
    return [float(np.float32(v)) for v in values]


#: the smallest normal float32. Subnormals are left out of every strategy: builds that
#: flush them to zero (FTZ/DAZ, set by some compiled libraries) make hypothesis refuse
#: them, and the degenerate-image test below covers a subnormal fill directly.
TINY = float(np.finfo(np.float32).tiny)

NASTY = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False, width=32),
    st.sampled_from(f32(0.0, -0.0, TINY, 1e-30, 3.4e38, 1e30, -1e30, -1.0, 1.0)),
)
SHAPES = st.sampled_from([(1, 1), (1, 1, 3), (2, 3), (2, 3, 3), (3, 2, 1), (5, 7, 3), (4, 4, 4)])


def _check_display(out: np.ndarray, shape: tuple[int, ...]) -> None:
    assert out.dtype == np.float32
    assert out.shape == (shape[0], shape[1], 3)
    assert np.isfinite(out).all()
    assert out.min() >= 0.0 and out.max() <= 1.0


@pytest.mark.parametrize("method", list(METHODS))
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_input_gives_finite_display_values(method, data):
    shape = data.draw(SHAPES)
    img = data.draw(arrays(np.float32, shape, elements=NASTY))
    _check_display(tonemap(img, method), shape)


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize(
    "fill", [0.0, np.nan, np.inf, -np.inf, 1e-40, 3e38, -5.0, 1.0], ids=lambda v: f"fill={v}"
)
def test_uniform_and_degenerate_images(method, fill):
    img = np.full((6, 9, 3), fill, dtype=np.float32)
    out = tonemap(img, method)
    _check_display(out, img.shape)
    # a uniform image stays uniform (no operator invents structure)
    assert np.ptp(out) < 1e-5


@pytest.mark.parametrize("method", list(METHODS))
def test_float64_and_integer_input(method):
    rng = np.random.default_rng(5)
    img = np.exp(rng.normal(0, 2, (12, 16, 3)))
    a = tonemap(img, method)
    b = tonemap(img.astype(np.float32), method)
    np.testing.assert_allclose(a, b, atol=1e-4)
    _check_display(tonemap((img * 100).astype(np.uint16), method), img.shape)


def _scene(rng: np.random.Generator, h: int = 64, w: int = 64) -> np.ndarray:
    """Smooth log-normal radiance over ~10 stops, with colour."""
    import cv2

    base = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 4)
    base *= 3.0 / base.std()
    lum = np.exp(base + 0.1 * rng.normal(0, 1, (h, w)).astype(np.float32))
    return (lum[..., None] * np.array([1.0, 0.8, 0.6], np.float32)).astype(np.float32)


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("hot", [1e4, 1e30, np.inf, np.nan])
def test_one_bad_pixel_leaves_the_rest_of_the_frame_alone(method, hot):
    rng = np.random.default_rng(7)
    img = _scene(rng, 96, 96)
    median = float(np.median(img))
    bad = img.copy()
    bad[20, 40] = hot * median if np.isfinite(hot) else hot
    a, b = tonemap(img, method), tonemap(bad, method)
    _check_display(b, img.shape)
    yy, xx = np.mgrid[0:96, 0:96]
    far = (yy - 20) ** 2 + (xx - 40) ** 2 > 14**2
    diff = np.abs(a - b)[far]
    assert diff.mean() < 0.01, (method, hot, diff.mean())


@pytest.mark.parametrize("method", sorted(MONOTONE))
@settings(max_examples=30, deadline=None)
@given(
    values=arrays(
        np.float32,
        st.integers(2, 40),
        elements=st.one_of(
            st.floats(0, 1e6, allow_subnormal=False, width=32),
            st.sampled_from(f32(0.0, TINY, 1e-30, 1e20, np.inf, np.nan)),
        ),
    )
)
def test_monotone_operators_never_invert_an_order(method, values):
    img = np.repeat(values.reshape(1, -1, 1), 3, axis=2)
    out = tonemap(img, method)[0, :, 0]
    key = np.nan_to_num(values, nan=0.0, posinf=1e30)
    order = np.argsort(key, kind="stable")
    assert np.all(np.diff(out[order]) >= -1e-6)


@pytest.mark.parametrize("method", sorted(MONOTONE))
def test_monotone_operators_are_strictly_increasing_below_white(method):
    ramp = np.geomspace(1e-3, 1e3, 400, dtype=np.float32)
    rng = np.random.default_rng(3)
    perm = rng.permutation(ramp.size)  # spatial layout must not matter for global operators
    img = np.repeat(ramp[perm].reshape(20, 20, 1), 3, axis=2)
    out = tonemap(img, method)[..., 1].reshape(-1)
    ordered = np.empty_like(out)
    ordered[perm] = out
    shown = ordered[(ordered > 0.02) & (ordered < 0.98)]
    assert shown.size > 50
    assert np.all(np.diff(shown) > 0)


@pytest.mark.parametrize("method", list(METHODS))
def test_every_operator_declares_keyword_parameters(method):
    params = operator_parameters(method)
    assert isinstance(params, dict)
    img = _scene(np.random.default_rng(0), 16, 16)
    _check_display(tonemap(img, method, **params), img.shape)  # defaults round-trip


@pytest.mark.parametrize(
    ("method", "params"),
    [
        ("linear", {"gamma": 0}),
        ("linear", {"exposure": float("nan")}),
        ("log", {"contrast": 1.0}),
        ("photoreceptor", {"n": -1}),
        ("photoreceptor", {"a": 2}),
        ("reinhard-global", {"key": -0.18}),
        ("reinhard-local", {"num_scales": 0}),
        ("durand", {"target_contrast": 0.5}),
        ("durand", {"bilateral": "fft"}),
        ("durand", {"sigma_space": 1e-4}),
        ("retinex", {"mode": "hsv"}),
        ("retinex", {"low": 50, "high": 10}),
        ("mertens", {"step_ev": 0}),
        ("bloom", {"then": "bloom"}),
        ("bloom", {"radius": -1}),
    ],
)
def test_bad_parameters_are_config_errors(method, params):
    img = _scene(np.random.default_rng(0), 8, 8)
    with pytest.raises(TonemapParameterError) as info:
        tonemap(img, method, **params)
    assert isinstance(info.value, ConfigError) and isinstance(info.value, ValueError)


def test_dispatcher_rejects_unknown_names():
    img = np.ones((2, 2, 3), np.float32)
    with pytest.raises(TonemapParameterError, match="choose from linear"):
        tonemap(img, "drago2003")
    with pytest.raises(TonemapParameterError, match="no parameter exposur"):
        tonemap(img, "linear", exposur=1)


def test_to_srgb8_of_operator_output():
    img = _scene(np.random.default_rng(1), 8, 8)
    codes = to_srgb8(tonemap(img, "reinhard-global"))
    assert codes.dtype == np.uint8 and codes.shape == (8, 8, 3)
