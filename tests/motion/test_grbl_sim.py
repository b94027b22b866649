"""The real driver against the simulated GRBL on a real pty (and socket://, sim://)."""

from __future__ import annotations

import math
import random
import threading
import time

import pytest
import serial

from drivers.motion import (
    ControllerReset,
    GrblAlarm,
    GrblError,
    HomingRequired,
    MotionLocked,
    SettleTimeout,
    StepsPerUnitMismatch,
)
from rig.errors import ConfigError, Disconnected, LimitError, RigError
from rig.motion_url import make_simulator, open_motion
from simulators.grbl import SocketPort, register
from tests.motion.conftest import Rig, gantry_profile


def assert_true_settle(rig: Rig, report, n_stops_before: int) -> None:
    """Exactly one true stop happened during the move, and settled came after it."""
    new = [s for s in rig.sim.stops[n_stops_before:] if s.kind == "run"]
    assert len(new) == 1, new
    stop = new[0]
    assert report.settle.idle_at >= stop.time
    assert report.settle.settled_at >= stop.time + rig.profile.settle_time


def test_connect_on_real_pty(rig: Rig) -> None:
    assert rig.pty.device.startswith("/dev/pts/")
    info = rig.motion.info
    assert info.version == "1.1h.20190830" and info.reset_on_open
    assert info.settings[100] == 80.0
    # GRBL's homing-enabled start-up lock
    assert any("'$H'|'$X' to unlock" in m for m in info.messages)
    # homing leaves each axis $27 = 1 mm off its switch (limits.c), at logical 1 mm
    assert rig.motion.home() == {"x": 1.0, "y": 1.0}
    assert rig.sim.position[:2] == (-199.0, -199.0)  # machine coordinates: [-$13x, 0]


def test_200_random_moves_arrive_and_never_settle_early(rig: Rig) -> None:
    rig.motion.home()
    rng = random.Random(1234)
    early = 0
    worst = 0.0
    for _ in range(200):
        target = {"x": round(rng.uniform(0, 200), 3), "y": round(rng.uniform(0, 200), 3)}
        before = len(rig.sim.stops)
        r = rig.motion.move_to(target)
        for name in ("x", "y"):
            err = abs(r.position[name] - target[name])
            worst = max(worst, err)
            assert err <= 0.02, (name, target, r.position)
        stops = [s for s in rig.sim.stops[before:] if s.kind == "run"]
        if not stops:  # the same target twice in a row rounds to no motion at all
            continue
        assert len(stops) == 1
        if r.settle.settled_at < stops[0].time + rig.profile.settle_time:
            early += 1
        pose = rig.world.pose  # the simulated camera really is there
        assert math.isclose(pose.x_mm, target["x"], abs_tol=0.02)
        assert math.isclose(pose.y_mm, target["y"], abs_tol=0.02)
    assert early == 0
    assert worst <= 0.5 / 80 + 5e-4  # GRBL rounds to whole steps (80 steps/mm)


def test_limits_refused_before_any_byte_reaches_the_port(rig: Rig) -> None:
    rig.motion.home()
    rig.motion.move_to({"x": 10, "y": 10})
    lines_before = list(rig.sim.lines_received)
    mark = rig.traffic.mark()
    for bad in ({"x": 200.01}, {"y": -0.5}, {"x": 50, "y": 1e9}):
        with pytest.raises(LimitError, match="soft limits"):
            rig.motion.move_to(bad)
    with pytest.raises(LimitError):
        rig.motion.jog({"x": -20})  # 10 - 20 < 0
    with pytest.raises(LimitError):
        rig.motion.move_by({"y": 195})
    with pytest.raises(ConfigError):
        rig.motion.move_to({"azimuth": 5})
    assert rig.traffic.sent_since(mark) == b""
    assert rig.sim.lines_received == lines_before


def test_alarm_mid_move_then_nothing_moves_until_unlock_and_home(rig: Rig) -> None:
    rig.motion.home()
    rig.sim.arm_alarm_mid_move(code=1, at=0.4)
    with pytest.raises(GrblAlarm) as info:
        rig.motion.move_to({"x": 150, "y": 20})
    assert info.value.code == 1 and "Hard limit" in str(info.value)
    mark = rig.traffic.mark()
    with pytest.raises(MotionLocked):
        rig.motion.move_to({"x": 10})
    assert rig.traffic.sent_since(mark) == b""
    rig.motion.unlock()  # reset (GRBL asks for one) then $X
    with pytest.raises(HomingRequired):  # ALARM:1 loses the position
        rig.motion.move_to({"x": 10})
    assert b"G0" not in rig.traffic.sent_since(mark)
    rig.motion.home()
    before = len(rig.sim.stops)
    r = rig.motion.move_to({"x": 10, "y": 10})
    assert_true_settle(rig, r, before)
    assert rig.sim.world_position[:2] == pytest.approx((10, 10), abs=0.02)


