"""Byte-exact GRBL protocol tests: what the driver sends, what it accepts."""

from __future__ import annotations

import pytest

from drivers.motion import (
    AxisSpec,
    GrblAlarm,
    GrblError,
    HomingRequired,
    Motion,
    MotionLocked,
    NotGrbl,
    SerialLink,
    TrafficLog,
)
from drivers.motion.codes import alarm_codes, alarm_text, error_codes, error_text
from drivers.motion.grbl import GrblController, format_number, trapezoid_time
from rig.errors import DeviceTimeout, LimitError, ProtocolError
from simulators.clock import Clock
from tests.motion.fakeport import ScriptedPort

BANNER = b"\r\nGrbl 1.1h ['$' for help]\r\n"
VERSION = (b"$I\n", b"[VER:1.1h.20190830:]\r\n[OPT:V,15,128]\r\nok\r\n")
SETTINGS = (
    b"$$\n",
    b"$10=1\r\n$100=80.000\r\n$101=80.000\r\n$110=6000.000\r\n$111=6000.000\r\n"
    b"$120=500.000\r\n$121=500.000\r\n$22=0\r\nok\r\n",
)
GC = b"[GC:G0 G54 G17 G21 G90 G94 M5 M9 T{t} F0 S0]\r\n"
OFFSETS = (
    b"[G54:0.000,0.000,0.000]\r\n[G55:0.000,0.000,0.000]\r\n[G56:0.000,0.000,0.000]\r\n"
    b"[G57:0.000,0.000,0.000]\r\n[G58:0.000,0.000,0.000]\r\n[G59:0.000,0.000,0.000]\r\n"
    b"[G28:0.000,0.000,0.000]\r\n[G30:0.000,0.000,0.000]\r\n[G92:{g92}]\r\n[TLO:0.000]\r\n"
    b"[PRB:0.000,0.000,0.000:0]\r\nok\r\n"
)


def frame(tool: int = 0, g92: bytes = b"0.000,0.000,0.000") -> list[tuple[bytes, bytes]]:
    """What the driver reads of the controller's frame: $G (tool mark) and $# (offsets)."""
    return [
        (b"$G\n", GC.replace(b"{t}", str(tool).encode()) + b"ok\r\n"),
        (b"$#\n", OFFSETS.replace(b"{g92}", g92)),
    ]


IDLE0 = (b"?", b"<Idle|MPos:0.000,0.000,0.000|FS:0,0|WCO:0.000,0.000,0.000>\r\n")
CONNECT = [VERSION, SETTINGS, *frame(), IDLE0]
#: a board that did not reset since our last session: no banner, its frame still marked
CONNECT_KNOWN = [IDLE0, VERSION, SETTINGS, *frame(tool=42), IDLE0]


def controller(script, greeting=BANNER, **kw) -> tuple[GrblController, ScriptedPort]:
    port = ScriptedPort(script, greeting, polls=kw.pop("polls", None))
    link = SerialLink("/dev/ttyFAKE0", open_port=port.opener(), traffic=TrafficLog())
    kw.setdefault("banner_timeout", 0.05)
    kw.setdefault("response_timeout", 0.2)
    kw.setdefault("first_poll", "now")
    kw.setdefault("nudge_interval", 10.0)  # byte-exact scripts: no nudges unless asked
    ctl = GrblController(link, clock=Clock(0), poll_interval=0.2, **kw)
    return ctl, port


def connected(script, **kw) -> tuple[GrblController, ScriptedPort]:
    ctl, port = controller(CONNECT_KNOWN + script, greeting=b"", **kw)
    ctl.connect()
    assert not ctl.position_lost
    return ctl, port


def test_connect_reads_banner_identity_settings_and_frame() -> None:
    ctl, port = controller(list(CONNECT))
    info = ctl.connect()
    assert port.written == [b"$I\n", b"$$\n", b"$G\n", b"$#\n", b"?"]
    assert info.version == "1.1h.20190830"
    assert info.options == "V,15,128"
    assert info.settings[100] == 80.0 and info.settings[10] == 1
    assert info.reset_on_open
    # the reset on open zeroed the position counter: homing (or a declared origin) required
    assert ctl.position_lost and "reset when the port was opened" in ctl.lost_reason


def test_connect_board_without_reset_answers_status_probe() -> None:
    ctl, port = controller([IDLE0, *CONNECT], greeting=b"")
    info = ctl.connect()
    assert port.written == [b"?", b"$I\n", b"$$\n", b"$G\n", b"$#\n", b"?"]
    assert not info.reset_on_open
    # no banner, but the tool mark reads T0: a reset happened since the frame was set
    assert ctl.position_lost and "has been reset since" in ctl.lost_reason


