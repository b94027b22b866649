"""The simulated GRBL pinned to the real firmware, one fact per test, each citing its source.

Sources are gnea/grbl 1.1h files (``grbl/<file>.c``, function named); the reset on open
is the Arduino board's DTR auto-reset plus Linux's ``HUPCL`` handling (``termios(3)``).
"""

from __future__ import annotations

import os
import time

import pytest
import serial

from simulators.clock import Clock
from simulators.grbl import GrblSim, PtyPort, SimConfig
from tests.motion.test_simulator import Host


def make(clock: Clock | None = None, **config) -> tuple[GrblSim, Host]:
    config.setdefault("boot_delay", 0.0)
    sim = GrblSim(SimConfig(**config), clock=clock or Clock(0.01))
    host = Host(sim)
    host.until(lambda g: any(x.startswith("Grbl 1.1h") for x in g))
    return sim, host


def mpos(report: str) -> list[float]:
    return [float(v) for v in report.split("MPos:")[1].split("|", maxsplit=1)[0].split(",")]


@pytest.mark.parametrize("direction", [0, 1])
def test_soft_limits_allow_minus_travel_to_zero_whatever_the_homing_direction(direction) -> None:
    """system.c ``system_check_travel_limits``: ``target > 0 || target < -$13x`` fails.

    Without ``HOMING_FORCE_SET_ORIGIN`` (config.h leaves it off) ``$23`` plays no part:
    with ``$20=1`` and ``$130=20``, ``G0 X5`` is ALARM:2 and ``G0 X-5`` is fine.
    """
    sim, h = make(settings={22: 1, 20: 1, 23: direction, 130: 20})
    try:
        h.until(lambda g: any("unlock" in x for x in g) or True)
        assert h.ask("$X")[-1] == "ok"
        assert h.ask("$J=G90 X5 F100") == ["error:15"]  # jogs: gcode.c, error 15
        assert h.ask("G0 X-5") == ["ok"]
        h.ask("G4 P0")
        assert mpos(h.status())[0] == -5.0
        assert h.ask("$J=G90 X-21 F100") == ["error:15"]
        h.sim.receive(b"G0 X5\n")
        assert h.until(lambda g: "[MSG:Reset to continue]" in g) == [
            "ALARM:2",
            "[MSG:Reset to continue]",
        ]
        assert sim.position[0] == -5.0  # limits.c limits_soft_check: the block never ran
    finally:
        sim.close()


@pytest.mark.parametrize(("direction", "expected"), [(0, -1.0), (1, -(300.0 - 1.0))])
def test_homing_leaves_the_axis_at_minus_pull_off_not_zero(direction, expected) -> None:
    """limits.c ``limits_go_home``: ``set_axis_position = -$27`` on an axis homed toward
    +, ``$13x - $27`` below zero (``max_travel + pulloff``) on one homed toward -.

    The axis ends ``$27`` off its switch; nothing sets the machine position to 0.
    """
    settings = {22: 1, 23: direction * 7, 27: 1.0, 130: 300, 100: 80, 110: 6000, 120: 500,
                24: 600, 25: 3000}  # fmt: skip
    sim, h = make(settings=settings, start={"X": -150.0, "Y": -150.0, "Z": -150.0})
    try:
        assert h.ask("$H") == ["ok"]
        st = h.status()
        assert st.startswith("<Idle|")
        assert mpos(st)[0] == pytest.approx(expected)
        switch = -300.0 if direction else 0.0
        assert abs(sim.physical_position[0] - switch) == pytest.approx(1.0, abs=1e-6)
        # the frame is the homed machine's: MPos now reads the physical position
        assert sim.physical_position[0] == pytest.approx(expected)
    finally:
        sim.close()


def test_default_build_homes_z_first_then_x_and_y_together() -> None:
    """config.h: ``HOMING_CYCLE_0 (1<<Z_AXIS)``, ``HOMING_CYCLE_1 ((1<<X_AXIS)|(1<<Y_AXIS))``.

    Each cycle is seek, pull-off, locate, pull-off (limits.c ``limits_go_home``:
    ``n_cycle = 2*N_HOMING_LOCATE_CYCLE+1``), with the ``$26`` debounce after each.
    """
    fast = {120: 1e5, 121: 1e5, 122: 1e5}  # near-instant ramps: seek time is distance/rate
    sim, h = make(settings={22: 1, 25: 3000, 24: 600, **fast}, start={"X": -50, "Y": -80, "Z": -20})
    try:
        assert h.ask("$H") == ["ok"]
        phases = [(p.axes, p.phase) for p in sim.homing_log if p.phase != "debounce"]
        assert phases == [
            ("Z", "seek"), ("Z", "pull-off"), ("Z", "locate"), ("Z", "pull-off 2"),
            ("XY", "seek"), ("XY", "pull-off"), ("XY", "locate"), ("XY", "pull-off 2"),
        ]  # fmt: skip
        z_end = max(p.ended for p in sim.homing_log if p.axes == "Z")
        assert z_end <= min(p.started for p in sim.homing_log if p.axes == "XY")
        # X and Y seek at the same time; Y has further to go and arrives later
        seek = next(p for p in sim.homing_log if p.axes == "XY" and p.phase == "seek")
        assert seek.ended - seek.started == pytest.approx(80 / 50, rel=0.05)  # 3000 mm/min
        assert [round(v, 3) for v in mpos(h.status())] == [-1.0, -1.0, -1.0]
    finally:
        sim.close()


