"""Debevec's Memorial Church: leave-one-out re-exposure error on real film data.

Merge all frames but one, predict the held-out frame through the recovered response,
compare in 8-bit levels on pixels between 8 and 247 (pure-blue border markers
excluded). The bench (bench/merge.py) runs the full-resolution figure beside OpenCV;
here a 2x-decimated copy keeps the test fast.
"""

import numpy as np
import pytest

from pipeline.io import match_exposure_list, read_codes, read_exposure_list
from pipeline.merge import merge
from pipeline.response import recover_response
from tests.support import shared_dir

MEMORIAL = shared_dir("memorial")
OPENCV_DEFAULT_LEVELS = 3.85  # OpenCV CalibrateDebevec + MergeDebevec, defaults (issue 6)


def load(step: int = 2):
    files = sorted(MEMORIAL.glob("*.png"))
    times = np.array(match_exposure_list(
        read_exposure_list(MEMORIAL / "memorial.hdr_image_list.txt"), files))  # fmt: skip
    imgs = np.stack([read_codes(f)[0][::step, ::step] for f in files])
    valid = ~((imgs[..., 0] == 0) & (imgs[..., 1] == 0) & (imgs[..., 2] == 255))
    return imgs, times, valid


def leave_one_out(imgs, times, valid, **options) -> float:
    """Mean over held-out frames of the mean absolute error in levels."""
    per_frame = []
    for k in range(len(times)):
        keep = np.arange(len(times)) != k
        curve = recover_response(list(imgs[keep]), times[keep], valid=valid[keep],
                                 method="debevec1997", **options)  # fmt: skip
        res = merge(list(imgs[keep]), times[keep], response=curve, align="off", deghost="off")
        errs = []
        for c in range(3):
            pred = curve.to_codes(res.radiance[..., c] * times[k], c)
            z = imgs[k, ..., c].astype(np.float64)
            m = (z >= 8) & (z <= 247) & valid[k]
            errs.append(np.abs(pred - z)[m])
        per_frame.append(np.concatenate(errs).mean())
    return float(np.mean(per_frame))


@pytest.fixture(scope="module")
def memorial():
    return load()


@pytest.fixture(scope="module")
def default_error(memorial):
    return leave_one_out(*memorial)


@pytest.mark.slow
def test_memorial_leave_one_out_beats_opencv(default_error):
    assert default_error < 0.9 * OPENCV_DEFAULT_LEVELS


@pytest.mark.slow
@pytest.mark.parametrize("setting", [{"smoothness": 1.0}, {"smoothness": 10.0},
                                     {"quantiles": 512}, {"quantiles": 8192}])  # fmt: skip
def test_memorial_is_stable_across_samples_and_smoothness(memorial, default_error, setting):
    # Histogram samples (the default: 2048 quantiles, smoothness 3): within 10% of the
    # better of the two over a decade of smoothness and 16x the number of samples.
    other = leave_one_out(*memorial, **setting)
    best = min(other, default_error)
    assert max(other, default_error) <= 1.1 * best, (setting, other, default_error)


@pytest.fixture(scope="module")
def pixel_error(memorial):
    return leave_one_out(*memorial, sampling="pixels")


@pytest.mark.slow
@pytest.mark.parametrize("setting", [{"smoothness": 20.0}, {"smoothness": 30.0},
                                     {"samples": 500}, {"samples": 5000}])  # fmt: skip
def test_memorial_pixel_samples_are_stable_too(memorial, pixel_error, setting):
    # Pixel samples (smoothness 10, 2000 samples by default) beat OpenCV as well.
    assert pixel_error < 0.9 * OPENCV_DEFAULT_LEVELS
    other = leave_one_out(*memorial, sampling="pixels", **setting)
    best = min(other, pixel_error)
    assert max(other, pixel_error) <= 1.1 * best, (setting, other, pixel_error)


@pytest.mark.slow
def test_memorial_histogram_samples_beat_pixel_samples(default_error, pixel_error):
    assert default_error < 0.8 * pixel_error, (default_error, pixel_error)