def test_connect_keeps_a_marked_frame_across_connections() -> None:
    g92 = b"-150.000,0.000,0.000"
    script = [IDLE0, VERSION, SETTINGS, *frame(tool=42, g92=g92), IDLE0]
    ctl, port = controller(script, greeting=b"")
    ctl.connect()
    assert port.done and not ctl.position_lost
    assert ctl.token == 42 and ctl.work_offset == {"X": -150.0, "Y": 0.0, "Z": 0.0}


def test_set_position_sends_g92_then_a_tool_mark() -> None:
    import random

    token = random.Random(7).randint(1, 255)
    mark = f"T{token}\n".encode()
    after = OFFSETS.replace(b"{g92}", b"-10.000,0.000,0.000")
    script = [
        (b"G92 X10\n", b"ok\r\n"),
        (mark, b"ok\r\n"),
        (b"$G\n", GC.replace(b"{t}", str(token).encode()) + b"ok\r\n"),
        (b"$#\n", after),
    ]
    ctl, port = controller(CONNECT + script, rng=random.Random(7))
    ctl.connect()
    assert ctl.position_lost
    wco = ctl.set_position({"X": 10})
    assert port.done and not ctl.position_lost
    assert wco["X"] == -10.0 and ctl.token == token


def test_connect_silent_board_gets_soft_reset() -> None:
    script = [(b"?", b""), (b"?", b""), (b"\x18", BANNER), *CONNECT]
    ctl, port = controller(script, greeting=b"")
    ctl.connect()
    assert port.written[:3] == [b"?", b"?", b"\x18"]
    assert port.done
    assert ctl.position_lost and "soft reset" in ctl.lost_reason


def test_connect_no_answer_names_the_port() -> None:
    script = [(b"?", b""), (b"?", b""), (b"\x18", b""), (b"$I\n", b"")] + [(b"$G\n", b"")] * 3
    ctl, port = controller(script, greeting=b"", response_timeout=0.05)
    with pytest.raises(DeviceTimeout, match="/dev/ttyFAKE0"):
        ctl.connect()
    assert port.closed


def test_connect_garbage_is_not_grbl() -> None:
    junk = b"\xfe\x81 hello\r\n"
    script = [(b"?", junk), (b"?", junk), (b"\x18", junk), (b"$I\n", junk)] + [(b"$G\n", junk)] * 3
    ctl, _ = controller(script, greeting=b"Marlin 2.0\r\n", response_timeout=0.05)
    with pytest.raises(NotGrbl, match="/dev/ttyFAKE0"):
        ctl.connect()


def test_move_bytes_and_settle_needs_sync_and_idle() -> None:
    script = [
        (b"G21 G90 G53 G0 X10 Y20\n", b"ok\r\n"),
        (b"G4 P0.01\n", b""),
        (b"?", b"<Run|MPos:5.000,10.000,0.000|FS:3000,0>\r\n"),
        # Idle at the target, but the dwell is not acknowledged yet: not settled
        (b"?", b"<Idle|MPos:10.000,20.000,0.000|FS:0,0>\r\n"),
        (b"?", b"ok\r\n"),
        (b"?", b"<Idle|MPos:10.000,20.000,0.000|FS:0,0|Ov:100,100,100>\r\n"),
    ]
    ctl, port = connected(script)
    r = ctl.move({"X": 10, "Y": 20}, settle_time=0.3, tolerance={"X": 0.01, "Y": 0.01})
    assert port.done
    assert r.polls == 4
    assert r.position["X"] == 10.0 and r.position["Y"] == 20.0
    assert r.sent_at <= r.synced_at <= r.idle_at
    assert r.settled_at == pytest.approx(r.idle_at + 0.3, abs=0.01)


def test_feed_move_bytes() -> None:
    script = [
        (b"G21 G90 G53 G1 X1.5 Y-2.25 F600\n", b"ok\r\n"),
        (b"G4 P0.01\n", b""),
        (b"?", b"ok\r\n<Idle|MPos:1.500,-2.250,0.000|FS:0,0>\r\n"),
    ]
    ctl, port = connected(script)
    ctl.move({"X": 1.5, "Y": -2.25}, feed=600, tolerance={"X": 0.01, "Y": 0.01})
    assert port.done


def test_jog_and_realtime_bytes() -> None:
    script = [
        (b"?", b"<Idle|MPos:0.000,0.000,0.000|FS:0,0>\r\n"),
        (b"$J=G21 G91 X1 F300\n", b"ok\r\n"),
        (b"?", b"<Jog|MPos:0.500,0.000,0.000|FS:300,0>\r\n"),
        (b"?", b"<Idle|MPos:1.000,0.000,0.000|FS:0,0>\r\n"),
        (b"!", b""),
        (b"~", b""),
        (b"\x85", b""),
    ]
    ctl, port = connected(script)
    r = ctl.jog({"X": 1}, feed=300, tolerance={"X": 0.01})
    assert r.position["X"] == 1.0
    ctl.hold()
    ctl.resume()
    ctl.jog_cancel()
    assert port.done


