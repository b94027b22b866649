"""Timing model of the simulated camera: exposure, processing, and the link.

All times are simulated seconds on the shared :class:`~simulators.clock.Clock`, so a
test runs with ``Clock(0)`` (instant, order kept) and a timing benchmark with
``Clock(1)`` (real time).

- Exposure: the shutter stays open for exactly the exposure time the ExposureTime
  code means (:func:`simulators.ptp.exposure.exposure_time_s`).
- Processing: after the exposure the camera spends ``processing_s + bytes /
  card_write_bytes_per_s`` writing the files before ObjectAdded is sent.
- Link: transfers are paced at ``bytes_per_s`` (USB 2.0 high speed moves about
  35 MB/s of bulk payload in practice; 480 Mbit/s is the signalling rate). The link
  keeps a "busy until" time: a transfer of ``n`` bytes that starts at ``t0`` ends at
  ``max(t0, busy_until) + n / bytes_per_s``. Sleeping to that end time, rather than
  sleeping ``n / bytes_per_s`` each time, keeps scheduler overshoot from adding up over
  thousands of reads, so the measured throughput converges to the modelled one; an idle
  link earns no credit.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from simulators.clock import Clock

#: practical USB 2.0 high-speed bulk throughput, bytes per second
USB2_BYTES_PER_S = 35e6


class Link:
    """A paced byte pipe on a simulated clock (thread-safe).

    Parameters
    ----------
    clock : Clock
        Simulated time.
    bytes_per_s : float
        Modelled bandwidth.
    override : callable, optional
        Returns a bandwidth that replaces ``bytes_per_s`` while not None (the
        ``slow_link`` fault knob).
    """

    def __init__(
        self,
        clock: Clock,
        bytes_per_s: float = USB2_BYTES_PER_S,
        *,
        override: Callable[[], float | None] | None = None,
    ) -> None:
        if bytes_per_s <= 0:
            raise ValueError(f"link bandwidth must be > 0 bytes/s, got {bytes_per_s}")
        self.clock = clock
        self.bytes_per_s = float(bytes_per_s)
        self._override = override
        self._busy_until = 0.0
        self._lock = threading.Lock()

    @property
    def effective_bytes_per_s(self) -> float:
        """The bandwidth in force right now (a ``slow_link`` fault wins)."""
        slow = self._override() if self._override else None
        return slow if slow is not None else self.bytes_per_s

    def transfer(self, n_bytes: int) -> None:
        """Take the simulated time that moving ``n_bytes`` needs, then return."""
        if n_bytes <= 0:
            return
        with self._lock:
            start = max(self.clock.now(), self._busy_until)
            self._busy_until = start + n_bytes / self.effective_bytes_per_s
            end = self._busy_until
        self.clock.sleep_until(end)


__all__ = ["USB2_BYTES_PER_S", "Link"]
