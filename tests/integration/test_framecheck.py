"""Frame check against a mirror ball rendered here, independently of the simulator.

The renderer below draws a disc (a reflected room: dark floor, bright window band, a
texture) on a smooth backdrop with 4 x 4 supersampling, blurs it by a known Gaussian
and encodes it as a JPEG, like a live-view frame. The measured outline width must follow
the blur (a blurred step of sigma ``s`` measures about ``2.5 s``), and go / no-go must
follow focus, margin and size.
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from rig.framecheck import Limits, check_frame

W, H = 480, 320


def render(cx: float, cy: float, r: float, sigma: float, *, ss: int = 4) -> bytes:
    """A JPEG of a textured ball on a smooth backdrop, blurred by ``sigma`` px."""
    ys, xs = np.mgrid[0 : H * ss, 0 : W * ss]
    x = (xs + 0.5) / ss
    y = (ys + 0.5) / ss
    back = 0.55 + 0.25 * (1 - y / H)  # linear luminance, a sky-like gradient
    dx, dy = (x - cx) / r, (y - cy) / r
    inside = dx * dx + dy * dy < 1.0
    tex = 0.12 + 0.06 * np.sin(17 * dx) * np.cos(13 * dy)
    tex = np.where(dy < -0.2, 0.9, tex)  # a bright window band in the upper part
    lin = np.where(inside, tex, back)
    lin = lin.reshape(H, ss, W, ss).mean(axis=(1, 3))
    if sigma > 0:
        lin = cv2.GaussianBlur(lin, (0, 0), sigma)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    u8 = np.clip(np.rint(srgb * 255), 0, 255).astype(np.uint8)
    ok, enc = cv2.imencode(".jpg", np.dstack([u8] * 3), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return enc.tobytes()


def test_a_sharp_well_framed_ball_is_go_with_its_true_geometry() -> None:
    r = check_frame(render(231.3, 158.7, 120.0, 0.0))
    assert r.go, r.reasons
    assert r.cx == pytest.approx(231.3, abs=0.5) and r.cy == pytest.approx(158.7, abs=0.5)
    assert r.diameter == pytest.approx(240.0, abs=1.5)
    assert r.margin_px == pytest.approx(158.7 - 120.0, abs=1.0)
    assert r.edge_width_px < 2.0
    assert r.laplacian_var > 0


@pytest.mark.parametrize("sigma", [1.5, 2.0, 2.5])
def test_outline_width_follows_the_blur(sigma: float) -> None:
    r = check_frame(render(240, 160, 115.0, sigma))
    assert r.found
    assert r.edge_width_px == pytest.approx(math.sqrt(2 * math.pi) * sigma, rel=0.25)
    assert not r.go and any("out of focus" in why for why in r.reasons)


def test_focus_measure_rises_monotonically_with_blur() -> None:
    widths = [check_frame(render(240, 160, 115.0, s)).edge_width_px for s in (0, 0.7, 1.4, 2.8)]
    assert all(a < b for a, b in itertools.pairwise(widths)), widths


def test_ball_cut_by_the_frame_edge_is_no_go() -> None:
    r = check_frame(render(130, 160, 140.0, 0.0))
    assert not r.go
    assert any("edge" in why or "frame the whole ball" in why for why in r.reasons), r.reasons


def test_small_ball_is_no_go_and_thresholds_can_be_relaxed() -> None:
    jpeg = render(240, 160, 26.0, 0.0)  # 52 px across: 16 % of the frame height
    r = check_frame(jpeg)
    assert r.found and not r.go and any("small" in why for why in r.reasons)
    assert check_frame(jpeg, Limits(min_diameter=0.1)).go


def test_no_ball_at_all_is_no_go_with_a_reason() -> None:
    flat = np.full((H, W, 3), 128, np.uint8)
    _, enc = cv2.imencode(".jpg", flat)
    r = check_frame(enc.tobytes())
    assert not r.found and not r.go and r.reasons
    assert r.as_dict()["cx"] is None
