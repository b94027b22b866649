import numpy as np
import pytest

from pipeline.io import read_raw
from pipeline.merge import (
    DARK,
    INVALID,
    SATURATED,
    BracketError,
    merge,
    merge_raw,
)
from pipeline.response import ResponseCurve, recover_response

from .conftest import TIMES, log2_error

GAMMA = 2.2


def gamma_curve() -> ResponseCurve:
    z = np.arange(256, dtype=np.float64)
    e = (z / 255.0) ** GAMMA
    return ResponseCurve(z, np.repeat(e[:, None], 3, 1), 255, "gamma")


def expose(radiance: np.ndarray, t: float, rng=None) -> np.ndarray:
    """8-bit frame through the gamma response (a test oracle, not the pipeline)."""
    v = np.clip(radiance * t, 0, 1)
    if rng is not None:
        v = np.clip(v * (1 + 0.01 * rng.standard_normal(v.shape)), 0, 1)
    return np.round(255.0 * v ** (1 / GAMMA)).astype(np.uint8)


def ramp(h=32, w=64, lo=-6.0, hi=6.0) -> np.ndarray:
    """Horizontal log ramp of radiance, 2**lo .. 2**hi, grey."""
    x = np.linspace(lo, hi, w)
    return np.repeat(np.repeat((2.0**x)[None, :, None], h, 0), 3, 2).astype(np.float32)


TIMES_G = [1 / 64, 1 / 16, 1 / 4, 1.0]


def test_raw_merge_matches_simulator_truth(sky_bracket):
    raws = [read_raw(f.dng) for f in sky_bracket.frames]
    res = merge_raw(raws, TIMES, white_balance=False)
    truth = sky_bracket.truth.radiance
    assert np.isfinite(res.radiance).all()
    assert log2_error(res.radiance, truth) < 0.05
    assert res.info["align_detected"] is False  # a rig bracket is never resampled
    assert res.info["motion_found"] is False


def test_jpeg_merge_matches_simulator_truth(sky_bracket):
    frames = [f.rgb8 for f in sky_bracket.frames]
    res = merge(frames, TIMES)
    assert np.isfinite(res.radiance).all()
    assert log2_error(res.radiance, sky_bracket.truth.scene_radiance) < 0.15
    assert res.shifts == [(0.0, 0.0)] * len(TIMES)


@pytest.mark.parametrize("weights", ["noise", "hat"])
def test_gamma_ramp_is_recovered_exactly_enough(weights):
    rad = ramp()
    frames = [expose(rad, t) for t in TIMES_G]
    res = merge(frames, TIMES_G, response=gamma_curve(), weights=weights, align="off",
                deghost="off")  # fmt: skip
    ok = res.flags == 0
    assert ok.mean() > 0.9
    err = np.abs(np.log2(res.radiance[ok] / rad[ok]))
    assert err.mean() < 0.02


def test_saturated_in_every_frame_is_a_flagged_lower_bound():
    rad = ramp(lo=8, hi=12)  # brighter than the shortest frame can hold
    frames = [expose(rad, t) for t in TIMES_G]
    assert (np.stack(frames) == 255).all()
    res = merge(frames, TIMES_G, response=gamma_curve(), align="off", deghost="off")
    assert (res.flags & SATURATED).all()
    bound = (250 / 255) ** GAMMA / min(TIMES_G)  # last trusted code / shortest time
    assert np.all(res.radiance <= bound * 1.05) and np.all(res.radiance >= bound * 0.9)
    assert np.isfinite(res.radiance).all() and (res.confidence == 0).all()


def test_black_in_every_frame_is_flagged_dark():
    frames = [np.zeros((8, 8, 3), np.uint8) for _ in TIMES_G]
    res = merge(frames, TIMES_G, response=gamma_curve(), align="off", deghost="off")
    assert (res.flags & DARK).all()
    assert np.isfinite(res.radiance).all()
    assert (res.radiance >= 0).all() and res.radiance.max() <= (3 / 255) ** GAMMA


