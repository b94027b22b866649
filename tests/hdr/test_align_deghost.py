import numpy as np
import pytest

from pipeline.align import estimate_shifts
from pipeline.io import read_raw
from pipeline.merge import GHOST, merge, merge_raw

from .conftest import TIMES, log2_error


def _shoot(scene):
    from simulators.shoot import shoot_bracket

    return shoot_bracket(scene, TIMES, width=192, height=128, seed=1)


def test_known_translation_is_recovered_subpixel():
    rng = np.random.default_rng(0)
    import cv2

    base = cv2.GaussianBlur(rng.random((160, 200)).astype(np.float32), (0, 0), 2.0) * 255
    true = (2.3, -4.6)  # (dy, dx) to apply to the moved frame
    M = np.array([[1, 0, -true[1]], [0, 1, -true[0]]], np.float64)
    moved = cv2.warpAffine(base, M, (200, 160), flags=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_REFLECT)  # fmt: skip
    a = estimate_shifts([base, moved * 0.5], 0)  # half the exposure: MTB does not care
    assert a.detected
    dy, dx = a.shifts[1]
    assert abs(dy - true[0]) < 0.35 and abs(dx - true[1]) < 0.35


@pytest.mark.parametrize("max_pixels", [200_000, 48_000])  # searched at 1/2 and 1/4 size
def test_translation_found_on_a_downsampled_copy_is_refined_at_full_size(max_pixels):
    import cv2

    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(rng.random((800, 960)).astype(np.float32), (0, 0), 3.0) * 255
    true = (5.3, -3.4)
    M = np.array([[1, 0, -true[1]], [0, 1, -true[0]]], np.float64)
    moved = cv2.warpAffine(base, M, (960, 800), flags=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_REFLECT)  # fmt: skip
    a = estimate_shifts([base, moved], 0, max_pixels=max_pixels)
    dy, dx = a.shifts[1]
    assert abs(dy - true[0]) < 0.35 and abs(dx - true[1]) < 0.35, a.shifts
    still = estimate_shifts([base, base + rng.normal(0, 2, base.shape)], 0, max_pixels=max_pixels)
    assert not still.detected, still.shifts


def test_static_bracket_is_never_resampled(sky_bracket):
    greys = [f.rgb8.mean(axis=2) for f in sky_bracket.frames]
    a = estimate_shifts(greys, 2)
    assert not a.detected and a.shifts == [(0.0, 0.0)] * 5


def test_smooth_static_bracket_with_dark_short_frames_is_never_resampled():
    # Smooth gradients put the median threshold's contour inside the exclusion band:
    # a handful of bitmap pixels decide, and a 1-pixel "shift" once won by 5 of 25.
    import cv2

    rng = np.random.default_rng(0)
    x = np.mgrid[0:256, 0:384][1].astype(np.float32)
    blobs = cv2.GaussianBlur(rng.random((256, 384)).astype(np.float32), (0, 0), 12.0)
    rad = np.exp(4.0 * (blobs - blobs.mean()) / blobs.std() * 0.5 + x / 384.0)
    times = [1 / 2000, 1 / 500, 1 / 125, 1 / 30, 1 / 8, 1 / 2, 2.0]
    frames = [
        np.clip(255 * np.clip(rad * t * 4 + rng.normal(0, 0.004, rad.shape), 0, 1) ** (1 / 2.2),
                0, 255).astype(np.uint8)
        for t in times
    ]  # fmt: skip
    a = estimate_shifts(frames, 3)
    assert not a.detected, a.shifts


def test_shaken_jpeg_bracket_is_aligned():
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Shake

    scene = Shake(SkyEnvironment(seed=0), 2.0, reference_frame=2)
    b = _shoot(scene)
    frames = [f.rgb8 for f in b.frames]
    on = merge(frames, TIMES, deghost="off")
    off = merge(frames, TIMES, align="off", deghost="off")
    # Frames the MTB can see (not mostly clipped) get the simulator's shift back.
    for k in (0, 1):
        sx, sy = scene.shift_px(k)
        dy, dx = on.shifts[k]
        assert abs(dy + sy) < 0.5 and abs(dx + sx) < 0.5, (k, on.shifts[k], (sy, sx))
    truth = b.truth.per_frame[2].radiance
    inner = np.zeros(truth.shape[:2], bool)
    inner[8:-8, 8:-8] = True
    assert log2_error(on.radiance, truth, inner) < log2_error(off.radiance, truth, inner)


