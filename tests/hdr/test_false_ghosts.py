"""No false ghosts on static brackets; moving objects still caught.

Static brackets from outside the simulator: Debevec's Memorial Church film frames
(their blue marker borders cropped), and brackets rendered inside this test from the
Memorial radiance map through steep tone curves, sensor-like noise and real JPEG
compression (4:2:0, quality 75 and 95) with a reference frame dark over most of the
image (few code values there). Moving objects: the simulator's moving disc.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.deghost.consistency import DeghostParams, consistency_test
from pipeline.io import match_exposure_list, read_codes, read_exposure_list
from pipeline.merge import GHOST, merge
from tests.support import shared_dir

#: rows and columns of the Memorial frames that no frame's blue marker border touches
MARKER_FREE = (slice(32, 748), slice(4, 505))
LIMIT = 0.005  # the goal: under 0.5% of pixels flagged on a static bracket


@pytest.fixture(scope="module")
def memorial():
    root = shared_dir("memorial")
    files = sorted(root.glob("*.png"))
    times = np.array(match_exposure_list(
        read_exposure_list(root / "memorial.hdr_image_list.txt"), files))  # fmt: skip
    return [read_codes(f)[0][MARKER_FREE] for f in files], times


def ghost_fraction(result) -> float:
    return float(np.mean((result.flags & GHOST) != 0))


@pytest.mark.slow
@pytest.mark.parametrize("frames", ["all", "every other", "2 s .. 1/32 s"])
def test_memorial_static_bracket_is_not_deghosted(memorial, frames):
    imgs, times = memorial
    pick = {"all": slice(None), "every other": slice(None, None, 2),
            "2 s .. 1/32 s": slice(4, 11)}[frames]  # fmt: skip
    res = merge(imgs[pick], times[pick])
    assert ghost_fraction(res) < LIMIT, ghost_fraction(res)


def test_memorial_static_bracket_decimated_is_not_deghosted(memorial):
    imgs, times = memorial
    res = merge([im[::2, ::2] for im in imgs[4:11]], times[4:11])
    assert ghost_fraction(res) < LIMIT, ghost_fraction(res)


def _steep(x: np.ndarray, g: float) -> np.ndarray:
    """Log-logistic tone curve of contrast g (mid grey 0.18), 1 at 1: steep, few dark codes."""
    x0 = 0.18
    xg = np.power(np.clip(x, 0, 1), g)
    return (xg / (xg + x0**g)) * (1 + x0**g)


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, quality,
              cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]  # fmt: skip
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), params)
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()


@pytest.fixture(scope="module")
def church_radiance(memorial):
    """A real scene's radiance (the Memorial merged), 2x decimated, 99.5% at 1."""
    imgs, times = memorial
    rad = merge([im[::2, ::2] for im in imgs], times, align="off", deghost="off").radiance
    return rad.astype(np.float64) / np.percentile(rad, 99.5)


@pytest.mark.parametrize("contrast", [1.5, 3.0, 5.0])
@pytest.mark.parametrize("quality", [75, 95])
def test_rendered_static_jpeg_brackets_with_a_dark_reference_are_not_deghosted(
    church_radiance, contrast, quality
):
    rng = np.random.default_rng(int(10 * contrast) + quality)
    times = [1 / 64, 1 / 16, 1 / 4, 1.0, 4.0, 16.0, 64.0]
    frames = []
    for t in times:
        v = church_radiance * t * 0.5
        v = v + rng.standard_normal(v.shape) * np.sqrt(v / 2000 + 1e-6)  # shot + read
        codes = np.clip(np.rint(255 * _steep(v, contrast)), 0, 255).astype(np.uint8)
        frames.append(_jpeg(codes, quality))
    ref = frames[3]
    assert np.mean(ref.max(axis=2) < 16) > 0.5  # the reference is dark over most of it
    res = merge(frames, times)
    assert ghost_fraction(res) < LIMIT, ghost_fraction(res)


