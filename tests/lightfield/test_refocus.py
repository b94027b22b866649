import numpy as np
import pytest

from pipeline.lightfield import (
    CameraGeometry,
    LightField,
    LightFieldError,
    LightFieldOptionError,
    choose_method,
    estimate_alpha_range,
    focal_stack,
    fourier_slice_stack,
    from_array,
    refocus,
    shift_add_stack,
)
from pipeline.lightfield._geometry import plan_views
from pipeline.lightfield.cost import Costs, measured_costs, predict, work
from tests.lightfield.synthetic import (
    grid_offsets,
    plane_lightfield,
    psnr,
    render,
    texture_spectrum,
)

METHODS = ["shift-add", "fourier-slice"]


@pytest.fixture(scope="module")
def plane():
    """5 x 5 views of one band-limited plane at a fractional disparity."""
    views, pos, centre = plane_lightfield(5, 40, 48, alpha_true=0.63, seed=3)
    return from_array(views, pos), centre


def _interior(shape, margin):
    mask = np.zeros(shape[:2], bool)
    mask[margin:-margin, margin:-margin] = True
    return mask


@pytest.mark.parametrize("method", METHODS)
def test_refocus_at_true_alpha_recovers_centre_view(plane, method):
    lf, centre = plane
    result = refocus(lf, alpha=0.63, method=method)
    assert result.method == method
    assert result.image.shape == centre.shape and result.image.dtype == np.float32
    mask = _interior(centre.shape, 6)
    assert np.all(result.confidence[mask] == 1.0)
    floor = {"shift-add": 45.0, "fourier-slice": 60.0}[method]
    assert psnr(result.image, centre, mask) > floor
    # out of focus it is not the centre view
    assert psnr(refocus(lf, alpha=0.0, method=method).image, centre, mask) < 30


def test_methods_agree_on_a_stack(plane):
    lf, _ = plane
    alphas = np.linspace(-0.5, 1.2, 5)
    a = shift_add_stack(lf.views, lf.offsets, lf.aperture_weights(), alphas, order=5)
    b = fourier_slice_stack(lf.views, lf.offsets, lf.aperture_weights(), alphas)
    mask = _interior(a.shape[1:], 8)
    for d in range(len(alphas)):
        assert psnr(a[d], b[d], mask) > 50


@pytest.mark.parametrize(
    ("method", "order", "floor"),
    [("shift-add", 3, 0.96), ("shift-add", 5, 0.99), ("fourier-slice", 3, 0.995)],
)
def test_half_pixel_shift_does_not_blur_unevenly(method, order, floor):
    """A 0.25 cycle/px wave shifted by +-0.5 px. Bilinear keeps cos(pi f) = 0.71 of it
    (|1 - 2t| at Nyquist: nothing); the splines and Fourier shifts keep nearly all."""
    h, w = 8, 64
    x = np.arange(w)
    f = 0.25

    def wave(shift):
        return np.broadcast_to(np.cos(2 * np.pi * f * (x - shift)), (h, w))[..., None]

    # view u = -0.5 holds the wave moved by +0.5 px; refocus at alpha = 1 undoes +-0.5 px
    views = np.stack([wave(0.5), wave(-0.5)])[None].astype(np.float32)
    lf = LightField(views, np.array([[[-0.5, 0.0], [0.5, 0.0]]]))
    truth = wave(0.0)[:, 16:-16, 0]
    out = refocus(lf, alpha=1.0, method=method, order=order).image[:, 16:-16, 0]
    gain = np.abs(out).max() / np.abs(truth).max()
    bilinear = abs(np.cos(np.pi * f))
    assert floor <= gain <= 1.005
    assert gain > bilinear + 0.25
    np.testing.assert_allclose(out, truth * gain, atol=2e-3)


