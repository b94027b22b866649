"""Plans, dry runs and the exposure planner."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import pytest

from rig.errors import ConfigError, LimitError
from rig.exposure import (
    Metering,
    NoiseModel,
    ev_bracket,
    format_time,
    nearest,
    parse_evs,
    parse_time,
    parse_times,
    plan_bracket,
)
from rig.plans import (
    Auto,
    Expose,
    Exposure,
    Meter,
    Move,
    Times,
    grid_positions,
    lightfield,
    position_for_azimuth,
    probe,
    summarize,
)

# 30 s .. 1/8000 s in 1/3 stops, as exact values
ALLOWED = sorted({Fraction(2 ** (k / 3)).limit_denominator(10000) / 8000 for k in range(0, 58)})


@pytest.mark.parametrize(
    ("text", "value"),
    [("1/250", Fraction(1, 250)), ("0.5", Fraction(1, 2)), ("2", Fraction(2)), ("30s", 30)],
)
def test_parse_time(text: str, value: Fraction) -> None:
    assert parse_time(text) == value


@pytest.mark.parametrize("bad", ["", "abc", "1/0", "-1", "0"])
def test_parse_time_errors(bad: str) -> None:
    with pytest.raises(ConfigError):
        parse_time(bad)


def test_parse_lists() -> None:
    assert parse_times("1/1000,1/60, 1/4") == [Fraction(1, 1000), Fraction(1, 60), Fraction(1, 4)]
    assert parse_evs("-4,-2,0,2,4") == [-4, -2, 0, 2, 4]
    with pytest.raises(ConfigError):
        parse_evs("-2,x")


def test_format_time() -> None:
    assert format_time(Fraction(1, 250)) == "1/250"
    assert format_time(Fraction(2)) == '2"'
    assert format_time(Fraction(6, 10)) == '0.6"'
    assert format_time(Fraction(62, 10000)) == "1/160"  # the body's 1/160, not "1/161"


def test_nearest_and_ev_bracket() -> None:
    assert (
        nearest(Fraction(1, 251), ALLOWED) == Fraction(1, 250)
        or abs(math.log2(float(nearest(Fraction(1, 251), ALLOWED)) * 250)) < 1 / 6
    )
    times = ev_bracket(Fraction(1, 60), [-2, 0, 2], ALLOWED)
    assert len(times) == 3 and [s.time for s in times] == sorted(s.time for s in times)
    with pytest.raises(LimitError, match="given twice"):  # refused, never silently dropped
        ev_bracket(Fraction(1, 60), [-2, 0, 2, 2], ALLOWED)


def test_serpentine_grid() -> None:
    g = grid_positions(3, 2, 10.0)
    assert [p for p, _ in g] == ["r00c00", "r00c01", "r00c02", "r01c02", "r01c01", "r01c00"]
    assert g[0][1] == {"x": -10.0, "y": 5.0}
    with pytest.raises(ConfigError):
        grid_positions(0, 2, 10.0)


def test_probe_plan_steps_and_names() -> None:
    assert position_for_azimuth(90) == "az090"
    assert position_for_azimuth(-45) == "azm045"
    assert position_for_azimuth(12.5) == "az012p5"
    plan = probe(Times((Fraction(1, 100), Fraction(1, 10))))
    steps = []
    reply = None
    while True:
        try:
            step = plan.send(reply)
        except StopIteration:
            break
        reply = None
        steps.append(step)
        if isinstance(step, Meter):
            reply = [Exposure(t) for t in step.policy.times]
    moves = [s for s in steps if isinstance(s, Move)]
    shots = [s for s in steps if isinstance(s, Expose)]
    assert [m.target for m in moves] == [{"azimuth": 0.0}, {"azimuth": 90.0}]
    assert [(s.position, s.index) for s in shots] == [
        ("az000", 0),
        ("az000", 1),
        ("az090", 0),
        ("az090", 1),
    ]


def test_dry_run_summary() -> None:
    plan = lightfield(2, 2, 5.0, Auto())
    s = summarize(
        plan,
        assume_bracket=[Exposure(Fraction(1, 10)), Exposure(Fraction(1, 2))],
        move_seconds=lambda a, b: 1.0,
        bytes_per_frame=1000,
        link_bytes_per_s=1000.0,
    )
    assert len(s.positions) == 4 and len(s.shots) == 8
    assert s.exposure_s == pytest.approx(4 * 0.6)
    assert s.motion_s == 4.0 and s.transfer_s == 8.0 and s.disk_bytes == 8000
    assert s.metered


@pytest.mark.parametrize("stops", [8, 14, 20])
def test_planner_covers_the_range(stops: int) -> None:
    noise = NoiseModel()
    m = Metering(highlight=500.0, shadow=500.0 / 2**stops)
    choice = plan_bracket(m, ALLOWED, noise=noise, target_snr=10)
    times = choice.times
    assert times == sorted(times) and set(times) <= set(ALLOWED)
    # highlights unclipped in the shortest frame
    assert m.highlight * float(times[0]) <= noise.clip_margin
    # shadows reach the SNR target in the longest frame
    e = m.shadow * float(times[-1]) * noise.full_well_e
    assert noise.snr(e) >= 10 - 1e-9
    # contiguous coverage: each frame saturates below where the previous reaches SNR 10
    e_req = noise.electrons_for_snr(10)
    for a, b in itertools.pairwise(times):
        assert noise.clip_margin / float(b) >= e_req / (float(a) * noise.full_well_e) - 1e-12
    assert len(times) <= choice.fixed_2ev_count


def test_planner_low_range_scene_gets_fewer_shots() -> None:
    low = plan_bracket(Metering(100.0, 100.0 / 2**6), ALLOWED)
    high = plan_bracket(Metering(100.0, 100.0 / 2**20), ALLOWED)
    assert len(low.times) == 1 and len(high.times) > len(low.times)


def test_planner_refuses_nonsense() -> None:
    with pytest.raises(ConfigError):
        plan_bracket(Metering(0.0, 1.0), ALLOWED)
