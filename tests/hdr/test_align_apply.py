"""Alignment applied by the merge equals a merge of frames registered by hand.

Frames are rendered inside the test from an analytic radiance field R(y, x) (not by
the simulator): frame j of a bracket shifted by (dy_j, dx_j) samples R(y + dy_j,
x + dx_j), so translating it by (dy_j, dx_j) (the :class:`pipeline.align.Alignment`
convention) registers it, and "registered by hand" means sampling R(y, x) directly.
Integer shifts must give the hand-registered merge within float rounding; fractional
shifts within the interpolation error of a smooth field. Shifts take both signs on
both axes and straddle every strip boundary (strips of 1, 7 and 60 rows).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.deghost.consistency import DeghostParams
from pipeline.merge import INVALID, ArraySource, MosaicSource, merge
from pipeline.merge.engine import merge_strips
from pipeline.merge.weights import float_model, ldr_model, raw_model
from pipeline.response import ResponseCurve

H, W = 72, 44
TIMES = [1 / 256, 1 / 64, 1 / 16, 1 / 4, 1.0]
#: integer shifts (dy, dx) per frame; frame 2 is the reference
INTEGER_SHIFTS = [(3, -2), (-5, 4), (0, 0), (9, -7), (-1, 11)]
FRACTIONAL_SHIFTS = [(2.5, -1.25), (-3.75, 0.5), (0.0, 0.0), (0.3, 0.0), (-6.6, 2.9)]
GAMMA = 2.2


def radiance(ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Smooth colour field, about 100:1, at (fractional) pixel positions; (..., 3)."""
    c = np.arange(3)[None, None, :]
    y, x = ys[..., None], xs[..., None]
    log_r = (1.2 * np.sin(2 * np.pi * y / 97 + c) + 1.0 * np.cos(2 * np.pi * x / 83 - 0.5 * c)
             + 0.3 * np.sin(2 * np.pi * (x + y) / 131))  # fmt: skip
    return 0.35 * np.exp(log_r)


def grid(dy: float = 0.0, dx: float = 0.0, h: int = H, w: int = W):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    return ys + dy, xs + dx


def gamma_curve(code_max: int = 255) -> ResponseCurve:
    z = np.arange(code_max + 1, dtype=np.float64)
    e = (z / code_max) ** GAMMA
    return ResponseCurve(z, np.repeat(e[:, None], 3, 1), code_max, "gamma")


def codes(rad: np.ndarray, t: float, code_max: int = 255) -> np.ndarray:
    v = np.clip(rad * t, 0, 1) ** (1 / GAMMA)
    dtype = np.uint8 if code_max == 255 else np.uint16
    return np.round(code_max * v).astype(dtype)


def overlap(shifts, h: int = H, w: int = W) -> tuple[slice, slice]:
    """Output rows and columns every translated frame covers."""
    y0 = max(int(np.ceil(dy)) for dy, _ in shifts)
    y1 = h + min(int(np.floor(dy)) for dy, _ in shifts)
    x0 = max(int(np.ceil(dx)) for _, dx in shifts)
    x1 = w + min(int(np.floor(dx)) for _, dx in shifts)
    return slice(y0, y1), slice(x0, x1)


def _ldr_pair(shifts, code_max=255):
    moved = [
        codes(radiance(*grid(dy, dx)), t, code_max)
        for (dy, dx), t in zip(shifts, TIMES, strict=True)
    ]
    still = [codes(radiance(*grid()), t, code_max) for t in TIMES]
    models = [ldr_model(gamma_curve(code_max), t) for t in TIMES]
    return moved, still, models


def _assert_equal_within_rounding(aligned, by_hand, region, keys=("radiance", "variance")):
    for key in keys:
        a, b = aligned[key][region], by_hand[key][region]
        assert np.isfinite(a).all()
        np.testing.assert_allclose(a, b, rtol=3e-6, atol=0, err_msg=key)
    np.testing.assert_array_equal(aligned["flags"][region], by_hand["flags"][region])


@pytest.mark.parametrize("strip_rows", [1, 7, 60])
@pytest.mark.parametrize("deghost", [False, True])
def test_integer_shifts_ldr_equal_the_merge_registered_by_hand(strip_rows, deghost):
    moved, still, models = _ldr_pair(INTEGER_SHIFTS)
    params = DeghostParams(reference=2) if deghost else None
    aligned = merge_strips([ArraySource(f) for f in moved], models, shifts=INTEGER_SHIFTS,
                           deghost=params, want_variance=False, strip_rows=strip_rows)  # fmt: skip
    by_hand = merge_strips([ArraySource(f) for f in still], models, deghost=params,
                           want_variance=False)  # fmt: skip
    region = overlap(INTEGER_SHIFTS)
    keys = ("radiance", "variance") + (("consistent",) if deghost else ())
    _assert_equal_within_rounding(aligned, by_hand, region, keys)
    if deghost:
        for key in ("ghost_count", "ghost_violation", "ghost_bound_only"):
            np.testing.assert_array_equal(aligned[key][region], by_hand[key][region])
    # Outside the overlap each pixel is merged from the frames that cover it: never
    # invalid (the reference covers every pixel), never zero, close to the field.
    assert not (aligned["flags"] & INVALID).any()
    truth = radiance(*grid())
    ok = aligned["flags"] == 0
    rel = np.abs(aligned["radiance"] / truth - 1)[ok]
    assert rel.max() < 0.08, rel.max()


