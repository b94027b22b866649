"""Simulated time shared by every simulator.

A :class:`Clock` maps simulated seconds (what a device would take: a 1/4 s exposure,
a 2 s turntable move, a 25 MB download at 35 MB/s) onto wall-clock seconds.
``scale=1`` keeps real timings (timing benchmarks); ``scale=0.01`` runs 100x faster
(tests); ``scale=0`` makes every ``sleep`` instant and advances simulated time by the
slept amount, so ordering is kept while nothing waits.
"""

from __future__ import annotations

import threading
import time


class Clock:
    """Simulated seconds on top of ``time.monotonic``.

    Parameters
    ----------
    scale : float
        Wall seconds per simulated second. ``0`` means instant.
    """

    def __init__(self, scale: float = 1.0) -> None:
        if scale < 0:
            raise ValueError(f"clock scale must be >= 0, got {scale}")
        self.scale = float(scale)
        self._t0 = time.monotonic()
        self._skipped = 0.0
        self._lock = threading.Lock()

    def now(self) -> float:
        """Simulated seconds since the clock was made."""
        real = time.monotonic() - self._t0
        if self.scale == 0:
            with self._lock:
                return real + self._skipped
        return real / self.scale

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass."""
        if seconds <= 0:
            return
        if self.scale == 0:
            with self._lock:
                self._skipped += seconds
            return
        time.sleep(seconds * self.scale)

    def sleep_until(self, t: float) -> None:
        """Sleep until simulated time ``t`` (returns at once if it has passed)."""
        self.sleep(t - self.now())

    def to_wall(self, seconds: float) -> float:
        """Wall seconds that ``seconds`` of simulated time take (0 when instant)."""
        return seconds * self.scale
