"""`rig process` on an external `dask scheduler` and two `dask worker` processes.

The test starts them itself on 127.0.0.1 (ephemeral ports, a scheduler file) and stops
them by PID at the end; the module's fixture then checks that none is left running.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from rig.process import process
from tests.process.sessions import (
    differing,
    exr_bytes,
    fresh_copy,
    grid_session,
    leftovers,
    serial_reference,
)
from tests.support import SUBPROCESS_TIMEOUT

pytestmark = pytest.mark.slow  # three Dask processes, real sessions, a killed worker

DASK = Path(sys.executable).with_name("dask")


def _stop(procs: list[subprocess.Popen]) -> None:
    """SIGTERM each process (its nanny stops its worker), SIGKILL what is left, by PID."""
    import psutil

    family = []
    for p in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            family += psutil.Process(p.pid).children(recursive=True)
    for p in reversed(procs):  # workers first, the scheduler last
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    _, alive = psutil.wait_procs(family, timeout=30)
    for child in alive:
        child.kill()


@pytest.fixture(scope="module")
def external(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """A scheduler and two single-thread workers with a MEMORY resource."""
    if not DASK.exists():
        pytest.fail(f"{DASK} is missing: distributed installs it")
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    log = (d / "dask.log").open("w")
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", sched_file], stdout=log, stderr=subprocess.STDOUT,
        ))  # fmt: skip
        deadline = time.monotonic() + SUBPROCESS_TIMEOUT
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, (d / "dask.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)  # written whole
        address = json.loads(sched_file.read_text())["address"]
        for k in range(2):
            procs.append(subprocess.Popen(
                [DASK, "worker", "--scheduler-file", sched_file, "--host", "127.0.0.1",
                 "--nthreads", "1", "--no-dashboard", "--memory-limit", "3GiB",
                 "--resources", "MEMORY=2.5e9", "--name", f"w{k}"],
                stdout=log, stderr=subprocess.STDOUT,
            ))  # fmt: skip
        from distributed import Client

        with Client(address, timeout=60, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=SUBPROCESS_TIMEOUT)
        yield {"address": address, "procs": procs, "log": d / "dask.log"}
    finally:
        _stop(procs)
        log.close()


@pytest.fixture(scope="module")
def big_grid(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 4x4 grid with three raw exposures per position: merges long enough to kill."""
    base = tmp_path_factory.mktemp("grid")
    grid = grid_session(base / "grid", nx=4, ny=4, size=(320, 240),
                        times=("1/250", "1/60", "1/15"))  # fmt: skip
    return {"grid": grid, "serial": serial_reference(grid, base / "serial")}


def test_external_scheduler_writes_the_serial_bits(
    external: dict, sessions: dict[str, Path], tmp_path: Path
) -> None:
    probe = fresh_copy(sessions["probe"], tmp_path / "probe")
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    result = process([probe, grid], scheduler=external["address"], stages=["probe", "lightfield"])
    assert result.workers == 2
    assert len({r.worker for r in result.results.values()}) == 2
    for name, got in (("probe", probe), ("grid", grid)):
        assert not differing(exr_bytes(sessions[f"{name}-serial"]), exr_bytes(got)), name
        assert not leftovers(got)


def test_a_worker_killed_mid_merge_is_retried_with_the_same_bits(
    external: dict, big_grid: dict[str, Path], tmp_path: Path
) -> None:
    grid = fresh_copy(big_grid["grid"], tmp_path / "grid")
    staging = grid / "derived" / ".staging"
    outcome: dict = {}

    def run() -> None:
        try:
            outcome["result"] = process([grid], scheduler=external["address"],
                                        stages=["lightfield"])  # fmt: skip
        except BaseException as exc:
            outcome["error"] = exc

    runner = threading.Thread(target=run)
    runner.start()
    killed = None
    deadline = time.monotonic() + SUBPROCESS_TIMEOUT
    try:
        # a task's staging directory is named <task>.<worker pid>.<random> while it runs
        while killed is None and runner.is_alive() and time.monotonic() < deadline:
            for d in staging.glob("merge~*"):
                pid = int(d.name.split(".")[1])
                os.kill(pid, signal.SIGKILL)
                killed = (d.name.split(".")[0].replace("~", "/"), pid)
                break
            time.sleep(0.005)
    finally:
        runner.join(SUBPROCESS_TIMEOUT)
    assert killed is not None, "no merge was caught running"
    assert "error" not in outcome, outcome.get("error")
    result = outcome["result"]
    redone = next(r for r in result.results.values() if r.name == killed[0])
    assert not redone.worker.endswith(f":{killed[1]}")
    assert not differing(exr_bytes(big_grid["serial"]), exr_bytes(grid))
    assert not leftovers(grid)
