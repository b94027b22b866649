"""Resume guards: a rig that lost its position, and a camera whose settings changed."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.devices import connect
from rig.journal import CaptureDir, Journal
from rig.runner import Interrupted, PositionUnknown, Runner
from rig.session import Session, build_plan

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
SPEC = {"name": "probe", "policy": {"times": ["1/500", "1/60"]}, "azimuths": [0, 90, 180]}


def _stop_after_second_view(d: CaptureDir, camera, rig) -> None:
    holder: list[Runner] = []

    def stop_after_second_view(event: dict) -> None:
        if event["event"] == "saved" and event["position"] == "az090":
            holder[0].request_stop()

    runner = Runner(d, camera, rig, on_event=stop_after_second_view)
    holder.append(runner)
    with pytest.raises(Interrupted):
        runner.run(build_plan(SPEC))


def _interrupted_probe(out: Path) -> None:
    d = CaptureDir(out)
    d.create({"plan": SPEC, "devices": {}})
    with connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=(96, 64)
    ) as (camera, rig):
        camera.camera.set_exposure(f_number=4, iso=400)
        _stop_after_second_view(d, camera, rig)


def _journal_since(out: Path, n: int) -> list[dict]:
    return Journal.open(out / "journal.jsonl").records[n:]


def test_resume_refuses_a_rig_that_lost_its_position(tmp_path: Path) -> None:
    out = tmp_path / "p"
    d = CaptureDir(out)
    d.create({"plan": SPEC, "devices": {}})
    with connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=(96, 64)
    ) as (camera, rig):
        table = rig.motion.simulator
        _stop_after_second_view(d, camera, rig)
        # the stop lands after az090's last frame; a move already under way may settle
        where = round(table.world_position[0], 1)
        assert where in (90.0, 180.0)
        label = f"az{int(where):03d}"
        # `rig resume` opens the port again: the Arduino resets on DTR and its controller
        # says 0 while the table still points at 90
        rig.motion.close()
        rig.motion.connect()
        assert not rig.position_known and rig.position()["azimuth"] == pytest.approx(0, abs=0.01)
        before = len(Journal.open(out / "journal.jsonl").records)
        with pytest.raises(PositionUnknown, match="accept-position") as info:
            Runner(d, camera, rig).run(build_plan(SPEC))
        message = str(info.value)
        assert f"rig resume {out}" in message and "DIR" not in message
        assert f"was at {label}" in message and "reports azimuth=0.000" in message
        assert table.world_position[0] == pytest.approx(where, abs=0.05)  # nothing moved
        assert not [r for r in _journal_since(out, before) if r["kind"] in ("moving", "saved")]
        # asked instead: "no" changes nothing
        asked: list[str] = []
        with pytest.raises(PositionUnknown):
            Runner(d, camera, rig, confirm_position=lambda q: asked.append(q) or False).run(
                build_plan(SPEC)
            )
        assert asked and "Is the rig there?" in asked[0]
        # the operator turns the table to what the controller reports (0) and says yes
        table.push("X", -where)
        Runner(d, camera, rig, confirm_position=lambda q: True).run(build_plan(SPEC))
        accepted = [r for r in _journal_since(out, before) if r["kind"] == "position"]
        assert accepted and accepted[0]["source"] == "accepted"
        assert table.world_position[0] == pytest.approx(180, abs=0.05)  # the last view
    assert Session(out).complete


def test_resume_keeps_the_sessions_aperture_and_iso(tmp_path: Path) -> None:
    out = tmp_path / "p"
    _interrupted_probe(out)
    with connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=(96, 64)
    ) as (camera, rig):
        assert camera.camera.f_number == 8  # a fresh body at its defaults
        Runner(CaptureDir(out), camera, rig, accept_position=True).run(build_plan(SPEC))
    frames = Session(out).frames()
    assert len(frames) == 6
    assert {(f.exposure.f_number, f.exposure.iso) for f in frames} == {(4.0, 400)}
