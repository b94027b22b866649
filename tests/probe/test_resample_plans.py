"""Cached read plans of the resampler: reuse, invalidation, bounds, seams, goldens."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.panorama import ConventionError, SourceMap, convert, map_directions
from pipeline.panorama import conventions as cv
from pipeline.panorama import resample as rs
from tests.probe.test_conventions import BALL_GOLDEN, CUBE_GOLDEN, LATLONG_GOLDEN
from tests.probe.test_resample import smooth_env

SIZES = {"latlong": (128, 64), "cube": 32, "angular": 64, "ball": 64}
KINDS = tuple(SIZES)


@pytest.fixture(autouse=True)
def _fresh_cache():
    rs.clear_plan_cache()
    yield
    rs.clear_plan_cache()


def _source(kind, size=None):
    d, _ = map_directions(kind, size or SIZES[kind])
    return smooth_env(d)


@pytest.mark.parametrize("filter_", ["bilinear", "area"])
def test_cached_plan_gives_identical_results(filter_):
    src = _source("latlong")
    first = convert(src, "latlong", "cube", 24, filter=filter_)
    assert rs.plan_cache_info()["plans"] == 1
    again = convert(src, "latlong", "cube", 24, filter=filter_)
    assert rs.plan_cache_info()["plans"] == 1  # reused, not recomputed
    np.testing.assert_array_equal(again, first)
    # another map of the same size reuses the plan and gets its own values
    other = convert(src * np.float32(2.0), "latlong", "cube", 24, filter=filter_)
    np.testing.assert_allclose(other, 2.0 * first, rtol=1e-6)
    rs.clear_plan_cache()
    np.testing.assert_array_equal(convert(src, "latlong", "cube", 24, filter=filter_), first)


def test_cache_invalidates_for_another_size():
    src = _source("latlong")
    small = convert(src, "latlong", "cube", 16, filter="bilinear")
    large = convert(src, "latlong", "cube", 40, filter="bilinear")
    assert small.shape == (6, 16, 16, 3) and large.shape == (6, 40, 40, 3)
    # a source of another size with the same target gets its own plan
    src2 = _source("latlong", (96, 48))
    out2 = convert(src2, "latlong", "cube", 16, filter="bilinear")
    assert rs.plan_cache_info()["plans"] == 3
    for out, n in ((small, 16), (large, 40), (out2, 16)):
        truth = smooth_env(cv.cube_directions(n))
        assert (np.abs(out - truth) / truth).max() < 0.05
    # and the filter is part of the key
    convert(src, "latlong", "cube", 16, filter="area")
    assert rs.plan_cache_info()["plans"] == 4


def test_cache_is_bounded_by_count_and_bytes(monkeypatch):
    src = _source("latlong")
    monkeypatch.setattr(rs, "PLAN_CACHE_SIZE", 2)
    for n in (8, 12, 16):
        convert(src, "latlong", "cube", n, filter="bilinear")
    info = rs.plan_cache_info()
    assert info["plans"] == 2
    assert info["bytes"] >= 8 * 6 * (12 * 12 + 16 * 16)  # two float maps per texel
    monkeypatch.setattr(rs, "PLAN_CACHE_BYTES", 1)
    newest = convert(src, "latlong", "cube", 20, filter="bilinear")
    assert rs.plan_cache_info()["plans"] == 1  # the newest plan is always kept
    np.testing.assert_array_equal(convert(src, "latlong", "cube", 20, filter="bilinear"), newest)


@pytest.mark.parametrize("src", KINDS)
@pytest.mark.parametrize("dst", KINDS)
@pytest.mark.parametrize("filter_", ["bilinear", "area"])
def test_constant_map_stays_constant_at_seams_and_poles(src, dst, filter_):
    """Every read is a convex blend: a constant HDR map comes out the same constant,
    across cube seams, the lat-long wrap and poles and disc rims (also when shrinking)."""
    shape = map_directions(src, SIZES[src])[0].shape[:-1]
    value = np.float32(37000.5)
    image = np.full((*shape, 3), value, np.float32)
    for size in (SIZES[dst], _shrunk(dst)):
        out = convert(image, src, dst, size, filter=filter_)
        _, valid = map_directions(dst, size)
        np.testing.assert_allclose(out[valid], value, rtol=2e-6)
        assert np.all(out[~valid] == 0)


def _shrunk(kind):
    size = SIZES[kind]
    return (size[0] // 4, size[1] // 4) if isinstance(size, tuple) else size // 4


def _spot(d, centre, k=400.0):
    """A narrow bright spot around ``centre`` on a dim floor."""
    c = np.asarray(centre, np.float64) / np.linalg.norm(centre)
    dot = np.asarray(d, np.float64) @ c
    v = 0.01 + np.exp(k * (dot - 1.0))
    return np.repeat(v[..., None], 3, -1).astype(np.float32)


def _golden_cases():
    for d, (face, s, t) in CUBE_GOLDEN:
        yield d, "cube", (face, s, t)
    for d, (u, v) in LATLONG_GOLDEN:
        if u is not None:
            yield d, "latlong", (u, v)
    for d, ball, angular in BALL_GOLDEN:
        if d[2] > -0.5:  # the rim point -Z is the whole circle
            yield d, "ball", ball
            yield d, "angular", angular


@pytest.mark.parametrize(("d", "dst", "where"), list(_golden_cases()))
@pytest.mark.parametrize("src", ["latlong", "cube"])
def test_known_direction_lands_where_the_goldens_say(d, dst, where, src):
    """A spot at a golden direction, converted, peaks at the golden map position."""
    size = {"latlong": (256, 128), "cube": 64, "ball": 128, "angular": 128}
    image = _spot(map_directions(src, size[src])[0], d)
    out = convert(image, src, dst, size[dst], filter="bilinear")[..., 0]
    peak = np.unravel_index(np.argmax(out), out.shape)
    if dst == "cube":
        n = size["cube"]
        face, s, t = where
        assert peak[0] == face
        assert abs((peak[2] + 0.5) / n - s) <= 1.0 / n
        assert abs((peak[1] + 0.5) / n - t) <= 1.0 / n
    elif dst == "latlong":
        w, h = size["latlong"]
        u, v = where
        du = abs((peak[1] + 0.5) / w - u)
        assert min(du, 1.0 - du) <= 1.0 / w
        assert abs((peak[0] + 0.5) / h - v) <= 1.0 / h
    else:
        s = size[dst]
        a, b = where
        assert abs(2.0 * (peak[1] + 0.5) / s - 1.0 - a) <= 2.0 / s
        assert abs(1.0 - 2.0 * (peak[0] + 0.5) / s - b) <= 2.0 / s


def test_large_cube_faces_are_laid_out_for_opencv(monkeypatch):
    """Faces too many to stack six high (OpenCV reads < 32767 rows) go three or two per
    column and read the same values; past two per column it is a clear error."""
    cube = _source("cube")
    ll = _source("latlong")
    want_from = convert(cube, "cube", "latlong", (128, 64), filter="area")
    want_to = convert(ll, "latlong", "cube", 32, filter="area")
    rs.clear_plan_cache()
    monkeypatch.setattr(rs, "_SHRT", 100)  # 6 x 32 rows no longer fit; 3 x 32 do
    src = SourceMap(cube, "cube")
    assert src.base(0).shape[:2] == (96, 64)
    np.testing.assert_allclose(
        rs.resample(src, "latlong", (128, 64)), want_from, rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(
        convert(ll, "latlong", "cube", 32, filter="area"), want_to, rtol=1e-5, atol=1e-6
    )
    with pytest.raises(ConventionError, match="exceed"):
        SourceMap(np.zeros((6, 64, 64, 3), np.float32), "cube")


def test_huge_finite_values_are_kept():
    """Values whose sum overflows float32 are finite HDR, not NaN: nothing is zeroed."""
    image = np.full((64, 128, 3), 3.0e38, np.float32)
    image[10, 10] = np.nan
    out = convert(image, "latlong", "cube", 16, filter="bilinear")
    assert np.isfinite(out).all()
    assert out.max() == pytest.approx(3.0e38, rel=1e-5)


def test_planar_cube_directions_match():
    for n in (1, 5, 16):
        d = cv.cube_directions(n)
        for i, c in enumerate(cv.cube_directions_planar(n)):
            np.testing.assert_array_equal(c, d[..., i])


@pytest.mark.parametrize(
    ("src", "dst", "size"),
    [
        ("cube", "latlong", (128, 64)),  # a mild shrink at the face corners: base + patch
        ("latlong", "cube", 4),  # an 8x shrink everywhere: no base level
        ("latlong", "ball", 48),
        ("angular", "latlong", (96, 48)),
    ],
)
def test_base_level_plan_equals_the_summed_plan(monkeypatch, src, dst, size):
    """Reading every pixel at one level and patching the rest changes no value."""
    rng = np.random.default_rng(5)
    image = _source(src) * rng.uniform(0.5, 2.0, (*np.shape(_source(src))[:-1], 1))
    image = image.astype(np.float32)
    fast = convert(image, src, dst, size)
    rs.clear_plan_cache()
    monkeypatch.setattr(rs, "BASE_LEVEL_SHARE", 2.0)  # never: every pixel scattered
    summed = convert(image, src, dst, size)
    np.testing.assert_allclose(fast, summed, rtol=2e-6, atol=1e-6)
    if (src, dst) == ("cube", "latlong"):
        monkeypatch.setattr(rs, "BASE_LEVEL_SHARE", 0.5)
        rs.clear_plan_cache()
        plan, _ = rs._plan_for(SourceMap(image, "cube"), dst, size, "area")
        assert plan[0].mode == "set" and plan[0].index is None
        assert {s.mode for s in plan[1:]} == {"mix"}  # only the corners blend a level up
        assert 0 < sum(s.index.size for s in plan[1:]) < 0.2 * 128 * 64


def test_stacked_cube_halving_equals_per_face_halving():
    rng = np.random.default_rng(6)
    faces = rng.random((6, 16, 16, 3)).astype(np.float32)
    source = SourceMap(faces, "cube")
    level1 = source.base(1).reshape(6, 8, 8, 3)
    for k in range(6):
        np.testing.assert_allclose(level1[k], rs._halve(faces[k], (8, 8)), rtol=1e-6)
    # an odd face size halves face by face (no 2 x 2 box may straddle two faces)
    odd = SourceMap(rng.random((6, 15, 15, 3)).astype(np.float32), "cube")
    assert odd.base(1).shape == (6 * 7, 7, 3)
