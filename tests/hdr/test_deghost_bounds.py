"""Deghosting against a censored reference, and what must not be called motion."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.merge import merge
from pipeline.merge.result import GHOST, SATURATED

TIMES = [1 / 8, 1 / 4, 1 / 2, 1.0, 2.0]  # the reference is the middle one, 1/2 s
H = W = 96


def _codes(radiance: np.ndarray, t: float, rng) -> np.ndarray:
    """Linear 8-bit codes of radiance x t (1.0 = code 255), 0.5 code of noise."""
    z = radiance * t * 255.0 + rng.normal(0.0, 0.5, radiance.shape)
    return np.clip(np.round(z), 0, 255).astype(np.uint8)


def _bracket(scene_at):
    rng = np.random.default_rng(0)
    return [_codes(scene_at(j), t, rng) for j, t in enumerate(TIMES)]


def _background() -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    return np.repeat((0.3 + 0.1 * np.sin(x / 9.0) * np.cos(y / 7.0))[..., None], 3, 2)


def test_bright_object_over_a_clipped_reference_is_found_and_bounded():
    # A bright square (radiance 4: clipped at the reference's 1/2 s) sits at A at the
    # reference's instant and at B in every other frame.
    def scene(j):
        img = _background()
        if j == 2:
            img[20:44, 10:34] = 4.0  # A
        else:
            img[50:74, 60:84] = 4.0  # B
        return img

    frames = _bracket(scene)
    res = merge(frames, TIMES, response="linear", weights="hat", align="off")
    assert res.info["motion_found"]
    a = (slice(24, 40), slice(14, 30))
    b = (slice(54, 70), slice(64, 80))
    # A: no frame measured the object there; its lower bound (1 / 0.5 s = 2) stands,
    # flagged as a bound, instead of the background the other frames saw
    assert (res.flags[a] & GHOST).all() and (res.flags[a] & SATURATED).all()
    assert res.radiance[a].min() >= 0.9 * 2.0
    # B: the reference saw background there, and that is what the merge keeps
    assert (res.flags[b] & GHOST).all()
    np.testing.assert_allclose(res.radiance[b], _background()[b], rtol=0.25)
    # without the test the merge averages the object into the background at both
    off = merge(frames, TIMES, response="linear", weights="hat", align="off", deghost="off")
    assert off.radiance[a].max() < 1.0


def test_thin_bright_lines_inside_a_clipped_area_are_not_motion():
    # A window clipped in the reference (radiance 4) crossed by 1-px mullions that the
    # short frames resolve (0.2) but the reference's blooming filled in: film halation.
    def scene(j):
        img = _background()
        img[20:70, 20:70] = 4.0
        if j < 2:
            img[20:70, 30::10][:, :4] = 0.2
            img[40, 20:70] = 0.2
        return img

    res = merge(_bracket(scene), TIMES, response="linear", weights="hat", align="off")
    ghost = (res.flags & GHOST) > 0
    assert ghost.mean() < 0.01, ghost.mean()


@pytest.mark.parametrize(("gain", "motion"), [(1.3, False), (4.0, True)])
def test_marginal_disagreement_is_not_motion_but_a_large_one_is(gain, motion):
    # One frame sees a 24x24 patch brighter: by 30 % (flare, a response error), or 4x
    # (something moved there).
    def scene(j):
        img = _background()
        if j == 1:
            img[30:54, 30:54] *= gain
        return img

    res = merge(_bracket(scene), TIMES, response="linear", weights="hat", align="off")
    patch = (res.flags[32:52, 32:52] & GHOST) > 0
    assert patch.all() == motion
    assert bool(res.info["motion_found"]) == motion


def _ghosts_by_the_rule(count, params, excess, violation):
    """find_ghosts' documented rule, step by step, with no shortcut."""
    import cv2

    m = cv2.morphologyEx((count > 0).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels = cv2.connectedComponents(m, connectivity=8)
    keep = np.zeros(m.shape, bool)
    for i in range(1, n):
        region = labels == i
        high = np.count_nonzero(excess[region] >= params.min_excess)  # at least half: median
        if region.sum() >= params.min_area and 2 * high >= region.sum():
            keep |= region
    d = params.bound_open_px
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))
    keep |= cv2.morphologyEx(violation.astype(np.uint8), cv2.MORPH_OPEN, disc) > 0
    if np.count_nonzero(keep) < params.min_fraction * keep.size:
        return None
    r = round(params.feather_px)
    ball = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(keep.astype(np.uint8), ball).astype(bool)


@pytest.mark.parametrize("seed", range(6))
def test_find_ghosts_follows_its_rule_with_and_without_motion(seed):
    """Speckle noise, scattered bound violations, and (in odd seeds) a moving blob and
    a violated patch: the mask (or None) is what the rule gives, shortcut or not."""
    from pipeline.deghost.consistency import DeghostParams, find_ghosts

    rng = np.random.default_rng(seed)
    h, w = 120, 160
    count = (rng.random((h, w)) < 0.08).astype(np.uint8)  # noise rejections
    excess = rng.random((h, w)).astype(np.float32) * 6
    violation = rng.random((h, w)) < 0.01
    if seed % 2:
        count[30:50, 40:70] = 2
        excess[30:50, 40:70] = 5.0
        violation[80:100, 100:125] = True
    params = DeghostParams(reference=0, min_fraction=2e-3)
    got = find_ghosts(count, params, excess=excess, violation=violation)
    want = _ghosts_by_the_rule(count, params, excess, violation)
    assert (got is None) == (want is None) == (seed % 2 == 0)
    if want is not None:
        np.testing.assert_array_equal(got, want)
