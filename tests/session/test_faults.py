"""Faults during a session: each stops the run with a clear message, resumable.

Every test runs a real session (rig.session.start) on the simulated camera (PTP over
its simulated USB bus, through the real driver) and the simulated GRBL controller (the
real motion driver over the ``sim://`` serial scheme), injects a fault with the
simulators' own knobs, checks the message and that the session directory is
consistent, then resumes and checks that the plan completes with every hash verifying.

- camera disconnect mid-download: ``faults.drop_connection`` while a frame larger than
  one USB read (1 MiB) streams, so the device vanishes inside the GetObject data phase;
- motion alarm mid-move: ``GrblSim.arm_alarm_mid_move`` (ALARM:1, hard limit): the same
  connection then refuses every move and sends nothing; a new connection homes as the
  gantry's profile requires before its first move, and the resume completes;
- a full disk: the session writes into a small tmpfs that another writer fills up
  mid-session (ENOSPC), then the tmpfs is remounted bigger and the session resumed;
  and the disk preflight refuses to start a plan whose estimate does not fit.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import subprocess
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from drivers.motion.link import TrafficLog
from rig import devices
from rig.camera_url import open_camera
from rig.errors import DeviceError, RigError, StorageError
from rig.journal import Journal, sha256_file
from rig.plans import summarize
from rig.session import Session, build_plan, resume, start
from tests.support import IN_CI

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"
SMALL = (160, 120)
LF_SPEC = {
    "name": "lightfield",
    "policy": {"times": ["1/200", "1/50"]},
    "nx": 3,
    "ny": 2,
    "spacing_mm": 10.0,
    "centre": [150.0, 150.0],
}


def _planned(spec: Mapping[str, Any]) -> set[tuple[str, int]]:
    """Every (position, index) a static-exposure plan shoots."""
    summary = summarize(build_plan(spec), assume_bracket=[])
    return {(s.position, s.index) for s in summary.shots}


def _assert_consistent(out: Path) -> set[tuple[str, int]]:
    """Journal vouches only for complete, hash-verified files; nothing journaled twice."""
    saved = list(Journal.open(out / "journal.jsonl").of_kind("saved"))
    keys = [(r["position"], int(r["index"])) for r in saved]
    assert len(keys) == len(set(keys)), "a frame was journaled twice"
    for rec in saved:
        for f in rec["files"]:
            path = out / f["file"]
            assert path.stat().st_size == f["size"]
            assert sha256_file(path) == f["sha256"], f"{path} does not match its hash"
    return set(keys)


def _assert_complete(out: Path, spec: Mapping[str, Any]) -> None:
    done = _assert_consistent(out)
    plan = _planned(spec)
    assert done == plan, f"missing {plan - done}, extra {done - plan}"
    session = Session(out)
    assert session.complete
    for frame in session.frames():
        for path, digest in zip(frame.files, frame.sha256, strict=True):
            assert sha256_file(path) == digest
    vouched = {(out / f).resolve() for fr in session.frames() for f in fr.files}
    on_disk = {p.resolve() for p in (out / "frames").rglob("*") if p.is_file()}
    assert on_disk == vouched, "frames/ holds files the journal does not vouch for"


def _last_fault(out: Path) -> dict[str, Any]:
    records = Journal.open(out / "journal.jsonl").records
    assert records[-1]["kind"] == "fault", records[-1]
    return records[-1]


# ---------------------------------------------------------------------- camera


@pytest.mark.slow  # ~11 s: two 960 x 640 renders per view and the driver's reconnect wait
def test_camera_disconnect_mid_download_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "probe"
    spec = {"name": "probe", "policy": {"times": ["1/250", "1/60"]}, "azimuths": [0.0, 90.0]}
    # 960 x 640: a DNG of 1.2 MB spans two 1 MiB USB reads, so the drop lands inside
    # the GetObject data phase, after the driver has started writing the file
    with devices.connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=(960, 640)
    ) as (camera, rig):
        sim = camera.simulator
        armed: list[str] = []

        def on_event(e: dict[str, Any]) -> None:
            frame = e.get("frame")
            if e["event"] == "download" and frame == "az000/1.dng" and not armed:
                sim.faults.drop_connection(after_bytes=100_000)
                armed.append(frame)

        with pytest.raises(DeviceError) as info:
            start(out, spec, camera, rig, on_event=on_event)
        assert sim.faults.fired == ["drop@100000"]
        message = str(info.value)
        assert isinstance(info.value, ConnectionError)
        assert "GetObject" in message and "camera" in message
        assert re.search(r"no longer on the bus|is gone", message)
        assert "run again" in message  # says what to do next
        fault = _last_fault(out)
        assert fault["error"] == type(info.value).__name__
        done = _assert_consistent(out)
        assert ("az000", 0) in done and ("az000", 1) not in done
        # the interrupted download left no partial file behind
        assert not any(p.name.endswith(".part") for p in (out / "frames").rglob("*"))
        assert not (out / "frames" / "az000" / "1.dng").exists()

        # the operator replugs the camera: a new connection to the same body (card kept)
        sim.replug()
        camera2 = devices.PtpCamera(
            open_camera("sim:", simulator=sim), shot_bytes=camera.shot_bytes, simulator=sim
        )
        try:
            result = resume(out, camera2, rig)
        finally:
            camera2.close()
    assert result.complete
    assert result.skipped == 1 and result.shot == 3
    _assert_complete(out, spec)


# ---------------------------------------------------------------------- motion


def test_motion_alarm_mid_move_then_rehome_and_resume(tmp_path: Path) -> None:
    out = tmp_path / "lf"
    with devices.connect(
        "sim:", "sim://grbl", GANTRY, time_scale=0.02, scene_hint="lightfield", sim_size=SMALL
    ) as (camera, rig):
        grbl = rig.motion.simulator

        def on_event(e: dict[str, Any]) -> None:
            if e["event"] == "move" and e["position"] == "r00c02":
                grbl.arm_alarm_mid_move(code=1, at=0.5)

        with pytest.raises(DeviceError) as info:
            start(out, LF_SPEC, camera, rig, on_event=on_event)
        message = str(info.value)
        assert "ALARM:1" in message and "Hard limit" in message
        assert rig.motion.port in message and "home" in message
        assert _last_fault(out)["error"] == "GrblAlarm"
        done = _assert_consistent(out)
        assert done == {("r00c00", 0), ("r00c00", 1), ("r00c01", 0), ("r00c01", 1)}
        stopped_at = grbl.position
        where = grbl.world_position  # logical x: the machine frame is [-$130, 0]
        assert 150.0 < where[0] < 160.0, "the alarm should stop the move half-way"

        # the same connection: every move is refused and nothing reaches the controller
        log = TrafficLog()
        rig.motion.controller.link.traffic = log
        with pytest.raises(DeviceError, match=r"locked.*nothing was sent"):
            rig.move_to({"x": 100.0, "y": 100.0})
        with pytest.raises(DeviceError, match="nothing was sent"):
            resume(out, camera, rig)
        assert not re.search(rb"G[01] [XYZ]|\$H|\$X|\$J", log.sent()), log.sent()
        assert grbl.position == stopped_at
        assert _last_fault(out)["error"] in ("MotionLocked", "HomingRequired")
        rig.close()

        # `rig resume`'s way: a new connection, which homes as the profile requires
        log2 = TrafficLog()
        rig2 = devices.open_rig(rig.motion.port, GANTRY, traffic=log2)
        try:
            result = resume(out, camera, rig2)
        finally:
            rig2.close()
    sent = log2.sent().decode("ascii", "replace")
    first_move = re.search(r"\bG[01] [XYZ]", sent)
    homing = sent.find("$H")
    assert homing >= 0 and first_move is not None and homing < first_move.start()
    assert result.complete and result.skipped == 4 and result.shot == 8
    assert result.moved == 4  # r00c02 again (the interrupted move), then three more
    _assert_complete(out, LF_SPEC)


# ---------------------------------------------------------------------- disk


@contextlib.contextmanager
def _tmpfs(where: Path, size: str) -> Iterator[Path]:
    """Mount a tmpfs of ``size`` at ``where`` (skip where mounting is not permitted)."""
    where.mkdir(parents=True, exist_ok=True)
    mount = shutil.which("mount")
    proc = (
        subprocess.run(
            [mount, "-t", "tmpfs", "-o", f"size={size},mode=0700", "tmpfs", str(where)],
            capture_output=True,
            text=True,
            check=False,
        )
        if mount and hasattr(os, "geteuid") and os.geteuid() == 0
        else None
    )
    if proc is None or proc.returncode != 0:
        why = proc.stderr.strip() if proc is not None else "needs root and mount(8)"
        message = f"cannot mount a tmpfs to fill up ({why})"
        if IN_CI:
            pytest.fail(f"CI=true but {message}", pytrace=False)
        pytest.skip(message)
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, check=False)


def _remount(where: Path, size: str) -> None:
    subprocess.run(["mount", "-o", f"remount,size={size}", str(where)], check=True)


def test_disk_full_mid_session_then_grow_and_resume(tmp_path: Path) -> None:
    with (
        _tmpfs(tmp_path / "disk", "1m") as disk,
        devices.connect(
            "sim:", "sim://grbl", GANTRY, time_scale=0.02, scene_hint="lightfield", sim_size=SMALL
        ) as (camera, rig),
    ):
        out = disk / "lf"
        estimate = summarize(
            build_plan(LF_SPEC), assume_bracket=[], bytes_per_frame=devices.bytes_per_shot(camera)
        ).disk_bytes
        assert estimate * 1.1 < shutil.disk_usage(disk).free  # the preflight lets it start
        filled: list[int] = []

        def on_event(e: dict[str, Any]) -> None:
            # another program fills the card reader's disk while we shoot
            key = (e.get("position"), e.get("index"))
            if e["event"] == "saved" and key == ("r00c01", 0) and not filled:
                free = shutil.disk_usage(disk).free
                with (disk / "someone_else.bin").open("wb") as f:
                    f.write(b"\0" * (free - 60_000))
                filled.append(free)

        with pytest.raises(StorageError) as info:
            start(out, LF_SPEC, camera, rig, on_event=on_event, estimate_bytes=estimate)
        message = str(info.value)
        assert "No space left on device" in message or "disk full" in message
        assert str(out) in message
        assert "free disk space" in message.lower() or "free some space" in message.lower()
        assert isinstance(info.value, OSError)
        done = _assert_consistent(out)
        assert {("r00c00", 0), ("r00c00", 1), ("r00c01", 0)} <= done
        assert len(done) < len(_planned(LF_SPEC))
        records = Journal.open(out / "journal.jsonl").records
        if records[-1]["kind"] == "fault":  # the fault record itself may not fit
            assert records[-1]["error"] == "StorageError"
        assert not any(p.name.endswith(".part") for p in (out / "frames").rglob("*"))

        # grow the disk so the rest of the plan fits, but not the whole plan again:
        # the preflight of a resume counts only what is still to be shot
        usage = shutil.disk_usage(disk)
        remaining = estimate - sum(
            f["size"]
            for r in Journal.open(out / "journal.jsonl").of_kind("saved")
            for f in r["files"]
        )
        room = int(remaining * 1.1) + 64_000
        assert room < estimate * 1.1
        _remount(disk, f"{(usage.used + room) // 1024 + 1}k")
        result = resume(out, camera, rig, estimate_bytes=estimate)
        assert result.complete and result.skipped == len(done)
        _assert_complete(out, LF_SPEC)


def test_disk_preflight_refuses_before_anything_moves(tmp_path: Path) -> None:
    with (
        _tmpfs(tmp_path / "disk", "256k") as disk,
        devices.connect(
            "sim:", "sim://grbl", GANTRY, time_scale=0.02, scene_hint="lightfield", sim_size=SMALL
        ) as (camera, rig),
    ):
        out = disk / "lf"
        estimate = summarize(
            build_plan(LF_SPEC), assume_bracket=[], bytes_per_frame=devices.bytes_per_shot(camera)
        ).disk_bytes
        before = rig.motion.simulator.position
        with pytest.raises(StorageError) as info:
            start(out, LF_SPEC, camera, rig, estimate_bytes=estimate)
        assert info.value.errno == errno.ENOSPC
        message = str(info.value)
        assert f"{estimate / 1e6:.0f} MB" in message and str(out) in message
        assert "free space or choose another disk" in message
        # refused before anything moved or was shot
        assert rig.motion.simulator.position == before
        assert camera.simulator.captured == []
        kinds = [r["kind"] for r in Journal.open(out / "journal.jsonl").records]
        assert "moved" not in kinds and "saved" not in kinds
        # with room, the same session starts and completes
        _remount(disk, "4m")
        result = resume(out, camera, rig, estimate_bytes=estimate)
        assert result.complete
        _assert_complete(out, LF_SPEC)


def test_disk_full_while_journaling_keeps_what_was_written(tmp_path: Path) -> None:
    """ENOSPC while journaling (not while streaming): a StorageError saying how to resume."""
    with _tmpfs(tmp_path / "disk", "64k") as disk:
        journal = Journal.open(disk / "journal.jsonl")
        journal.append("started")
        with contextlib.suppress(OSError), (disk / "fill.bin").open("ab", buffering=0) as f:
            while True:  # another writer takes every free page
                f.write(b"\0" * 4096)
        with pytest.raises(StorageError, match=r"disk full.*rig resume") as info:
            for _ in range(1000):
                journal.append("saved", position="p", index=0, files=[{"file": "x" * 2000}])
        assert info.value.errno == errno.ENOSPC
        assert isinstance(info.value, RigError)
        # what was journaled before stays readable
        assert Journal.open(disk / "journal.jsonl").records[0]["kind"] == "started"
