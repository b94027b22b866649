"""Progress that never looks hung: each processing stage says what it is doing.

After a capture the bars stop; then every stage (merge, probe or light field, previews,
report) gets its own line: on a terminal a live line with a spinner, what it is doing
now and its time; in a log one line when it starts and one when it ends; a first-run
compile of the numerical kernels says so on the running stage's line.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console

from rig.progress import COMPILING, StageProgress
from rig.stages import StageResult
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]


def _rig(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args], capture_output=True, text=True,
        timeout=SUBPROCESS_TIMEOUT, check=False, cwd=ROOT, env=env or dict(os.environ),
    )  # fmt: skip


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("progress") / "b"
    r = _rig("capture", "bracket", str(out), "--camera", "sim:", "--times",
             "1/2000,1/250,1/30", "--time-scale", "0", "--sim-size", "64x48")  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.slow  # merge, previews and report in a child process
def test_report_process_prints_a_line_per_stage(session):
    r = _rig("report", str(session), "--process")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    expected = [
        "merge: merging 1 bracket ...",
        "merge: here (1 of 1): 3 frames",
        "merge: done in",
        "previews: tone-mapping previews ...",
        "previews: done in",
        "report: writing the report ...",
        "report: done in",
    ]
    at = 0
    for want in expected:  # in this order
        hits = [i for i, line in enumerate(lines) if line.startswith(want) and i >= at]
        assert hits, f"no {want!r} after line {at}:\n{r.stderr}"
        at = hits[0]


def test_terminal_lines_show_each_stage_and_its_time():
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=200, color_system=None)
    progress = StageProgress(console)
    with progress:
        progress.on_start("merge", "merging 2 brackets")
        progress.on_step("merge", "az090 (2 of 2): 3 frames")
        progress._on_compile()  # what the numba event does on a first run
        progress.on_stage(StageResult("merge", 12.3))
        progress.on_start("probe", "unwrapping 2 mirror-ball views")
        progress.on_stage(StageResult("probe", 1.5, error="failed: no ball",
                                      info={"failed": True}))  # fmt: skip
    text = buf.getvalue()
    final = text.split("\r")[-1] if "\r" in text else text
    assert "merge" in final and "done 12.3 s" in final
    assert "probe" in final and "failed 1.5 s  no ball" in final
    assert COMPILING in text  # shown while it compiled


def test_log_lines_and_the_compile_notice_without_a_terminal():
    buf = io.StringIO()
    progress = StageProgress(Console(file=buf, width=200, color_system=None))
    with progress:
        progress.on_start("merge", "merging 1 bracket")
        progress._on_compile()
        progress.on_stage(StageResult("merge", 80.0))
    assert buf.getvalue().splitlines() == [
        "merge: merging 1 bracket ...",
        f"merge: {COMPILING}",
        "merge: done in 80.0 s",
    ]


@pytest.mark.slow  # compiles every merge kernel in a fresh cache: a minute or more
def test_a_first_run_compile_says_so_on_the_stage_line(session, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR",)}
    env["HDRIG_CACHE_DIR"] = str(tmp_path / "fresh-cache")
    import shutil

    fresh = tmp_path / "b"  # nothing processed yet: an earlier run's outputs would be reused
    shutil.copytree(session, fresh, ignore=shutil.ignore_patterns("derived"))
    r = _rig("report", str(fresh), "--process", env=env)
    assert r.returncode == 0, r.stderr
    assert f"merge: {COMPILING}" in r.stderr.splitlines(), r.stderr


@pytest.mark.slow
def test_demo_capture_bars_end_before_the_stages(tmp_path):
    r = _rig("demo", str(tmp_path / "d"), "--size", "96x64", "--time-scale", "0")
    assert r.returncode == 0, r.stderr
    err = r.stderr
    last_bar = err.rfind("positions")
    first_stage = err.find("merge: merging")
    assert 0 <= last_bar < first_stage, err
    for stage in ("merge", "probe", "previews", "viewer", "report"):
        assert f"{stage}: done in" in err, stage
