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
    """Parse an exposure time: ``1/250``, ``0.5``, ``2``, ``30s``, ``2"`` -> exact seconds.

    The camera driver's parser does the work (one grammar for the whole CLI); a
    bracket cannot hold ``bulb``.
    """
    from drivers.ptp.vendors.generic import parse_exposure_time

    value = parse_exposure_time(text)
    if not isinstance(value, Fraction):
        raise ConfigError(f"{text!r} cannot be part of a bracket; give a time like 1/250")
    return value


def parse_times(text: str | Sequence[str], *, option: str = "--times") -> list[Fraction]:
    """Parse a comma-separated list of exposure times; a time given twice is refused."""
    items = text.split(",") if isinstance(text, str) else [str(t) for t in text]
    items = [t.strip() for t in items]
    if not items or not all(items):
        raise ConfigError(
            f"{option} {text!r}: an empty entry; give times like 1/1000,1/60,1/4"
            if any(items)
            else f"{option}: an empty list of exposure times; give times like 1/1000,1/60,1/4"
        )
    times = [parse_time(t) for t in items]
    seen: dict[Fraction, str] = {}
    for item, t in zip(items, times, strict=True):
        if t in seen:
            same = f"{item!r} is {seen[t]!r}" if item != seen[t] else f"{item!r}"
            raise ConfigError(
                f"{option} {text!r}: {same} given twice; every time of a bracket must differ"
            )
        seen[t] = item
    return times


#: EV steps farther than this from 0 are refused when parsed (2**1000 still fits a float)
MAX_EV_STEP = 1000.0


def parse_ev(text: str, *, option: str = "--bracket") -> Fraction:
    """One EV step: ``-2``, ``+1``, ``0.5``, ``-1/3`` -> exact stops."""
    item = text.strip().lower().removesuffix("ev").strip()
    try:
        ev = Fraction(item.lstrip("+")) if item.lstrip("+") else None
    except (ValueError, ZeroDivisionError):
        ev = None
    if ev is None:
        raise ConfigError(
            f"{option}: {text.strip()!r} is not an EV step; write steps like -4,-2,0,2,4 or "
            "-2/3,0,2/3"
        )
    if abs(ev) > MAX_EV_STEP:
        raise ConfigError(f"{option}: an EV step of {text.strip()} is beyond any camera")
    return ev


def parse_evs(text: str, *, option: str = "--bracket") -> list[Fraction]:
    """Parse EV offsets like ``-4,-2,0,2,4`` (exact); a step given twice is refused."""
    items = [x for x in text.split(",")]
    if not text.strip() or not all(x.strip() for x in items):
        raise ConfigError(
            f"{option} {text!r}: write auto, or EV steps like -4,-2,0,2,4 (no empty entries)"
        )
    evs = [parse_ev(x, option=option) for x in items]
    for k, ev in enumerate(evs):
        if ev in evs[:k]:
            raise ConfigError(
                f"{option} {text!r}: EV {format_ev(ev)} is given twice; every step must differ"
            )
    return evs


def format_ev(ev: Fraction | float) -> str:
    """``+2``, ``-1/3``, ``0``, ``+0.5`` (EV steps as written)."""
    ev = Fraction(ev).limit_denominator(1000) if isinstance(ev, float) else Fraction(ev)
    if ev == 0:
        return "0"
    size = abs(ev)
    body = str(size) if size.denominator in (1, 3, 6) else f"{float(size):g}"
    return ("+" if ev > 0 else "-") + body


def ev_time(base: Fraction, ev: Fraction | float) -> Fraction:
    """``base * 2**ev``, exact for whole stops."""
    ev = Fraction(ev)
    if ev.denominator == 1:
        return Fraction(base) * Fraction(2) ** int(ev)
    return Fraction(base) * Fraction(2.0 ** float(ev))


# ---------------------------------------------------------------------------- display


