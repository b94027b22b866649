"""Resampling between lat-long, cube, angular and ball maps against analytic truth."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.panorama import ConventionError, SourceMap, convert, map_directions
from pipeline.panorama import conventions as cv
from pipeline.panorama.resample import resample


def smooth_env(d: np.ndarray) -> np.ndarray:
    """A smooth HDR environment (three channels, range ~1..e^3)."""
    d = np.asarray(d, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack(
        [1.5 + np.sin(3 * x) * np.cos(2 * y), 1.2 + 0.8 * z * x, np.exp(1.5 * y + 1.5)], -1
    ).astype(np.float32)


def busy_env(d: np.ndarray, freq: float = 60.0) -> np.ndarray:
    """High angular frequency pattern (aliases when point-sampled on a small map)."""
    d = np.asarray(d, np.float64)
    v = 1.0 + 0.9 * np.sin(freq * d[..., 0]) * np.sin(freq * d[..., 1]) * np.sin(freq * d[..., 2])
    return np.repeat(v[..., None], 3, -1).astype(np.float32)


SIZES = {"latlong": (256, 128), "cube": 64, "angular": 128, "ball": 128}


def _source(kind: str) -> np.ndarray:
    d, _ = map_directions(kind, SIZES[kind])
    return smooth_env(d)


@pytest.mark.parametrize("src", ["latlong", "cube", "angular", "ball"])
@pytest.mark.parametrize("dst", ["latlong", "cube", "angular", "ball"])
def test_every_conversion_matches_truth(src, dst):
    out = convert(_source(src), src, dst, SIZES[dst], filter="bilinear")
    d, valid = map_directions(dst, SIZES[dst])
    assert out.dtype == np.float32
    assert out.shape[:-1] == valid.shape
    truth = smooth_env(d)
    rel = np.abs(out - truth) / truth
    if src == "ball":
        # the ball's rim compresses -Z to nothing: judge it away from the rim
        keep = valid & (d[..., 2] > -0.7)
    elif dst in ("ball", "angular"):
        keep = valid & (d[..., 2] > -0.98)
    else:
        keep = valid
    assert np.percentile(rel[keep], 99) < 0.01
    assert rel[keep].max() < 0.05
    if dst in ("ball", "angular"):
        assert np.all(out[~valid] == 0)


def test_round_trip_latlong_cube_latlong():
    src = _source("latlong")
    cube = convert(src, "latlong", "cube", 96)
    back = convert(cube, "cube", "latlong", (256, 128))
    rel = np.abs(back - src) / src
    assert rel.max() < 0.01


def test_no_seam_or_pole_artifacts():
    """Errors at cube seams and lat-long poles look like errors anywhere else."""
    n = 48
    src = _source("latlong")
    cube = convert(src, "latlong", "cube", n, filter="bilinear")
    truth = smooth_env(cv.cube_directions(n))
    err = np.abs(cube - truth).max(-1) / truth.max(-1)
    edge = np.zeros((n, n), bool)
    edge[[0, -1], :] = edge[:, [0, -1]] = True
    assert err[:, edge].max() < 3 * err[:, ~edge].max() + 1e-4
    # cube -> lat-long: the rows at the poles (and the u = 0 / 1 seam) behave like the rest
    ll = convert(convert(src, "latlong", "cube", 96), "cube", "latlong", (256, 128))
    e2 = np.abs(ll - src).max(-1) / src.max(-1)
    assert e2[[0, -1]].max() < 3 * np.percentile(e2, 99) + 1e-4
    assert e2[:, [0, -1]].max() < 3 * np.percentile(e2, 99) + 1e-4
    # the pole rows of a lat-long built from a cube are uniform (one direction)
    assert np.ptp(ll[0], axis=0).max() / ll[0].mean() < 0.01


def test_area_filter_prevents_aliasing():
    """Shrinking a busy map 8x: the mip area filter follows the area-averaged truth."""
    src = busy_env(cv.latlong_directions(2048, 1024))
    n = 32
    k = 16  # truth: 16 x 16 samples per target texel
    f = (np.arange(n * k) + 0.5) / (n * k)
    ss, tt = np.meshgrid(f, f)
    truth = np.stack(
        [busy_env(cv.cube_to_dir(np.full(ss.shape, i), ss, tt)).reshape(n, k, n, k, 3)
         .mean(axis=(1, 3)) for i in range(6)]
    )  # fmt: skip
    area = convert(src, "latlong", "cube", n, filter="area")
    point = convert(src, "latlong", "cube", n, filter="bilinear")
    e_area = np.abs(area - truth).mean()
    e_point = np.abs(point - truth).mean()
    assert e_area < 0.35 * e_point
    assert e_area < 0.08


def test_identity_sizes_are_not_blurred():
    src = _source("latlong")
    same = convert(src, "latlong", "latlong", (256, 128))
    np.testing.assert_allclose(same, src, rtol=1e-5)
    cube = _source("cube")
    np.testing.assert_allclose(convert(cube, "cube", "cube", 64), cube, rtol=1e-5)


def test_hdr_range_nan_and_layouts():
    src = _source("latlong") * np.float32(1e6)
    src[10, 10] = np.nan
    src[20, 20] = np.inf
    out = convert(src, "latlong", "cube", 32, layout="cross-h")
    assert out.shape == (96, 128, 3)
    assert np.isfinite(out).all()
    assert out.max() > 1e6
    faces = cv.layout_to_faces(out)
    vcross = convert(src, "latlong", "cube", 32, layout="cross-v")
    np.testing.assert_array_equal(cv.layout_to_faces(vcross), faces)
    back = convert(out, "cube", "latlong", (64, 32))
    assert back.shape == (32, 64, 3)
    # a single-channel map stays single-channel
    gray = convert(src[..., :1], "latlong", "angular", 32)
    assert gray.shape == (32, 32, 1)


def test_default_sizes_and_errors():
    src = _source("latlong")
    assert convert(src, "latlong", "cube").shape == (6, 64, 64, 3)
    assert convert(src, "latlong", "ball").shape == (128, 128, 3)
    with pytest.raises(ConventionError, match="square"):
        SourceMap(np.zeros((10, 12, 3)), "ball")
    with pytest.raises(ConventionError, match="map kind"):
        convert(src, "latlong", "fisheye", 8)
    with pytest.raises(ConventionError, match="filter"):
        resample(SourceMap(src, "latlong"), "cube", 8, filter="lanczos")
