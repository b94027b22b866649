"""Exposure tables of the simulated camera and how their codes go on the wire.

ExposureTime 0x500D (u32)
    ISO 15740 5.5.4 defines the value in units of 0.1 ms (1/10000 s). The code always
    means exactly that here: the sensor integrates for ``code / 10000`` seconds, and the
    EXIF ExposureTime of the file is the reduced fraction ``code/10000``; libgphoto2
    shows the same number (``_get_ExpTime`` prints ``code/10000.0`` with ``%0.4fs``).

    The camera offers the 55 nominal settings from 30 s to 1/8000 s in 1/3 stops. From
    1/1000 s (code 10) down to 30 s (code 300000) each nominal value is rounded to the
    nearest 0.1 ms (1/60 s -> 167 = 16.7 ms, as Nikon bodies report it) and the codes
    are all distinct. The nine nominal settings faster than 1/1000 s (1/8000 ...
    1/1250) cannot all be told apart in 0.1 ms units (1/6400 and 1/5000 both round to
    2), so they take the only distinct codes left, 1 ... 9, i.e. 0.1 ms ... 0.9 ms.
    Consequence, stated once: at the fast end the *real* times are steps of 0.1 ms,
    not 1/3 stops (the nominal "1/4000" exposes for 0.4 ms). Every code stays exact, so
    a merge that uses the reported time is right; an exposure planner that needs true
    1/3-stop spacing should stay at 1/1000 s or slower.

FNumber 0x5007 (u16, f-number x 100) and ExposureIndex 0x500F (u16 ISO)
    The usual marked 1/3-stop values, f/1.8 ... f/22 and ISO 100 ... 12800; the sensor
    model uses the marked number (code / 100 and the ISO code as is).
"""

from __future__ import annotations

from fractions import Fraction

#: nominal shutter speeds, longest first, as marked on a camera (seconds)
SHUTTER_LABELS: tuple[str, ...] = (
    "30", "25", "20", "15", "13", "10", "8", "6", "5", "4", "3.2", "2.5", "2", "1.6",
    "1.3", "1", "0.8", "0.6", "0.5", "0.4", "0.3", "1/4", "1/5", "1/6", "1/8", "1/10",
    "1/13", "1/15", "1/20", "1/25", "1/30", "1/40", "1/50", "1/60", "1/80", "1/100",
    "1/125", "1/160", "1/200", "1/250", "1/320", "1/400", "1/500", "1/640", "1/800",
    "1/1000", "1/1250", "1/1600", "1/2000", "1/2500", "1/3200", "1/4000", "1/5000",
    "1/6400", "1/8000",
)  # fmt: skip

#: units of ExposureTime 0x500D per second (ISO 15740: 0.1 ms)
EXPOSURE_TIME_UNITS_PER_S = 10000


def _nominal_seconds(label: str) -> Fraction:
    return Fraction(label)


def _shutter_codes() -> tuple[int, ...]:
    codes: list[int] = []
    fast = [lab for lab in SHUTTER_LABELS if _nominal_seconds(lab) < Fraction(1, 1000)]
    for label in SHUTTER_LABELS:
        t = _nominal_seconds(label)
        if t >= Fraction(1, 1000):
            codes.append(round(t * EXPOSURE_TIME_UNITS_PER_S))
        else:
            # fastest label gets code 1, the next 2, ... (see the module docstring)
            codes.append(len(fast) - fast.index(label))
    return tuple(codes)


#: ExposureTime codes in the same order as :data:`SHUTTER_LABELS` (strictly decreasing)
SHUTTER_CODES: tuple[int, ...] = _shutter_codes()

#: f-numbers x 100, widest first (f/1.8 ... f/22 in 1/3 stops)
F_NUMBER_CODES: tuple[int, ...] = (
    180, 200, 220, 250, 280, 320, 350, 400, 450, 500, 560, 630, 710, 800, 900, 1000,
    1100, 1300, 1400, 1600, 1800, 2000, 2200,
)  # fmt: skip

#: ISO speeds (ExposureIndex codes), ISO 100 ... 12800 in 1/3 stops
ISO_CODES: tuple[int, ...] = (
    100, 125, 160, 200, 250, 320, 400, 500, 640, 800, 1000, 1250, 1600, 2000, 2500,
    3200, 4000, 5000, 6400, 8000, 10000, 12800,
)  # fmt: skip


def exposure_time_s(code: int) -> float:
    """Seconds the sensor integrates for ExposureTime code ``code`` (exactly code/10000)."""
    return code / EXPOSURE_TIME_UNITS_PER_S


def exposure_time_fraction(code: int) -> Fraction:
    """ExposureTime code as an exact fraction of a second (for EXIF rationals)."""
    return Fraction(code, EXPOSURE_TIME_UNITS_PER_S)


def shutter_label(code: int) -> str:
    """Nominal label (``"1/250"``) of an ExposureTime code of this camera."""
    return SHUTTER_LABELS[SHUTTER_CODES.index(code)]


def shutter_code(label: str) -> int:
    """ExposureTime code of a nominal label such as ``"1/250"`` or ``"2.5"``."""
    return SHUTTER_CODES[SHUTTER_LABELS.index(label)]


__all__ = [
    "EXPOSURE_TIME_UNITS_PER_S",
    "F_NUMBER_CODES",
    "ISO_CODES",
    "SHUTTER_CODES",
    "SHUTTER_LABELS",
    "exposure_time_fraction",
    "exposure_time_s",
    "shutter_code",
    "shutter_label",
]
