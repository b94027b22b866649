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
  keeps a "busy until" time: a transfer of ``n`` bytes that the host asks for right
  after the previous one returned starts when the previous one ended, and ends
  ``n / bytes_per_s`` later; the simulator sleeps to that end time. Sleeping to an
  absolute end time, rather than for ``n / bytes_per_s`` each time, keeps the
  simulator's own scheduling overshoot (milliseconds on a loaded machine) from adding
  up, so the measured throughput converges to the modelled one; at most ``max_debt_s``
  of overshoot is carried. A host that leaves the link idle for longer than
  ``slack_s`` (1 ms of wall time) between transfers loses that time, as on a real bus.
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

    #: wall seconds a host may take between transfers and still keep the link busy
    slack_s = 1e-3
    #: wall seconds of the simulator's own sleep overshoot that are made up later
    max_debt_s = 20e-3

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
        self._returned_at = float("-inf")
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
        scale = self.clock.scale
        slack = self.slack_s / scale if scale > 0 else 0.0
        debt = self.max_debt_s / scale if scale > 0 else 0.0
        with self._lock:
            now = self.clock.now()
            if now - self._returned_at > slack:  # the host left the link idle
                start = max(now, self._busy_until)
            else:  # back-to-back: continue where the last transfer ended
                start = max(self._busy_until, now - debt)
            self._busy_until = start + n_bytes / self.effective_bytes_per_s
            end = self._busy_until
        self.clock.sleep_until(end)
        with self._lock:
            self._returned_at = self.clock.now()


__all__ = ["USB2_BYTES_PER_S", "Link"]
