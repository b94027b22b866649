"""Ctrl-C during a capture: the first finishes the frame and stops resumable, the second
aborts at once; either way `rig resume` completes the plan."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.journal import Journal, sha256_file
from tests.support import SUBPROCESS_TIMEOUT, lightfield_capture_cmd


def _start(out: Path) -> subprocess.Popen:
    cmd = lightfield_capture_cmd(out, nx=4, ny=3, times="1/100,1/25", time_scale=0.2)
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_frames(out: Path, n: int, proc: subprocess.Popen, limit: float = 60) -> None:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline and proc.poll() is None:
        journal = out / "journal.jsonl"
        if journal.exists() and journal.read_text().count('"kind": "saved"') >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"no {n} frames within {limit} s: {proc.poll()}")


def _consistent(out: Path) -> int:
    saved = list(Journal.open(out / "journal.jsonl").of_kind("saved"))
    keys = [(r["position"], r["index"]) for r in saved]
    assert len(keys) == len(set(keys))
    for r in saved:
        for f in r["files"]:
            assert sha256_file(out / f["file"]) == f["sha256"]
    return len(saved)


def _resume(out: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "rig.cli.main", "resume", str(out)],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert _consistent(out) == 24


@pytest.mark.slow
def test_first_ctrl_c_finishes_the_frame_and_stops_resumable(tmp_path: Path) -> None:
    out = tmp_path / "lf"
    proc = _start(out)
    _wait_for_frames(out, 3, proc)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
    assert proc.returncode == 130, err
    assert "rig resume" in err
    records = Journal.open(out / "journal.jsonl").records
    assert records[-1]["kind"] == "interrupted"
    assert not list((out / "frames").rglob("*.part"))
    assert 3 <= _consistent(out) < 24
    _resume(out)


@pytest.mark.slow
def test_second_ctrl_c_aborts_at_once_and_stays_consistent(tmp_path: Path) -> None:
    out = tmp_path / "lf"
    proc = _start(out)
    _wait_for_frames(out, 2, proc)
    os.kill(proc.pid, signal.SIGINT)
    time.sleep(0.05)
    os.kill(proc.pid, signal.SIGINT)
    t0 = time.monotonic()
    proc.communicate(timeout=SUBPROCESS_TIMEOUT)
    assert time.monotonic() - t0 < 10
    assert proc.returncode != 0
    _consistent(out)
    _resume(out)
