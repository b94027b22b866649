"""The fused numba kernels against the numpy paths they replace, on the hard cases."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pipeline.merge import DARK, SATURATED, ArraySource, MosaicSource, merge, merge_raw
from pipeline.merge.demosaic import _G_AT_RB, _RB_AT_BR, _RB_AT_G_COL, _RB_AT_G_ROW, demosaic
from pipeline.merge.engine import merge_strips
from pipeline.merge.weights import ldr_model, raw_model
from pipeline.response import ResponseCurve
from tests.support import SUBPROCESS_TIMEOUT

from .test_merge import TIMES_G, gamma_curve

RNG_SEED = 11


def _ldr_frames(kind: str, n: int, dtype=np.uint8, shape=(23, 37, 3)) -> list[np.ndarray]:
    """Random codes with every hard case present (or the whole image one case)."""
    rng = np.random.default_rng(RNG_SEED)
    top = int(np.iinfo(dtype).max)
    if kind == "saturated":
        return [np.full(shape, top, dtype) for _ in range(n)]
    if kind == "black":
        return [np.zeros(shape, dtype) for _ in range(n)]
    frames = [rng.integers(0, top + 1, shape).astype(dtype) for _ in range(n)]
    for f in frames:
        f[0, :5] = top  # saturated in every frame
        f[1, :5] = 0  # dark in every frame
    frames[int(np.argmin(TIMES_G[:n]))][2, :5] = 0  # gap: dark in the shortest,
    for j in range(n):  # clipped in all the others
        if j != int(np.argmin(TIMES_G[:n])):
            frames[j][2, :5] = top
    return frames


def _both(sources, models, want_variance):
    fused = merge_strips(sources, models, want_variance=want_variance)
    ref = merge_strips(sources, models, want_variance=want_variance, kernel=False)
    assert fused.get("finite") and not ref.get("finite")
    return fused, ref


def _assert_same(fused, ref):
    np.testing.assert_array_equal(fused["flags"], ref["flags"])
    for key in ("radiance", "variance"):
        assert np.isfinite(fused[key]).all()
        np.testing.assert_allclose(fused[key], ref[key], rtol=2e-6, atol=0)


@pytest.mark.parametrize("weights", ["noise", "hat"])
@pytest.mark.parametrize("kind", ["mixed", "saturated", "black"])
@pytest.mark.parametrize("n", [1, 4])
def test_ldr_kernel_equals_numpy_path(weights, kind, n):
    frames = _ldr_frames(kind, n)
    models = [ldr_model(gamma_curve(), t, weights=weights) for t in TIMES_G[:n]]
    fused, ref = _both([ArraySource(f) for f in frames], models, weights == "hat")
    _assert_same(fused, ref)
    if kind == "mixed":
        assert (fused["flags"][0, :5] & SATURATED).all()
        assert (fused["flags"][1, :5] & DARK).all()
        assert (fused["flags"][3:] == 0).any()
    elif kind == "saturated":
        assert (fused["flags"] == SATURATED).all()
    else:
        assert (fused["flags"] == DARK).all()


@pytest.mark.parametrize("hat", [False, True])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_three_channel_kernel_is_bit_identical_to_the_general_one(hat, dtype):
    """merge_lut_rgb (C == 3) against merge_lut: zero weights, overflow, huge sums."""
    from pipeline.merge import _kernels

    rng = np.random.default_rng(RNG_SEED)
    K = int(np.iinfo(dtype).max) + 1
    frames = tuple(rng.integers(0, K, (19, 41, 3)).astype(dtype) for _ in range(5))
    wl = (rng.random((5, 3, K)) + 1j * rng.random((5, 3, K))).astype(np.complex64)
    wl[:, :, 0] = 0  # code 0: no weight (an empty channel where every frame reads 0)
    wl[:, 1, 1] = 3e38 + 1e-3j  # float32 overflow of X: becomes 0
    for f in frames:
        f[0, :4] = 0
        f[1, :4, 1] = 1
    ql = (rng.random((5, 3, K if hat else 0))).astype(np.float32)
    tiny = np.float32(np.finfo(np.float32).tiny)
    outs = []
    for kernel in (_kernels.merge_lut, _kernels.merge_lut_rgb):
        o, v, f = np.empty((19, 41, 3), np.float32), np.empty((19, 41, 3), np.float32), \
            np.empty((19, 41), np.uint8)  # fmt: skip
        outs.append((kernel(frames, wl, ql, o, v, f, tiny), o, v, f))
    (n0, *a), (n1, *b) = outs
    assert n0 == n1 >= 4
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert np.isfinite(b[0]).all() and np.isfinite(b[1]).all()


def test_sixteen_bit_and_strided_frames_use_strips_with_the_same_result():
    z = np.arange(65536, dtype=np.float64)
    curve = ResponseCurve(z, np.repeat(((z / 65535) ** 2.2)[:, None], 3, 1), 65535, "g")
    frames = _ldr_frames("mixed", 3, np.uint16, shape=(150, 40, 3))
    # A strided view is not C-contiguous: the kernel reads it in strips.
    wide = [np.repeat(f, 2, axis=1) for f in frames]
    views = [w_[:, ::2] for w_ in wide]
    assert not views[0].flags.c_contiguous
    models = [ldr_model(curve, t, weights="hat") for t in TIMES_G[:3]]
    fused, ref = _both([ArraySource(v) for v in views], models, True)
    _assert_same(fused, ref)
    whole = merge_strips([ArraySource(f) for f in frames], models, want_variance=True)
    np.testing.assert_array_equal(whole["radiance"], fused["radiance"])


def test_grey_frames_and_merge_api_match_numpy_path():
    frames = [f[..., 0] for f in _ldr_frames("mixed", 4)]  # H x W: one channel
    z = np.arange(256, dtype=np.float64)
    grey = ResponseCurve(z, ((z / 255.0) ** 2.2)[:, None], 255, "gamma")
    res = merge(frames, TIMES_G, response=grey, align="off", deghost="off")
    models = [ldr_model(grey, t) for t in TIMES_G]
    ref = merge_strips([ArraySource(f) for f in frames], models, want_variance=False,
                       kernel=False)  # fmt: skip
    np.testing.assert_allclose(res.radiance, ref["radiance"], rtol=2e-6)
    np.testing.assert_allclose(res.variance, ref["variance"], rtol=2e-6)
    np.testing.assert_array_equal(res.flags, ref["flags"])


def _mosaics(n: int, shape=(18, 26)) -> list[np.ndarray]:
    rng = np.random.default_rng(RNG_SEED)
    out = []
    for _ in range(n):
        m = rng.integers(400, 16384, shape).astype(np.uint16)
        m[:2, :4] = 16383  # saturated everywhere
        m[2:4, :4] = 500  # below black
        out.append(m)
    return out


@pytest.mark.parametrize("weights", ["noise", "hat"])
@pytest.mark.parametrize("n", [1, 3])
def test_raw_mosaic_kernel_equals_numpy_path(weights, n):
    mosaics = _mosaics(n)
    black = np.array([512.0, 510.0, 514.0, 512.0])
    white = np.array([16383.0, 16000.0, 16383.0, 16200.0])
    models = [raw_model(t, black, white, noise=(2e-5, 1e-6), weights=weights)
              for t in TIMES_G[:n]]  # fmt: skip
    fused, ref = _both([MosaicSource(m) for m in mosaics], models, weights == "hat")
    _assert_same(fused, ref)
    assert (fused["flags"][0, :2] & SATURATED).all()


def _filter2d_demosaic(mosaic, cfa):
    """Reference: the paper's four 5x5 filters through OpenCV, then the range clamp."""
    import cv2

    m = np.ascontiguousarray(mosaic, np.float32)
    conv = {k: cv2.filter2D(m, -1, f, borderType=cv2.BORDER_REFLECT_101)
            for k, f in (("g", _G_AT_RB), ("row", _RB_AT_G_ROW), ("col", _RB_AT_G_COL),
                         ("diag", _RB_AT_BR))}  # fmt: skip
    # ... each clamped to the range of the samples bilinear would average
    p = np.pad(m, 1, mode="reflect")
    H, W = m.shape
    n, s_, w, e = p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]
    d = [p[:-2, :-2], p[:-2, 2:], p[2:, :-2], p[2:, 2:]]

    def clamp(v, *nb):
        return np.clip(v, np.minimum.reduce(nb), np.maximum.reduce(nb))

    conv = {"g": clamp(conv["g"], n, s_, w, e), "row": clamp(conv["row"], w, e),
            "col": clamp(conv["col"], n, s_), "diag": clamp(conv["diag"], *d)}  # fmt: skip
    out = np.empty((H, W, 3), np.float32)
    for sy in (0, 1):
        for sx in (0, 1):
            here = int(cfa[sy, sx])
            ys, xs = slice(sy, None, 2), slice(sx, None, 2)
            out[ys, xs, here] = m[ys, xs]
            if here == 1:
                row_colour = int(cfa[sy, 1 - sx])
                out[ys, xs, row_colour] = conv["row"][ys, xs]
                out[ys, xs, 2 - row_colour] = conv["col"][ys, xs]
            else:
                out[ys, xs, 1] = conv["g"][ys, xs]
                out[ys, xs, 2 - here] = conv["diag"][ys, xs]
    return out