def test_error_reply_is_typed_with_grbl_text() -> None:
    ctl, _ = connected([(b"G21 G90 G53 G0 X10\n", b"error:20\r\n")])
    with pytest.raises(GrblError) as info:
        ctl.move({"X": 10})
    assert info.value.code == 20
    assert "Unsupported command" in info.value.text
    assert "Unsupported or invalid g-code command found in block" in str(info.value)


def test_alarm_mid_move_locks_out_motion() -> None:
    script = [
        (b"G21 G90 G53 G0 X10\n", b"ok\r\n"),
        (b"G4 P0.01\n", b""),
        (b"?", b"ALARM:1\r\n[MSG:Reset to continue]\r\n"),
    ]
    ctl, port = connected(script)
    with pytest.raises(GrblAlarm) as info:
        ctl.move({"X": 10})
    assert info.value.code == 1
    assert info.value.text.startswith("Hard limit")
    assert info.value.position_lost
    n = len(port.written)
    with pytest.raises(MotionLocked):
        ctl.move({"X": 0})
    assert len(port.written) == n  # nothing was sent


def test_unlock_after_critical_alarm_resets_first_then_requires_homing() -> None:
    script = [
        (b"G21 G90 G53 G0 X10\n", b"ok\r\n"),
        (b"G4 P0.01\n", b""),
        (b"?", b"ALARM:1\r\n[MSG:Reset to continue]\r\n"),
        (b"\x18", BANNER + b"[MSG:'$H'|'$X' to unlock]\r\n"),
        (b"?", b"<Alarm|MPos:4.000,0.000,0.000|FS:0,0|Pn:X>\r\n"),
        (b"$X\n", b"[MSG:Caution: Unlocked]\r\nok\r\n"),
    ]
    ctl, port = connected(script)
    with pytest.raises(GrblAlarm):
        ctl.move({"X": 10})
    ctl.unlock()
    assert port.done
    assert ctl.locked_reason is None
    with pytest.raises(HomingRequired):  # ALARM:1: GRBL says the position is likely lost
        ctl.move({"X": 0})


def test_lost_ok_is_recovered_with_gc_barrier() -> None:
    script = [
        (b"G21 G90 G53 G0 X10\n", b""),  # the ok never arrives
        (b"$G\n", b"[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]\r\nok\r\n"),
        (b"G4 P0.01\n", b"ok\r\n"),
        (b"?", b"<Idle|MPos:10.000,0.000,0.000|FS:0,0>\r\n"),
    ]
    ctl, port = connected(script, response_timeout=0.05)
    r = ctl.move({"X": 10})
    assert port.done and r.position["X"] == 10.0


def test_corrupt_status_lines_are_skipped() -> None:
    script = [
        (b"G21 G90 G53 G0 X10\n", b"ok\r\n"),
        (b"G4 P0.01\n", b""),
        (b"?", b"<Rum|MPos:5.000,0.000,0.000>\r\nok\r\n"),
        (b"?", b"<Idle|MPos:10.0x0,0.000,0.000|FS:0,0>\r\n"),
        (b"?", b"<Idle|MPos:10.000,0.000,0.000|FS:0,0>\r\n"),
    ]
    ctl, port = connected(script)
    ctl.move({"X": 10})
    assert port.done and ctl.garbage_lines == 2


def test_idle_elsewhere_after_sync_is_a_position_error() -> None:
    from drivers.motion import PositionError

    script = [
        (b"G21 G90 G53 G0 X10\n", b"ok\r\n"),
        (b"G4 P0.01\n", b"ok\r\n"),
        # one report may be a corrupted line that still parses: the driver asks again
        (b"?", b"<Idle|MPos:1.000,0.000,0.000|FS:0,0>\r\n"),
        (b"?", b"<Idle|MPos:18.000,0.000,0.000|FS:0,0>\r\n"),
        (b"?", b"<Idle|MPos:18.000,0.000,0.000|FS:0,0>\r\n"),
    ]
    ctl, port = connected(script)
    with pytest.raises(PositionError, match=r"X=18\.000"):
        ctl.move({"X": 10})
    assert port.done


def test_banner_mid_move_is_a_reset_and_loses_position() -> None:
    from drivers.motion import ControllerReset

    script = [
        (b"G21 G90 G53 G0 X10\n", b"ok\r\n"),
        (b"G4 P0.01\n", b""),
        (b"?", BANNER),
    ]
    ctl, port = connected(script)
    with pytest.raises(ControllerReset):
        ctl.move({"X": 10})
    assert ctl.position_lost
    n = len(port.written)
    with pytest.raises(HomingRequired):
        ctl.move({"X": 10})
    assert len(port.written) == n


