"""The CPU reference frame against truths computed here: a white furnace, where things are
in the view, what a mirror at the centre reflects, how a grey ball is metered."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.errors import ConfigError
from rig.viewer import ViewState, default_state, prepare
from rig.viewer import reference as ref
from rig.viewer.state import GREY_CARD
from tests.viewer.conftest import sky_latlong

W, H = 96, 64


def _patch_latlong(direction, colour, width: int = 128, radius_deg: float = 12.0) -> np.ndarray:
    """A dim grey lat-long with one bright patch around ``direction`` (docs/design.md mapping)."""
    h = width // 2
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(h) + 0.5) / h
    phi, theta = (u - 0.5) * 2 * math.pi, v * math.pi
    x = np.sin(theta)[:, None] * np.sin(phi)[None, :]
    y = np.repeat(np.cos(theta)[:, None], width, axis=1)
    z = -np.sin(theta)[:, None] * np.cos(phi)[None, :]
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    img = np.full((h, width, 3), 0.01, np.float32)
    img[(x * d[0] + y * d[1] + z * d[2]) > math.cos(math.radians(radius_deg))] = colour
    return img


def test_white_furnace():
    env = prepare(np.full((32, 64, 3), 0.25, np.float32), source="furnace")
    state = ViewState(ev=0.0, bloom=0.0, op="linear", albedo=0.5)
    rad, regions = ref.scene_radiance(env, state, W, H)
    assert set(np.unique(regions)) == {ref.BACKGROUND, ref.MIRROR, ref.MATTE}
    np.testing.assert_allclose(rad[regions == ref.BACKGROUND], 0.25, rtol=1e-3)
    # a Lambertian sphere of albedo a under constant radiance L shows a L (E = pi L)
    np.testing.assert_allclose(rad[regions == ref.MATTE], 0.5 * 0.25, rtol=5e-3)
    # the mirror shows the room (rim included), or the diffuse sphere where it faces it
    mirror = rad[regions == ref.MIRROR][:, 0]
    room, ball = np.abs(mirror - 0.25) < 3e-4, np.abs(mirror - 0.125) < 1e-3
    assert (room | ball).all() and room.sum() > 5 * ball.sum() > 0
    sh9 = ref.scene_radiance(env, state.replace(irradiance="sh9"), W, H)[0]
    np.testing.assert_allclose(sh9[regions == ref.MATTE], 0.5 * 0.25, rtol=5e-3)
    # Schlick's Fresnel: F0 at normal incidence, 1 at grazing
    fres = ref.scene_radiance(env, state.replace(fresnel=True, f0=0.2), W, H)[0]
    f = fres[regions == ref.MIRROR][:, 1] / rad[regions == ref.MIRROR][:, 1]
    assert 0.2 - 1e-4 < f.min() < 0.21 and 0.6 < f.max() <= 1.0


@pytest.mark.parametrize(
    ("direction", "yaw"), [((0, 0, -1), 0.0), ((1, 0, 0), -90.0), ((-1, 0, 0), 90.0)]
)
def test_background_shows_the_direction_the_camera_faces(direction, yaw):
    env = prepare(_patch_latlong(direction, (5.0, 5.0, 5.0)), source="patch")
    state = ViewState(ev=0.0, bloom=0.0, yaw=yaw, mirror=(0, 50, 0, 0.5), matte=(0, -50, 0, 0.5))
    rad, _ = ref.scene_radiance(env, state, W, H)
    assert rad[H // 2, W // 2, 0] > 4.0  # the patch at the centre of the view
    assert rad[2, 2, 0] < 0.1 and rad[-3, -3, 0] < 0.1


def test_mirror_at_the_centre_reflects_what_is_behind_the_camera():
    env = prepare(_patch_latlong((0, 0, 1), (0.0, 8.0, 0.0)), source="behind")
    state = ViewState(ev=0.0, bloom=0.0, pos=(0, 0, 3), mirror=(0, 0, 0, 0.5),
                      matte=(0, 50, 0, 0.5))  # fmt: skip
    rad, regions = ref.scene_radiance(env, state, W, H)
    assert regions[H // 2, W // 2] == ref.MIRROR
    assert rad[H // 2, W // 2, 1] > 6.0  # +Z, toward the camera: the patch (mip-blurred)
    assert rad[2, 2, 1] < 0.1  # the background looks toward -Z


def test_diffuse_sphere_is_lit_from_the_side_of_the_light():
    env = prepare(_patch_latlong((0, 1, 0), (50.0, 50.0, 50.0), radius_deg=20), source="top")
    state = ViewState(ev=0.0, bloom=0.0, pos=(0, 0, 3), matte=(0, 0, 0, 0.8),
                      mirror=(0, 50, 0, 0.5))  # fmt: skip
    rad, regions = ref.scene_radiance(env, state, W, H)
    col = rad[:, W // 2, 1]
    rows = np.flatnonzero(regions[:, W // 2] == ref.MATTE)
    top, bottom = col[rows[2]], col[rows[-3]]
    assert top > 20 * bottom


def test_mirror_reflects_the_diffuse_sphere():
    env = prepare(np.full((32, 64, 3), 1.0, np.float32), source="white")
    state = ViewState(ev=0.0, bloom=0.0, albedo=0.2, pos=(0, 0, 4),
                      mirror=(-0.55, 0, 0, 0.5), matte=(0.55, 0, 0, 0.5))  # fmt: skip
    rad, regions = ref.scene_radiance(env, state, 160, 100)
    m = regions == ref.MIRROR
    # part of the mirror shows the dark diffuse sphere (0.2), the rest the white room (1)
    vals = rad[m][:, 0]
    assert (np.abs(vals - 0.2) < 0.01).sum() > 20 and (np.abs(vals - 1.0) < 0.01).sum() > 100


def test_incident_metering_shows_the_grey_ball_at_18_percent():
    env = prepare(sky_latlong(128), source="sky")
    state = default_state(env)
    from pipeline.panorama.ramamoorthi2001 import irradiance

    e = irradiance(env.sh9, np.array([0.0, 0.0, 1.0])) @ np.array([0.2126, 0.7152, 0.0722])
    shown = 2.0**state.ev * GREY_CARD * float(e) / math.pi
    assert 0.18 / 2 ** (1 / 6) <= shown <= 0.18 * 2 ** (1 / 6)  # ev is rounded to 1/3 stop
    assert state.white >= 1.0


def test_every_operator_renders_a_finite_8_bit_frame():
    env = prepare(sky_latlong(128), source="sky")
    state = default_state(env)
    for op in ("linear", "scurve", "retinex", "reinhard"):
        frame = ref.render(env, state.replace(op=op), W, H)
        assert frame.display.shape == (H, W, 3) and frame.display.dtype == np.uint8
        assert frame.display.std() > 5  # not a flat frame
    bright = ref.render(env, state.replace(op="linear", ev=state.ev + 3), W, H).display
    assert bright.mean() > ref.render(env, state.replace(op="linear"), W, H).display.mean()


def test_view_state_round_trip_and_checks():
    s = ViewState(pos=(1, 2, 3), op="retinex", fresnel=True)
    assert ViewState.from_json(s.as_json()) == s
    assert s.replace(ev=2.0).ev == 2.0 and s.replace(ev=2.0).op == "retinex"
    b = s.replace(yaw=37.0, pitch=-20.0).basis()
    np.testing.assert_allclose(b.T @ b, np.eye(3), atol=1e-12)
    centre = ViewState(yaw=-90.0).rays(3, 3)[1, 1]
    np.testing.assert_allclose(centre, [1, 0, 0], atol=1e-12)  # yaw -90 looks along +X
    np.testing.assert_allclose(ViewState(pitch=90.0 - 1e-9).rays(3, 3)[1, 1], [0, 1, 0],
                               atol=1e-6)  # fmt: skip
    for bad in ({"op": "drago"}, {"fov": 0.5}, {"sigma": 0.0}, {"matte": (0, 0, 0, -1)},
                {"ev": float("nan")}, {"irradiance": "sh4"}, {"bloom": -1},
                {"surrounds": (0, 0, 0)}, {"surrounds": (1, 1)}):  # fmt: skip
        with pytest.raises(ConfigError):
            ViewState().replace(**bad)
    with pytest.raises(ConfigError, match="unknown view settings"):
        ViewState.from_json({"exposure": 1})


def test_psnr_and_interior_helpers():
    a = np.zeros((10, 10, 3), np.uint8)
    assert ref.psnr(a, a) == math.inf
    b = a.copy()
    b[0, 0, 0] = 255
    assert ref.psnr(a, b) == pytest.approx(10 * math.log10(300), abs=1e-9)
    regions = np.zeros((6, 6), np.uint8)
    regions[1:5, 1:5] = 1
    inner = ref.interior(regions, 1)
    assert inner.sum() == 4 and inner[2:4, 2:4].all()
