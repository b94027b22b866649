"""Histogram (quantile) samples for response recovery (Grossberg & Nayar 2003)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.response import ResponseError, recover_response
from pipeline.response.samples import histogram_frames

from .conftest import TIMES
from .test_response import _curve_error_stops


@pytest.fixture(scope="module")
def shaken_bracket():
    """The static sky, shaken by 1.5 px RMS and with a moving band, 192 x 128."""
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Moving, Shake
    from simulators.shoot import shoot_bracket

    scene = Shake(Moving(SkyEnvironment(seed=0), velocity=(0.15, 0.0)), 1.5, reference_frame=2)
    return shoot_bracket(scene, TIMES, width=192, height=128, seed=1)


def test_virtual_pixels_are_each_frames_quantiles():
    rng = np.random.default_rng(0)
    scene = rng.uniform(0, 1, (40, 50, 2))
    frames = [np.clip(255 * (scene * k) ** 0.5, 0, 255).astype(np.uint8) for k in (0.25, 1.0)]
    out = histogram_frames(frames, quantiles=100)
    assert [f.shape for f in out] == [(1, 100, 2)] * 2
    for f, v in zip(frames, out, strict=True):
        for c in range(2):
            # virtual pixel i is the (i + 1/2) / Q quantile of the frame's codes
            want = np.quantile(f[..., c], (np.arange(100) + 0.5) / 100, method="inverted_cdf")
            np.testing.assert_array_equal(v[0, :, c], want)
            assert np.all(np.diff(v[0, :, c].astype(int)) >= 0)


def test_valid_mask_keeps_marker_pixels_out_of_every_histogram():
    a = np.full((10, 10, 1), 100, np.uint8)
    b = np.full((10, 10, 1), 200, np.uint8)
    a[0], b[0] = 0, 255  # a marker row
    valid = np.ones((2, 10, 10), bool)
    valid[1, 0] = False  # invalid in one frame: left out of both
    va, vb = histogram_frames([a, b], valid, quantiles=16)
    assert (va == 100).all() and (vb == 200).all()


def test_histogram_samples_recover_the_response_under_shake_and_motion(shaken_bracket, sky_bracket):
    frames = [f.rgb8 for f in shaken_bracket.frames]
    truth = sky_bracket.truth.response
    hist = recover_response(frames, TIMES, method="debevec1997", sampling="histogram")
    pixels = recover_response(frames, TIMES, method="debevec1997", sampling="pixels")
    h_mean, h_max = _curve_error_stops(hist, truth)
    p_mean, _ = _curve_error_stops(pixels, truth)
    assert hist.info["sampling"] == "histogram"
    assert h_mean < 0.08 and h_max < 0.35
    assert h_mean < p_mean  # correspondence-free samples are not bent by the motion


def test_histogram_samples_match_the_static_curve(sky_bracket, shaken_bracket):
    static = [f.rgb8 for f in sky_bracket.frames]
    moved = [f.rgb8 for f in shaken_bracket.frames]
    z = np.arange(32, 241)

    def shift_of_curve(sampling):
        a = recover_response(static, TIMES, method="debevec1997", sampling=sampling)
        b = recover_response(moved, TIMES, method="debevec1997", sampling=sampling)
        return float(np.abs(np.log2(a.exposure[z] / b.exposure[z])).mean())

    hist, pixels = shift_of_curve("histogram"), shift_of_curve("pixels")
    # 192 x 128: the moving band changes the histograms a little; pixels move 4x more
    assert hist < 0.08 and hist < 0.5 * pixels, (hist, pixels)


def test_bad_sampling_and_quantiles_are_clear_errors(sky_bracket):
    frames = [f.rgb8 for f in sky_bracket.frames]
    with pytest.raises(ResponseError, match="sampling must be"):
        recover_response(frames, TIMES, sampling="random")
    with pytest.raises(ValueError, match="quantiles"):
        histogram_frames(frames, quantiles=1)
    with pytest.raises(ResponseError, match="differ in size"):
        recover_response([frames[0], frames[1][:-1]], TIMES[:2], sampling="histogram")


def test_cli_sampling_option(tmp_path, sky_bracket, capsys):
    from pipeline.io import write_image
    from pipeline.response import load_response
    from rig.cli.main import main

    paths = []
    for i, f in enumerate(sky_bracket.frames):
        p = tmp_path / f"f{i}.png"
        write_image(p, f.rgb8)
        paths.append(str(p))
    times = ",".join(f"1/{round(1 / t)}" for t in TIMES)
    csv = tmp_path / "r.csv"
    assert main(["response", *paths, "--times", times, "--sampling", "histogram",
                 "-o", str(csv)]) == 0  # fmt: skip
    assert load_response(csv).exposure.shape == (256, 3)
    out = tmp_path / "m.exr"
    assert main(["merge", *paths, "--times", times, "--sampling", "histogram",
                 "-o", str(out)]) == 0  # fmt: skip
    assert out.stat().st_size > 0
    capsys.readouterr()
    assert main(["merge", *paths, "--times", times, "--sampling", "grid", "-o", str(out)]) == 2
    assert "--sampling 'grid'" in capsys.readouterr().err
