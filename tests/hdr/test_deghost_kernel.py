"""The fused consistency-test kernel against the numpy path it replaces (no shifts).

``merge_strips(..., deghost=params)`` on integer frames runs the fused merge kernel
and ``_kernels.consistency_lut[_mosaic]``; ``kernel=False`` runs the numpy strip
loop with :func:`pipeline.deghost.consistency.consistency_test`. Both read the same
float32 tables, so ghost counts, bound violations and bound-only pixels must be
identical and the consistent merge and excess equal to float32 rounding.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from pipeline.deghost.consistency import DeghostParams
from pipeline.merge import ArraySource, MosaicSource, bracket, engine, merge, merge_raw
from pipeline.merge.engine import merge_strips
from pipeline.merge.result import GHOST
from pipeline.merge.weights import ldr_model, raw_model
from pipeline.response import ResponseCurve

TIMES = [1 / 8, 1 / 4, 1 / 2, 1.0, 2.0]  # reference: the middle one (index 2)
GHOST_KEYS = ("ghost_count", "ghost_violation", "ghost_bound_only")


def _scene(h: int, w: int, j: int, c: int = 3) -> np.ndarray:
    """Radiance with a bright square that moves, and a dark square that moves."""
    y, x = np.mgrid[0:h, 0:w]
    img = np.repeat((0.3 + 0.1 * np.sin(x / 5.0) * np.cos(y / 4.0))[..., None], c, 2)
    if j == 2:
        img[2:10, 3:11] = 6.0  # bright at the reference only: clipped there
        img[12:18, 20:28] = 0.002  # dark at the reference only
    else:
        img[14:22, 5:13] = 6.0  # elsewhere in the others
        img[2:8, 22:30] = 0.002
    img[-3:] = 50.0  # saturated in every frame
    img[-6:-3] = 0.0  # black in every frame
    return img


def _ldr(h=30, w=36, dtype=np.uint8, times=TIMES, seed=0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    top = int(np.iinfo(dtype).max)
    out = []
    for j, t in enumerate(times):
        z = _scene(h, w, j) * t * top + rng.normal(0.0, 0.002 * top, (h, w, 3))
        out.append(np.clip(np.round(z), 0, top).astype(dtype))
    out[3][0, 0:3] = [top, 0, top // 2]  # mixed clipped / dark / valid channels
    return out


def _curve(top: int) -> ResponseCurve:
    z = np.arange(top + 1, dtype=np.float64)
    return ResponseCurve(z, np.repeat((z / top)[:, None], 3, 1), top, "linear")


def _params(n: int, ref: int = 2, **kw) -> DeghostParams:
    scales = tuple(1.0 + 0.25 * (j % 3) for j in range(n))
    return DeghostParams(reference=ref, scales=scales, **kw)


def _compare(sources, models, params, want_variance=False) -> dict:
    fused = merge_strips(sources, models, deghost=params, want_variance=want_variance)
    ref = merge_strips(sources, models, deghost=params, want_variance=want_variance,
                       kernel=False)  # fmt: skip
    assert fused.get("finite") and not ref.get("finite")  # the kernel path ran
    for key in GHOST_KEYS:
        assert fused[key].dtype == ref[key].dtype
        np.testing.assert_array_equal(fused[key], ref[key], err_msg=key)
    np.testing.assert_array_equal(fused["flags"], ref["flags"])
    for key in ("radiance", "variance", "consistent", "ghost_excess"):
        assert fused[key].dtype == np.float32 and np.isfinite(fused[key]).all()
        # float32 rounding of the sums; near zero (raw values below black cancel) the
        # rounding is relative to the values summed, not to the result
        atol = 1e-6 * float(np.abs(ref[key]).max())
        np.testing.assert_allclose(fused[key], ref[key], rtol=2e-6, atol=atol, err_msg=key)
    return fused


@pytest.mark.parametrize("weights", ["noise", "hat"])
def test_ldr_bracket_with_motion_clipped_and_dark_references(weights):
    frames = _ldr()
    models = [ldr_model(_curve(255), t, weights=weights) for t in TIMES]
    got = _compare([ArraySource(f) for f in frames], models, _params(5), weights == "hat")
    # every branch of the test is exercised
    assert (got["ghost_count"] > 0).any() and (got["ghost_excess"] > 1).any()
    assert got["ghost_violation"][2:10, 3:11].all()  # below a clipped reference's bound
    assert got["ghost_bound_only"].any()
    assert got["ghost_violation"][12:18, 20:28].any()  # above a dark reference's bound


def test_random_codes_and_duplicate_times():
    # Uniform random codes: every pixel a different mix of rejections. Duplicate times
    # put another frame first in the time order (the reference is the stable middle).
    rng = np.random.default_rng(5)
    times = [1 / 4, 1 / 2, 1 / 2, 1 / 2, 2.0]
    frames = [rng.integers(0, 256, (25, 31, 3)).astype(np.uint8) for _ in times]
    models = [ldr_model(_curve(255), t) for t in times]
    got = _compare([ArraySource(f) for f in frames], models, _params(5, ref=2, rel_tol=0.02))
    assert (got["ghost_count"] > 1).any() and got["ghost_violation"].any()


@pytest.mark.parametrize("kind", ["saturated", "black"])
def test_all_saturated_and_all_black(kind):
    value = 255 if kind == "saturated" else 0
    frames = [np.full((9, 11, 3), value, np.uint8) for _ in TIMES]
    models = [ldr_model(_curve(255), t) for t in TIMES]
    got = _compare([ArraySource(f) for f in frames], models, _params(5))
    assert not got["ghost_count"].any() and not got["ghost_violation"].any()


def test_single_frame():
    frame = _ldr()[2]
    got = _compare([ArraySource(frame)], [ldr_model(_curve(255), 0.5)],
                   DeghostParams(reference=0))  # fmt: skip
    assert not got["ghost_count"].any()


def test_sixteen_bit_strided_frames_in_strips(monkeypatch):
    # Strided views are read in strips; a small strip size gives several of them.
    monkeypatch.setattr(engine, "STRIP_BYTES", 1 << 12)
    frames = _ldr(h=150, w=20, dtype=np.uint16)
    views = [np.repeat(f, 2, axis=1)[:, ::2] for f in frames]
    assert not views[0].flags.c_contiguous
    models = [ldr_model(_curve(65535), t, weights="hat") for t in TIMES]
    got = _compare([ArraySource(v) for v in views], models, _params(5), True)
    assert got["ghost_violation"].any() and (got["ghost_count"] > 0).any()


def _raw_bracket(h=28, w=36, times=TIMES, seed=1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    black, white = 512.0, 16383.0
    out = []
    for j, t in enumerate(times):
        lin = _scene(h, w, j, c=1)[..., 0]
        e = rng.poisson(np.minimum(lin * t * 12000.0, 1e6)).astype(np.float64)
        dn = black + e + rng.normal(0.0, 2.0, (h, w))
        out.append(np.clip(np.round(dn), 0, white).astype(np.uint16))
    return out


@pytest.mark.parametrize("weights", ["noise", "hat"])
def test_raw_mosaic_sites_are_channels(weights):
    mosaics = _raw_bracket()
    black = np.array([512.0, 510.0, 514.0, 512.0])
    white = np.array([16383.0, 16000.0, 16383.0, 16200.0])
    models = [raw_model(t, black, white, noise=(1e-4, 1e-6), weights=weights) for t in TIMES]
    got = _compare([MosaicSource(m) for m in mosaics], models, _params(5), weights == "hat")
    assert got["ghost_violation"].any() and (got["ghost_count"] > 0).any()
    assert got["ghost_bound_only"].any()


def _numpy_path(monkeypatch):
    monkeypatch.setattr(bracket, "merge_strips", functools.partial(merge_strips, kernel=False))


def _assert_results_equal(a, b):
    np.testing.assert_array_equal(a.flags, b.flags)
    np.testing.assert_array_equal(a.ghost_mask, b.ghost_mask)
    for x, y in ((a.radiance, b.radiance), (a.variance, b.variance)):
        np.testing.assert_allclose(x, y, rtol=2e-6, atol=1e-6 * float(np.abs(y).max()))
    assert a.info["motion_found"] == b.info["motion_found"]


def test_merge_defaults_equal_the_numpy_path(monkeypatch):
    frames = _ldr(h=96, w=96)
    fused = merge(frames, TIMES, response=_curve(255), align="off")
    assert fused.info["motion_found"] and (fused.flags & GHOST).any()
    _numpy_path(monkeypatch)
    ref = merge(frames, TIMES, response=_curve(255), align="off")
    _assert_results_equal(fused, ref)


def test_merge_raw_defaults_equal_the_numpy_path(monkeypatch):
    from pipeline.io.raw import RawFrame

    raws = [RawFrame(mosaic=m, cfa=np.array([[0, 1], [1, 2]]),
                     black_level=np.full((2, 2), 512.0), white_level=np.full((2, 2), 16383.0),
                     wb_multipliers=np.array([2.0, 1.0, 1.5]), color_matrix=np.eye(3),
                     exposure_time=t)
            for m, t in zip(_raw_bracket(h=96, w=96), TIMES, strict=True)]  # fmt: skip
    fused = merge_raw(raws, TIMES, align="off")
    assert fused.info["motion_found"]
    _numpy_path(monkeypatch)
    ref = merge_raw(raws, TIMES, align="off")
    _assert_results_equal(fused, ref)


@pytest.mark.parametrize("rel_tol", [0.0, 0.1])
def test_tolerance_borderline_samples_agree_with_numpy(rel_tol):
    """Frames whose disagreement sits on the tolerance for many samples.

    With noise of about one tolerance, many of the 60 000 samples per frame lie close
    to it: every count must still match the numpy path (the kernel's tolerance is
    formed in the same float32 operations).
    """
    rng = np.random.default_rng(7)
    h, w, top = 100, 200, 65535
    base = rng.uniform(0.05, 0.2, (h, w, 3))
    frames = []
    for t in TIMES:
        # disagreements of about k sigma (+ rel_tol X)
        z = base * t * top * (1.0 + rng.normal(0.0, 0.6 * rel_tol, (h, w, 3)))
        z += rng.normal(0.0, 4.0, (h, w, 3))
        frames.append(np.clip(np.round(z), 0, top).astype(np.uint16))
    models = [ldr_model(_curve(top), t) for t in TIMES]
    got = _compare([ArraySource(f) for f in frames], models, _params(5, rel_tol=rel_tol))
    assert 0.05 < (got["ghost_count"] > 0).mean() < 0.95  # the test sits on the boundary


@pytest.mark.parametrize("case", ["motion", "random", "negative", "hat16"])
def test_rgb_consistency_kernel_is_bit_identical_to_the_general_one(case):
    """``consistency_lut_rgb`` (three channels held in scalars) against
    ``consistency_lut`` on the same tables: every output, bit for bit."""
    from pipeline.merge import _kernels

    rng = np.random.default_rng(11)
    times, top, weights = TIMES, 255, "noise"
    if case == "motion":
        frames = _ldr(h=40, w=52)
    elif case == "random":  # every pixel a different mix of rejections
        frames = [rng.integers(0, 256, (33, 41, 3)).astype(np.uint8) for _ in times]
    elif case == "negative":  # raw-like values below zero in one frame: bound tests on
        frames = _ldr(h=30, w=36, seed=3)
    else:
        top, weights = 65535, "hat"
        frames = _ldr(h=24, w=30, dtype=np.uint16, seed=4)
    models = [ldr_model(_curve(top), t, weights=weights) for t in times]
    params = _params(len(times))
    tables = engine._consistency_tables(models, params, 3)
    if case == "negative":  # as a raw frame's codes below black give
        tables[0][0, :, :12, 0] -= np.float32(0.004)
        tables[-1][4] = 1.0
    out = merge_strips([ArraySource(f) for f in frames], models)["radiance"]
    results = []
    for kernel in (_kernels.consistency_lut, _kernels.consistency_lut_rgb):
        got = engine._ghost_outputs(*out.shape)
        kernel(tuple(frames), *tables, out, *got.values())
        results.append(got)
    for key in results[0]:
        a, b = results[0][key], results[1][key]
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a.view(np.uint8), b.view(np.uint8), err_msg=key)
    assert (results[0]["ghost_count"] > 0).any() and results[0]["ghost_violation"].any()


@pytest.mark.parametrize("case", ["ldr8", "ldr16", "grey-curve", "few-valid"])
def test_fused_noise_scales_equal_the_numpy_ones(case):
    """The compiled disagreement pass plus scales_from_ratios gives the noise scales of
    sample_arrays + noise_scales, bit for bit (odd and even valid counts, a grey curve
    broadcast over three channels, frames with too few valid samples)."""
    from pipeline.deghost.consistency import noise_scales, scales_from_ratios

    times, curve = TIMES, _curve(255)
    if case == "ldr16":
        curve = _curve(65535)
        frames = _ldr(h=37, w=41, dtype=np.uint16, seed=6)
    else:
        frames = _ldr(h=61, w=75, seed=7)
    top = int(np.iinfo(frames[0].dtype).max)
    rng = np.random.default_rng(8)  # frame 1 noisier than its model: its scale > 1
    noisy = frames[1] + rng.normal(0.0, 0.01 * top, frames[1].shape)
    frames[1] = np.clip(np.round(noisy), 0, top).astype(frames[1].dtype)
    if case == "grey-curve":
        z = np.arange(256, dtype=np.float64)
        curve = ResponseCurve(z, (z / 255) ** 2.0, 255, "grey")
    if case == "few-valid":
        frames[0][:] = 255  # clipped: fewer than 100 valid samples -> scale 1
    models = [ldr_model(curve, t) for t in times]
    if case == "grey-curve":  # as merge() broadcasts a one-channel curve
        for m in models:
            for name in ("value", "weight", "weighted", "wvar", "var", "high", "low"):
                setattr(m, name, getattr(m, name) * 3)
    sources = [ArraySource(f) for f in frames]
    fused = engine.noise_ratio_samples(sources, models, 2)
    assert fused is not None
    want = noise_scales(*engine.sample_arrays(sources, models), 2)
    assert scales_from_ratios(*fused, 2) == want
    assert want[1] > 1.0 and want[2] == 1.0
    if case == "few-valid":
        assert want[0] == 1.0


def test_fused_noise_scales_leave_mosaics_and_floats_to_numpy():
    rng = np.random.default_rng(0)
    mosaic = MosaicSource(rng.integers(0, 4096, (8, 10)).astype(np.uint16))
    floats = ArraySource(rng.random((8, 10, 3)).astype(np.float32))
    models = [ldr_model(_curve(255), t) for t in TIMES[:2]]
    assert engine.noise_ratio_samples([mosaic, mosaic], models, 0) is None
    assert engine.noise_ratio_samples([floats, floats], models, 0) is None