def test_no_z_switch_with_the_default_cycles_is_alarm_9_then_ok_then_reset() -> None:
    """limits.c: an approach that ends without its switch is ``EXEC_ALARM_HOMING_FAIL_APPROACH``
    (ALARM:9); the ``$H`` line still returns ``ok`` (system.c returns STATUS_OK after
    ``mc_homing_cycle``), then the system abort prints the banner and the alarm lock.
    """
    sim, h = make(settings={22: 1, 25: 6000, 132: 10, 122: 1e5}, switches="XY")
    try:
        h.sim.receive(b"$H\n")
        out = h.until(lambda g: any("unlock" in x for x in g))
        assert out == ["ALARM:9", "ok", "Grbl 1.1h ['$' for help]", "[MSG:'$H'|'$X' to unlock]"]
        seek = sim.homing_log[0]
        assert (seek.axes, seek.phase) == ("Z", "seek")
        assert seek.ended - seek.started == pytest.approx(15 / 100, rel=0.05)  # 1.5 x $132
        assert len(sim.homing_log) == 1  # X and Y never started
    finally:
        sim.close()


def test_pull_off_that_does_not_clear_the_switch_is_alarm_8() -> None:
    """limits.c: after a pull-off, ``limits_get_state() & cycle_mask`` is
    ``EXEC_ALARM_HOMING_FAIL_PULLOFF`` (ALARM:8)."""
    sim, h = make(settings={22: 1, 27: 0.05, 25: 6000}, switch_release=0.1)
    try:
        out = h.ask("$H")
        assert out[:2] == ["ALARM:8", "ok"]
    finally:
        sim.close()


def test_alarm_lockout_drops_a_reset_sent_within_500_ms() -> None:
    """report.c ``report_alarm_message``: ``delay_ms(500)`` after ``ALARM:N``; protocol.c
    ``protocol_exec_rt_system`` then prints ``[MSG:Reset to continue]`` and clears
    ``EXEC_RESET`` ("Disable any existing reset") before its critical-event loop, which
    answers nothing until the next reset.

    An instant clock: simulated time moves only when the test sleeps on it, so the
    500 ms window is exact whatever the machine's load.
    """
    clock = Clock(0)
    sim, h = make(clock, settings={22: 1, 20: 1, 130: 20})
    try:
        h.ask("$X")
        h.sim.receive(b"G0 X5\n")
        assert h.until(lambda g: "ALARM:2" in g) == ["ALARM:2"]
        t_alarm = clock.now()
        h.sim.receive(b"\x18?")  # well inside the 500 ms: dropped, no report either
        time.sleep(0.05)
        assert h.lines() == []
        clock.sleep(0.5 - (clock.now() - t_alarm) + 1e-3)
        assert h.until(bool) == ["[MSG:Reset to continue]"]
        h.sim.receive(b"?")
        time.sleep(0.05)
        assert h.lines() == []  # the critical loop: no status reports
        h.sim.receive(b"\x18")
        out = h.until(lambda g: any("unlock" in x for x in g))
        assert out[-2:] == ["Grbl 1.1h ['$' for help]", "[MSG:'$H'|'$X' to unlock]"]
    finally:
        sim.close()


def test_reset_during_motion_is_alarm_3_and_the_banner_waits_500_ms() -> None:
    """mc_reset during a cycle sets ``EXEC_ALARM_ABORT_CYCLE``; the ALARM:3 report keeps
    its 500 ms pause (report.c), then the abort re-initialises (main.c banner)."""
    clock = Clock(0)
    sim, h = make(clock, settings={110: 600, 120: 50})
    try:
        h.ask("G1 X100 F600")
        clock.sleep(1.0)
        h.sim.receive(b"\x18")
        t_reset = clock.now()
        assert h.until(bool) == ["ALARM:3"]
        clock.sleep(0.6)
        out = h.until(lambda g: any("unlock" in x for x in g))
        assert out[-1] == "[MSG:'$H'|'$X' to unlock]"
        assert clock.now() - t_reset >= 0.5
    finally:
        sim.close()