def test_single_frame():
    rad = ramp(lo=-3, hi=0)
    res = merge([expose(rad, 1.0)], [1.0], response=gamma_curve())
    ok = res.flags == 0
    assert ok.mean() > 0.8 and np.isfinite(res.radiance).all()
    assert np.abs(np.log2(res.radiance[ok] / rad[ok])).mean() < 0.05
    with pytest.raises(BracketError, match="two distinct"):
        merge([expose(rad, 1.0)], [1.0], response="auto")


def test_equal_times_average_and_unsorted_duplicated_times_do_not_matter():
    rng = np.random.default_rng(0)
    rad = ramp()
    frames = [expose(rad, t, rng) for t in TIMES_G]
    ref = merge(frames, TIMES_G, response=gamma_curve(), align="off", deghost="off")
    order = [2, 0, 3, 1]
    shuffled = merge([frames[i] for i in order], [TIMES_G[i] for i in order],
                     response=gamma_curve(), align="off", deghost="off")  # fmt: skip
    np.testing.assert_allclose(shuffled.radiance, ref.radiance, rtol=1e-5)
    # Two frames at the same time: their average, nothing breaks.
    twin = merge([frames[2], frames[2]], [TIMES_G[2]] * 2, response=gamma_curve())
    single = merge([frames[2]], [TIMES_G[2]], response=gamma_curve())
    np.testing.assert_allclose(twin.radiance, single.radiance, rtol=1e-6)
    dup = merge([*frames, frames[1]], [*TIMES_G, TIMES_G[1]], response=gamma_curve(),
                align="off", deghost="off")  # fmt: skip
    assert np.isfinite(dup.radiance).all()
    assert np.abs(np.log2(dup.radiance / ref.radiance))[ref.flags == 0].mean() < 0.01


def test_huge_scene_range_1e6_to_1e_minus_6():
    # 16-bit linear frames of a 1e-6..1e6 scene, 4 stops apart over 40 stops.
    rad = ramp(lo=np.log2(1e-6), hi=np.log2(1e6), w=256)
    times = [2.0**-k for k in range(-20, 21, 4)]
    frames = [np.round(np.clip(rad * t, 0, 1) * 65535).astype(np.uint16) for t in times]
    res = merge(frames, times, response="linear", align="off", deghost="off")
    assert np.isfinite(res.radiance).all() and np.isfinite(res.variance).all()
    ok = res.flags == 0
    assert ok.mean() > 0.95
    assert np.abs(np.log2(res.radiance[ok] / rad[ok])).max() < 0.05


def test_nan_and_inf_in_float_input():
    rad = ramp(lo=-4, hi=0)
    frames = [np.clip(rad * t, 0, 1).astype(np.float32) for t in [0.5, 1.0]]
    frames[0][0, :5] = np.nan
    frames[1][0, :5] = np.nan
    frames[0][1, :5] = np.inf
    frames[1][1, :5] = np.inf
    frames[1][2, :5] = -np.inf
    res = merge(frames, [0.5, 1.0], white=1.0, align="off", deghost="off")
    assert np.isfinite(res.radiance).all() and np.isfinite(res.variance).all()
    assert (res.flags[0, :5] & INVALID).all() and (res.flags[1, :5] & INVALID).all()
    assert (res.radiance[:2, :5] == 0).all()
    # Row 2: frame 0 is still finite there and carries the estimate.
    np.testing.assert_allclose(res.radiance[2, :5], rad[2, :5], rtol=1e-5)


def test_frames_of_different_sizes_are_a_clear_error():
    with pytest.raises(BracketError, match="differ in size"):
        merge([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)], [1, 2],
              response=gamma_curve())  # fmt: skip
    with pytest.raises(BracketError, match="2 exposure times for 1 frames"):
        merge([np.zeros((4, 4, 3), np.uint8)], [1, 2], response=gamma_curve())
    with pytest.raises(BracketError, match="positive"):
        merge([np.zeros((4, 4, 3), np.uint8)], [0], response=gamma_curve())


