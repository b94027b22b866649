"""The driver against the corrected simulator: issue 17's items 1 to 5 and 7.

Each test runs the real driver over a real pty (or the ``sim://`` scheme) against the
simulated GRBL whose firmware facts ``test_firmware_facts.py`` pins to the source.
"""

from __future__ import annotations

import re
import termios
import time
import warnings
from typing import Any

import pytest

from drivers.motion import (
    FirmwareMismatch,
    FirmwareWarning,
    GrblAlarm,
    HomingRequired,
    MotionLocked,
    SerialLink,
    StoppedShort,
    TrafficLog,
)
from rig.errors import LimitError
from rig.motion_url import make_simulator, open_motion
from rig.profile import parse_profile
from simulators.clock import Clock
from simulators.grbl import PtyPort
from tests.motion.conftest import Rig, gantry_profile


def axis(**kw: Any) -> dict[str, Any]:
    base = {
        "controller_axis": "X", "unit": "mm", "steps_per_unit": 80.0, "min": 0.0,
        "max": 200.0, "max_rate": 6000.0, "acceleration": 500.0, "tolerance": 0.02,
    }  # fmt: skip
    base.update(kw)
    return {k: v for k, v in base.items() if v is not None}


def profile_of(homing: bool = True, **kw: Any):
    return parse_profile(
        {
            "name": "t",
            "settle_time": 0.0,
            "homing": {"enabled": homing},
            "axes": {"x": axis(**kw)},
        },
        "t.toml",
    )


class PtyRig:
    """A simulator on a pty and a driver for it; ``open()`` may be called again."""

    def __init__(self, tmp_path, profile, *, clock: Clock | None = None, **sim: Any) -> None:
        self.clock = clock or Clock(0.01)
        self.profile = profile
        sim.setdefault("boot_delay", 0.2)
        self.sim = make_simulator(profile, clock=self.clock, **sim)
        self.pty = PtyPort(self.sim, link_path=str(tmp_path / "ttyGRBL"))
        self.traffic = TrafficLog()
        self.motion: Any = None

    def open(self, **options: Any):
        if self.motion is not None:
            self.motion.close()
        options.setdefault("banner_timeout", 0.5)
        options.setdefault("response_timeout", 1.0)
        self.motion = open_motion(
            self.pty.path, self.profile, clock=self.clock, traffic=self.traffic, **options
        )
        return self.motion

    def close(self) -> None:
        if self.motion is not None:
            self.motion.close()
        self.pty.close()
        self.sim.close()


