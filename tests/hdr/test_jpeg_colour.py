"""Colour kept on JPEG-only brackets: degenerate response solves detected, neutrals neutral.

A dark JPEG-only bracket shows few code levels per channel: a 256-level curve is then
extrapolated and each channel's scale with it (red merged 14x low). Brackets here come
from the simulated camera (the probe studio and the neutral wedge through its sRGB and
film tone curves) and from a grey wedge rendered inside the test through one tone
curve for all channels and real 4:2:0 JPEG compression.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.merge import merge
from pipeline.response import MIN_LEVELS_ANY, MIN_LEVELS_FULL, recover_response


def _decode(jpeg: bytes) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].copy()


def _neutral_deviation(result, frames, patch_id) -> float:
    """Worst |R/G - 1|, |B/G - 1| over patches some frame exposes well (mean code 32..224;
    darker, 4:2:0 chroma quantisation alone moves a channel by a code, 5% at code 20)."""
    import cv2

    worst = 0.0
    for k in np.unique(patch_id[patch_id >= 0]):
        m = cv2.erode((patch_id == k).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        m &= result.flags == 0
        if m.sum() < 20 or not any(32 <= f[m].mean() <= 224 for f in frames):
            continue
        rgb = np.median(result.radiance[m], axis=0)
        worst = max(worst, float(np.max(np.abs(rgb / rgb[1] - 1))))
    return worst


WEDGE_BRACKETS = [
    [1 / 8000, 1 / 4000],
    [1 / 8000, 1 / 2000],
    [1 / 4000, 1 / 1000, 1 / 250],
    [1 / 8000, 1 / 1000, 1 / 125],
    [1 / 2000, 1 / 500, 1 / 125, 1 / 30, 1 / 8],
]


@pytest.mark.parametrize("times", WEDGE_BRACKETS, ids=lambda t: f"{len(t)}-from-{1 / t[0]:.0f}")
@pytest.mark.parametrize("curve", ["srgb", "film"])
def test_simulated_camera_neutral_wedge_stays_neutral(times, curve):
    from simulators.scenes.wedge import Wedge
    from simulators.shoot import shoot_bracket

    b = shoot_bracket(Wedge(stops=14, max_radiance=2e4), times, width=320, height=240, seed=1,
                      formats=("jpeg",), response=curve)  # fmt: skip
    frames = [_decode(f.jpeg) for f in b.frames]
    res = merge(frames, times)
    assert _neutral_deviation(res, frames, b.truth.extra["layers"]["patch_id"]) < 0.02


@pytest.mark.parametrize("times", [[1 / 8000, 1 / 4000], [1 / 8000, 1 / 2000],
                                   [1 / 4000, 1 / 1000]])  # fmt: skip
def test_dark_jpeg_probe_bracket_keeps_its_colour(times):
    """The bracket of the issue: dark neutral-ish JPEGs of the probe studio (means about
    13..57 per channel). The merge's colour follows the scene's: the median ratio of each
    channel to the simulator's truth is within 15% of green's (it was 0.07 to 2.1; what
    is left is the shape of a curve seen over 40 dark codes, not its channel scale)."""
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.probe import ProbeStudio
    from simulators.shoot import shoot_bracket

    b = shoot_bracket(ProbeStudio(SkyEnvironment(seed=0)), times, width=320, height=240,
                      seed=1, formats=("jpeg",))  # fmt: skip
    res = merge([_decode(f.jpeg) for f in b.frames], times)
    truth = b.truth.scene_radiance
    ok = (truth > 0).all(2) & (res.radiance > 0).all(2) & (res.flags == 0)
    ratio = np.median(res.radiance[ok] / truth[ok], axis=0)
    assert np.all(np.abs(ratio / ratio[1] - 1) < 0.15), ratio / ratio[1]


def _grey_wedge_jpegs(times, *, size=(96, 160), steps=12, quality=90):
    """A grey step wedge rendered here: one tone curve (gamma 2.2) for all channels,
    mild noise, 4:2:0 JPEG. Returns (frames, patch ids)."""
    import cv2

    h, w = size
    cols = np.minimum(np.arange(w) * steps // w, steps - 1)
    pid = np.broadcast_to(cols, (h, w)).copy()
    rad = 2.0 ** -(pid.astype(np.float64) * 0.75)
    rng = np.random.default_rng(3)
    frames = []
    for t in times:
        v = np.clip(rad * t, 0, 1)[..., None].repeat(3, 2)
        v = np.clip(v + rng.normal(0, 0.002, v.shape), 0, 1)
        codes = np.round(255 * v ** (1 / 2.2)).astype(np.uint8)
        params = [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                  cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]  # fmt: skip
        _, buf = cv2.imencode(".jpg", codes, params)
        frames.append(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy())
    return frames, pid


@pytest.mark.parametrize("times", [[1 / 64, 1 / 32], [1 / 32, 1 / 8, 1 / 2], [1 / 8, 1, 8]])
def test_rendered_grey_wedge_stays_neutral(times):
    frames, pid = _grey_wedge_jpegs(times)
    res = merge(frames, times)
    assert _neutral_deviation(res, frames, pid) < 0.02


def _few_level_frames(levels: int, times) -> list[np.ndarray]:
    """Frames of ``levels`` grey patches whose codes step by one per frame: the bracket
    shows about ``levels + len(times)`` distinct codes in all."""
    rng = np.random.default_rng(0)
    patches = rng.integers(0, levels, (40, 50))
    return [np.repeat((90 + patches + j)[..., None], 3, 2).astype(np.uint8)
            for j in range(len(times))]  # fmt: skip


def test_too_few_levels_fall_back_to_srgb_and_say_so():
    times = [1 / 100, 1 / 50, 1 / 25]
    frames = _few_level_frames(MIN_LEVELS_ANY - 4, times)
    curve = recover_response(frames, times)
    assert curve.method == "srgb"
    assert "too few" in curve.info["fallback"]
    res = merge(frames, times)
    assert res.info["response"] == "srgb" and "sRGB" in res.info["response_fallback"]


def test_few_levels_allow_only_low_parameter_models_even_when_asked():
    times = [1 / 100, 1 / 50]
    frames = _few_level_frames(20, times)
    assert MIN_LEVELS_ANY <= min(recover_response(frames, times).info["levels"]) < MIN_LEVELS_FULL
    curve = recover_response(frames, times, method="debevec1997")
    assert curve.method in ("mitsunaga1999", "srgb")
    assert "asked for debevec1997" in curve.info["fallback"]


def test_colour_speckle_is_no_worse_than_opencv_on_dark_probe_brackets():
    """Channels disagreeing pixel by pixel in the darkest quarter (a chroma jump of 50%
    against the 5x5 median): at most OpenCV's count on the same JPEG brackets."""
    import cv2

    from simulators.scenes import SkyEnvironment
    from simulators.scenes.probe import ProbeStudio
    from simulators.shoot import shoot_bracket

    def speckle(img):
        img = np.maximum(np.asarray(img, np.float32), 1e-12)
        lum = img.mean(2)
        dark = lum <= np.percentile(lum, 25)
        out = np.zeros(dark.shape, bool)
        for c in (0, 2):
            chroma = np.log(img[..., c] / img[..., 1])
            out |= np.abs(chroma - cv2.medianBlur(chroma, 5)) > np.log(1.5)
        return int((out & dark).sum())

    for times in ([1 / 8000, 1 / 2000, 1 / 500], [1 / 4000, 1 / 1000, 1 / 250, 1 / 60]):
        b = shoot_bracket(ProbeStudio(SkyEnvironment(seed=0)), times, width=480, height=320,
                          seed=1, formats=("jpeg",))  # fmt: skip
        frames = [_decode(f.jpeg) for f in b.frames]
        bgr = [np.ascontiguousarray(f[..., ::-1]) for f in frames]
        t = np.asarray(times, np.float32)
        resp = cv2.createCalibrateDebevec().process(bgr, t)
        theirs = cv2.createMergeDebevec().process(bgr, t, resp)[..., ::-1]
        assert speckle(merge(frames, times).radiance) <= speckle(theirs), times
