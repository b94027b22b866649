"""Exposure values, manual brackets and the scene-metered bracket planner.

Exposure times are kept as exact :class:`fractions.Fraction` seconds: the camera's own
value, never a rounded float.

The automatic planner follows the coverage view of noise-optimal capture (Hasinoff,
Durand & Freeman 2010, "Noise-optimal capture for high dynamic range photography",
CVPR; Gallo, Tico, Manduchi, Gelfand & Pulli 2012, "Metering for exposure stacks",
Eurographics): every scene radiance between the metered shadow and highlight levels
must be recorded unclipped at a signal-to-noise ratio of at least ``target_snr`` in at
least one frame. With the sensor's Poisson-Gaussian noise (shot noise plus read noise
``sigma_r`` electrons) a frame of time ``t`` records radiance ``L`` (in full-scale
units per second) with ``e = L t W`` electrons (``W`` the full well), so

    SNR(e) = e / sqrt(e + sigma_r^2)                         (Hasinoff 2010, eq. 3)

and it covers ``[L_lo(t), L_sat(t)]`` with ``L_sat = c / t`` (``c`` the clip margin) and
``L_lo(t) = e*(T) / (t W)``, where ``e*(T) = (T^2 + sqrt(T^4 + 4 T^2 sigma_r^2)) / 2``
solves SNR = T. Starting from the longest time that keeps the highlights unclipped,
each next time is the longest allowed one whose saturation level still reaches below
the previous frame's ``L_lo``: a greedy cover, which is optimal in the number of shots
for nested intervals, and stops as soon as the shadows are covered. A low-range scene
gets one or two shots; a fixed 2-EV ladder over the same range needs several times more.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from fractions import Fraction

from rig.errors import ConfigError, LimitError


def parse_time(text: str | float | Fraction) -> Fraction:
    """Parse an exposure time: ``1/250``, ``0.5``, ``2``, ``30s`` -> exact seconds.

    The camera driver's parser does the work (one grammar for the whole CLI); a
    bracket cannot hold ``bulb``.
    """
    from drivers.ptp.vendors.generic import parse_exposure_time

    value = parse_exposure_time(text)
    if not isinstance(value, Fraction):
        raise ConfigError(f"{text!r} cannot be part of a bracket; give a time like 1/250")
    return value


def parse_times(text: str | Sequence[str]) -> list[Fraction]:
    """Parse a comma-separated list of exposure times."""
    items = text.split(",") if isinstance(text, str) else list(text)
    times = [parse_time(t) for t in items if str(t).strip()]
    if not times:
        raise ConfigError("an empty list of exposure times")
    return times


def parse_evs(text: str) -> list[float]:
    """Parse EV offsets like ``-4,-2,0,2,4``."""
    try:
        evs = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{text!r} is not a list of EV steps like -4,-2,0,2,4") from None
    if not evs or any(not math.isfinite(e) for e in evs):
        raise ConfigError(f"{text!r} is not a list of finite EV steps")
    return evs


def format_time(t: Fraction | float) -> str:
    """Photographer's notation: ``1/250``, ``0.6``, ``2``, ``30``."""
    t = Fraction(t)
    if t >= Fraction(1, 2):
        return str(t.numerator) if t.denominator == 1 else f"{float(t):.3g}"
    inverse = 1 / float(t)
    if abs(inverse - round(inverse)) < 0.05 * inverse:
        return f"1/{round(inverse)}"
    return f"{float(t):.4g}"


def nearest(value: Fraction | float, allowed: Sequence[Fraction]) -> Fraction:
    """The allowed time nearest to ``value`` in stops (log2)."""
    if not allowed:
        raise LimitError("the camera reported no allowed exposure times")
    v = math.log2(float(value))
    return min(allowed, key=lambda a: abs(math.log2(float(a)) - v))


def ev_bracket(base: Fraction, evs: Iterable[float], allowed: Sequence[Fraction]) -> list[Fraction]:
    """Times ``base * 2**ev`` snapped to the camera's values, duplicates dropped, sorted."""
    out = sorted({nearest(Fraction(base) * Fraction(2.0**ev), allowed) for ev in evs})
    return out


