"""Rig profiles: the shipped examples load; bad profiles are ConfigErrors naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.errors import ConfigError
from rig.motion_url import simulator_settings
from rig.profile import load_profile, parse_profile

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "profiles"


def test_examples_load() -> None:
    turntable = load_profile(EXAMPLES / "turntable.toml")
    assert list(turntable.axes) == ["azimuth"]
    az = turntable.axes["azimuth"]
    assert (az.controller_axis, az.unit, az.minimum, az.maximum) == ("X", "deg", -180, 360)
    assert not turntable.homing_enabled
    gantry = load_profile(EXAMPLES / "gantry_xy.toml")
    assert [a.controller_axis for a in gantry.axes.values()] == ["X", "Y"]
    assert gantry.homing_required
    assert [a.origin for a in gantry.axes.values()] == [-300.0, -300.0]
    assert [a.home for a in gantry.axes.values()] == ["min", "min"]
    assert gantry.pull_off == 1.0
    settings, axis_map = simulator_settings(gantry)
    assert settings[100] == 80 and settings[110] == 6000 and settings[22] == 1
    # GRBL's soft limits check machine [-$130, 0] = [-300, 0]: x in [0, 300] at origin -300
    assert settings[20] == 1 and settings[130] == 300
    assert settings[23] == 3 and settings[27] == 1.0  # homes X and Y toward -, 1 mm pull-off
    assert axis_map == {"X": "x", "Y": "y"}
    spec = gantry.axes["x"].spec()
    assert (spec.origin, spec.home, spec.max_rate, spec.acceleration) == (-300, "min", 6000, 500)
    t_settings, _ = simulator_settings(turntable)
    assert (t_settings[22], t_settings[20], t_settings[23]) == (0, 0, 0)


BASE = {
    "axes": {
        "x": {
            "controller_axis": "X", "steps_per_unit": 80, "min": 0, "max": 100,
            "max_rate": 1000, "acceleration": 100,
        }
    }
}  # fmt: skip


def with_axis(**changes):
    axis = {**BASE["axes"]["x"], **changes}
    return {"axes": {"x": {k: v for k, v in axis.items() if v is not None}}}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({}, "needs at least one"),
        ({"axes": {"theta": BASE["axes"]["x"]}}, "unknown logical axis"),
        (with_axis(controller_axis="Q"), "controller_axis"),
        (with_axis(unit="deg"), "measured in mm"),
        (with_axis(min=100), "must be below max"),
        (with_axis(steps_per_unit=0), "must be > 0"),
        (with_axis(max_rate="fast"), "expected a number"),
        (with_axis(tolerance=0.001), "finer than half a step"),
        (with_axis(max_rate=None), "missing required key 'max_rate'"),
        (with_axis(bogus=1), "unknown key"),
        ({**BASE, "homing": {"required": True}}, "needs enabled"),
        ({**BASE, "settle_time": -1}, "settle_time"),
        ({**BASE, "flavour": "x"}, "unknown key"),
        (with_axis(home="left"), 'expected "min" or "max"'),
        (with_axis(origin="far"), "expected a number"),
        ({**BASE, "homing": {"enabled": True, "pull_off": -1}}, "pull_off"),
        ({**BASE, "homing": {"enabled": True, "pull_of": 1}}, "unknown key"),
        (
            {"axes": {"x": BASE["axes"]["x"], "y": {**BASE["axes"]["x"]}}},
            "already used by x",
        ),
    ],
)
def test_bad_profiles(data, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        parse_profile(data, "rig.toml")
    assert "rig.toml" in str(info.value)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_profile(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[axes.x\ncontroller_axis = ", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_profile(bad)