@pytest.mark.parametrize("strip_rows", [1, 7, 60])
def test_integer_shifts_float_equal_the_merge_registered_by_hand_everywhere(strip_rows):
    """Float frames registered by hand carry NaN where the frame has no data: the two
    merges then agree on every pixel, borders included."""
    moved, still = [], []
    for (dy, dx), t in zip(INTEGER_SHIFTS, TIMES, strict=True):
        moved.append(np.minimum(radiance(*grid(dy, dx)) * t, 1.0).astype(np.float32))
        f = np.minimum(radiance(*grid()) * t, 1.0).astype(np.float32)
        ys, xs = grid()
        outside = (ys - dy < 0) | (ys - dy >= H) | (xs - dx < 0) | (xs - dx >= W)
        f[outside] = np.nan
        still.append(f)
    models = [float_model(t, white=1.0) for t in TIMES]
    aligned = merge_strips([ArraySource(f) for f in moved], models, shifts=INTEGER_SHIFTS,
                           want_variance=True, strip_rows=strip_rows)  # fmt: skip
    by_hand = merge_strips([ArraySource(f) for f in still], models, want_variance=True)
    everything = (slice(None), slice(None))
    _assert_equal_within_rounding(aligned, by_hand, everything)


def _mosaic(dy: float, dx: float, t: float, black=512, white=16383) -> np.ndarray:
    """RGGB mosaic (2H, 2W) of the field seen through plane shift (dy, dx)."""
    Y, X = np.mgrid[0 : 2 * H, 0 : 2 * W].astype(np.float64)
    rad = radiance(Y / 2 + dy, X / 2 + dx)
    cfa = np.array([[0, 1], [1, 2]])[Y.astype(int) % 2, X.astype(int) % 2]
    lin = np.take_along_axis(rad, cfa[..., None], axis=2)[..., 0]
    dn = black + np.round(np.clip(lin * t, 0, 1.5) * (white - black))
    return np.minimum(dn, white).astype(np.uint16)


@pytest.mark.parametrize("strip_rows", [1, 7, 60])
def test_integer_shifts_raw_mosaic_equal_the_merge_registered_by_hand(strip_rows):
    """Raw frames shift in whole site-plane pixels (2 mosaic pixels: the CFA phase is kept)."""
    moved = [
        MosaicSource(_mosaic(dy, dx, t)) for (dy, dx), t in zip(INTEGER_SHIFTS, TIMES, strict=True)
    ]
    still = [MosaicSource(_mosaic(0, 0, t)) for t in TIMES]
    models = [raw_model(t, np.full(4, 512.0), np.full(4, 16383.0), noise=(2e-5, 1e-8))
              for t in TIMES]  # fmt: skip
    aligned = merge_strips(moved, models, shifts=INTEGER_SHIFTS, want_variance=False,
                           strip_rows=strip_rows)  # fmt: skip
    by_hand = merge_strips(still, models, want_variance=False)
    _assert_equal_within_rounding(aligned, by_hand, overlap(INTEGER_SHIFTS))


@pytest.mark.parametrize("strip_rows", [1, 7, 60])
def test_fractional_shifts_float_match_the_field_registered_by_hand(strip_rows):
    """Sub-pixel shifts interpolate in the linear domain: the aligned merge matches the
    frames sampled in place to the bilinear error of this smooth field (< 0.5%)."""
    moved = [np.minimum(radiance(*grid(dy, dx)) * t, 1.0).astype(np.float32)
             for (dy, dx), t in zip(FRACTIONAL_SHIFTS, TIMES, strict=True)]  # fmt: skip
    still = [np.minimum(radiance(*grid()) * t, 1.0).astype(np.float32) for t in TIMES]
    models = [float_model(t, white=1.0) for t in TIMES]
    aligned = merge_strips([ArraySource(f) for f in moved], models, shifts=FRACTIONAL_SHIFTS,
                           want_variance=False, strip_rows=strip_rows)  # fmt: skip
    by_hand = merge_strips([ArraySource(f) for f in still], models, want_variance=False)
    region = overlap(FRACTIONAL_SHIFTS)
    rel = np.abs(aligned["radiance"][region] / by_hand["radiance"][region] - 1)
    assert rel.max() < 5e-3, rel.max()
    np.testing.assert_array_equal(aligned["flags"][region], by_hand["flags"][region])


