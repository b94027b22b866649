"""The simulated GRBL on its own: command set, buffers, states, status fields, alarms."""

from __future__ import annotations

import threading
import time

import pytest

from simulators.clock import Clock
from simulators.grbl import GrblSim, SimConfig
from simulators.grbl.motion import Trapezoid
from simulators.world import World


class Host:
    """Talks to a GrblSim directly (no port): collects its output lines."""

    def __init__(self, sim: GrblSim) -> None:
        self.sim = sim
        self.buf = bytearray()
        self.cond = threading.Condition()
        sim.attach(self._out)

    def _out(self, data: bytes) -> None:
        with self.cond:
            self.buf.extend(data)
            self.cond.notify_all()

    def lines(self) -> list[str]:
        with self.cond:
            text = self.buf.decode()
            self.buf.clear()
        return [x for x in text.replace("\r", "").split("\n") if x]

    def until(self, pred, timeout: float = 2.0) -> list[str]:
        got: list[str] = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got += self.lines()
            if pred(got):
                return got
            time.sleep(0.001)
        raise AssertionError(f"timed out; got {got}")

    def ask(self, line: str, n_ok: int = 1) -> list[str]:
        self.sim.receive(line.encode() + b"\n")
        return self.until(lambda g: sum(1 for x in g if x == "ok" or x.startswith("error")) >= n_ok)

    def status(self) -> str:
        self.sim.receive(b"?")
        return self.until(lambda g: any(x.startswith("<") for x in g))[-1]


@pytest.fixture
def host():
    clock = Clock(0.01)
    world = World(clock=clock)
    sim = GrblSim(
        SimConfig(
            settings={100: 80, 101: 80, 110: 6000, 111: 6000, 120: 500, 121: 500},
            axis_map={"X": "x", "Y": "azimuth"},
            boot_delay=0.0,
        ),
        world=world,
    )
    h = Host(sim)
    h.until(lambda g: any(x.startswith("Grbl 1.1h") for x in g))
    yield h
    sim.close()


def test_banner_then_idle_and_identity(host: Host) -> None:
    assert host.status().startswith("<Idle|MPos:0.000,0.000,0.000|FS:0,0")
    assert host.ask("$I") == ["[VER:1.1h.20190830:]", "[OPT:V,15,128]", "ok"]
    settings = host.ask("$$")
    assert "$100=80.000" in settings and "$10=1" in settings and settings[-1] == "ok"


def test_error_codes_for_bad_lines(host: Host) -> None:
    cases = {
        "G0 X": "error:2", "$Q": "error:3", "$100=-1": "error:4", "$H": "error:5",
        "G38.2 X1": "error:20", "G0 G1 X1": "error:21", "G1 X1": "error:22",
        "X1 X2": "error:25", "G4": "error:28", "$20=1": "error:10", "$J=G0 X1 F100": "error:16",
        "G0 X" + "1" * 90: "error:11",
    }  # fmt: skip
    for line, want in cases.items():
        assert host.ask(line)[-1] == want, line
    assert host.ask("") == ["ok"]  # empty lines sync, as in GRBL
    assert host.ask("G0 X1 (comment) ; trailing") == ["ok"]


def test_motion_trapezoid_world_and_true_stop(host: Host) -> None:
    host.ask("G0 X100")
    assert host.status().startswith("<Run|")
    host.ask("G4 P0.01")  # acknowledged only after the move
    stop = host.sim.stops[-1]
    expected = Trapezoid(100, 100, 500).duration  # 6000 mm/min = 100 mm/s
    assert stop.time - stop.started == pytest.approx(expected, abs=1e-9)
    assert host.sim.clock.now() >= stop.time + 0.01
    assert host.sim.world.pose.x_mm == pytest.approx(100)
    assert host.status().startswith("<Idle|MPos:100.000,0.000,0.000")


def test_rounds_targets_to_whole_steps(host: Host) -> None:
    host.ask("G0 X1.0049")
    host.ask("G4 P0")
    assert host.status().startswith("<Idle|MPos:1.000,")  # 80 steps/mm: 0.0125 mm a step


def test_status_mask_wpos_bf_wco_ov(host: Host) -> None:
    host.ask("$10=2")  # WPos + buffer state
    host.ask("G0 X10")
    host.ask("G4 P0")
    host.ask("G92 X0")  # the current point is now X0 in work coordinates
    reports = [host.status() for _ in range(12)]
    assert all(r.startswith("<Idle|WPos:0.000,0.000,0.000|Bf:15,128|FS:0,0") for r in reports)
    assert sum("WCO:10.000,0.000,0.000" in r for r in reports) >= 1
    assert sum("Ov:100,100,100" in r for r in reports) >= 1
    assert not any("WCO" in r and "Ov" in r for r in reports)


def test_rx_buffer_overflow_loses_bytes(host: Host) -> None:
    host.ask("G4 P5")  # blocks the line executor for 5 simulated seconds
    host.sim.receive(b"G0 X1\n" * 30)  # 180 bytes: only 128 fit
    assert len(host.sim._rx) == 128
    st = host.status()
    assert st.startswith("<Idle|MPos:")