def test_spurious_reset_mid_move_requires_homing(rig: Rig) -> None:
    rig.motion.home()
    rig.sim.arm_reset_mid_move(at=0.5)
    with pytest.raises(ControllerReset, match="position is lost"):
        rig.motion.move_to({"x": 120, "y": 120})
    # the board rebooted where it stood; its counter restarted at 0
    stuck = rig.sim.world_position
    assert 0 < stuck[0] < 120
    mark = rig.traffic.mark()
    with pytest.raises((HomingRequired, MotionLocked)):
        rig.motion.move_to({"x": 10})
    assert b"G0" not in rig.traffic.sent_since(mark)
    rig.motion.home()
    r = rig.motion.move_to({"x": 30, "y": 40})
    assert rig.sim.world_position[:2] == pytest.approx((30, 40), abs=0.02)
    assert r.position == pytest.approx({"x": 30, "y": 40}, abs=0.02)


def test_stall_never_idle_is_stopped_with_typed_error(make_rig) -> None:
    rig = make_rig(motion_timeout_margin=2.0)
    rig.motion.home()
    rig.sim.arm_stall(at=0.3)
    with pytest.raises(SettleTimeout, match="did not settle"):
        rig.motion.move_to({"x": 100})
    assert not rig.sim.is_moving  # the driver stopped it (feed hold + soft reset)
    with pytest.raises(HomingRequired):
        rig.motion.move_to({"x": 10})
    rig.motion.unlock()
    rig.motion.home()
    rig.motion.move_to({"x": 10})
    assert rig.sim.world_position[0] == pytest.approx(10, abs=0.02)


@pytest.mark.parametrize("direction", ["out", "in"])
def test_noisy_link_recovers_or_fails_typed(make_rig, direction: str) -> None:
    rig = make_rig(motion_timeout_margin=3.0, response_timeout=0.3)
    rig.motion.home()
    rig.sim.set_noise(drop_rate=0.004, corrupt_rate=0.004, direction=direction)
    rng = random.Random(7)
    ok = errors = 0
    kinds: list[str] = []
    for _ in range(25):
        target = {"x": round(rng.uniform(0, 200), 2), "y": round(rng.uniform(0, 200), 2)}
        before = len(rig.sim.stops)
        try:
            r = rig.motion.move_to(target)
        except RigError as exc:
            errors += 1
            kinds.append(f"{type(exc).__name__}: {str(exc)[:150]}")
            rig.sim.set_noise()  # clean link for the recovery
            recover(rig)
            rig.sim.set_noise(drop_rate=0.004, corrupt_rate=0.004, direction=direction)
            continue
        ok += 1
        assert r.position == pytest.approx(target, abs=0.02)
        stops = [s for s in rig.sim.stops[before:] if s.kind == "run"]
        assert all(r.settle.idle_at >= s.time for s in stops)
    rig.sim.set_noise()
    recover(rig)
    c = rig.motion.controller
    print(f"noise {direction}: {ok} ok, {errors} typed errors, {c.lost_oks} lost oks")
    print("\n".join(kinds))
    r = rig.motion.move_to({"x": 5, "y": 5})
    assert rig.sim.world_position[:2] == pytest.approx((5, 5), abs=0.02)
    assert ok >= 10, (ok, errors)


def recover(rig: Rig) -> None:
    """What a plan does after a typed motion error: reconnect/reset, unlock, home."""
    c = rig.motion.controller
    try:
        c.status()
    except RigError:
        rig.motion.reconnect(timeout=5)
    if c.needs_reset or c.locked_reason:
        rig.motion.unlock()
    if c.position_lost:
        rig.motion.home()


def when(condition, action) -> threading.Thread:
    """Run ``action`` from another thread as soon as ``condition()`` holds."""

    def watch() -> None:
        for _ in range(20000):
            if condition():
                action()
                return
            time.sleep(0.0005)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def test_unplug_mid_move_reconnect_then_home(rig: Rig) -> None:
    rig.motion.home()
    rig.motion.move_to({"x": 20, "y": 20})
    # USB-powered: the board loses power once the axes are under way
    t = when(lambda: rig.sim.world_position[0] > 30, rig.pty.unplug)
    with pytest.raises(Disconnected, match="reconnect"):
        rig.motion.move_to({"x": 180, "y": 180}, feed=1200)  # 20 mm/s: ~11 simulated s
    t.join()
    assert 30 < rig.sim.world_position[0] < 180
    with pytest.raises(Disconnected):  # still unplugged: a clear error, no hang
        rig.motion.reconnect(timeout=0.3)
    rig.pty.replug()  # a new /dev/pts/N behind the same symlink
    info = rig.motion.reconnect(timeout=5)
    assert info.reset_on_open
    assert rig.motion.controller.position_lost  # the board rebooted: say so, require homing
    mark = rig.traffic.mark()
    with pytest.raises(MotionLocked, match="home"):
        rig.motion.move_to({"x": 10})
    assert rig.traffic.sent_since(mark) == b""
    rig.motion.home()
    rig.motion.move_to({"x": 10, "y": 10})
    assert rig.sim.world_position[:2] == pytest.approx((10, 10), abs=0.02)


