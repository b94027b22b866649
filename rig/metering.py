"""Metering a scene from a few fast test shots.

The camera's small JPEGs (thumbnails where it makes them, else its JPEG) are
linearised with the sRGB transfer curve (IEC 61966-2-1): a camera's own tone curve is
close enough for metering, and the planner keeps a clip margin for the difference.
Test shots walk in 5-stop steps: shorter until the brightest pixels stop clipping,
longer until the darkest pixels rise above the JPEG's quantisation floor. Highlight
radiance comes from the shortest shot, shadow radiance from the longest, both in
full-scale units per second (signal fraction of the clip level divided by time).

The highlight statistic is the second-brightest pixel, not a percentile: a light
probe's sun is a handful of pixels, and a percentile would let it clip in every frame;
taking the second pixel still ignores a single hot pixel. Meter from full-size JPEGs
where the camera writes them: a thumbnail averages a small sun away.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from rig.errors import DataError
from rig.exposure import Metering, nearest

#: 8-bit code treated as clipped in a test shot
CLIP_CODE = 250
#: darkest linear level (fraction of full scale) a JPEG resolves reliably
FLOOR = 4.0 / 255.0


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """Inverse sRGB transfer function on values in [0, 1] (IEC 61966-2-1)."""
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def decode_jpeg_luma(data: bytes) -> np.ndarray:
    """8-bit luma (max of channels, so no channel clips unseen) of a JPEG's bytes."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError("the camera's test-shot JPEG could not be decoded")
    return img.max(axis=2)


@dataclass(frozen=True)
class TestShot:
    """One metering shot: its time and its 8-bit luma."""

    exposure_time: Fraction
    luma: np.ndarray


def meter_scene(
    shoot: Callable[[Fraction], np.ndarray],
    allowed: Sequence[Fraction],
    *,
    start: Fraction = Fraction(1, 60),
    highlight_rank: int = 2,
    shadow_percentile: float = 1.0,
    max_shots: int = 8,
) -> tuple[Metering, list[TestShot]]:
    """Meter a scene by test shots.

    Parameters
    ----------
    shoot : callable
        ``shoot(exposure_time) -> uint8 luma`` takes one test shot.
    allowed : sequence of Fraction
        The camera's allowed exposure times.
    start : Fraction
        First test time (snapped to an allowed value).
    highlight_rank : int
        The highlight level is the ``highlight_rank``-th brightest pixel.
    shadow_percentile : float
        The shadow level is this percentile of the longest shot's unclipped pixels.
    max_shots : int
        Cap on test shots.

    Returns
    -------
    Metering, list of TestShot
    """
    times = sorted(set(allowed))
    shots: list[TestShot] = []

    def take(t: Fraction) -> TestShot:
        shot = TestShot(t, np.asarray(shoot(t)))
        shots.append(shot)
        return shot

    first = take(nearest(start, times))
    short = long = first

    # shorter until the highlights stop clipping
    def brightest(luma: np.ndarray) -> float:
        flat = luma.ravel()
        k = min(highlight_rank, flat.size)
        return float(np.partition(flat, flat.size - k)[flat.size - k])

    while (
        brightest(short.luma) >= CLIP_CODE
        and short.exposure_time > times[0]
        and len(shots) < max_shots
    ):
        short = take(nearest(short.exposure_time / 32, times))
    # longer until the shadows rise above the JPEG floor
    while (
        srgb_to_linear(np.percentile(long.luma, shadow_percentile) / 255.0) < FLOOR
        and long.exposure_time < times[-1]
        and len(shots) < max_shots
    ):
        long = take(nearest(long.exposure_time * 32, times))

    hi_code = brightest(short.luma)
    clipped = hi_code >= CLIP_CODE
    hi = max(float(srgb_to_linear(hi_code / 255.0)), FLOOR) / float(short.exposure_time)
    # shadows: the dark percentile of the longest shot, among pixels it did not clip
    lin_long = srgb_to_linear(long.luma / 255.0)
    usable = lin_long[long.luma < CLIP_CODE]
    lo_level = float(np.percentile(usable, shadow_percentile)) if usable.size else FLOOR
    lo = max(lo_level, FLOOR / 4) / float(long.exposure_time)
    if not (math.isfinite(hi) and math.isfinite(lo)) or lo <= 0:
        raise DataError("metering produced no usable levels (is the lens cap on?)")
    return Metering(highlight=hi, shadow=min(lo, hi), clipped_highlights=clipped), shots