@pytest.mark.parametrize("path", ["raw", "jpeg"])
def test_moving_object_is_deghosted(path):
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Moving

    b = _shoot(Moving(SkyEnvironment(seed=0), velocity=(0.15, 0.0)))
    if path == "raw":
        raws = [read_raw(f.dng) for f in b.frames]
        on = merge_raw(raws, TIMES, white_balance=False)
        off = merge_raw(raws, TIMES, white_balance=False, deghost="off")
        truth = b.truth.per_frame[2].radiance
    else:
        frames = [f.rgb8 for f in b.frames]
        on = merge(frames, TIMES)
        off = merge(frames, TIMES, deghost="off")
        truth = b.truth.scene_radiance  # frame-0 render; the disc region is checked below
    assert on.info["motion_found"] is True
    assert np.isfinite(on.radiance).all()
    masks = [r.layers["object_mask"] for r in b.truth.per_frame]
    moved = np.logical_or.reduce(masks)
    ghost = (on.flags & GHOST) != 0
    # The mask covers most of where the disc was in any frame but the reference ...
    assert ghost[moved & ~masks[2]].mean() > 0.5
    # ... and little else (beyond the feathering ring around the disc's path).
    import cv2

    near = cv2.dilate(moved.astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)
    assert ghost[~near].mean() < 0.05
    assert on.ghost_mask.max() == 1.0 and on.ghost_mask.min() == 0.0
    if path == "raw":
        # Where the disc passed but the reference shows background, the deghosted
        # merge shows the background; the plain merge shows a ghost of the disc.
        region = moved & ~masks[2]
        err_on = log2_error(on.radiance, truth, region)
        err_off = log2_error(off.radiance, truth, region)
        assert err_on < 0.8 * err_off


def test_xor_count_on_the_overlap_equals_the_shifted_copy_definition():
    """``_error`` counts only where the moved bitmap has pixels: the paper's XOR of a
    zero-padded shifted copy gives the same count for every shift, even past the edge."""
    from pipeline.align import ward2003

    rng = np.random.default_rng(3)
    tb_r, eb_r, tb, eb = (rng.random((23, 31)) > 0.5 for _ in range(4))

    def shifted(b, dy, dx):
        out = np.zeros_like(b)
        h, w = b.shape
        for y in range(h):
            for x in range(w):
                if 0 <= y - dy < h and 0 <= x - dx < w:
                    out[y, x] = b[y - dy, x - dx]
        return out

    for dy in (-24, -7, -1, 0, 1, 5, 22, 23):
        for dx in (-31, -3, 0, 2, 30, 40):
            want = np.count_nonzero((tb_r ^ shifted(tb, dy, dx)) & eb_r & shifted(eb, dy, dx))
            assert ward2003._error(tb_r, eb_r, tb, eb, (dy, dx)) == want


def test_reference_bitmaps_made_once_give_the_same_shifts():
    """estimate_shifts builds the reference's bitmaps once for every frame: a shift found
    with them is the shift shift_between finds computing them itself (pyramid search and
    full-resolution refinement), and the shifts are the true ones."""
    import cv2

    from pipeline.align import ward2003

    rng = np.random.default_rng(5)
    field = cv2.GaussianBlur(rng.random((420, 560)).astype(np.float32), (0, 0), 4.0)
    base = (field - field.min()) / np.ptp(field) * 200 + 20
    true = [(0, 0), (3, -5), (-7, 2), (1, 11)]
    frames = []
    for k, (dy, dx) in enumerate(true):
        M = np.array([[1, 0, dx], [0, 1, dy]], np.float64)
        moved = cv2.warpAffine(base, M, (560, 420), borderMode=cv2.BORDER_REFLECT)
        frames.append(np.clip(moved * 1.1**k + rng.normal(0, 0.5, moved.shape), 0, 255))
    ref, tol = np.asarray(frames[0], np.float32), (6.0, 7.0)
    levels = ward2003._levels(ref.shape, 64)
    bits = ward2003._level_bitmaps(ref, tol[0], levels)
    for g in frames[1:]:
        gi = np.asarray(g, np.float32)
        assert ward2003.shift_between(ref, gi, tolerance=tol, ref_bitmaps=bits) == \
            ward2003.shift_between(ref, gi, tolerance=tol)  # fmt: skip
        one = [ward2003.mtb(ref, tol[0])]
        for start in ((-2, 4), (0, 0)):
            assert ward2003.shift_between(ref, gi, tolerance=tol, start=start, radius=2,
                                          ref_bitmaps=one) == \
                ward2003.shift_between(ref, gi, tolerance=tol, start=start, radius=2)  # fmt: skip
    for max_pixels in (2_000_000, 60_000):  # full resolution; downsampled, then refined
        a = estimate_shifts(frames, 0, max_pixels=max_pixels)
        assert a.detected
        for (dy, dx), got in zip(true[1:], a.shifts[1:], strict=True):
            assert abs(got[0] + dy) < 0.6 and abs(got[1] + dx) < 0.6, (max_pixels, got)