@pytest.mark.parametrize("cfa", [[[0, 1], [1, 2]], [[2, 1], [1, 0]], [[1, 0], [2, 1]],
                                 [[1, 2], [0, 1]]])  # fmt: skip
def test_demosaic_kernel_equals_the_filters(cfa):
    cfa = np.array(cfa)
    rng = np.random.default_rng(3)
    mosaic = rng.random((14, 20), dtype=np.float32) * 4 - 1
    np.testing.assert_allclose(demosaic(mosaic, cfa), _filter2d_demosaic(mosaic, cfa),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    tiny = rng.random((2, 2), dtype=np.float32)  # smaller than the filters: still defined
    assert np.isfinite(demosaic(tiny, cfa)).all()


def test_raw_develop_matches_the_reference_steps():
    """merge_raw's develop (clip before white balance, demosaic, variance per colour)."""
    from pipeline.io.raw import RawFrame

    rng = np.random.default_rng(9)
    cfa = np.array([[0, 1], [1, 2]])
    base = rng.uniform(600, 9000, (24, 30))
    raws = [RawFrame(mosaic=np.clip(512 + (base - 512) * t * 4, 0, 16383).astype(np.uint16),
                     cfa=cfa, black_level=np.full((2, 2), 512.0),
                     white_level=np.full((2, 2), 16383.0), wb_multipliers=np.array([2.0, 1.0, 1.5]),
                     color_matrix=np.eye(3), exposure_time=t)
            for t in TIMES_G]  # fmt: skip
    noise = (2e-5, 1e-6)
    res = merge_raw(raws, TIMES_G, align="off", deghost="off", noise=noise)
    planes = merge_raw(raws, TIMES_G, align="off", deghost="off", noise=noise,
                       white_balance=False)  # fmt: skip
    assert np.isfinite(res.radiance).all() and (res.variance >= 0).all()
    # Reference: rebuild from the un-balanced result's sites (balance is per colour).
    wb = np.array([2.0, 1.0, 1.5])
    top = 1.0 / min(TIMES_G)
    site = np.empty((24, 30), np.float32)
    for sy in (0, 1):
        for sx in (0, 1):
            c = cfa[sy, sx]
            v = planes.radiance[sy::2, sx::2, c]
            site[sy::2, sx::2] = np.minimum(v, np.float32(top * wb.min() / wb[c])) * wb[c]
    np.testing.assert_allclose(res.radiance, np.maximum(_filter2d_demosaic(site, cfa), 0),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    np.testing.assert_allclose(res.variance, planes.variance * (wb**2)[None, None, :], rtol=1e-6)
    np.testing.assert_array_equal(res.flags, planes.flags)
    assert res.flags.shape == (24, 30) and res.ghost_mask.shape == (24, 30)


def test_float_frames_with_nan_still_take_the_numpy_path():
    f = np.ones((6, 7, 3), np.float32)
    f[0, 0] = np.nan
    f[1, 1] = np.inf
    parts = merge_strips([ArraySource(f), ArraySource(2 * f)], [_float_model(1.0),
                         _float_model(2.0)])  # fmt: skip
    assert not parts.get("finite")
    res = merge([f, 2 * f], [1.0, 2.0], align="off", deghost="off")
    assert np.isfinite(res.radiance).all() and np.isfinite(res.variance).all()


def _float_model(t):
    from pipeline.merge.weights import float_model

    return float_model(t)


@pytest.mark.slow
def test_no_writable_cache_compiles_without_a_warning(tmp_path):
    """With no usable cache location the kernels still compile, silently."""
    code = textwrap.dedent("""
        import warnings
        warnings.simplefilter("error")
        from numba.core import caching
        def refuse(self):
            raise OSError("read-only")
        caching._CacheLocator.ensure_cache_path = refuse
        import numpy as np
        from pipeline.merge import _kernels
        assert not _kernels.CACHED
        f = np.zeros((2, 3, 1), np.uint8)
        out = np.empty((2, 3, 1), np.float32)
        wl = np.full((1, 1, 256), 1 + 1j, np.complex64)
        ql = np.zeros((1, 1, 0), np.float32)
        n = _kernels.merge_lut((f,), wl, ql, out, out.copy(), np.empty((2, 3), np.uint8),
                               np.float32(1e-38))
        assert n == 0 and (out == 1).all()
        print("ok")
    """)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True,
                       text=True, timeout=SUBPROCESS_TIMEOUT, env=env, cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


@pytest.mark.parametrize("weights", ["noise", "hat"])
@pytest.mark.parametrize("kind", ["mixed", "saturated", "black"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_shared_weight_kernel_equals_numpy_path(weights, kind, dtype):
    """merge_lut_shared (one weight per frame and pixel for all three channels) against
    the numpy strip path with the same rule: flags exactly, values to float32 rounding."""
    top = int(np.iinfo(dtype).max)
    curve = gamma_curve() if dtype == np.uint8 else _curve16()
    frames = _ldr_frames(kind, 4, dtype=dtype)
    models = [ldr_model(curve, t, weights=weights) for t in TIMES_G[:4]]
    for m in models:
        m.shared = True
    fused, ref = _both([ArraySource(f) for f in frames], models, weights == "hat")
    _assert_same(fused, ref)
    assert top > 0


def _curve16() -> ResponseCurve:
    z = np.arange(65536, dtype=np.float64)
    e = (z / 65535.0) ** 2.2
    return ResponseCurve(z, np.repeat(e[:, None], 3, 1), 65535, "gamma16")


def test_shared_weights_take_a_pixel_from_the_frames_valid_in_every_channel():
    """A frame clipped in one channel gives none of the pixel's channels (no colour mixed
    from different exposures); where no frame is valid in all, channels go their own way."""
    curve = gamma_curve()
    times = [1 / 4, 1.0]
    rad = np.array([[[0.5, 0.2, 0.1], [3.0, 0.05, 0.05]]], np.float32)  # 2nd: red clips at 1 s
    frames = [np.round(255 * np.clip(rad * t, 0, 1) ** (1 / 2.2)).astype(np.uint8) for t in times]
    models = [ldr_model(curve, t) for t in times]
    for m in models:
        m.shared = True
    got = merge_strips([ArraySource(f) for f in frames], models, want_variance=False)
    # Pixel 1: red is clipped in the 1 s frame, so green and blue come from 1/4 s alone.
    want = np.array([curve.lut(c)[frames[0][0, 1, c]] / times[0] for c in range(3)])
    np.testing.assert_allclose(got["radiance"][0, 1], want, rtol=1e-5)
    separate = merge_strips([ArraySource(f) for f in frames],
                            [ldr_model(curve, t) for t in times], want_variance=False)  # fmt: skip
    assert not np.allclose(separate["radiance"][0, 1, 1:], want[1:], rtol=1e-3)


def test_compiled_confidence_gives_the_numpy_bits():
    from pipeline.merge.result import MergeResult

    rng = np.random.default_rng(0)
    r = rng.random((50, 60, 3), dtype=np.float32) * 100
    v = rng.random((50, 60, 3), dtype=np.float32) * 10
    f = (rng.random((50, 60)) < 0.2).astype(np.uint8) * np.uint8(DARK)
    fast = MergeResult(r, v, f, np.zeros((50, 60), np.float32)).confidence
    slow = MergeResult(r, v.astype(np.float64), f, np.zeros((50, 60), np.float32)).confidence
    np.testing.assert_array_equal(fast.view(np.uint32), slow.view(np.uint32))
    assert (fast[f != 0] == 0).all() and fast.dtype == np.float32