@pytest.mark.parametrize("strip_rows", [1, 7, 60])
@pytest.mark.parametrize("code_max", [255, 65535])
def test_fractional_shifts_ldr_match_the_merge_registered_by_hand(strip_rows, code_max):
    """LDR codes: each row (strip boundaries included) agrees with the hand-registered
    merge to quantisation and interpolation error; no row is off."""
    moved, still, models = _ldr_pair(FRACTIONAL_SHIFTS, code_max)
    aligned = merge_strips([ArraySource(f) for f in moved], models, shifts=FRACTIONAL_SHIFTS,
                           want_variance=False, strip_rows=strip_rows)  # fmt: skip
    by_hand = merge_strips([ArraySource(f) for f in still], models, want_variance=False)
    region = overlap(FRACTIONAL_SHIFTS)
    rel = np.abs(aligned["radiance"][region] / by_hand["radiance"][region] - 1)
    per_row = np.median(rel.reshape(rel.shape[0], -1), axis=1)
    bound = 0.01 if code_max == 255 else 5e-3
    assert per_row.max() < bound, per_row.max()
    assert rel.max() < (0.06 if code_max == 255 else 0.01), rel.max()


@pytest.fixture(scope="module")
def memorial_crops():
    """Middle Memorial frames (2x decimated), each cropped at a known integer offset:
    the real photographs translated by hand; and the same frames cropped in place."""
    from pipeline.io import match_exposure_list, read_codes, read_exposure_list
    from tests.support import shared_dir

    root = shared_dir("memorial")
    files = sorted(root.glob("*.png"))
    times = np.array(match_exposure_list(
        read_exposure_list(root / "memorial.hdr_image_list.txt"), files))  # fmt: skip
    keep = slice(2, 10)  # 8 s .. 1/32 s: frames the MTB can read
    imgs = [read_codes(f)[0][::2, ::2] for f in files[keep]]
    shifts = [(9, 3), (0, -6), (-5, -11), (-11, -12), (0, 0), (4, 10), (0, 3), (12, 6)]
    m = 16
    h, w = imgs[0].shape[0] - 2 * m, imgs[0].shape[1] - 2 * m
    moved = [
        im[m + dy : m + dy + h, m + dx : m + dx + w]
        for im, (dy, dx) in zip(imgs, shifts, strict=True)
    ]
    still = [im[m : m + h, m : m + w] for im in imgs]
    return moved, still, list(times[keep]), shifts


@pytest.mark.parametrize("strip_rows", [7, 60])
def test_memorial_translated_by_hand_merges_like_the_frames_in_place(memorial_crops, strip_rows):
    """Real film frames: applying the true integer shifts gives the in-place merge."""
    from pipeline.response import recover_response

    moved, still, times, shifts = memorial_crops
    curve = recover_response(still, times)
    models = [ldr_model(curve, t) for t in times]
    aligned = merge_strips([ArraySource(f) for f in moved], models, shifts=shifts,
                           want_variance=False, strip_rows=strip_rows)  # fmt: skip
    by_hand = merge_strips([ArraySource(f) for f in still], models, want_variance=False)
    _assert_equal_within_rounding(aligned, by_hand, overlap(shifts, *moved[0].shape[:2]))


def test_memorial_translated_by_hand_is_found_and_applied_by_merge(memorial_crops):
    """merge(align="auto") recovers the shifts (to the MTB's sub-pixel precision) and no
    row of the overlap, strip boundaries included, departs from the in-place merge by
    more than a 0.3 px misregistration of real texture can (a row read from the wrong
    offset was 0.5 stops, 29%, off; a missing one 100%)."""
    from pipeline.response import recover_response

    moved, still, times, shifts = memorial_crops
    curve = recover_response(still, times)
    aligned = merge(moved, times, response=curve, deghost="off")
    for got, true in zip(aligned.shifts, shifts, strict=True):
        assert abs(got[0] - true[0]) < 0.3 and abs(got[1] - true[1]) < 0.3, (got, true)
    by_hand = merge(still, times, response=curve, align="off", deghost="off")
    ys, xs = overlap(shifts, *moved[0].shape[:2])
    a, b = aligned.radiance[ys, xs], by_hand.radiance[ys, xs]
    ok = (b > 0).all(2)
    rel = np.where(ok[..., None], np.abs(a / np.where(b > 0, b, 1) - 1), 0)
    per_row = np.median(rel.reshape(rel.shape[0], -1), axis=1)
    assert np.median(rel) < 0.03 and per_row.max() < 0.08, (np.median(rel), per_row.max())
    assert (aligned.confidence[ys, xs] > 0).mean() > 0.99