def test_reset_keeps_g54_but_clears_g92_and_the_tool_number() -> None:
    """gcode.h ``coord_offset`` (G92): "Non-persistent. Cleared upon reset and boot";
    gcode.c ``gc_init`` zeroes the parser state (tool ``T`` only tracked, step 5) and
    reloads G54..G59 from EEPROM (settings.c ``settings_read_coord_data``); a reset
    while idle keeps the machine position."""
    sim, h = make()
    try:
        h.ask("G0 X12")
        h.ask("G4 P0")
        assert h.ask("G10 L2 P1 X-5") == ["ok"]
        assert h.ask("G92 X1") == ["ok"]
        assert h.ask("T7") == ["ok"]
        assert "T7" in h.ask("$G")[0] and "T256" not in h.ask("T256")[0]
        assert h.ask("T256") == ["error:38"]
        offsets = h.ask("$#")
        assert "[G54:-5.000,0.000,0.000]" in offsets and "[G92:16.000,0.000,0.000]" in offsets
        h.sim.receive(b"\x18")
        h.until(lambda g: any(x.startswith("Grbl") for x in g))
        assert " T0 " in h.ask("$G")[0]
        offsets = h.ask("$#")
        assert "[G54:-5.000,0.000,0.000]" in offsets and "[G92:0.000,0.000,0.000]" in offsets
        assert mpos(h.status())[0] == 12.0
    finally:
        sim.close()


def test_open_resets_the_board_unless_dtr_was_kept(tmp_path) -> None:
    """An Arduino resets when DTR rises; Linux raises DTR on open and lowers it on the
    last close only while ``HUPCL`` is set (termios(3)). Power-up zeroes the machine
    position (main.c: initialise, then ``report_init_message``)."""
    import termios

    sim = GrblSim(SimConfig(boot_delay=0.05), clock=Clock(0.01))
    pty = PtyPort(sim, link_path=str(tmp_path / "tty"))

    def open_port() -> serial.Serial:
        p = serial.serial_for_url(pty.path, baudrate=115200, timeout=0.5)
        return p

    def banner(p: serial.Serial) -> bool:
        deadline = time.monotonic() + 0.5
        data = b""
        while time.monotonic() < deadline and b"Grbl" not in data:
            data += p.read(p.in_waiting or 1)
        return b"Grbl 1.1h" in data

    def ask(p: serial.Serial, line: bytes) -> bytes:
        p.write(line)
        data = b""
        deadline = time.monotonic() + 1
        while time.monotonic() < deadline and not data.endswith(b"ok\r\n"):
            data += p.read(p.in_waiting or 1)
        return data

    try:
        p = open_port()
        assert banner(p)  # the first open raises DTR: reset
        ask(p, b"G0 X7\nG4 P0\n")
        p.close()
        assert pty.wait_closed()
        p = open_port()
        assert banner(p) and pty.resets == 2  # HUPCL set: the close dropped DTR
        assert sim.position[0] == 0.0
        ask(p, b"G0 X7\nG4 P0\n")
        attrs = termios.tcgetattr(p.fileno())
        attrs[2] &= ~termios.HUPCL  # stty -hupcl: keep DTR up after close
        termios.tcsetattr(p.fileno(), termios.TCSANOW, attrs)
        p.close()
        assert pty.wait_closed()
        p = open_port()
        assert not banner(p) and pty.resets == 2
        assert sim.position[0] == 7.0
        p.close()
    finally:
        pty.close()
        sim.close()
        assert not os.path.exists(tmp_path / "tty")


def test_buffered_input_answers_a_line_only_after_the_next_byte() -> None:
    """grbl-sim as shipped reads its input buffered: the line end is seen once another
    byte arrives. Real-time bytes still act at once (serial.c picks them off)."""
    sim, h = make(buffered_input=True)
    try:
        h.sim.receive(b"$G\n")
        time.sleep(0.03)
        assert h.lines() == []
        h.sim.receive(b"?")  # any byte releases the line; '?' is answered as well
        out = h.until(lambda g: "ok" in g and any(x.startswith("<") for x in g))
        assert any(x.startswith("[GC:") for x in out)
    finally:
        sim.close()


def test_stop_short_reports_idle_and_keeps_the_rest_queued() -> None:
    """The fault the issue saw: Idle short of the target, the dwell not answered, the
    rest of the move still queued; a cycle start (``~``) runs it, a feed hold then a
    reset clears it (a hold while Idle completes at once, protocol.c)."""
    sim, h = make(settings={110: 6000, 120: 500, 100: 80})
    try:
        sim.arm_stop_short(at=0.4)
        h.ask("G0 X100")
        h.sim.receive(b"G4 P0\n")
        time.sleep(0.05)
        st = h.status()
        assert st.startswith("<Idle|") and 0 < mpos(st)[0] < 100
        assert "ok" not in h.lines()
        h.sim.receive(b"~")
        h.until(lambda g: "ok" in g)
        assert mpos(h.status())[0] == 100.0
        sim.arm_stop_short(at=0.4)
        h.ask("G0 X0")
        h.sim.receive(b"G4 P0\n")
        time.sleep(0.05)
        where = mpos(h.status())[0]
        h.sim.receive(b"!")
        assert h.status().startswith("<Hold:0|")
        h.sim.receive(b"\x18")
        out = h.until(lambda g: any(x.startswith("Grbl") for x in g))
        assert not any(x.startswith("ALARM") for x in out)  # not in motion: no ALARM:3
        time.sleep(0.03)
        st = h.status()
        assert st.startswith("<Idle|") and mpos(st)[0] == where
    finally:
        sim.close()
