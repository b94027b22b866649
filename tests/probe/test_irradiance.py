"""Irradiance: white furnace, SH9 projection, SH9 against brute-force cosine convolution."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.panorama import brute_force_irradiance, irradiance_map, sh9_coefficients
from pipeline.panorama import conventions as cv
from pipeline.panorama import ramamoorthi2001 as rh
from pipeline.panorama.irradiance import split_lights
from tests.probe.outdoor_sky import OutdoorSky
from tests.probe.simprobe import room_latlong, sky


@pytest.mark.parametrize("kind", ["latlong", "cube", "angular", "ball"])
def test_white_furnace(kind):
    size = {"latlong": (64, 32), "cube": 16, "angular": 64, "ball": 64}[kind]
    _d, valid = cv.map_directions(kind, size)
    ones = np.ones((*valid.shape, 3), np.float32)
    for method in ("sh9", "sh9-lights"):
        e = irradiance_map(ones, kind, size=(32, 16), method=method)
        assert np.abs(e - np.pi).max() < 1e-4
    if kind == "latlong":
        coeffs = sh9_coefficients(ones)
        # R&H's Y00 = 0.282095 (rounded 1 / sqrt(4 pi)), integrated exactly over 4 pi
        assert coeffs[0, 0] == pytest.approx(0.282095 * 4 * np.pi, rel=1e-12)
        assert np.abs(coeffs[1:]).max() < 1e-12


def test_projection_recovers_basis_functions():
    """A map equal to one basis function projects onto that coefficient only."""
    d = cv.latlong_directions(512, 256, dtype=np.float64)
    basis = rh.sh9_basis(d)
    for k in range(9):
        c = sh9_coefficients(basis[..., k : k + 1])
        expect = np.zeros(9)
        expect[k] = 1.0
        np.testing.assert_allclose(c[:, 0], expect, atol=2e-4)


def test_eq13_equals_band_form_and_matrix_form():
    rng = np.random.default_rng(0)
    coeffs = rng.normal(size=(9, 2))
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # E = sum_l A_l L_lm Y_lm(n), A = (pi, 2 pi / 3, pi / 4)
    a = np.array([np.pi] + [2 * np.pi / 3] * 3 + [np.pi / 4] * 5)
    band = rh.sh9_basis(n) @ (a[:, None] * coeffs)
    np.testing.assert_allclose(rh.irradiance(coeffs, n), band, rtol=2e-5, atol=2e-5)
    M = rh.irradiance_matrix(coeffs)
    nh = np.concatenate([n, np.ones((50, 1))], 1)
    quad = np.einsum("ni,cij,nj->nc", nh, M, nh)
    np.testing.assert_allclose(quad, band, rtol=2e-5, atol=2e-5)


def test_brute_force_is_exact_for_a_linear_map():
    # L = 1 + y gives E(n) = pi + (2 pi / 3) n_y exactly
    d = cv.latlong_directions(512, 256, dtype=np.float64)
    env = (1.0 + d[..., 1:2]).astype(np.float32)
    n = cv.latlong_directions(16, 8, dtype=np.float64)
    e = brute_force_irradiance(env, n, max_source=256)[..., 0]
    np.testing.assert_allclose(e, np.pi + 2 * np.pi / 3 * n[..., 1], rtol=2e-3)


def _compare(env: np.ndarray, method: str) -> tuple[float, float]:
    n = cv.latlong_directions(32, 16, dtype=np.float64)
    ref = brute_force_irradiance(env, n, max_source=128)
    est = irradiance_map(env, size=(32, 16), method=method)
    rel = np.abs(est - ref) / ref
    return float(rel.mean()), float(rel.max())


@pytest.fixture(scope="module")
def sky_map():
    return sky().latlong(512, 256)


def test_sh9_against_brute_force_on_sky(sky_map):
    mean, worst = _compare(sky_map, "sh9-lights")
    assert mean <= 0.01
    assert worst <= 0.05
    # the default method is the one that meets the goal
    np.testing.assert_array_equal(
        irradiance_map(sky_map, size=(32, 16)),
        irradiance_map(sky_map, size=(32, 16), method="sh9-lights"),
    )
    # plain SH9 cannot hold the sun: its ringing is the documented failure
    mean9, _worst9 = _compare(sky_map, "sh9")
    assert mean9 > 0.02


def test_sh9_against_brute_force_on_measured_looking_room():
    room = room_latlong(512)
    mean, worst = _compare(room, "sh9-lights")
    assert mean <= 0.01
    assert worst <= 0.05
    # plain SH9 on a lamp-lit room: the same documented ringing
    mean9, _ = _compare(room, "sh9")
    assert mean9 > 0.02


@pytest.mark.parametrize(
    ("sun_elevation", "turbidity", "albedo"),
    [
        (40.0, 2.5, (0.05, 0.3)),  # grass and paths in the afternoon
        (15.0, 3.0, (0.03, 0.1)),  # low sun over dark ground: the sky is all "lights"
        (60.0, 2.0, (0.02, 0.08)),  # high sun over asphalt
        (25.0, 6.0, (0.05, 0.15)),  # hazy
    ],
)
def test_sh9_lights_on_an_analytic_outdoor_panorama(sun_elevation, turbidity, albedo):
    """Perez/Preetham sky, a real-size sun, a skyline and textured ground (no simulator)."""
    env = OutdoorSky(sun_elevation, 130.0, turbidity=turbidity, ground_albedo=albedo)
    env = env.latlong(512, 256)
    n = cv.latlong_directions(64, 32, dtype=np.float64)
    ref = brute_force_irradiance(env, n, max_source=256)
    rel = np.abs(irradiance_map(env, size=(64, 32)) - ref) / ref
    assert rel.mean() <= 0.01
    assert rel.max() <= 0.05
    # nine coefficients alone are far off on every one of them
    rel9 = np.abs(irradiance_map(env, size=(64, 32), method="sh9") - ref) / ref
    assert rel9.mean() > 0.05
    # the lights are few whatever the sky: the brightest MAX_LIGHTS pixels at most
    _, dirs, _ = split_lights(env)
    assert 0 < len(dirs) <= 1024


def test_split_lights_conserves_energy(sky_map):
    ambient, dirs, flux = split_lights(sky_map)
    om = cv.latlong_solid_angles(512, 256)[:, None, None]
    total = (sky_map.astype(np.float64) * om).sum(axis=(0, 1))
    parts = (ambient.astype(np.float64) * om).sum(axis=(0, 1)) + flux.sum(axis=0)
    np.testing.assert_allclose(parts, total, rtol=1e-5)
    sun = np.asarray(sky().sun_direction)
    assert len(dirs) > 0
    assert np.degrees(np.arccos(np.clip(dirs @ sun, -1, 1))).min() < 1.0
    # with a cap on their number the lights are the brightest pixels, energy still kept
    few_amb, few_dirs, few_flux = split_lights(sky_map, threshold=0.5, max_lights=100)
    assert len(few_dirs) <= 100
    parts = (few_amb.astype(np.float64) * om).sum(axis=(0, 1)) + few_flux.sum(axis=0)
    np.testing.assert_allclose(parts, total, rtol=1e-5)


def test_irradiance_outputs_cube_and_bad_method():
    ones = np.ones((32, 64, 3), np.float32)
    cube = irradiance_map(ones, out_kind="cube", size=8, out_layout="cross-h")
    assert cube.shape == (24, 32, 3)
    with pytest.raises(ValueError, match="irradiance method"):
        irradiance_map(ones, method="sh16")