def _grid_plan(n, depths, shift=1.0):
    off = np.stack(np.meshgrid(np.arange(n) - (n - 1) / 2, np.arange(n) - (n - 1) / 2), -1)
    return plan_views(off, np.full((n, n), 1.0 / n**2), np.linspace(-shift, shift, depths))


def test_choose_method_by_the_cost_model():
    big = _grid_plan(9, 32)
    shape = (256, 256, 3)
    # asked for: runs as asked, says so
    asked = choose_method(big, shape, "shift-add")
    assert asked.method == "shift-add" and "as asked" in asked.reason
    assert asked.predicted_seconds is None
    with pytest.raises(LightFieldOptionError, match="unknown refocus method"):
        choose_method(big, shape, "bilinear")
    # auto follows the unit costs: whichever predicts less runs, and the reason says why
    cheap_fft = Costs(1e-8, 1e-9, 1e-12, 1e-12)
    cheap_taps = Costs(1e-12, 1e-12, 1e-8, 1e-8)
    for costs, expect in ((cheap_fft, "fourier-slice"), (cheap_taps, "shift-add")):
        choice = choose_method(big, shape, costs=costs)
        assert choice.method == expect
        p = choice.predicted_seconds
        assert p[expect] == min(p.values())
        assert choice.reason.startswith(f"auto: {expect}, predicted")
    # the work grows with depths, views and pixels
    w_small = work(_grid_plan(5, 8), 64, 64, 3)
    w_big = work(big, 256, 256, 3)
    for name in ("shift-add", "fourier-slice"):
        assert all(b > s for b, s in zip(w_big[name], w_small[name], strict=True))
    # a tiny job takes shift-add without timing anything
    tiny = choose_method(_grid_plan(3, 2), (32, 32, 3))
    assert tiny.method == "shift-add" and "small job" in tiny.reason


def test_measured_costs_are_positive_and_predict_both_methods():
    costs = measured_costs()
    assert all(v >= 0 for v in costs.as_dict().values())
    assert costs.shift_add_per_depth > 0 and costs.fourier_per_depth > 0
    few, many = (predict(_grid_plan(9, d), 128, 128, 3) for d in (4, 64))
    for name in ("shift-add", "fourier-slice"):
        assert many[name] > few[name] > 0


def test_focal_stack_reports_method_and_alphas(plane):
    lf, _ = plane
    few = focal_stack(lf, alphas=[0.1, 0.5])
    assert few.method == "shift-add" and len(few) == 2
    assert few.method_reason
    many = focal_stack(lf, n=8, alpha_range=(1.0, -0.5), method="fourier-slice")
    assert many.method == "fourier-slice" and many.method_reason == "fourier-slice as asked"
    np.testing.assert_allclose(many.alphas, np.linspace(-0.5, 1.0, 8))
    assert many.images.shape == (8, 40, 48, 3)
    assert many.confidence.shape == (8, 40, 48)
    assert many.depths_mm is None  # no geometry


def test_aperture_radius_and_mask(plane):
    lf, _ = plane
    # radius 0 about the centre: the centre view alone, whatever alpha
    only = refocus(lf, alpha=3.7, aperture=0.0)
    np.testing.assert_allclose(only.image, lf.views[2, 2], atol=1e-5)
    assert int((only.weights > 0).sum()) == 1
    # radius 1: the centre and its 4 neighbours (the diagonal ones are sqrt(2) away)
    assert int((refocus(lf, alpha=0.2, aperture=1.0).weights > 0).sum()) == 5
    mask = np.zeros((5, 5))
    mask[2, :] = 1
    row = refocus(lf, alpha=0.63, aperture=mask)
    np.testing.assert_allclose(row.weights.sum(axis=1)[2], 1.0)
    # a single row refocused at alpha 0.63: still the centre view
    assert psnr(row.image, lf.views[2, 2], _interior((40, 48), 6)) > 45