def format_time(t: Fraction | float) -> str:
    """An exposure time as photographers write it: ``1/160``, ``1/4``, ``0.8"``, ``2"``.

    The camera driver's notation (one for the whole CLI,
    :func:`drivers.ptp.vendors.generic.format_exposure_time`): a time within 0.07
    stop of a marked shutter speed is shown as that mark, others as ``1/N`` or in
    seconds. The exact value always stays in the journal.
    """
    from drivers.ptp.vendors.generic import format_exposure_time

    return format_exposure_time(Fraction(t))


def format_times(times: Iterable[Fraction]) -> str:
    """``1/1000, 1/60, 0.8"``."""
    return ", ".join(format_time(t) for t in times)


# ---------------------------------------------------------------------------- validation

#: a requested time this close (in stops) to one the camera offers is snapped to it with
#: a note; farther off it is refused
SNAP_TOLERANCE_STOPS = 1 / 3


def _stops(a: Fraction, b: Fraction) -> float:
    """``log2(a / b)`` without overflow for huge or tiny exact values."""
    return (
        math.log2(a.numerator)
        - math.log2(a.denominator)
        - math.log2(b.numerator)
        + math.log2(b.denominator)
    )


@dataclass(frozen=True)
class ExposureRange:
    """The exposure times a camera can make.

    Attributes
    ----------
    allowed : tuple of Fraction
        The timed settings the camera offers, exact seconds, shortest first.
    bulb_max : Fraction, optional
        Longer times are made in bulb (the host opens and closes the shutter) up to
        this many seconds; None when the body or its driver cannot.
    """

    allowed: tuple[Fraction, ...]
    bulb_max: Fraction | None = None

    def __post_init__(self) -> None:
        times = tuple(sorted({Fraction(t) for t in self.allowed if Fraction(t) > 0}))
        if not times:
            raise LimitError("the camera reported no allowed exposure times")
        object.__setattr__(self, "allowed", times)

    @property
    def shortest(self) -> Fraction:
        """The shortest time."""
        return self.allowed[0]

    @property
    def longest(self) -> Fraction:
        """The longest time (in bulb when the camera times bulb exposures)."""
        return self.bulb_max if self.bulb_max is not None else self.allowed[-1]

    def describe(self) -> str:
        """``1/8000 to 30"`` (``, longer in bulb up to 1800"``)."""
        text = f"{format_time(self.shortest)} to {format_time(self.allowed[-1])}"
        if self.bulb_max is not None:
            text += f", longer in bulb up to {format_time(self.bulb_max)}"
        return text


@dataclass(frozen=True)
class Snapped:
    """A requested exposure time and the camera time that will be shot for it."""

    requested: Fraction
    time: Fraction
    label: str = ""

    @property
    def stops(self) -> float:
        """Signed distance, stops (positive: the camera time is longer)."""
        return _stops(self.time, self.requested)

    @property
    def exact(self) -> bool:
        """Whether the camera makes exactly the requested time (or shows it the same)."""
        return self.time == self.requested or format_time(self.time) == format_time(self.requested)

    def note(self) -> str:
        """``1/8000 is not a setting of the camera: 1/10000 is used (-0.32 stop)``."""
        what = self.label or format_time(self.requested)
        return (
            f"{what} is not a setting of the camera: {format_time(self.time)} is used "
            f"({self.stops:+.2f} stop)"
        )


def snap_time(t: Fraction, rng: ExposureRange, *, label: str = "") -> Snapped:
    """The camera time shot for ``t``: itself, its nearest setting within 1/3 stop, or refused.

    Raises
    ------
    LimitError
        When ``t`` lies farther than :data:`SNAP_TOLERANCE_STOPS` from every time the
        camera can make; the message gives the camera's range.
    """
    t = Fraction(t)
    what = label or format_time(t)
    if t <= 0:
        raise LimitError(f"exposure {what} must be longer than 0 s")
    if rng.bulb_max is not None and rng.allowed[-1] < t <= rng.bulb_max:
        return Snapped(t, t, label)  # timed by the host in bulb: exact
    best = min(rng.allowed, key=lambda a: abs(_stops(a, t)))
    if abs(_stops(best, t)) <= SNAP_TOLERANCE_STOPS + 1e-9:
        return Snapped(t, best, label)
    if t < rng.shortest or t > rng.longest:
        where = "shorter" if t < rng.shortest else "longer"
        raise LimitError(
            f"exposure {what} is {where} than the camera can make (its range is {rng.describe()})"
        )
    raise LimitError(
        f"exposure {what} is {abs(_stops(best, t)):.2f} stop from the camera's nearest "
        f"setting ({format_time(best)}); give a time within 1/3 stop of one it offers "
        f"(range {rng.describe()})"
    )


