"""Fixtures: a simulated GRBL gantry on a real pty, with the driver on the same clock."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from drivers.motion import TrafficLog
from rig.motion_url import make_simulator, open_motion
from rig.profile import RigProfile, parse_profile
from simulators.clock import Clock
from simulators.grbl import PtyPort
from simulators.world import World

#: simulated seconds per wall second is 1/SCALE: 100x faster than real time
SCALE = 0.01


def gantry_profile(*, homing: bool = True, settle: float = 0.05) -> RigProfile:
    # GRBL's machine range is [-$13x, 0]: x in [0, 200] is machine [-200, 0] (origin -200),
    # with the switches at the x = 0 end (home = "min", $23 bits set)
    axis = {
        "unit": "mm", "steps_per_unit": 80.0, "min": 0.0, "max": 200.0,
        "max_rate": 6000.0, "acceleration": 500.0, "tolerance": 0.02,
        "origin": -200.0, "home": "min",
    }  # fmt: skip
    if not homing:
        axis.pop("home")
    return parse_profile(
        {
            "name": "test-gantry",
            "settle_time": settle,
            "poll_interval": 0.2,
            "homing": {"enabled": homing, "required": False},
            "axes": {
                "x": {"controller_axis": "X", **axis},
                "y": {"controller_axis": "Y", **axis},
            },
        },
        "test-gantry.toml",
    )


class Rig:
    """A simulator on a pty plus the rig Motion that drives it."""

    def __init__(self, tmp_path: Any, *, homing: bool = True, reset_on_open: bool = True,
                 boot_delay: float = 0.5, **options: Any) -> None:  # fmt: skip
        self.clock = Clock(SCALE)
        self.world = World(clock=self.clock)
        self.profile = gantry_profile(homing=homing)
        self.sim = make_simulator(
            self.profile, world=self.world, reset_on_open=reset_on_open, boot_delay=boot_delay
        )
        self.pty = PtyPort(self.sim, link_path=str(tmp_path / "ttyGRBL"))
        self.traffic = TrafficLog()
        options.setdefault("banner_timeout", 0.5)
        options.setdefault("response_timeout", 1.0)
        self.motion = open_motion(
            self.pty.path, self.profile, clock=self.clock, traffic=self.traffic, **options
        )

    def close(self) -> None:
        self.motion.close()
        self.pty.close()
        self.sim.close()


@pytest.fixture
def rig(tmp_path: Any) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.close()


@pytest.fixture
def make_rig(tmp_path: Any) -> Iterator[Any]:
    made: list[Rig] = []

    def make(**kw: Any) -> Rig:
        d = tmp_path / f"rig{len(made)}"
        d.mkdir()
        r = Rig(d, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()