def test_a_poorly_exposed_reference_is_not_the_yardstick():
    """Where the middle frame's code sits in the toe (its weight a tiny fraction of the
    best frame's), a well-exposed frame stands in: the reference's poor value is the one
    rejected, and the consistent value comes from the well-exposed frames, not from it."""
    h, w = 4, 5
    ones = np.ones((h, w), np.float32)
    no, yes = np.zeros((h, w), bool), np.ones((h, w), bool)

    def frame(value, weight, var):  # value, weight, var, high, low, finite (one channel)
        return [(value * ones, weight * ones, var * ones, no, no, yes)]

    short, ref, long_ = frame(0.95, 20.0, 0.05), frame(3.0, 0.01, 0.05), frame(1.0, 100.0, 0.01)

    class Model:
        def __init__(self, t):
            self.time, self.low, self.value = t, None, None

    models = [Model(1 / 16), Model(1 / 4), Model(1.0)]
    out = np.ones((1, h, w), np.float32)
    got = consistency_test([short, ref, long_], DeghostParams(reference=1), models, out)
    assert (got["count"] == 1).all()  # the reference
    assert np.allclose(got["consistent"], (20 * 0.95 + 100 * 1.0) / 120, rtol=1e-6)
    # The old rule (any valid sample of the reference is the yardstick) rejects the two
    # good frames and fills from the reference.
    old = consistency_test([short, ref, long_], DeghostParams(reference=1, well_exposed=0.0),
                           models, out)  # fmt: skip
    assert (old["count"] == 2).all() and np.allclose(old["consistent"], 3.0)


@pytest.mark.parametrize("velocity", [(0.15, 0.0), (0.05, 0.02)])
@pytest.mark.parametrize("path", ["raw", "jpeg"])
def test_moving_disc_is_still_caught(velocity, path):
    """Recall: most of where the disc was in the other frames but not in the reference
    is flagged, and little away from its path."""
    import cv2

    from pipeline.io import read_raw
    from pipeline.merge import merge_raw
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Moving
    from simulators.shoot import shoot_bracket

    times = [1 / 1000, 1 / 250, 1 / 60, 1 / 15, 1 / 4]
    b = shoot_bracket(Moving(SkyEnvironment(seed=0), velocity=velocity), times, width=192,
                      height=128, seed=1)  # fmt: skip
    if path == "raw":
        res = merge_raw([read_raw(f.dng) for f in b.frames], times, white_balance=False)
    else:
        res = merge([f.rgb8 for f in b.frames], times)
    masks = [r.layers["object_mask"] for r in b.truth.per_frame]
    moved = np.logical_or.reduce(masks)
    ghost = (res.flags & GHOST) != 0
    near = cv2.dilate(moved.astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)
    assert ghost[moved & ~masks[2]].mean() > 0.6
    assert ghost[~near].mean() < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["static", "moving"])
def test_subgrid_prefilter_changes_nothing_but_the_time(scene, monkeypatch):
    """Brackets of a megapixel or more are first tested on a 4 px subgrid: a static one
    then skips the full test (same result as running it), a moving one runs it (same
    mask as without the prefilter)."""
    from pipeline.merge import engine
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Moving
    from simulators.shoot import shoot_bracket

    times = [1 / 1000, 1 / 250, 1 / 60, 1 / 15, 1 / 4]
    sky = SkyEnvironment(seed=0)
    world = sky if scene == "static" else Moving(sky, velocity=(0.15, 0.0))
    b = shoot_bracket(world, times, width=1280, height=854, seed=1, formats=("jpeg",))
    frames = [f.rgb8 for f in b.frames]
    assert frames[0].shape[0] * frames[0].shape[1] >= engine.PREFILTER_PIXELS
    fast = merge(frames, times, align="off")
    monkeypatch.setattr(engine, "PREFILTER_PIXELS", 1 << 40)
    full = merge(frames, times, align="off")
    np.testing.assert_array_equal(fast.flags, full.flags)
    np.testing.assert_array_equal(fast.radiance, full.radiance)
    assert fast.info["motion_found"] is (scene == "moving")
    assert ("deghost_test" in fast.info) is (scene == "static")
