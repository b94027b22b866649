"""Crash safety: kill -9 the capture at random moments, resume, and lose nothing.

A 40-frame light-field session (5 x 4 grid, 2 exposures each) on the simulated camera
and gantry runs as a real `rig` process. It is killed with SIGKILL at 25 random
moments; after each kill the journal and frames are checked, and `rig resume` carries
on (and is itself killed). A last resume finishes the plan.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.journal import Journal, sha256_file
from rig.plans import grid_positions
from tests.support import SUBPROCESS_TIMEOUT, lightfield_capture_cmd

TIMES = ("1/200", "1/50")
NX, NY = 5, 4


def _rig(*args: str) -> list[str]:
    return [sys.executable, "-m", "rig.cli.main", *args]


def _check_consistent(out: Path) -> set[tuple[str, int]]:
    journal = Journal.open(out / "journal.jsonl")
    saved = list(journal.of_kind("saved"))
    keys = [(r["position"], int(r["index"])) for r in saved]
    assert len(keys) == len(set(keys)), "a frame was journaled twice"
    shots = [(r["position"], r["exposure"]["exposure_time"]) for r in saved]
    assert len(shots) == len(set(shots)), "the same pose and exposure was shot twice"
    for r in saved:
        for f in r["files"]:
            path = out / f["file"]
            assert path.exists(), f"journaled file {path} is missing"
            assert sha256_file(path) == f["sha256"], f"{path} does not match its hash"
    return set(keys)


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_kill_minus_nine_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "lf"
    start = lightfield_capture_cmd(
        out, nx=NX, ny=NY, times=",".join(TIMES), time_scale=0.01, json=True
    )
    resume = _rig("resume", str(out), "--json")
    rng = random.Random(20261213)
    # 25 kills at random points of the session: each run is killed a random 0-3
    # journal records after it started writing (about 3 records per frame), a little
    # after the record lands so some kills fall mid-download or mid-write; one in five
    # falls during start-up instead, before anything is journaled.
    steps = [rng.randint(0, 3) for _ in range(25)]
    kills = 0
    seen_progress = []
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    journal = out / "journal.jsonl"

    def records() -> int:
        try:
            return journal.read_bytes().count(b"\n")
        except FileNotFoundError:
            return 0

    for step in steps:
        point = records() + 1 + step  # this run's own "started" record, then `step` more
        cmd = start if not (out / "session.json").exists() else resume
        proc = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=tmp_path
        )
        if rng.random() < 0.2:
            time.sleep(rng.uniform(0.2, 0.8))
        else:
            deadline = time.monotonic() + 60
            while records() < point and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            time.sleep(rng.uniform(0.0, 0.08))
        if proc.poll() is not None:
            err = proc.stderr.read().decode()
            assert proc.returncode == 0, err
            proc.stderr.close()
            break  # finished before this kill point: the assertion on `kills` reports it
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
        kills += 1
        if journal.exists():
            seen_progress.append(len(_check_consistent(out)))
    final = subprocess.run(
        resume,
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=SUBPROCESS_TIMEOUT,
        check=False,
    )
    assert final.returncode == 0, final.stderr
    done = _check_consistent(out)
    plan = {(pos, k) for pos, _ in grid_positions(NX, NY, 10.0) for k in range(len(TIMES))}
    assert done == plan, f"missing {plan - done}, extra {done - plan}"
    # every file in frames/ is one the journal vouches for
    vouched = {
        (out / f["file"]).resolve()
        for r in Journal.open(out / "journal.jsonl").of_kind("saved")
        for f in r["files"]
    }
    on_disk = {p.resolve() for p in (out / "frames").rglob("*") if p.is_file()}
    assert on_disk == vouched
    assert kills == 25, f"only {kills} kills landed before the session finished"
    assert seen_progress == sorted(seen_progress), "frames were lost between kills"
    events = [json.loads(x) for x in final.stdout.splitlines() if x.startswith("{")]
    assert events[-1]["event"] == "complete"