@pytest.fixture
def pty_rig(tmp_path):
    made: list[PtyRig] = []

    def make(profile, **kw: Any) -> PtyRig:
        d = tmp_path / f"r{len(made)}"
        d.mkdir()
        r = PtyRig(d, profile, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


# ---------------------------------------------------------------- 1. machine coordinates


@pytest.mark.parametrize("home", ["min", "max"])
def test_homed_rig_lands_where_the_plan_says(pty_rig, home) -> None:
    """x in [0, 200] is machine [-200, 0] (origin -200); after $H the axis sits $27 off
    its switch, at logical 1 (switch at x=0) or 199 (switch at x=200), not at 0."""
    r = pty_rig(profile_of(origin=-200.0, home=home))
    m = r.open()
    assert r.sim.settings[23] == (1 if home == "min" else 0)
    here = m.home()
    assert here["x"] == pytest.approx(1.0 if home == "min" else 199.0)
    assert r.sim.world_position[0] == pytest.approx(here["x"])
    for x in (150.0, 0.0, 200.0, 37.5):
        rep = m.move_to({"x": x})
        assert rep.position["x"] == pytest.approx(x, abs=0.02)
        assert r.sim.world_position[0] == pytest.approx(x, abs=0.02)  # the camera is there
        assert -200 <= r.sim.position[0] <= 0  # GRBL's machine range
    assert b"G53" in r.traffic.sent()


def test_unhomed_rig_lands_where_its_declared_origin_says(pty_rig) -> None:
    r = pty_rig(profile_of(homing=False), start={"x": 40.0})  # the carriage is at x=40
    m = r.open()
    with pytest.raises(HomingRequired, match="set-origin"):
        m.move_to({"x": 150})
    m.set_origin({"x": 40})  # the operator measured it
    m.move_to({"x": 150})
    assert r.sim.world_position[0] == pytest.approx(150, abs=0.02)
    assert r.sim.position[0] == pytest.approx(110, abs=0.02)  # MPos counts from power-up


# ---------------------------------------------------------------- 2. profile against $$


def test_range_outside_the_firmware_travel_is_refused_naming_both_numbers(pty_rig) -> None:
    """A plan to -40 on a firmware with 20 of travel: refused before any move, with the
    cause (`$130=20`) and both ranges named, not ALARM:2 on every resume."""
    r = pty_rig(profile_of(min=-40.0, max=0.0, origin=0.0, home="min"))
    r.sim.settings[130] = 20.0
    m = r.open()
    assert m.problems and "$130=20" in m.problems[0]
    mark = r.traffic.mark()
    with pytest.raises(FirmwareMismatch) as info:
        m.move_to({"x": -30})
    text = str(info.value)
    assert "[-40, 0]" in text and "[-20, 0]" in text and "$130=40" in text
    assert "nothing was sent" in text
    sent = r.traffic.sent_since(mark)
    assert not re.search(rb"G[01] |\$J=", sent), sent


def test_homing_side_and_homing_switch_setting_are_checked(pty_rig) -> None:
    r = pty_rig(profile_of(origin=-200.0, home="min"))
    r.sim.settings[23] = 0  # the board homes X toward +, the profile says the switch is at min
    m = r.open()
    assert any("$23=0" in p and "set bit 0" in p for p in m.problems)
    with pytest.raises(FirmwareMismatch):
        m.move_to({"x": 10})
    r2 = pty_rig(profile_of(origin=-200.0))
    r2.sim.settings[22] = 0
    m2 = r2.open()
    assert any("$22=0" in p for p in m2.problems)


def test_rates_accelerations_and_pull_off_differences_warn(pty_rig) -> None:
    prof = parse_profile(
        {
            "homing": {"enabled": True, "pull_off": 2.0},
            "axes": {"x": axis(origin=-200.0, speed=9000.0)},
        },
        "t.toml",
    )
    r = pty_rig(prof)
    r.sim.settings.update({110: 3000.0, 120: 100.0, 27: 1.0, 21: 0})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = r.open()
    texts = [str(w.message) for w in caught if issubclass(w.category, FirmwareWarning)]
    assert any("$110=3000" in t and "max_rate = 6000" in t for t in texts)
    assert any("speed = 9000" in t and "above $110=3000" in t for t in texts)
    assert any("$120=100" in t for t in texts)
    assert any("$27=1" in t and "pull_off = 2" in t for t in texts)
    assert any("$21=0 (hard limits)" in t for t in texts)
    assert not m.problems  # costs time, not safety


def test_soft_limit_of_the_firmware_is_checked_before_sending(pty_rig) -> None:
    r = pty_rig(profile_of(origin=-200.0, home="min"))
    m = r.open()
    m.home()
    m.set_origin({"x": -10})  # an operator's override: now x=195 would be machine +6
    mark = r.traffic.mark()
    with pytest.raises(LimitError, match=r"\$130"):
        m.move_to({"x": 195})
    assert b"G53" not in r.traffic.sent_since(mark)


# ---------------------------------------------------------------- 3. alarm unlock


def test_unlock_after_a_soft_limit_alarm_waits_out_the_500_ms_lockout(pty_rig) -> None:
    """An instant clock: simulated time passes only when someone sleeps on it, so the
    500 ms window is exact. The old driver reset ~50 ms after the alarm; GRBL dropped
    that reset and the unlock timed out."""
    r = pty_rig(profile_of(origin=-200.0, home="min"), clock=Clock(0))
    m = r.open()
    m.home()
    m.move_to({"x": 100})
    c = m.controller
    with pytest.raises(GrblAlarm) as info:
        c.move({"X": 5.0})  # machine +5: outside [-200, 0], GRBL's own ALARM:2
    assert info.value.code == 2 and not info.value.position_lost
    mark = r.traffic.mark()
    with pytest.raises(MotionLocked):
        m.move_to({"x": 50})
    m.unlock()
    assert r.traffic.sent_since(mark).count(b"\x18") == 1  # one reset, after the pause
    assert m.position_known  # ALARM:2 keeps the position; the frame was put back
    m.move_to({"x": 50})
    assert r.sim.world_position[0] == pytest.approx(50, abs=0.02)


def test_unlock_right_after_the_alarm_line_still_gets_through(pty_rig) -> None:
    """Real time (scale 1): the reset goes out only after GRBL's 500 ms pause (report.c),
    however early ``unlock()`` is called; one reset, no retry."""
    from drivers.motion.grbl_lines import Alarm

    r = pty_rig(profile_of(origin=-200.0, home="min"), clock=Clock(1.0), boot_delay=0.05)
    m = r.open()
    c = m.controller
    c.unlock()  # the start-up lock; MPos 0 after power-up
    c.link.write(b"G53 G0 X5\n")  # outside [-200, 0]: ALARM:2 from GRBL itself
    assert c._read_until(lambda msg: isinstance(msg, Alarm), wall=2.0) is not None
    mark = r.traffic.mark()
    t0 = time.monotonic()
    c.unlock()
    assert time.monotonic() - t0 >= 0.25  # it waited for the pause to end (not ~0 s)
    assert r.traffic.sent_since(mark).count(b"\x18") == 1
    assert c.locked_reason is None and not c.needs_reset


# ---------------------------------------------------------------- 4. across connections


def test_position_survives_between_connections_and_a_reset_is_never_missed(pty_rig) -> None:
    r = pty_rig(profile_of(homing=False))
    m = r.open()
    assert not m.position_known and "reset when the port was opened" in m.unknown_reason
    m.set_origin()
    m.move_to({"x": 90})
    m = r.open()  # another `rig` command: the port keeps DTR up, no reset
    assert m.position_known and m.position()["x"] == pytest.approx(90, abs=0.02)
    m.jog({"x": 5})
    assert r.sim.world_position[0] == pytest.approx(95, abs=0.02)
    assert r.pty.resets == 1
    # the board loses power while no one has the port open: its banner goes nowhere
    m.close()
    assert r.pty.wait_closed()
    r.sim.power_off()
    r.sim.power_on()
    m = r.open()
    assert not m.position_known and "has been reset since" in m.unknown_reason
    assert m.position()["x"] == pytest.approx(0, abs=0.01)  # what it reports...
    assert r.sim.world_position[0] == pytest.approx(95, abs=0.02)  # ...is not where it is
    with pytest.raises(HomingRequired):
        m.move_to({"x": 10})
    # a program that sets HUPCL again (stty hupcl) drops DTR on close: the next open
    # resets the board, and the driver sees the banner
    m.set_origin({"x": 95})
    m.close()
    link = SerialLink(r.pty.path, keep_dtr=False)
    link.open()
    assert r.pty.wait_host(open=True)
    fd = link._port.fileno()
    attrs = termios.tcgetattr(fd)
    termios.tcsetattr(fd, termios.TCSANOW, [*attrs[:2], attrs[2] | termios.HUPCL, *attrs[3:]])
    link.close()
    assert r.pty.wait_closed()  # the pty side has seen the close (and the DTR drop)
    m = r.open()
    assert not m.position_known and "reset when the port was opened" in m.unknown_reason
    assert r.pty.resets == 2


# ---------------------------------------------------------------- 5. stopped short


def test_a_move_that_stops_short_is_diagnosed_and_its_rest_cleared(pty_rig) -> None:
    r = pty_rig(profile_of(homing=False))
    m = r.open()
    m.set_origin()
    r.sim.arm_stop_short(at=0.4)
    with pytest.raises(StoppedShort) as info:
        m.move_to({"x": 150})
    text = str(info.value)
    assert "stopped at X=" in text and "short of the target X=150.000" in text
    assert "check the cable and power" not in text
    stopped = r.sim.world_position[0]
    assert 0 < stopped < 150
    assert info.value.position["X"] == pytest.approx(stopped, abs=0.02)
    m.controller.resume()  # a later cycle start must not run the old rest any more
    m.status()
    assert not r.sim.is_moving and r.sim.world_position[0] == pytest.approx(stopped, abs=0.02)
    assert m.position_known  # reset at rest: GRBL kept its position; the frame is back
    m.move_to({"x": 150})
    assert r.sim.world_position[0] == pytest.approx(150, abs=0.02)


# ---------------------------------------------------------------- 7. buffered links


def test_a_link_that_holds_each_line_until_the_next_byte(pty_rig) -> None:
    r = pty_rig(gantry_profile(), buffered_input=True)
    m = r.open()
    c = m.controller
    assert m.info.settings[100] == 80.0 and m.info.settings[131] == 200.0
    assert "OPT" in " ".join(c.messages)
    m.home()
    for x, y in ((10, 20), (150, 5), (60, 180), (0, 0), (199, 199)):
        rep = m.move_to({"x": x, "y": y})
        assert rep.position == pytest.approx({"x": x, "y": y}, abs=0.02)
        assert r.sim.world_position[:2] == pytest.approx((x, y), abs=0.02)
    assert c.lost_oks == 0
    sent = r.traffic.sent()
    # every $G was one the driver meant (connect, marks), none a barrier for a "lost" ok
    assert sent.count(b"$G\n") == 2


# ---------------------------------------------------------------- 6. messages


def test_homing_fail_text_is_said_once(pty_rig) -> None:
    prof = parse_profile(
        {"homing": {"enabled": True, "pull_off": 0.05}, "axes": {"x": axis(origin=-200.0)}},
        "t.toml",
    )
    r = pty_rig(prof)  # a pull-off inside the switch's release distance: ALARM:8
    m = r.open()
    with pytest.raises(GrblAlarm) as info:
        m.home()
    text = str(info.value)
    assert info.value.code == 8
    assert text.count("Homing fail") == 1 and text.count("Pull off travel failed") == 1
    assert "home the rig" in text


def test_locked_advice_offers_homing_only_to_rigs_that_can_home(pty_rig) -> None:
    r = pty_rig(profile_of(homing=False))
    m = r.open()
    m.set_origin()
    c = m.controller
    r.sim.arm_alarm_mid_move(code=1, at=0.3)
    with pytest.raises(GrblAlarm) as info:
        m.move_to({"x": 150})
    assert "rig motion home" not in str(info.value) and "set-origin" in str(info.value)
    with pytest.raises(MotionLocked) as locked:
        m.move_to({"x": 10})
    assert "home" not in str(locked.value) and "set-origin" in str(locked.value)
    assert c.needs_reset


def test_rig_profile_gantry_example_homes_to_its_documented_place(tmp_path) -> None:
    from pathlib import Path

    from rig.profile import load_profile

    prof = load_profile(Path(__file__).resolve().parents[2] / "examples/profiles/gantry_xy.toml")
    sim = make_simulator(prof, clock=Clock(0.01), boot_delay=0.0)
    pty = PtyPort(sim, link_path=str(tmp_path / "tty"))
    try:
        m = open_motion(pty.path, prof, clock=sim.clock, banner_timeout=0.5)
        assert not m.problems
        assert m.home() == {"x": 1.0, "y": 1.0}  # machine -299: $27 off the X0 Y0 switches
        assert sim.position[:2] == (-299.0, -299.0)
        m.move_to({"x": 150, "y": 300})
        assert sim.world_position[:2] == pytest.approx((150, 300), abs=0.02)
        m.close()
    finally:
        pty.close()
        sim.close()


def test_rig_fixture_still_homes(rig: Rig) -> None:
    assert rig.motion.home() == {"x": 1.0, "y": 1.0}
