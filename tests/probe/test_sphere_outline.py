"""The ball's outline on chrome balls ray traced by an independent renderer.

The renderer (:mod:`tests.probe.chrome_ball`) shares no code with the simulator or the
pipeline. Its balls reflect the backdrop at the rim (Fresnel reflectance tends to 1 at
grazing incidence), the case where gradient-based edges sit 0.3-0.6 px inside.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.probe import find_sphere, refine_outline
from pipeline.probe.models import SphereFit
from pipeline.probe.outline import fit_outline
from tests.probe.chrome_ball import (
    CHROMIUM,
    ChromeBall,
    outdoor_environment,
    studio_environment,
    textured_backdrop,
)


def _ball(diameter, *, distance=8.0, environment=studio_environment, eta=CHROMIUM, **kw):
    """A ball of ``diameter`` px, off the pixel grid, in a frame a little larger."""
    r = diameter / 2
    w, h = int(diameter * 1.25) + 11, int(diameter * 1.15) + 7
    centre = (w / 2 + 0.37, h / 2 - 0.21) if distance else (w * 0.47 + 0.13, h * 0.52 + 0.41)
    return ChromeBall(w, h, r, centre, distance=distance, environment=environment, eta=eta, **kw)


def _errors(fit, ball):
    cx, cy = ball.centre_px
    return math.hypot(fit.cx - cx, fit.cy - cy), fit.radius - ball.radius_px


@pytest.mark.parametrize(
    ("diameter", "distance", "environment"),
    [
        (200, 8.0, studio_environment),
        (200, None, studio_environment),
        (400, 8.0, studio_environment),
        (400, None, outdoor_environment),
        pytest.param(1000, 8.0, outdoor_environment, marks=pytest.mark.slow),
        pytest.param(1000, None, studio_environment, marks=pytest.mark.slow),
    ],
)
def test_centre_and_radius_within_a_tenth_of_a_pixel(diameter, distance, environment):
    ball = _ball(diameter, distance=distance, environment=environment)
    fit = find_sphere(ball.render(ss=1, rim_ss=8, rim_px=5.0))
    dc, dr = _errors(fit, ball)
    assert dc < 0.1
    assert abs(dr) < 0.1
    assert fit.blur_px < 0.2  # an ideal box-filtered image: no lens blur found


def test_a_step_edge_ball_and_a_blurred_noisy_one():
    # a constant-reflectance ball: the outline is a plain step
    ball = _ball(300, distance=12.0, eta=None)
    dc, dr = _errors(find_sphere(ball.render(ss=1, rim_ss=8, rim_px=5.0)), ball)
    assert dc < 0.05
    assert abs(dr) < 0.05
    # a lens blur of 0.5 px before the pixels integrate, and 0.3 % pixel noise
    ball = _ball(200)
    fit = find_sphere(ball.render(rim_ss=6, blur_px=0.5, noise=0.003, seed=3))
    dc, dr = _errors(fit, ball)
    assert fit.blur_px == pytest.approx(0.5, abs=0.08)
    assert dc < 0.1
    assert abs(dr) < 0.1


def test_textured_backdrop_is_no_worse_than_the_edge_fit():
    # a painted backdrop shows inside the rim as a chirp finer than a pixel: the model's
    # limit (the bench prints the figure); the result must still be near the outline
    ball = _ball(400, distance=20.0, environment=outdoor_environment, backdrop=textured_backdrop)
    fit = find_sphere(ball.render(ss=1, rim_ss=8, rim_px=5.0))
    dc, dr = _errors(fit, ball)
    assert dc < 0.3
    assert abs(dr) < 0.5


def test_outline_fit_declines_where_there_is_no_outline():
    rng = np.random.default_rng(4)
    flat = np.full((120, 160, 3), 5.0, np.float32)
    assert fit_outline(flat, (80.0, 60.0, 40.0)) is None
    noise = rng.lognormal(0.0, 0.5, (120, 160, 3)).astype(np.float32)
    assert fit_outline(noise, (80.0, 60.0, 40.0)) is None
    assert fit_outline(flat, (5000.0, 60.0, 40.0)) is None  # off the image
    # refine_outline then keeps the given circle as it was
    given = SphereFit(80.0, 60.0, 40.0, source="auto")
    assert refine_outline(flat, given) == given
    # NaN and Inf count as black, not as numbers
    ball = _ball(200)
    img = ball.render(ss=1, rim_ss=8, rim_px=5.0)
    img[:5] = np.nan
    img[-3:, :4] = np.inf
    fit = fit_outline(img, (ball.centre_px[0] + 0.4, ball.centre_px[1] - 0.3, 99.5))
    assert fit is not None
    assert math.hypot(fit.cx - ball.centre_px[0], fit.cy - ball.centre_px[1]) < 0.1
