"""Fixtures of the processing tests: sessions shot once per module, one local cluster."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.process.sessions import child_processes, grid_session, probe_session, serial_reference


@pytest.fixture(scope="module", autouse=True)
def no_dask_left_behind() -> Iterator[None]:
    """Every Dask process a module started is gone when it ends (checked like `ps`)."""
    before = {p.pid for p in child_processes()}
    yield
    import time

    deadline = time.monotonic() + 30
    while (left := [p for p in child_processes() if p.pid not in before]) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.2)
    assert not left, [" ".join(p.cmdline()) for p in left]


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A probe and a 3x3 grid, as shot, and their serial references."""
    base = tmp_path_factory.mktemp("sessions")
    probe = probe_session(base / "probe")
    grid = grid_session(base / "grid")
    return {
        "probe": probe,
        "grid": grid,
        "probe-serial": serial_reference(probe, base / "probe-serial"),
        "grid-serial": serial_reference(grid, base / "grid-serial"),
    }


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A LocalCluster of two worker processes (one thread each); its scheduler address."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=":0",
    ) as c:
        yield c.scheduler_address
