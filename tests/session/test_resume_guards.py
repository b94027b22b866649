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


def _interrupted_probe(out: Path) -> None:
    d = CaptureDir(out)
    d.create({"plan": SPEC, "devices": {}})
    with connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=(96, 64)
    ) as (camera, rig):
        camera.camera.set_exposure(f_number=4, iso=400)
        holder: list[Runner] = []

        def stop_after_second_view(event: dict) -> None:
            if event["event"] == "saved" and event["position"] == "az090":
                holder[0].request_stop()

        runner = Runner(d, camera, rig, on_event=stop_after_second_view)
        holder.append(runner)
        with pytest.raises(Interrupted):
            runner.run(build_plan(SPEC))


def test_resume_refuses_a_rig_that_lost_its_position(tmp_path: Path) -> None:
    out = tmp_path / "p"
    _interrupted_probe(out)
    # a new controller (an Arduino reset on open): it says azimuth 0, the journal says 90
    with connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=(96, 64)
    ) as (camera, rig):
        runner = Runner(CaptureDir(out), camera, rig)
        before = len(Journal.open(out / "journal.jsonl").records)
        with pytest.raises(PositionUnknown, match="accept-position"):
            runner.run(build_plan(SPEC))
        assert rig.position()["azimuth"] == pytest.approx(0.0, abs=0.1)  # nothing moved
        assert not [
            r
            for r in Journal.open(out / "journal.jsonl").records[before:]
            if r["kind"] in ("moved", "saved")
        ]
        # the operator put the table back: resume completes
        Runner(CaptureDir(out), camera, rig, accept_position=True).run(build_plan(SPEC))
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
