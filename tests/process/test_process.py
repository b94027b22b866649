"""`rig process` on a local cluster of two workers: the serial bits, crash safety, reruns."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.errors import ConfigError, DataError
from rig.process import (
    RECORDS,
    SchedulerUnreachable,
    SessionBusy,
    WorkerOutOfMemory,
    process,
    session_graph,
)
from tests.process.sessions import differing, exr_bytes, fresh_copy, leftovers
from tests.support import SUBPROCESS_TIMEOUT


def _rig(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        check=False,
    )


def test_the_graph_splits_where_the_stages_do(sessions: dict[str, Path]) -> None:
    probe = [t.name for t in session_graph(sessions["probe"])]
    assert probe[:2] == ["merge/az000", "merge/az090"]
    assert {"probe-view/az000", "probe-view/az090", "probe-fill", "report"} <= set(probe)
    assert "preview/probe/latlong" in probe
    grid = {t.name: t for t in session_graph(sessions["grid"])}
    assert sum(n.startswith("merge/") for n in grid) == 9
    chunks = [n for n in grid if n.startswith("lightfield/")]
    assert chunks == [f"lightfield/{k:02d}-{k + 3:02d}" for k in (0, 4, 8, 12)]
    assert grid["lightfield-finish"].deps == ("lightfield-depths", *chunks)
    assert set(grid["lightfield-depths"].deps) == {n for n in grid if n.startswith("merge/")}
    assert all(t.memory > 0 for t in grid.values())
    # a subset of stages brings what it needs, and nothing after it
    only = [t.stage for t in session_graph(sessions["grid"], stages=["lightfield"])]
    assert set(only) == {"merge", "lightfield"}


def test_local_cluster_writes_the_serial_bits(
    sessions: dict[str, Path], cluster: str, tmp_path: Path
) -> None:
    probe = fresh_copy(sessions["probe"], tmp_path / "probe")
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    result = process([probe, grid], scheduler=cluster, stages=["probe", "lightfield"])
    assert result.workers == 2 and result.skipped == 0
    workers = {r.worker for r in result.results.values()}
    assert len(workers) == 2, "both workers took tasks"
    for name, got in (("probe", probe), ("grid", grid)):
        ref = exr_bytes(sessions[f"{name}-serial"])
        assert len(ref) >= 4
        assert not differing(ref, exr_bytes(got)), name
        assert not leftovers(got)
    # the stack the chunks wrote is the serial stack
    assert len([k for k in exr_bytes(grid) if k.startswith("lightfield/stack/")]) == 16


def test_inline_writes_the_serial_bits(sessions: dict[str, Path], tmp_path: Path) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    events: list[dict] = []
    process([grid], workers=0, stages=["lightfield"], on_event=events.append)
    assert not differing(exr_bytes(sessions["grid-serial"]), exr_bytes(grid))
    assert events[0]["event"] == "start" and events[0]["workers"] == 0
    assert events[-1]["event"] == "done"
    assert {e["stage"] for e in events if e["event"] == "task"} == {"merge", "lightfield"}


def test_a_rerun_skips_what_is_done_and_redoes_what_is_gone(
    sessions: dict[str, Path], cluster: str, tmp_path: Path
) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    first = process([grid], scheduler=cluster, stages=["lightfield"])
    assert first.ran == len(first.results) and first.skipped == 0
    again = process([grid], scheduler=cluster, stages=["lightfield"])
    assert again.ran == 0 and again.skipped == len(first.results)
    # lose one merged view: only its merge runs again; its bytes come back the same, so
    # every task downstream finds its inputs unchanged and is reused
    (grid / "derived" / "merged" / "r01c01.exr").unlink()
    third = process([grid], scheduler=cluster, stages=["lightfield"])
    ran = sorted(r.name for r in third.results.values() if not r.skipped)
    assert ran == ["merge/r01c01"]
    assert not differing(exr_bytes(sessions["grid-serial"]), exr_bytes(grid))
    records = [json.loads(line) for line in (grid / "derived" / RECORDS).read_text().splitlines()]
    assert all(len(r["input_hash"]) == 64 for r in records)
    assert [r["name"] for r in records].count("merge/r01c01") == 2


def test_a_changed_output_is_redone_not_trusted(sessions: dict[str, Path], tmp_path: Path) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    process([grid], workers=0, stages=["merge"])
    victim = grid / "derived" / "merged" / "r00c02.exr"
    victim.write_bytes(victim.read_bytes()[:100])  # truncated by something else
    again = process([grid], workers=0, stages=["merge"])
    assert [r.name for r in again.results.values() if not r.skipped] == ["merge/r00c02"]
    assert not differing(
        {k: v for k, v in exr_bytes(sessions["grid-serial"]).items() if k.startswith("merged/")},
        exr_bytes(grid),
    )


def test_a_damaged_frame_names_its_stage_and_position(
    sessions: dict[str, Path], cluster: str, tmp_path: Path
) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    victim = sorted((grid / "frames" / "r01c02").glob("0.*"))[0]
    victim.write_bytes(victim.read_bytes()[:500])
    with pytest.raises(DataError) as err:
        process([grid], scheduler=cluster, stages=["merge"])
    msg = str(err.value)
    assert "merge of position r01c02" in msg and str(victim) in msg and "rig resume" in msg
    assert not (grid / "derived" / "merged" / "r01c02.exr").exists()
    assert not leftovers(grid)


def test_a_missing_session_is_one_clear_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such session directory"):
        process([tmp_path / "nope"], workers=0)
    (tmp_path / "empty").mkdir()
    r = _rig("process", str(tmp_path / "empty"), "--workers", "0")
    assert r.returncode == 2
    assert "not an hdrig session" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_options_are_refused_before_anything_runs(
    sessions: dict[str, Path], tmp_path: Path
) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    for kwargs, match in (
        ({"stages": ["probe"]}, "does not apply to a 'lightfield' session"),
        ({"stages": ["merj"]}, "unknown stage 'merj'"),
        ({"scheduler": "tcp://127.0.0.1:1", "workers": 2}, "not both"),
        ({"memory_per_worker": "lots"}, "write it like 2GiB"),
        ({"memory_per_worker": "100MB"}, "needs more than"),
    ):
        with pytest.raises(ConfigError, match=match):
            process([grid], **kwargs)
    assert not (grid / "derived" / RECORDS).exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_that_does_not_answer_fails_within_10_s(
    sessions: dict[str, Path], tmp_path: Path
) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(SchedulerUnreachable, match="did not answer"):
        process([grid], scheduler=f"tcp://127.0.0.1:{_free_port()}")
    assert time.monotonic() - t0 < 10
    # something accepts the connection and never says a word
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    try:
        t0 = time.monotonic()
        r = _rig("process", str(grid), "--scheduler", f"tcp://127.0.0.1:{silent.getsockname()[1]}")
        assert time.monotonic() - t0 < 10 + 20  # + the interpreter's start on a loaded machine
        assert r.returncode == 2, r.stderr
        assert "did not answer" in r.stderr and "Traceback" not in r.stderr
    finally:
        silent.close()
    assert not (grid / "derived" / "merged").exists()


def test_a_second_run_on_the_same_session_is_refused(
    sessions: dict[str, Path], tmp_path: Path
) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    from rig.process import _Records

    holder = _Records([str((grid / "derived").resolve())])
    try:
        with pytest.raises(SessionBusy, match="another `rig process`"):
            process([grid], workers=0, stages=["merge"])
    finally:
        holder.close()


def test_a_task_too_big_for_any_worker_is_refused_up_front(
    sessions: dict[str, Path], tmp_path: Path
) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    with pytest.raises(WorkerOutOfMemory, match=r"merge of position r00c00 .* needs about"):
        # 440 MiB leaves 40 MiB for tasks: less than any task's fixed 64 MiB allowance
        process([grid], workers=1, memory_per_worker="440MiB", stages=["merge"])
    assert not (grid / "derived" / "merged").exists()


def _write_bracket(folder: Path, size: tuple[int, int], times: list[str]) -> None:
    """A synthetic bracket of 8-bit PNGs (a ramp scene) with its list file."""
    import cv2
    import numpy as np

    folder.mkdir(parents=True)
    w, h = size
    scene = np.linspace(0.01, 4.0, w, dtype=np.float32)[None, :, None] * np.ones((h, 1, 3))
    lines = []
    for i, t in enumerate(times):
        num, _, den = t.partition("/")
        seconds = float(num) / float(den or 1)
        codes = np.clip(255 * (scene * seconds * 30) ** (1 / 2.2), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"{i}.png"), codes)
        lines.append(f"{i}.png {t}")
    (folder / "exposures.txt").write_text("\n".join(lines) + "\n")


@pytest.mark.slow  # the nanny stops the worker twice (once, then its retry)
def test_a_worker_that_runs_out_of_memory_is_named_and_nothing_is_half_written(
    tmp_path: Path,
) -> None:
    import dask
    from distributed import LocalCluster

    big = tmp_path / "big"
    _write_bracket(big, (2400, 1600), ["1/250", "1/60", "1/15"])
    # workers that say nothing of their memory to the scheduler (no MEMORY resource):
    # nothing can refuse the task up front, the nanny has to stop the worker
    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 1}),
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            memory_limit="450MiB",
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address=":0",
        ) as c,
        pytest.raises(WorkerOutOfMemory) as err,
    ):
        process([big], brackets=True, scheduler=c.scheduler_address)
    msg = str(err.value)
    assert f"merge of position {big}" in msg and "ran out of memory" in msg
    assert not (big / "derived" / "merged.exr").exists()
    assert not list((big / "derived").glob(".staging/*"))


def test_bracket_folders_on_real_photos(cluster: str, tmp_path: Path) -> None:
    """Memorial Church (Debevec & Malik 1997): folders of its frames, times from the list."""
    from pipeline.io import read_image
    from pipeline.io.exposures import read_exposure_list
    from tests.support import shared_dir

    src = shared_dir("memorial")
    if not src.is_dir():
        pytest.skip(f"{src} is not there")
    entries = read_exposure_list(next(src.glob("*.hdr_image_list.txt")))
    folders = []
    for k, picked in enumerate((entries[4:8], entries[8:12])):
        d = tmp_path / f"bracket{k}"
        d.mkdir()
        for name, _ in picked:  # the list names the original .ppm files
            (d / f"{Path(name).stem}.png").symlink_to(src / f"{Path(name).stem}.png")
        (d / "list.txt").write_text("".join(f"{n} {t!r}\n" for n, t in picked))
        folders.append(d)
    result = process(folders, brackets=True, scheduler=cluster)
    assert result.ran == 2
    inline_out = tmp_path / "inline"
    process(folders, brackets=True, workers=0, output=inline_out)
    for d in folders:
        merged = d / "derived" / "merged.exr"
        image, _ = read_image(merged)
        assert image.shape[:2] == (768, 512) and image[..., :3].max() > 0
        info = json.loads((d / "derived" / "merged.json").read_text())
        assert len(info["frames"]) == 4
        assert merged.read_bytes() == (inline_out / f"{d.name}.exr").read_bytes()
    assert process(folders, brackets=True, scheduler=cluster).skipped == 2


def test_bracket_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such folder"):
        process([tmp_path / "nope"], brackets=True, workers=0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="holds no photos"):
        process([tmp_path / "empty"], brackets=True, workers=0)
    d = tmp_path / "two-lists"
    _write_bracket(d, (32, 16), ["1/250", "1/60"])
    (d / "other.txt").write_text("0.png 1/4\n")
    with pytest.raises(ConfigError, match="2 list files"):
        process([d], brackets=True, workers=0)
    d = tmp_path / "wrong-list"
    _write_bracket(d, (32, 16), ["1/250", "1/60"])
    (d / "exposures.txt").write_text("0.png 1/250\n")
    with pytest.raises(ConfigError, match=r"1\.png: no entry"):
        process([d], brackets=True, workers=0)
    assert not (d / "derived" / "merged.exr").exists()


def test_rig_process_cli_json_events(sessions: dict[str, Path], tmp_path: Path) -> None:
    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    r = _rig("process", str(grid), "--workers", "0", "--stages", "merge", "--json")
    assert r.returncode == 0, r.stderr
    events = [json.loads(line) for line in r.stdout.splitlines()]
    assert events[0]["event"] == "start" and events[0]["stages"] == {"merge": 9}
    assert [e["status"] for e in events if e["event"] == "task"] == ["done"] * 9
    assert events[-1] == {**events[-1], "event": "done", "ran": 9, "skipped": 0}
    r = _rig("process", str(grid), "--workers", "0", "--stages", "merge")
    assert r.returncode == 0, r.stderr
    assert "0 tasks ran, 9 reused" in r.stdout


@pytest.mark.slow  # a local cluster of its own, stopped mid-run, then a second run
def test_an_interrupted_run_leaves_no_partial_outputs_and_continues(
    sessions: dict[str, Path], tmp_path: Path
) -> None:
    import signal

    grid = fresh_copy(sessions["grid"], tmp_path / "grid")
    cmd = [sys.executable, "-m", "rig.cli.main", "process", str(grid), "--workers", "2",
           "--stages", "lightfield", "--json"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        done = 0
        for line in proc.stdout:
            if json.loads(line)["event"] == "task":
                done += 1
                if done == 3:
                    proc.send_signal(signal.SIGINT)
                    break
        _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "run the same command again" in err
    assert not leftovers(grid)
    records = (grid / "derived" / RECORDS).read_text().splitlines()
    assert 3 <= len(records) < 15
    # every file under its final name is whole: a record vouches for it, or the rerun
    # overwrites it with the same bytes
    again = process([grid], workers=0, stages=["lightfield"])
    assert again.skipped >= 3
    assert not differing(exr_bytes(sessions["grid-serial"]), exr_bytes(grid))


def test_a_folder_of_raw_and_jpeg_pairs_merges_its_raws_like_the_session(
    sessions: dict[str, Path], tmp_path: Path
) -> None:
    import shutil

    folder = tmp_path / "az000"
    shutil.copytree(sessions["probe"] / "frames" / "az000", folder)
    assert {p.suffix for p in folder.iterdir()} == {".dng", ".jpg"}
    result = process([folder], brackets=True, workers=0)  # times from the raws' EXIF
    (r,) = result.results.values()
    assert r.info["frames"] == ["0.dng", "1.dng", "2.dng"]
    assert r.info["times"] == pytest.approx([1 / 2000, 1 / 250, 1 / 30], rel=2e-3)
    # the session's journal holds the camera's exact times; LibRaw's EXIF times are
    # float32 (and 1/30 s is written 0.0333): the same merge to that precision
    from pipeline.io import read_image

    got, _ = read_image(folder / "derived" / "merged.exr")
    ref, _ = read_image(sessions["probe-serial"] / "derived" / "merged" / "az000.exr")
    scale = float(ref[..., :3].max())
    assert got.shape == ref.shape
    assert float(abs(got[..., :3] - ref[..., :3]).max()) < 2e-3 * scale
