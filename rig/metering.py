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

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import DataError, RigError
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


@dataclass
class ShotTiming:
    """Wall seconds one test shot took, step by step, and what the camera wrote.

    What a dry run learns about the camera from its test shots: ``files`` are the
    sizes the camera reports for each file (ObjectInfo), ``download_s`` the time the
    files took to reach the disk (only when they were downloaded, else None).
    """

    exposure_time: Fraction
    apply_s: float = 0.0
    trigger_s: float = 0.0
    read_s: float = 0.0
    files: list[tuple[str, int]] = dataclasses.field(default_factory=list)
    download_s: float | None = None
    total_s: float = 0.0

    @property
    def bytes(self) -> int:
        """Bytes of every file of the shot."""
        return sum(size for _, size in self.files)


def metering_shot(
    camera: Any,
    exposure: Any,
    *,
    download_to: Path | None = None,
    timings: list[ShotTiming] | None = None,
) -> np.ndarray:
    """Take one metering shot and return its 8-bit luma; nothing stays on the card.

    The luma comes from the shot's full-size JPEG where the camera writes one (a
    thumbnail averages a small sun away), else from its thumbnail. With
    ``download_to`` every file of the shot is downloaded there first, as a session
    would (the dry run's measurement of the link); ``timings`` receives how long each
    step took.
    """
    t0 = time.monotonic()
    camera.apply(exposure)
    t1 = time.monotonic()
    objects = camera.trigger()
    t2 = time.monotonic()
    record = ShotTiming(
        exposure.exposure_time,
        apply_s=t1 - t0,
        trigger_s=t2 - t1,
        files=[(obj.filename, int(obj.size or 0)) for obj in objects],
    )
    try:
        jpeg = None
        if download_to is not None:
            saved = []
            for k, obj in enumerate(objects):
                ext = Path(obj.filename).suffix.lower() or ".bin"
                saved.append(camera.download(obj, download_to / f"test{k}{ext}", None))
            record.download_s = time.monotonic() - t2
            record.files = [
                (obj.filename, int(f.size)) for obj, f in zip(objects, saved, strict=True)
            ]
            for f in saved:
                if f.path.suffix.lower() in (".jpg", ".jpeg") and jpeg is None:
                    jpeg = f.path.read_bytes()
        t3 = time.monotonic()
        for obj in objects if not jpeg else ():  # a full-size JPEG first
            jpeg = camera.preview(obj)
            if jpeg:
                break
        for obj in objects if not jpeg else ():
            jpeg = camera.thumbnail(obj)
            if jpeg:
                break
        record.read_s = time.monotonic() - t3
        if not jpeg:
            raise DataError(
                f"{camera.label} gives no thumbnail or JPEG to meter from; use "
                "--bracket EVS --base TIME or --times instead of --bracket auto"
            )
        return decode_jpeg_luma(jpeg)
    finally:
        for obj in objects:
            with contextlib.suppress(RigError):
                camera.delete(obj)
        record.total_s = time.monotonic() - t0
        if timings is not None:
            timings.append(record)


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

    average = _log_average(shots)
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
    metering = Metering(
        highlight=hi, shadow=min(lo, hi), clipped_highlights=clipped, average=average
    )
    return metering, shots


def _log_average(shots: Sequence[TestShot]) -> float | None:
    """Log-average radiance (full-scale/s) from the best-exposed test shot.

    The shot with the most pixels between the JPEG floor and the clip code is used;
    its linear levels, clamped to ``[FLOOR, 1]``, are averaged in log2 and divided by
    its time (the average a reflected-light meter takes, in full-scale units).
    """

    def usable(shot: TestShot) -> int:
        lin = srgb_to_linear(shot.luma / 255.0)
        return int(((lin >= FLOOR) & (shot.luma < CLIP_CODE)).sum())

    best = max(shots, key=usable, default=None)
    if best is None or best.luma.size == 0:
        return None
    lin = np.clip(srgb_to_linear(best.luma / 255.0), FLOOR, 1.0)
    value = float(2.0 ** np.mean(np.log2(lin))) / float(best.exposure_time)
    return value if math.isfinite(value) and value > 0 else None