@pytest.mark.parametrize(
    "aperture",
    [-1.0, np.nan, np.zeros((5, 5)), np.ones((4, 5)), -np.ones((5, 5)), np.full((5, 5), np.inf)],
)
def test_bad_apertures(plane, aperture):
    lf, _ = plane
    with pytest.raises(LightFieldOptionError):
        refocus(lf, alpha=0.1, aperture=aperture)


def test_aperture_between_views_holds_none():
    lf = from_array(np.ones((2, 2, 4, 4, 1), np.float32))
    with pytest.raises(LightFieldOptionError, match="holds no view"):
        lf.aperture_weights(0.1)


def test_metric_depth_needs_geometry_and_mm(plane):
    lf, _ = plane
    with pytest.raises(LightFieldOptionError, match="geometry"):
        refocus(lf, depth_mm=1000.0)
    geo = CameraGeometry(focal_length_mm=50.0, pixel_pitch_mm=0.01)  # f = 5000 px
    metric = LightField(lf.views, lf.positions, units="mm", geometry=geo)
    result = refocus(metric, depth_mm=5000.0 / 0.63)
    assert result.alpha == pytest.approx(0.63)
    assert result.depth_mm == pytest.approx(5000.0 / 0.63)
    with pytest.raises(LightFieldOptionError, match="positive"):
        refocus(metric, depth_mm=-5.0)
    stack = focal_stack(metric, n=4, depth_range_mm=(4000.0, 16000.0))
    np.testing.assert_allclose(stack.depths_mm[[0, -1]], [16000.0, 4000.0])
    assert geo.depth_for_alpha(0.0) == np.inf


def test_exactly_one_depth_parameter(plane):
    lf, _ = plane
    with pytest.raises(LightFieldOptionError, match="exactly one"):
        refocus(lf)
    with pytest.raises(LightFieldOptionError, match="exactly one"):
        refocus(lf, alpha=0.1, depth_mm=100.0)
    with pytest.raises(LightFieldOptionError, match="one alpha"):
        refocus(lf, alpha=[0.1, 0.2])
    with pytest.raises(LightFieldOptionError, match="finite"):
        focal_stack(lf, alphas=[0.1, np.nan])
    with pytest.raises(LightFieldOptionError, match="n must be"):
        focal_stack(lf, n=0, alpha_range=(0, 1))


def test_hdr_range_and_linearity(plane):
    """HDR radiance goes through untouched: refocus is linear, nothing clips or normalises."""
    lf, _ = plane
    spot = np.zeros_like(lf.views)
    spot[:, :, 18:22, 20:26] = 1.0
    hdr = LightField(lf.views * 1e-3 + spot * 1e5, lf.positions)
    for method in METHODS:
        base = refocus(lf, alpha=0.63, method=method).image.astype(np.float64)
        lamp = refocus(LightField(spot, lf.positions), alpha=0.63, method=method).image
        big = refocus(hdr, alpha=0.63, method=method).image
        assert np.isfinite(big).all()
        expect = base * 1e-3 + lamp.astype(np.float64) * 1e5
        np.testing.assert_allclose(big, expect, rtol=1e-4, atol=1e5 * 1e-6)
        # the lamp's energy is conserved by the shifts
        assert big.sum(dtype=np.float64) == pytest.approx(expect.sum(), rel=1e-5)


def test_constant_light_field_stays_constant_even_at_borders():
    views = np.full((3, 3, 20, 24, 3), 7.5, np.float32)
    lf = from_array(views)
    for method in METHODS:
        out = refocus(lf, alpha=2.5, method=method)
        np.testing.assert_allclose(out.image, 7.5, rtol=1e-5)
        # border pixels sampled outside some views: coverage < 1 there, 1 inside
        assert out.confidence.min() < 1.0 and out.confidence[8:-8, 8:-8].min() == 1.0


