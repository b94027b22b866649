"""kill -9 of the motion controller mid-move during `rig capture`, restart, `rig resume`.

Three real processes: `rig sim motion` (the controller, on a pty behind a stable link, its
physical world kept in a state file so a restarted controller finds the table where the
killed one left it: a power loss), `rig capture probe` and later `rig resume`. The
controller's trace (wall time and true pose of every motion start and stop) is the
truth every journaled frame is checked against: zero frames journaled at a position the
rig was not at.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.journal import Journal

ROOT = Path(__file__).resolve().parents[2]
PROFILE = """
name = "fast-turntable"
controller = "grbl"
settle_time = 0.05
poll_interval = 0.05
[homing]
enabled = false
[axes.azimuth]
controller_axis = "X"
unit = "deg"
steps_per_unit = 44.444
min = -180.0
max = 360.0
max_rate = 7200.0
acceleration = 360.0
speed = 7200.0
tolerance = 0.05
"""
AZIMUTHS = [0.0, 90.0, 180.0, 270.0]


def _rig(*args: str) -> list[str]:
    return [sys.executable, "-m", "rig.cli.main", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


def _controller(tmp: Path, profile: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        _rig("sim", "motion", "--profile", str(profile), "--link", str(tmp / "ttyGRBL"),
             "--state", str(tmp / "state.json"), "--trace", str(tmp / "trace.jsonl")),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
    )  # fmt: skip
    line = proc.stdout.readline()
    assert line.startswith("simulated GRBL on "), line + proc.stderr.read()
    return proc


def _trace(tmp: Path) -> list[dict]:
    lines = (tmp / "trace.jsonl").read_text().splitlines()
    return [json.loads(x) for x in lines if x.strip().endswith("}")]


def _t(record: dict) -> float:
    return dt.datetime.fromisoformat(record["t"]).timestamp()


def _check_frames_against_the_truth(out: Path, tmp: Path) -> set[str]:
    """For every position with frames: from the move that brought the rig there to the
    next move intent (all its shots lie in between), the table rested at its target:
    the last motion event before that intent is a stop there."""
    records = Journal.open(out / "journal.jsonl").records
    trace = _trace(tmp)
    targets = {f"az{int(a):03d}": a for a in AZIMUTHS}
    shot: set[str] = set()
    for pos, target in targets.items():
        saved = [i for i, r in enumerate(records) if r["kind"] == "saved" and r["position"] == pos]
        if not saved:
            continue
        shot.add(pos)
        moves = [i for i, r in enumerate(records[: saved[0]]) if r["kind"] == "moving"]
        assert moves and records[moves[-1]]["position"] == pos, f"{pos}: shot without a move"
        i = moves[-1]
        end = next(
            (_t(r) for r in records[i + 1 :] if r["kind"] in ("moving", "fault", "complete")),
            time.time(),
        )
        last = [e for e in trace if e["t"] <= end][-1]
        assert last["event"] in ("stop", "boot"), f"{pos}: the table was moving ({last})"
        pose = last["world"]["azimuth"]
        assert pose == pytest.approx(target, abs=0.05), (
            f"frames of {pos} were shot with the table at {pose}"
        )
    return shot


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_kill_the_controller_mid_move_then_resume_asks_before_it_moves(tmp_path: Path) -> None:
    profile = tmp_path / "turntable.toml"
    profile.write_text(PROFILE, encoding="utf-8")
    link, out = str(tmp_path / "ttyGRBL"), tmp_path / "probe"
    m = ("--motion", link, "--profile", str(profile))
    ctl = _controller(tmp_path, profile)
    try:
        r = subprocess.run(
            _rig("motion", "set-origin", *m), capture_output=True, text=True, env=_env(),
            timeout=60, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        cap = subprocess.Popen(
            _rig("capture", "probe", str(out), "--camera", "sim:", *m, "--azimuths",
                 ",".join(f"{a:g}" for a in AZIMUTHS), "--times", "1/250,1/30",
                 "--sim-size", "96x64", "--json"),
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_env(),
        )  # fmt: skip
        # wait for the intent "moving to az180", then for the table to be on its way
        journal = out / "journal.jsonl"
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if journal.exists() and b'"az180"' in journal.read_bytes().split(b'"moving"')[-1]:
                break
            assert cap.poll() is None, cap.stderr.read()
            time.sleep(0.002)
        while time.monotonic() < deadline:
            pose = json.loads((tmp_path / "state.json").read_text())["world"]["azimuth"]
            if pose > 110:
                break
            time.sleep(0.001)
        ctl.kill()  # SIGKILL: the controller dies mid-move (power loss)
        ctl.communicate(timeout=10)
        cap_err = cap.communicate(timeout=60)[1]
        assert cap.returncode == 2, cap_err
        assert "rig resume" in cap_err
    finally:
        if ctl.poll() is None:
            ctl.kill()
            ctl.communicate(timeout=10)
    stuck = json.loads((tmp_path / "state.json").read_text())["world"]["azimuth"]
    assert 90 < stuck < 180
    motion = [
        (r["kind"], r["position"])
        for r in Journal.open(out / "journal.jsonl").records
        if r["kind"] in ("moving", "moved")
    ]
    assert motion[-1] == ("moving", "az180")

    ctl = _controller(tmp_path, profile)  # plugged in again: the table has not moved
    try:
        n_trace = len(_trace(tmp_path))
        n_records = len(Journal.open(out / "journal.jsonl").records)
        # on a terminal `rig resume` asks; the operator answers no
        master, slave = os.openpty()
        asked = subprocess.Popen(
            _rig("resume", str(out)), stdin=slave, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env=_env(),
        )  # fmt: skip
        os.close(slave)
        os.write(master, b"n\n")
        a_out, a_err = asked.communicate(timeout=90)
        os.close(master)
        assert asked.returncode == 2, a_err
        assert "Is the rig there?" in a_err and "the rig is there [y/N]" in a_out
        # without a terminal it refuses outright, naming what to do
        r = subprocess.run(
            _rig("resume", str(out)), capture_output=True, text=True, env=_env(), timeout=90,
            check=False,
        )  # fmt: skip
        assert r.returncode == 2, r.stderr
        assert "position is unknown" in r.stderr and "moving to az180" in r.stderr
        assert f"rig resume {out}" in r.stderr and "DIR" not in r.stderr
        # nothing moved before it asked, or after the answer
        assert [e["event"] for e in _trace(tmp_path)[n_trace:]] == []
        new = Journal.open(out / "journal.jsonl").records[n_records:]
        assert not [x for x in new if x["kind"] in ("moving", "moved", "saved")]
        # the operator reads the table's scale and says where it is; then the resume runs
        r = subprocess.run(
            _rig("motion", "set-origin", *m, "--at", f"azimuth={stuck:.3f}"),
            capture_output=True, text=True, env=_env(), timeout=60, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        r = subprocess.run(
            _rig("resume", str(out), "--json"), capture_output=True, text=True, env=_env(),
            timeout=120, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
    finally:
        ctl.terminate()
        ctl.communicate(timeout=10)
    shot = _check_frames_against_the_truth(out, tmp_path)
    assert shot == {f"az{int(a):03d}" for a in AZIMUTHS}