@pytest.mark.parametrize("shape", [(7, 9), (64, 50), (33, 2)])
def test_compiled_halving_gives_numpy_bits(shape):
    """The pyramid's compiled 2x2 mean is 0.25 * (a + b + c + d) in float32, in numpy's
    order, to the bit; an odd last row or column is dropped; float64 stays numpy's."""
    from pipeline.align import ward2003

    rng = np.random.default_rng(7)
    img = (rng.random(shape) * 255).astype(np.float32)
    h, w = shape[0] // 2 * 2, shape[1] // 2 * 2
    i = img[:h, :w]
    want = 0.25 * (i[0::2, 0::2] + i[1::2, 0::2] + i[0::2, 1::2] + i[1::2, 1::2])
    got = ward2003._downsample(img)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    wide = img.astype(np.float64)
    assert ward2003._downsample(wide).dtype == np.float64


@pytest.fixture(scope="module")
def memorial_greys():
    """Debevec's 16 Memorial frames (full size) as grey images, with their times."""
    from pipeline.io import match_exposure_list, read_codes, read_exposure_list
    from tests.support import shared_dir

    root = shared_dir("memorial")
    files = sorted(root.glob("*.png"))
    times = match_exposure_list(read_exposure_list(root / "memorial.hdr_image_list.txt"), files)
    return [read_codes(f)[0].mean(axis=2, dtype=np.float32) for f in files], list(times)


def test_memorial_static_bracket_is_never_resampled(memorial_greys):
    """Real film frames on a tripod (registered to 0.15 px by phase correlation): no
    frame is shifted, the darkest (a few % of unclipped pixels) included."""
    greys, times = memorial_greys
    a = estimate_shifts([g[20:-20, 20:-20] for g in greys], 8, times=times)
    assert not a.detected, a.shifts


def test_memorial_translated_by_hand_is_registered_frame_by_frame(memorial_greys):
    """Each real frame cropped at its own offset (up to 12 px): every frame that shares
    a band of unclipped pixels with another (down to 1/16 s here) gets its offset back;
    the darker ones, with too few, take the offset of the nearest registered frame."""
    greys, times = memorial_greys
    rng = np.random.default_rng(0)
    true = [tuple(int(v) for v in s) for s in rng.integers(-12, 13, (16, 2))]
    true[8] = (0, 0)
    h, w = greys[0].shape[0] - 40, greys[0].shape[1] - 40
    crops = [
        g[20 + dy : 20 + dy + h, 20 + dx : 20 + dx + w]
        for g, (dy, dx) in zip(greys, true, strict=True)
    ]
    a = estimate_shifts(crops, 8, times=times)
    measured = [j for j in range(16) if times[j] >= 1 / 16]
    for j in measured:
        assert np.hypot(a.shifts[j][0] - true[j][0], a.shifts[j][1] - true[j][1]) < 0.4, j
    for j in set(range(16)) - set(measured):
        assert a.shifts[j] == a.shifts[9], (j, a.shifts[j])


@pytest.mark.parametrize("k", [0, 1, 2, 3])
@pytest.mark.parametrize("shape", [(37, 53, 3), (64, 40, 3), (33, 70, 4)])
def test_downsampled_grey_in_one_pass_gives_the_bits_of_grey_then_halving(k, shape):
    from pipeline.align import ward2003
    from pipeline.merge import ArraySource, _kernels
    from pipeline.merge.bracket import _grey

    rng = np.random.default_rng(k)
    frame = rng.integers(0, 256, shape).astype(np.uint8)
    want = _grey(ArraySource(frame))
    for _ in range(k):
        want = ward2003._downsample(want)
    chans = tuple(frame[..., c] for c in range(shape[2] if shape[2] == 4 else 3))
    got = np.empty((shape[0] >> k, shape[1] >> k), np.float32)
    _kernels.grey_downsampled(chans, k, got)
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))


def test_merge_alignment_from_one_pass_equals_estimate_shifts_on_full_greys():
    """merge() registers from grey images made in one pass at the search scale; the
    shifts are those estimate_shifts finds from full-size grey images (search on a 4x
    downsampled copy, refinement on the central crop)."""
    import cv2

    from pipeline.merge import ArraySource
    from pipeline.merge.bracket import _align, _grey

    rng = np.random.default_rng(2)
    h, w = 1700, 2400  # 4 MP: searched at half size
    field = cv2.resize(rng.random((h // 16, w // 16, 3)).astype(np.float32), (w + 40, h + 40))
    times = [1 / 4, 1 / 2, 1.0]
    shifts = [(3, -5), (0, 0), (-4, 2)]
    frames = []
    for (dy, dx), t in zip(shifts, times, strict=True):
        crop = field[20 + dy : 20 + dy + h, 20 + dx : 20 + dx + w]
        frames.append(np.clip(crop * 255 * t * 1.5, 0, 255).astype(np.uint8))
    sources = [ArraySource(f) for f in frames]
    got = _align(sources, 1, np.array(times))
    want = estimate_shifts([_grey(s) for s in sources], 1, times=times)
    assert got.shifts == want.shifts and got.detected
    for (dy, dx), (gy, gx) in zip(shifts, got.shifts, strict=True):
        assert abs(gy - dy) <= 0.6 and abs(gx - dx) <= 0.6
