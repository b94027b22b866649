import numpy as np
import pytest

from pipeline.merge import merge
from pipeline.response import (
    METHODS,
    ResponseCurve,
    ResponseError,
    heldout_error,
    load_response,
    recover_response,
    save_response,
)

from .conftest import TIMES


@pytest.fixture(scope="module")
def jpeg_codes(sky_bracket):
    return [f.rgb8 for f in sky_bracket.frames]


def _curve_error_stops(curve: ResponseCurve, truth: np.ndarray, lo: int = 32, hi: int = 240):
    """(mean, max) |log2| difference over codes lo..hi after matching the scale at 128."""
    z = np.arange(lo, hi + 1)
    errs = []
    for c in range(3):
        est = np.log2(curve.lut(c)[z] / curve.lut(c)[128])
        tru = np.log2(truth[z, c] / truth[128, c])
        errs.append(np.abs(est - tru))
    e = np.concatenate(errs)
    return float(e.mean()), float(e.max())


@pytest.mark.parametrize(("method", "tol", "worst_tol"), [
    ("debevec1997", 0.08, 0.35), ("robertson2003", 0.15, 0.7), ("mitsunaga1999", 0.08, 0.35)
])  # fmt: skip
def test_recovers_the_simulator_response(jpeg_codes, sky_bracket, method, tol, worst_tol):
    # 192 x 128 JPEG frames: few pixels per code, so tolerances are in tenths of a stop.
    curve = recover_response(jpeg_codes, TIMES, method=method)
    assert curve.method == method
    mean, worst = _curve_error_stops(curve, sky_bracket.truth.response)
    assert mean < tol and worst < worst_tol


def test_auto_picks_by_heldout_error(jpeg_codes):
    """Every method, per channel and shared, and the fixed sRGB curve compete; a
    per-channel curve must win by SHARED_MARGIN."""
    from pipeline.response import SHARED_MARGIN

    curve = recover_response(jpeg_codes, TIMES)
    scores = curve.info["heldout_error"]
    assert set(scores) == {*METHODS, *(f"{m} shared" for m in METHODS), "srgb"}
    penalised = {k: v * (1 if k.endswith("shared") or k == "srgb" else SHARED_MARGIN)
                 for k, v in scores.items()}  # fmt: skip
    best = min(penalised, key=penalised.get)
    assert curve.method == best.split()[0]
    assert (curve.info.get("channels") == "shared") == best.endswith("shared")
    assert heldout_error(curve, jpeg_codes, TIMES) < 3.0


def test_debevec_is_stable_across_samples_and_smoothness(jpeg_codes):
    base = METHODS["debevec1997"](jpeg_codes, TIMES)
    for kw in [dict(samples=100), dict(samples=3000), dict(smoothness=5), dict(smoothness=30)]:
        other = METHODS["debevec1997"](jpeg_codes, TIMES, **kw)
        z = np.arange(32, 241)
        d = np.abs(np.log2(other.exposure[z] / base.exposure[z]))
        assert d.mean() < 0.05 and d.max() < 0.2, kw


def test_sample_rule_holds_for_few_frames(jpeg_codes):
    # Two frames: N (P - 1) > 255 needs > 255 samples; OpenCV's default 70 breaks it.
    from pipeline.response.samples import select_samples

    st = np.stack([jpeg_codes[1][..., 1], jpeg_codes[2][..., 1]]).astype(np.int32)
    idx = select_samples(st, samples=70)
    assert idx.size * (2 - 1) > 255
    assert len(np.unique(idx)) == idx.size


def test_csv_round_trip_and_opencv_layout(tmp_path, jpeg_codes):
    curve = recover_response(jpeg_codes, TIMES, method="debevec1997")
    save_response(tmp_path / "c.csv", curve)
    back = load_response(tmp_path / "c.csv")
    assert back.method == "debevec1997" and back.code_max == 255
    np.testing.assert_allclose(back.exposure, curve.exposure, rtol=1e-8)
    # OpenCV's 256 x 1 x 3 matrix written with np.savetxt: channels only, no code column.
    np.savetxt(tmp_path / "cv.csv", curve.exposure, delimiter=",")
    cv = load_response(tmp_path / "cv.csv")
    np.testing.assert_allclose(cv.exposure, curve.exposure, rtol=1e-8)
    np.testing.assert_array_equal(cv.codes, np.arange(256))


def test_bad_curves_are_clear_errors(tmp_path):
    (tmp_path / "down.csv").write_text("0,1\n1,0.5\n2,0.2\n")
    with pytest.raises(ResponseError, match="not monotonic"):
        load_response(tmp_path / "down.csv")
    (tmp_path / "junk.csv").write_text("0,1\nx,y\n")
    with pytest.raises(ResponseError, match=r"junk\.csv:2"):
        load_response(tmp_path / "junk.csv")
    with pytest.raises(ResponseError, match="two distinct"):
        recover_response([np.zeros((4, 4, 3), np.uint8)] * 2, [0.1, 0.1])


def test_sixteen_bit_bracket_recovers_and_merges(sky_bracket):
    from pipeline.io import read_codes

    frames = []
    for k, f in enumerate(sky_bracket.frames):
        # 16-bit version of the developed frame (codes * 257) plus sub-code dither.
        rng = np.random.default_rng(k)
        frames.append(np.clip(f.rgb8.astype(np.int64) * 257 + rng.integers(0, 257, f.rgb8.shape),
                              0, 65535).astype(np.uint16))  # fmt: skip
    curve = recover_response(frames, TIMES, method="debevec1997")
    assert curve.code_max == 65535 and curve.codes.size == 1024
    res = merge(frames, TIMES, response=curve, align="off", deghost="off")
    assert np.isfinite(res.radiance).all()
    assert read_codes  # the 16-bit reader itself is covered in test_io