def test_homing_disabled_is_error_5() -> None:
    ctl, _ = connected([(b"$H\n", b"error:5\r\n")])
    with pytest.raises(GrblError) as info:
        ctl.home()
    assert info.value.code == 5
    assert "Homing is not enabled" in info.value.text


def test_limits_refused_before_any_byte() -> None:
    ctl, port = connected([])
    motion = Motion(ctl, [AxisSpec("x", "X", "mm", 0.0, 100.0)])
    n = len(port.written)
    for bad in ({"x": 100.5}, {"x": -1}, {"x": float("nan")}):
        with pytest.raises(LimitError):
            motion.move_to(bad)
    assert len(port.written) == n


def test_status_fields_all_parsed() -> None:
    from drivers.motion.grbl_lines import Feedback, StartupEcho, Status, parse_line

    st = parse_line(
        "<Hold:1|WPos:1.000,2.000,3.000|Bf:15,128|Ln:99|FS:500,8000|Pn:XYZPDHRS|"
        "WCO:10.000,0.000,-1.000|Ov:100,50,120|A:SFM|Zz:1>"
    )
    assert isinstance(st, Status)
    assert (st.state, st.substate) == ("Hold", 1)
    assert st.mpos == {"X": 11.0, "Y": 2.0, "Z": 2.0}
    assert (st.planner_free, st.rx_free, st.line_number) == (15, 128, 99)
    assert (st.feed, st.spindle, st.pins, st.overrides, st.accessories) == (
        500.0, 8000.0, "XYZPDHRS", (100, 50, 120), "SFM",
    )  # fmt: skip
    st2 = parse_line("<Door:0|MPos:1.000,2.000,3.000|F:100>", last_wco={"X": 1.0})
    assert st2.wpos["X"] == 0.0 and st2.feed == 100.0
    assert parse_line("[PRB:0.000,0.000,1.492:1]") == Feedback("PRB", "0.000,0.000,1.492:1")
    assert parse_line("[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]").kind == "GC"
    assert parse_line(">G54G20:ok") == StartupEcho("G54G20")
    for bad in (
        "<Idle>",
        "<Flying|MPos:0,0,0>",
        "<Idle|MPos:1.0,a,0>",
        "error:x",
        "okk",
        "[nocolon]",
    ):
        with pytest.raises(ProtocolError):
            parse_line(bad)


def test_code_tables_are_grbl_text() -> None:
    assert len(error_codes()) == 36 and len(alarm_codes()) == 9
    assert error_text(9).startswith("G-code lock: G-code commands are locked out")
    assert alarm_text(2).startswith("Soft limit")
    assert "unknown" in error_text(99)


def test_number_format_and_trapezoid() -> None:
    assert [format_number(v) for v in (10, 10.5, -0.0, 1e-6, -2.25, 0.12345)] == [
        "10", "10.5", "0", "0", "-2.25", "0.1235",
    ]  # fmt: skip
    # 100 mm at 50 mm/s with 200 mm/s^2: 0.25 s ramps each way, 1.75 s cruise
    assert trapezoid_time(100, 50, 200) == pytest.approx(2.25)
    assert trapezoid_time(1, 50, 200) == pytest.approx(2 * (1 / 200) ** 0.5)


def test_a_late_reply_is_never_taken_for_the_next_command() -> None:
    """A link that holds each line until the next byte: the ``$G`` reply comes only on a
    later byte. The old driver sent a second ``$G`` as a barrier, cleared its queue on the
    first reply and then read the second ``[GC:]``/``ok`` as the answer to ``$$``."""
    gc = GC.replace(b"{t}", b"0") + b"ok\r\n"
    status = b"<Idle|MPos:0.000,0.000,0.000|FS:0,0>\r\n"
    script = [
        (b"$G\n", b""),  # held
        (b"?", status),  # the nudge: still held
        (b"?", gc + status),  # released by the next byte
        SETTINGS,
    ]
    ctl, port = connected(script, nudge_interval=0.05, polls=status)
    replies = ctl._command("$G")
    assert [m.kind for m in replies] == ["GC"]
    settings = [m for m in ctl._query("$$") if hasattr(m, "number")]
    assert {s.number for s in settings} >= {100, 110, 120, 22}
    assert port.done and port.written.count(b"$G\n") == 2  # connect's and this one
    assert ctl.lost_oks == 0


def test_gc_retires_lines_whose_ok_was_lost() -> None:
    """``[GC:]`` answers the oldest ``$G`` waiting: the lines before it ran, their oks lost."""
    script = [
        (b"G92 X1\n", b""),  # its ok is lost on the wire
        (b"$G\n", GC.replace(b"{t}", b"42") + b"ok\r\n"),
    ]
    ctl, port = connected(script, response_timeout=0.05)
    ctl._command("G92 X1")
    assert port.done and ctl.lost_oks == 1 and not ctl._pending
