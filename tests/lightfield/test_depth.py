import numpy as np
import pytest

from pipeline.lightfield import (
    FocalStack,
    LightFieldOptionError,
    depth_from_focus,
    focal_stack,
    from_array,
)
from tests.lightfield.synthetic import grid_offsets, psnr, render, texture_spectrum

H, W, N = 80, 96, 5
FLAT = 30  # rows of the untextured strip
A_FRONT, A_BACK = 1.1, 0.2


@pytest.fixture(scope="module")
def two_layers():
    """Front textured layer (alpha 1.1) on the left, back layer (0.2) on the right,
    a flat grey strip on top (no texture: no depth)."""
    s1, per1 = texture_spectrum(H, W, seed=11)
    s2, per2 = texture_spectrum(H, W, seed=12)
    pos = grid_offsets(N)
    views = np.empty((N, N, H, W, 3), np.float32)
    xs = np.arange(W)[None, :]
    for r in range(N):
        for c in range(N):
            u, v = pos[r, c]
            front = render(s1, per1, (-A_FRONT * v, -A_FRONT * u), H, W)
            back = render(s2, per2, (-A_BACK * v, -A_BACK * u), H, W)
            in_front = (xs + A_FRONT * u) < W / 2
            views[r, c] = np.where(in_front[..., None], front, back)
            views[r, c, :FLAT] = 0.5
    centre = views[N // 2, N // 2]
    return from_array(views, pos), centre


@pytest.mark.parametrize("method", ["shift-add", "fourier-slice"])
def test_depth_and_all_in_focus(two_layers, method):
    lf, centre = two_layers
    stack = focal_stack(lf, n=16, alpha_range=(-0.2, 1.5), method=method)
    result = depth_from_focus(stack, radius=3)
    step = float(np.diff(stack.alphas)[0])
    margin = 10
    left = np.s_[FLAT + margin : -margin, margin : W // 2 - margin]
    right = np.s_[FLAT + margin : -margin, W // 2 + margin : -margin]
    for region, truth in ((left, A_FRONT), (right, A_BACK)):
        err = np.abs(result.alpha[region] - truth)
        assert np.median(err) < 0.25 * step, (truth, np.median(err), step)
        assert np.percentile(err, 95) < step
        assert np.median(result.confidence[region]) > 0.2
    # the untextured strip has no focus cue: no confidence. Fourier (sinc) shifts ring
    # off the hard, non-band-limited occlusion edge (~0.4 % of the strip value 18 px
    # away, decaying as 1/distance), which the focus measure sees as texture.
    strip = np.s_[1 : FLAT - 14, 10:-10]
    if method == "shift-add":
        assert result.confidence[strip].max() < 0.05
    else:
        assert np.abs(stack.images[:, strip[0], strip[1]] - 0.5).max() < 0.01
    # all-in-focus: both layers sharp at once, close to the centre view
    for region in (left, right):
        assert psnr(result.all_in_focus[region], centre[region]) > 35
    assert result.depth_mm is None
    assert result.all_in_focus.dtype == np.float32
    for a in (result.all_in_focus, result.alpha, result.confidence):
        assert np.isfinite(a).all()
    assert result.confidence.min() >= 0 and result.confidence.max() <= 1


def test_bad_stacks(two_layers):
    lf, _ = two_layers
    two = focal_stack(lf, alphas=[0.1, 0.2])
    with pytest.raises(LightFieldOptionError, match="at least 3"):
        depth_from_focus(two)
    stack = focal_stack(lf, alphas=[0.1, 0.3, 0.2])
    with pytest.raises(LightFieldOptionError, match="increasing"):
        depth_from_focus(stack)
    ok = focal_stack(lf, alphas=[0.1, 0.2, 0.3])
    with pytest.raises(LightFieldOptionError, match="radius"):
        depth_from_focus(ok, radius=0)
    with pytest.raises(LightFieldOptionError, match="focus measure"):
        depth_from_focus(ok, measure="variance")


def test_black_stack_has_no_confidence_and_no_nan():
    images = np.zeros((4, 16, 16, 3), np.float32)
    stack = FocalStack(
        images=images,
        alphas=np.arange(4.0),
        depths_mm=None,
        confidence=np.ones((4, 16, 16), np.float32),
        method="shift-add",
        weights=np.ones((1, 1)),
    )
    result = depth_from_focus(stack)
    assert np.all(result.confidence == 0)
    assert np.isfinite(result.alpha).all()