def test_response_with_flat_stretches():
    z = np.arange(256, dtype=np.float64)
    e = (z / 255.0) ** GAMMA
    e[100:140] = e[100]  # a flat stretch: 40 codes claim one exposure
    e[200:] = e[200]  # and a flat shoulder
    curve = ResponseCurve(z, np.repeat(e[:, None], 3, 1), 255, "flat")
    rad = ramp()
    frames = [expose(rad, t) for t in TIMES_G]
    res = merge(frames, TIMES_G, response=curve, align="off", deghost="off")
    assert np.isfinite(res.radiance).all() and np.isfinite(res.variance).all()
    assert (res.radiance >= 0).all()
    pred = curve.to_codes(np.array([e[100], e[200] * 2]), 0)
    assert pred[0] == pytest.approx(119.5) and pred[1] == 255


def test_recovered_response_on_gamma_frames():
    rng = np.random.default_rng(3)
    rad = np.repeat(ramp(h=64, w=256, lo=-8, hi=4), 1, 0)
    rad = rad * (1 + 0.3 * rng.random((64, 1, 1)).astype(np.float32))
    times = [1 / 64, 1 / 16, 1 / 4, 1, 4]
    frames = [expose(rad, t, rng) for t in times]
    curve = recover_response(frames, times, method="debevec1997")
    z = np.arange(30, 240)
    d = np.log2(curve.lut(1)[z] / curve.lut(1)[128]) - np.log2((z / 128.0) ** GAMMA)
    assert np.abs(d).max() < 0.1


def test_streaming_from_files_equals_in_memory(tmp_path):
    from pipeline.io import write_image
    from pipeline.merge import FileSource

    rng = np.random.default_rng(5)
    rad = ramp(h=300, w=64)  # taller than one strip: several forward reads
    frames = [expose(rad, t, rng) for t in TIMES_G]
    paths = []
    for k, f in enumerate(frames):
        paths.append(write_image(tmp_path / f"f{k}.png", f))
    mem = merge(frames, TIMES_G, response=gamma_curve(), align="off", deghost="off")
    sources = [FileSource(p) for p in paths]
    streamed = merge(sources, TIMES_G, response=gamma_curve())
    for s in sources:
        s.close()
    np.testing.assert_array_equal(streamed.flags, mem.flags)
    np.testing.assert_allclose(streamed.radiance, mem.radiance, rtol=1e-6)


def _raw_noise_by_masks(planes, times, black, white):
    """estimate_raw_noise's binning written with one boolean mask per bin (its definition)."""
    from pipeline.merge.bracket import _raw_noise_pairs

    rows, rhs = [], []
    for r, d, x in _raw_noise_pairs(planes, times, black, white):
        idx = np.clip(np.searchsorted(np.quantile(x, np.linspace(0, 1, 21)), x) - 1, 0, 19)
        for b in range(20):
            sel = idx == b
            if sel.sum() >= 50:
                mad = np.median(np.abs(d[sel] - np.median(d[sel]))) * 1.4826
                rows.append([float(np.mean(x[sel])), 1.0 + r * r])
                rhs.append(mad * mad)
    (a, b), *_ = np.linalg.lstsq(np.asarray(rows), np.asarray(rhs), rcond=None)
    return (float(max(a, 1e-7)), float(max(b, 1e-10)))


@pytest.mark.parametrize("size", [(40, 60), (151, 203)])
def test_raw_noise_estimate_groups_bins_without_changing_a_bit(size):
    """Bins grouped by one stable sort give the (a, b) of one boolean mask per bin,
    exactly: each bin's samples keep their order, so its mean and MADs are the same."""
    from pipeline.merge.bracket import estimate_raw_noise

    rng = np.random.default_rng(9)
    scene = rng.random((*size, 4)) * 0.6
    times = np.array([1 / 60, 1 / 8, 1 / 30, 1 / 15])  # unsorted: pairs follow time order
    black, white = np.full(4, 512.0), np.full(4, 16383.0)
    planes = []
    for t in times:
        e = rng.poisson(scene * t * 8 * 20000) * (16383 - 512) / 20000 + 512
        planes.append(np.clip(e + rng.normal(0, 2, e.shape), 0, 16383).astype(np.uint16))
    got = estimate_raw_noise(planes, times, black, white)
    assert got == _raw_noise_by_masks(planes, times, black, white)
    assert got[0] > 1e-7  # a real fit, not the fallback