def test_feed_hold_resume_and_jog_cancel(host: Host) -> None:
    host.ask("G1 X150 F600")  # 10 mm/s: 15 simulated s, 150 ms of wall time
    time.sleep(0.003)
    host.sim.receive(b"!")
    assert host.status().split("|")[0] in ("<Hold:1", "<Hold:0")
    time.sleep(0.02)
    held = host.status()
    assert held.startswith("<Hold:0|")
    x_held = float(held.split("MPos:")[1].split(",")[0])
    time.sleep(0.01)
    assert host.status() == held or host.status().startswith("<Hold:0|")
    host.sim.receive(b"~")
    host.ask("G4 P0")
    assert host.status().startswith("<Idle|MPos:150.000")
    assert 0 < x_held < 150
    assert [s.kind for s in host.sim.stops][-2:] == ["hold", "run"]
    host.ask("$J=G91 X-100 F600")
    time.sleep(0.005)
    assert host.status().startswith("<Jog|")
    host.sim.receive(b"\x85")
    time.sleep(0.02)
    st = host.status()
    assert st.startswith("<Idle|")
    assert 50 < float(st.split("MPos:")[1].split(",")[0]) < 150


def test_alarm_lock_and_soft_reset_mid_move(host: Host) -> None:
    host.ask("G1 X100 F600")
    host.sim.receive(b"\x18")
    out = host.until(lambda g: any("unlock" in x for x in g))
    assert out[:3] == ["ALARM:3", "Grbl 1.1h ['$' for help]", "[MSG:'$H'|'$X' to unlock]"]
    assert host.ask("G0 X0") == ["error:9"]
    assert host.ask("$X") == ["[MSG:Caution: Unlocked]", "ok"]
    assert host.ask("G0 X0") == ["ok"]


def test_soft_limits_alarm_needs_reset() -> None:
    sim = GrblSim(SimConfig(settings={22: 1, 20: 1, 23: 1, 130: 100}, boot_delay=0.0),
                  clock=Clock(0.01))  # fmt: skip
    h = Host(sim)
    try:
        h.until(lambda g: any("unlock" in x for x in g))  # homing enabled: starts locked
        assert h.ask("$H") == ["ok"]
        assert h.ask("$J=G90 X150 F100") == ["error:15"]
        h.sim.receive(b"G0 X150\n")
        assert h.until(lambda g: len(g) >= 2) == ["ALARM:2", "[MSG:Reset to continue]"]
        h.sim.receive(b"$X\n")  # ignored until a reset, like GRBL's critical event loop
        time.sleep(0.01)
        assert h.lines() == []
        h.sim.receive(b"\x18")
        assert h.until(lambda g: any("unlock" in x for x in g))[-1] == "[MSG:'$H'|'$X' to unlock]"
    finally:
        sim.close()


def test_check_mode_and_gcode_state(host: Host) -> None:
    assert host.ask("$C") == ["[MSG:Enabled]", "ok"]
    host.ask("G0 X50")
    assert host.status().startswith("<Check|MPos:0.000")
    out = host.ask("$C")
    assert out[:2] == ["[MSG:Disabled]", "ok"]
    assert host.ask("$G")[0].startswith("[GC:G0 G54 G17 G21 G90 G94")


def test_arm_faults_fire_mid_move(host: Host) -> None:
    host.sim.arm_stall(at=0.5)
    host.ask("G0 X100")
    time.sleep(0.05)  # 5 simulated seconds: far past the 1.2 s the move needs
    st = host.status()
    assert st.startswith("<Run|") and 0 < float(st.split("MPos:")[1].split(",")[0]) < 100
    host.sim.receive(b"\x18")
    host.until(lambda g: any("unlock" in x for x in g))
    host.ask("$X")
    host.sim.arm_alarm_mid_move(code=1, at=0.5)
    host.ask("G0 X0")
    out = host.until(lambda g: "[MSG:Reset to continue]" in g)
    assert "ALARM:1" in out
    # the critical-event loop answers nothing, not even '?' (protocol.c), until a reset
    host.sim.receive(b"?")
    time.sleep(0.02)
    assert host.lines() == []
    host.sim.receive(b"\x18")
    host.until(lambda g: any("unlock" in x for x in g))
    assert "Pn:X" in host.status()  # still on the switch it hit


def test_noise_knob_changes_bytes(host: Host) -> None:
    host.sim.set_noise(corrupt_rate=1.0)
    host.sim.receive(b"?")
    time.sleep(0.01)
    raw = host.lines()
    assert raw and not raw[0].startswith("<Idle")
    host.sim.set_noise()
    assert host.status().startswith("<Idle")
    with pytest.raises(ValueError):
        host.sim.set_noise(direction="sideways")


@pytest.mark.parametrize(
    ("length", "vmax", "accel", "v0"),
    [(100, 50, 200, 0), (1, 50, 200, 0), (0.5, 10, 1000, 0), (6.25, 50, 200, 50), (3, 50, 200, 20)],
)
def test_trapezoid_profile_is_continuous_and_bounded(length, vmax, accel, v0) -> None:
    import numpy as np

    p = Trapezoid(length, vmax, accel, v0)
    ts = np.linspace(0, p.duration, 2001)
    pos = np.array([p.at(t)[0] for t in ts])
    vel = np.array([p.at(t)[1] for t in ts])
    assert pos[0] == pytest.approx(0) and pos[-1] == pytest.approx(length, abs=1e-9)
    assert np.all(np.diff(pos) >= -1e-12)  # never backwards
    assert vel.max() <= max(vmax, v0) + 1e-9 and vel[-1] == pytest.approx(0, abs=1e-6)
    dt = ts[1] - ts[0]
    assert np.all(np.abs(np.diff(vel)) <= accel * dt + 1e-6)  # |a| <= accel
    # position is the integral of velocity (trapezoid rule)
    assert np.trapezoid(vel, ts) == pytest.approx(length, rel=1e-3, abs=1e-6)