def test_unplug_adapter_only_keeps_position(make_rig) -> None:
    rig = make_rig(reset_on_open=False)
    rig.motion.home()
    rig.motion.move_to({"x": 40, "y": 50})
    rig.pty.unplug(power_cycle=False)  # the board keeps power: only the adapter went
    with pytest.raises(Disconnected):
        rig.motion.status()
    rig.pty.replug()
    info = rig.motion.reconnect(timeout=5)
    assert not info.reset_on_open
    assert not rig.motion.controller.position_lost
    r = rig.motion.move_to({"x": 45})
    assert r.position["x"] == pytest.approx(45, abs=0.02)


def test_feed_hold_and_resume_mid_move(rig: Rig) -> None:
    rig.motion.home()
    c = rig.motion.controller
    before = len(rig.sim.stops)

    def hold_then_resume() -> None:
        c.hold()
        while rig.sim.stops[-1].kind != "hold":
            time.sleep(0.0005)
        time.sleep(0.01)  # a simulated second at rest
        c.resume()

    t = when(lambda: rig.sim.world_position[0] > 50, hold_then_resume)
    r = rig.motion.move_to({"x": 190, "y": 0}, feed=1200)
    t.join()
    kinds = [s.kind for s in rig.sim.stops[before:]]
    assert kinds == ["hold", "run"]
    assert r.position["x"] == pytest.approx(190, abs=0.02)
    assert r.settle.idle_at >= rig.sim.stops[-1].time


def test_soft_reset_while_idle_keeps_position(rig: Rig) -> None:
    rig.motion.home()
    rig.motion.move_to({"x": 12, "y": 3})
    rig.motion.controller.reset()
    assert not rig.motion.controller.position_lost
    r = rig.motion.move_to({"x": 13})
    assert r.position["x"] == pytest.approx(13, abs=0.02)


def test_jog_on_pty(rig: Rig) -> None:
    rig.motion.home()
    rig.motion.move_to({"x": 10, "y": 10})
    r = rig.motion.jog({"x": 2.5})
    assert r.position["x"] == pytest.approx(12.5, abs=0.02)
    assert b"$J=G21 G91 X2.5 F300\n" in rig.traffic.sent()


def test_homing_disabled_rig(make_rig) -> None:
    rig = make_rig(homing=False)
    with pytest.raises(GrblError) as info:
        rig.motion.controller.home()
    assert info.value.code == 5
    with pytest.raises(ConfigError, match="no homing switches"):
        rig.motion.home()
    # the open reset the board: its position is unknown until the operator says where it is
    with pytest.raises(HomingRequired, match="set-origin"):
        rig.motion.move_to({"x": 3})
    rig.motion.set_origin({"x": 0, "y": 0})
    rig.motion.move_to({"x": 3})
    assert rig.sim.world_position[0] == pytest.approx(3, abs=0.02)


def test_steps_per_unit_mismatch_warns() -> None:
    profile = gantry_profile()
    sim = make_simulator(profile, boot_delay=0.0)
    sim.settings[100] = 100.0  # the board was configured for another belt
    url = register(sim)
    try:
        with pytest.warns(StepsPerUnitMismatch, match=r"\$100=100"):
            m = open_motion(url, profile, banner_timeout=0.5)
        m.close()
    finally:
        sim.close()


def test_socket_url(tmp_path) -> None:
    from simulators.clock import Clock

    profile = gantry_profile(homing=False)
    clock = Clock(0.01)
    sim = make_simulator(profile, clock=clock, boot_delay=0.3)
    server = SocketPort(sim)
    try:
        m = open_motion(server.url, profile, clock=clock, banner_timeout=0.5)
        assert not m.position_known  # the board reset when the bridge connected
        m.set_origin()  # the operator: the gantry is at x=0, y=0
        before = len(sim.stops)
        r = m.move_to({"x": 50, "y": 60})
        assert r.position == pytest.approx({"x": 50, "y": 60}, abs=0.02)
        assert r.settle.settled_at >= sim.stops[before].time
        server.unplug()  # the network bridge drops the connection; the board powers off
        with pytest.raises(Disconnected):
            m.status()
        server.replug()
        assert m.reconnect(timeout=5).reset_on_open
        assert m.controller.position_lost
        m.close()
    finally:
        server.close()
        sim.close()