@dataclass(frozen=True)
class NoiseModel:
    """Sensor noise in the units the planner needs.

    Attributes
    ----------
    full_well_e : float
        Electrons at the clip level (white minus black) at the ISO used.
    read_noise_e : float
        Read noise standard deviation, electrons.
    clip_margin : float
        Fraction of full scale treated as the highest safe level (0.9: headroom for
        noise and metering error).
    """

    full_well_e: float = 30000.0
    read_noise_e: float = 3.0
    clip_margin: float = 0.9

    def electrons_for_snr(self, target_snr: float) -> float:
        """Electrons needed for ``SNR = target_snr`` under shot plus read noise."""
        t2 = target_snr * target_snr
        return (t2 + math.sqrt(t2 * t2 + 4 * t2 * self.read_noise_e**2)) / 2

    def snr(self, electrons: float) -> float:
        """SNR of a signal of ``electrons``."""
        return electrons / math.sqrt(electrons + self.read_noise_e**2)


@dataclass(frozen=True)
class Metering:
    """What metering found: scene radiance in full-scale units per second.

    ``highlight`` is the brightest radiance that must stay unclipped, ``shadow`` the
    darkest that must reach the SNR target; ``clipped_highlights`` is true when even
    the shortest test shot was saturated (so ``highlight`` is only a lower bound).
    """

    highlight: float
    shadow: float
    clipped_highlights: bool = False

    @property
    def stops(self) -> float:
        """Scene dynamic range in stops."""
        return math.log2(self.highlight / self.shadow)


@dataclass(frozen=True)
class BracketChoice:
    """The exposures chosen and why."""

    times: list[Fraction]
    reason: str
    covered_shadow: float
    fixed_2ev_count: int


def plan_bracket(
    metering: Metering,
    allowed: Sequence[Fraction],
    *,
    noise: NoiseModel | None = None,
    target_snr: float = 10.0,
    max_shots: int = 15,
) -> BracketChoice:
    """Fewest allowed exposure times that cover the metered range at ``target_snr``.

    Parameters
    ----------
    metering : Metering
        Highlight and shadow radiance, full-scale units per second.
    allowed : sequence of Fraction
        The camera's allowed exposure times.
    noise : NoiseModel, optional
        Sensor noise (defaults: 30000 e- full well, 3 e- read noise).
    target_snr : float
        Minimum SNR for every radiance in range, in at least one frame.
    max_shots : int
        Hard cap on the bracket length.

    Returns
    -------
    BracketChoice
        Times (short to long), a one-line reason, the darkest radiance covered, and how
        many shots a fixed 2-EV ladder would need for the same coverage.
    """
    noise = noise or NoiseModel()
    if not allowed:
        raise LimitError("the camera reported no allowed exposure times")
    if not (metering.highlight > 0 and metering.shadow > 0) or not math.isfinite(
        metering.highlight / metering.shadow
    ):
        raise ConfigError(f"metering gave an unusable range: {metering}")
    times = sorted(set(allowed))
    e_req = noise.electrons_for_snr(target_snr)
    W, c = noise.full_well_e, noise.clip_margin

    def lowest_covered(t: Fraction) -> float:
        return e_req / (float(t) * W)

    fitting = [t for t in times if metering.highlight * float(t) <= c]
    first = fitting[-1] if fitting else times[0]
    chosen = [first]
    while lowest_covered(chosen[-1]) > metering.shadow and len(chosen) < max_shots:
        need = lowest_covered(chosen[-1])  # the next frame must saturate no lower than this
        longer = [t for t in times if t > chosen[-1] and c / float(t) >= need]
        if not longer:
            break
        # the shortest time that already covers the shadows, if it keeps coverage contiguous
        finishing = [t for t in longer if lowest_covered(t) <= metering.shadow]
        chosen.append(finishing[0] if finishing else longer[-1])
    covered = lowest_covered(chosen[-1])
    ladder = _fixed_ladder_count(first, metering.shadow, lowest_covered, times)
    reasons = [
        f"scene {metering.stops:.1f} stops (highlight {metering.highlight:.3g}, shadow "
        f"{metering.shadow:.3g} full-scale/s)",
        f"{len(chosen)} shot(s) cover it at SNR >= {target_snr:g}",
        f"a fixed 2-EV ladder needs {ladder}",
    ]
    if not fitting:
        reasons.append("highlights clip even at the camera's shortest time")
    if metering.clipped_highlights:
        reasons.append("the shortest test shot was saturated: highlights are a lower bound")
    if covered > metering.shadow:
        reasons.append(
            f"shadows reach only SNR {noise.snr(metering.shadow * float(chosen[-1]) * W):.1f} "
            "(longest allowed time or max_shots reached)"
        )
    return BracketChoice(chosen, "; ".join(reasons), covered, ladder)


def _fixed_ladder_count(first: Fraction, shadow: float, lowest_covered, times) -> int:
    t = float(first)
    n = 1
    longest = float(times[-1])
    while lowest_covered(t) > shadow and t * 4 <= longest * 1.0001 and n < 64:
        t *= 4
        n += 1
    return n
