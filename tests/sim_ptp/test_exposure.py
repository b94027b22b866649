import itertools
from fractions import Fraction

import pytest

from simulators.ptp.exposure import (
    F_NUMBER_CODES,
    ISO_CODES,
    SHUTTER_CODES,
    SHUTTER_LABELS,
    exposure_time_fraction,
    exposure_time_s,
    shutter_code,
    shutter_label,
)


def test_shutter_table_spans_30s_to_1_8000_in_third_stops():
    assert SHUTTER_LABELS[0] == "30" and SHUTTER_LABELS[-1] == "1/8000"
    assert len(SHUTTER_LABELS) == 18 * 3 + 1  # 18 stops, 1/3 stop apart
    assert len(set(SHUTTER_CODES)) == len(SHUTTER_CODES)
    assert all(a > b > 0 for a, b in itertools.pairwise(SHUTTER_CODES))


@pytest.mark.parametrize(
    ("label", "code"),
    [("30", 300000), ("1", 10000), ("1/60", 167), ("1/125", 80), ("1/160", 62),
     ("1/1000", 10), ("1/1250", 9), ("1/4000", 4), ("1/8000", 1)],
)  # fmt: skip
def test_golden_codes(label, code):
    assert shutter_code(label) == code
    assert shutter_label(code) == label


def test_codes_from_1_1000_down_are_the_nominal_time_to_0_1_ms():
    for label, code in zip(SHUTTER_LABELS, SHUTTER_CODES, strict=True):
        nominal = Fraction(label)
        if nominal >= Fraction(1, 1000):
            assert abs(code - nominal * 10000) <= Fraction(1, 2)


def test_the_code_is_the_exact_exposure():
    for code in SHUTTER_CODES:
        assert exposure_time_fraction(code) == Fraction(code, 10000)
        assert exposure_time_s(code) == code / 10000
    assert exposure_time_s(shutter_code("1/8000")) == 0.0001


def test_aperture_and_iso_tables():
    assert F_NUMBER_CODES[0] == 180 and F_NUMBER_CODES[-1] == 2200
    assert ISO_CODES[0] == 100 and ISO_CODES[-1] == 12800
    assert len(ISO_CODES) == 7 * 3 + 1
    for table in (F_NUMBER_CODES, ISO_CODES):
        assert list(table) == sorted(set(table))
