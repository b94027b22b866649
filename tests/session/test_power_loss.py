"""Power loss mid-move on a rig without homing: the resume asks before it moves.

The controller loses power while the turntable is on its way to the next view; the
board comes back with a machine position of 0 while the table points somewhere in
between. The journal says "moving to az180" without "moved"; the resume must not move
"to 270" from the controller's fresh 0 (frames of the next view would be shot from
wherever the table stopped). Truth: the simulated table's pose at every shutter release.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from rig import devices
from rig.errors import Disconnected
from rig.journal import Journal
from rig.runner import PositionUnknown
from rig.session import resume, start
from simulators import grbl as sim_grbl

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
SPEC = {"name": "probe", "policy": {"times": ["1/500", "1/60"]}, "azimuths": [0, 90, 180, 270]}
TARGETS = {"az000": 0.0, "az090": 90.0, "az180": 180.0, "az270": 270.0}


def test_power_loss_mid_move_then_resume_asks_before_it_moves(tmp_path: Path) -> None:
    out = tmp_path / "p"
    shots: list[tuple[str, float]] = []  # (position label, where the table truly was)
    fired: list[bool] = []
    with devices.connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.02, scene_hint="probe", sim_size=(96, 64)
    ) as (camera, rig):
        table = rig.motion.simulator
        link = sim_grbl.lookup(rig.motion.port.split("name=")[1])

        def pull_the_plug_mid_move() -> None:
            deadline = time.monotonic() + 10
            while table.world_position[0] < 120 and time.monotonic() < deadline:
                time.sleep(0.0005)
            link.unplug(power_cycle=True)  # the USB-powered board loses power

        def on_event(e: dict) -> None:
            if e["event"] == "expose":
                shots.append((e["position"], table.world_position[0]))
            if e["event"] == "move" and e["position"] == "az180" and not fired:
                fired.append(True)
                threading.Thread(target=pull_the_plug_mid_move, daemon=True).start()

        with pytest.raises(Disconnected):
            start(out, SPEC, camera, rig, on_event=on_event)
        records = Journal.open(out / "journal.jsonl").records
        motion = [(r["kind"], r["position"]) for r in records if r["kind"] in ("moving", "moved")]
        assert motion[-1] == ("moving", "az180")  # the intent is on disk, the arrival is not
        stuck = table.world_position[0]
        assert 120 <= stuck < 180

        link.replug()
        rig.motion.reconnect(timeout=5)  # `rig resume` opens the port again
        assert not rig.position_known
        assert rig.position()["azimuth"] == pytest.approx(0, abs=0.01)  # the fresh 0
        before = len(records)
        with pytest.raises(PositionUnknown) as info:
            resume(out, camera, rig, on_event=on_event)
        message = str(info.value)
        assert "was moving to az180" in message and "Nothing was moved" in message
        assert str(out) in message and "set-origin" in message
        assert table.world_position[0] == pytest.approx(stuck, abs=1e-6)
        new = Journal.open(out / "journal.jsonl").records[before:]
        assert not [r for r in new if r["kind"] in ("moving", "moved", "saved")]

        # the operator reads the table's scale and says where it is
        rig.motion.set_origin({"azimuth": round(stuck, 3)})
        result = resume(out, camera, rig, on_event=on_event)
        assert result.complete

    saved = {r["position"] for r in Journal.open(out / "journal.jsonl").of_kind("saved")}
    assert saved == set(TARGETS)
    assert len(shots) == 8
    wrong = [(p, at) for p, at in shots if abs(at - TARGETS[p]) > 0.05]
    assert wrong == [], "frames journaled at a position the rig was not at"
