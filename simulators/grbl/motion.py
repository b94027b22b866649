"""Trapezoidal velocity profiles for the simulated controller.

A block moves ``length`` units along a straight line: it accelerates at ``accel`` from
``v0`` to a peak speed (at most ``vmax``), cruises, then decelerates to rest at its end.
When the block is too short to reach ``vmax`` the profile is a triangle with peak
``vp = sqrt((2 a L + v0^2) / 2)``. GRBL plans the same shape per block (its planner also
blends junction speeds between consecutive blocks; point-to-point rig moves separated by
a ``G4`` sync always start and end at rest, which is what this model covers).
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class Trapezoid:
    """Rest-ending trapezoid along one path coordinate ``s`` in [0, length].

    Parameters
    ----------
    length : float
        Path length (units).
    vmax : float
        Cruise speed limit (units/s).
    accel : float
        Acceleration and deceleration (units/s^2).
    v0 : float
        Speed at the start (0 for a move from rest; > 0 for a feed-hold deceleration).
    """

    length: float
    vmax: float
    accel: float
    v0: float = 0.0

    def __post_init__(self) -> None:
        if self.length < 0 or self.vmax <= 0 or self.accel <= 0 or self.v0 < 0:
            raise ValueError(f"invalid trapezoid {self}")

    @property
    def peak(self) -> float:
        """Peak speed (units/s)."""
        vp = min(self.vmax, math.sqrt((2 * self.accel * self.length + self.v0**2) / 2))
        return max(vp, self.v0) if self._decel_only else vp

    @property
    def _decel_only(self) -> bool:
        # from v0 the stopping distance already uses the whole length
        return self.v0 > 0 and self.v0**2 / (2 * self.accel) >= self.length - 1e-12

    def _phases(self) -> tuple[float, float, float, float, float]:
        """(t_accel, t_cruise, t_decel, d_accel, d_cruise)."""
        a = self.accel
        if self._decel_only:
            v = self.v0
            t3 = v / a
            return 0.0, 0.0, t3, 0.0, 0.0
        vp = self.peak
        t1 = (vp - self.v0) / a
        d1 = (vp**2 - self.v0**2) / (2 * a)
        d3 = vp**2 / (2 * a)
        d2 = max(0.0, self.length - d1 - d3)
        return t1, d2 / vp if vp > 0 else 0.0, vp / a, d1, d2

    @property
    def duration(self) -> float:
        """Seconds from start to rest."""
        if self.length == 0:
            return 0.0
        t1, t2, t3, _, _ = self._phases()
        return t1 + t2 + t3

    def at(self, t: float) -> tuple[float, float]:
        """Path position and speed ``t`` seconds after the start."""
        if self.length == 0 or t <= 0:
            return 0.0, self.v0 if self.length > 0 else 0.0
        a = self.accel
        t1, t2, t3, d1, d2 = self._phases()
        if self._decel_only:
            v = self.v0
            tt = min(t, t3)
            return min(self.length, v * tt - 0.5 * a * tt * tt), max(0.0, v - a * tt)
        vp = self.peak
        if t < t1:
            return self.v0 * t + 0.5 * a * t * t, self.v0 + a * t
        if t < t1 + t2:
            return d1 + vp * (t - t1), vp
        tt = t - t1 - t2
        if tt < t3:
            return min(self.length, d1 + d2 + vp * tt - 0.5 * a * tt * tt), vp - a * tt
        return self.length, 0.0