def snap_bracket(
    times: Sequence[Fraction], rng: ExposureRange, *, labels: Sequence[str] | None = None
) -> list[Snapped]:
    """Snap every time of a bracket (shortest first); refuse ranges and duplicates.

    Raises
    ------
    LimitError
        A time outside the camera's range, or two requested times that end up as the
        same camera time (the bracket would silently lose a frame).
    """
    if not times:
        raise ConfigError("an empty bracket")
    names = list(labels) if labels is not None else [""] * len(times)
    snapped = [snap_time(t, rng, label=n) for t, n in zip(times, names, strict=True)]
    by_time: dict[Fraction, Snapped] = {}
    for s in snapped:
        other = by_time.get(s.time)
        if other is not None:
            a = other.label or format_time(other.requested)
            b = s.label or format_time(s.requested)
            if other.requested == s.requested:
                what = f"exposure {b} is given twice"
            else:
                what = f"exposures {a} and {b} are both shot as {format_time(s.time)}"
            raise LimitError(f"{what}; every frame of a bracket needs its own time")
        by_time[s.time] = s
    return sorted(snapped, key=lambda s: s.time)


def check_ev_span(evs: Sequence[Fraction | float], rng: ExposureRange) -> None:
    """Refuse EV steps that span more stops than the camera's whole range, whatever base.

    Raises
    ------
    LimitError
        With the span and the camera's range.
    """
    steps = [Fraction(e) for e in evs]
    if not steps:
        return
    span = float(max(steps) - min(steps))
    width = _stops(rng.longest, rng.shortest)
    if span > width + 2 * SNAP_TOLERANCE_STOPS:
        shown = ",".join(format_ev(e) for e in sorted(steps))
        raise LimitError(
            f"EV steps {shown} span {span:g} stops, more than the camera's whole range "
            f"({rng.describe()}, {width:.1f} stops)"
        )


def ev_bracket(
    base: Fraction, evs: Iterable[Fraction | float], rng: ExposureRange | Sequence[Fraction]
) -> list[Snapped]:
    """Times ``base * 2**ev`` snapped to the camera's settings (refused, never dropped)."""
    if not isinstance(rng, ExposureRange):
        rng = ExposureRange(tuple(rng))
    evs = list(evs)
    times = [ev_time(base, ev) for ev in evs]
    labels = [f"EV {format_ev(ev)} from {format_time(base)} ({format_time(t)})"
              for ev, t in zip(evs, times, strict=True)]  # fmt: skip
    return snap_bracket(times, rng, labels=labels)


def nearest(value: Fraction | float, allowed: Sequence[Fraction]) -> Fraction:
    """The allowed time nearest to ``value`` in stops (log2)."""
    if not allowed:
        raise LimitError("the camera reported no allowed exposure times")
    v = Fraction(value)
    return min(allowed, key=lambda a: abs(_stops(Fraction(a), v)))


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
    #: log-average scene radiance (full-scale units per second), None when not metered
    average: float | None = None

    @property
    def stops(self) -> float:
        """Scene dynamic range in stops."""
        return math.log2(self.highlight / self.shadow)

    def metered_time(self) -> float:
        """The time that puts the log-average radiance at middle grey (seconds).

        Average metering as a reflected-light meter does it: the log-mean scene
        luminance lands at :data:`MIDDLE_GREY` of full scale (the 0.18 "key" of
        Reinhard, Stark, Shirley & Ferwerda 2002). EV brackets are centred on it.
        """
        level = self.average if self.average else math.sqrt(self.highlight * self.shadow)
        return MIDDLE_GREY / level


#: fraction of full scale (linear) where metering puts the scene's log-average
MIDDLE_GREY = 0.18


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