def test_jittered_positions_fall_back_exactly():
    """Positions off a rectilinear grid: both methods still agree with the exact shifts."""
    h, w = 32, 40
    spec, period = texture_spectrum(h, w, seed=5)
    rng = np.random.default_rng(1)
    pos = grid_offsets(3) + rng.normal(0, 0.1, (3, 3, 2))
    alpha = 0.8
    views = np.empty((3, 3, h, w, 3), np.float32)
    for r in range(3):
        for c in range(3):
            u, v = pos[r, c] - pos.reshape(-1, 2).mean(axis=0)
            views[r, c] = render(spec, period, (-alpha * v, -alpha * u), h, w)
    lf = LightField(views, pos)
    truth = render(spec, period, (0.0, 0.0), h, w)
    mask = _interior((h, w), 6)
    for method, floor in (("shift-add", 40.0), ("fourier-slice", 55.0)):
        assert psnr(refocus(lf, alpha=alpha, method=method).image, truth, mask) > floor


def test_single_view_and_gray_views():
    one = from_array(np.random.default_rng(0).random((1, 1, 6, 7), dtype=np.float32))
    assert one.image_shape == (6, 7, 1)
    for method in METHODS:
        np.testing.assert_allclose(
            refocus(one, alpha=5.0, method=method).image, one.views[0, 0], atol=1e-5
        )
    with pytest.raises(LightFieldOptionError, match="one view"):
        estimate_alpha_range(one)


def test_bad_views_and_positions():
    good = np.zeros((2, 2, 4, 4, 3), np.float32)
    bad = good.copy()
    bad[1, 0, 2, 2, 1] = np.nan
    with pytest.raises(LightFieldError, match=r"NaN or Inf.*\(1, 0\)"):
        from_array(bad)
    with pytest.raises(LightFieldError, match="shape"):
        from_array(np.zeros((4, 4, 3)))
    with pytest.raises(LightFieldError, match="positions must have shape"):
        LightField(good, np.zeros((2, 3, 2)))
    with pytest.raises(LightFieldError, match="NaN"):
        LightField(good, np.full((2, 2, 2), np.nan))
    with pytest.raises(LightFieldOptionError, match="units"):
        LightField(good, np.zeros((2, 2, 2)), units="inch")
    with pytest.raises(LightFieldOptionError, match="positive"):
        CameraGeometry(focal_length_mm=0.0, pixel_pitch_mm=0.01)


def test_views_are_not_copied():
    views = np.zeros((2, 2, 4, 4, 3), np.float32)
    lf = from_array(views)
    assert np.shares_memory(lf.views, views)


def test_estimate_alpha_range_brackets_the_truth():
    views, pos, _ = plane_lightfield(3, 96, 96, alpha_true=1.4, seed=9)
    lo, hi = estimate_alpha_range(from_array(views, pos))
    assert lo < 1.4 < hi
    assert hi - lo < 4.0
    flat = from_array(np.ones((3, 3, 64, 64, 3), np.float32))
    with pytest.raises(LightFieldOptionError, match="could not estimate"):
        estimate_alpha_range(flat)


def test_costs_are_timed_once_per_machine_and_read_back(tmp_path, monkeypatch):
    """The method choice must not change between runs (same bits), so costs are kept."""
    import json

    from pipeline.lightfield import cost

    monkeypatch.setenv("HDRIG_CACHE_DIR", str(tmp_path))
    cost.measured_costs.cache_clear()
    try:
        first = cost.measured_costs()
        path = cost.costs_file()
        assert path.parent == tmp_path and json.loads(path.read_text()) == first.as_dict()
        kept = Costs(1e-9, 2e-9, 3e-9, 4e-9)  # what another process wrote first
        path.write_text(json.dumps(kept.as_dict()))
        cost.measured_costs.cache_clear()
        assert cost.measured_costs() == kept
        path.write_text("{not json")  # a damaged file is timed again, never fatal
        cost.measured_costs.cache_clear()
        assert cost.measured_costs().shift_add_per_depth > 0
        assert json.loads(path.read_text())  # and the file is whole again
    finally:
        cost.measured_costs.cache_clear()