def test_sim_scheme_through_serial_for_url() -> None:
    profile = gantry_profile(homing=False)
    m = open_motion("sim://grbl?scale=0.01", profile, banner_timeout=0.5)
    try:
        r = m.move_to({"x": 7})
        assert r.position["x"] == pytest.approx(7, abs=0.02)
        assert isinstance(serial.serial_for_url("sim://grbl", do_not_open=True), serial.SerialBase)
    finally:
        m.close()
        m.simulator.close()


def test_instant_clock_moves_never_settle_early() -> None:
    from simulators.clock import Clock
    from simulators.world import World

    world = World(clock=Clock(0))  # what `rig demo`-style runs use: no waiting at all
    m = open_motion("sim://grbl", gantry_profile(homing=False), world=world, clock=world.clock)
    try:
        rng = random.Random(5)
        for _ in range(20):
            target = {"x": round(rng.uniform(0, 200), 2), "y": round(rng.uniform(0, 200), 2)}
            before = len(m.simulator.stops)
            r = m.move_to(target)
            assert r.position == pytest.approx(target, abs=0.02)
            assert all(r.settle.idle_at >= s.time for s in m.simulator.stops[before:])
            assert world.pose.x_mm == pytest.approx(target["x"], abs=0.02)
        # time jumps past an armed fault: it still fires where it was due, mid-move
        m.move_to({"x": 200, "y": 0})
        m.simulator.arm_reset_mid_move(at=0.5)
        with pytest.raises(ControllerReset):
            m.move_to({"x": 0, "y": 0})
        assert m.simulator.world_position[0] == pytest.approx(100, abs=0.1)
    finally:
        m.close()
        m.simulator.close()


def test_sim_scheme_unplug_and_replug() -> None:
    from simulators.grbl import lookup

    profile = gantry_profile(homing=False)
    m = open_motion("sim://grbl?scale=0.01", profile, banner_timeout=0.5)
    try:
        m.move_to({"x": 20})
        link = lookup(m.port.split("name=")[1])
        link.unplug()  # USB-powered board: power lost too
        with pytest.raises(Disconnected):
            m.status()
        with pytest.raises(Disconnected, match="did not come back"):
            m.reconnect(timeout=0.2)
        link.replug()
        assert m.reconnect(timeout=2).reset_on_open
        with pytest.raises(HomingRequired, match="cannot home"):
            m.move_to({"x": 10})
        m.unlock(accept_position=True)  # the operator put it back at zero by hand
        assert m.move_to({"x": 10}).position["x"] == pytest.approx(10, abs=0.02)
    finally:
        m.close()
        m.simulator.close()


def test_not_grbl_and_silent_ports_name_the_port(tmp_path) -> None:
    import os
    import tty

    from drivers.motion import NotGrbl
    from rig.errors import DeviceTimeout

    profile = gantry_profile()
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    try:
        with pytest.raises(DeviceTimeout, match=path):
            open_motion(path, profile, banner_timeout=0.1, response_timeout=0.1)
        stop = threading.Event()

        def chatter() -> None:  # a device that answers everything with junk
            while not stop.is_set():
                os.write(master, b"\x1b[31mREADY>\r\n")
                stop.wait(0.01)

        t = threading.Thread(target=chatter, daemon=True)
        t.start()
        with pytest.raises(NotGrbl, match=path):
            open_motion(path, profile, banner_timeout=0.1, response_timeout=0.1)
        stop.set()
        t.join()
    finally:
        os.close(slave)
        os.close(master)


def test_soft_reset_mid_move_is_alarm_3_then_home(rig: Rig) -> None:
    rig.motion.home()
    c = rig.motion.controller
    t = when(lambda: rig.sim.world_position[0] > 20, lambda: c.link.write(b"\x18"))
    with pytest.raises(GrblAlarm) as info:
        rig.motion.move_to({"x": 150}, feed=1200)
    t.join()
    assert info.value.code == 3 and "Reset while in motion" in info.value.text
    assert c.position_lost
    mark = rig.traffic.mark()
    with pytest.raises(MotionLocked):
        rig.motion.move_to({"x": 10})
    assert rig.traffic.sent_since(mark) == b""
    rig.motion.home()
    assert rig.motion.move_to({"x": 10}).position["x"] == pytest.approx(10, abs=0.02)
