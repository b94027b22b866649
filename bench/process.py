"""Processing on Dask against serial: throughput, scheduler overhead, worker memory, scaling.

    python bench/process.py            # 16-position session at 640x480, 32 bracket folders
    python bench/process.py --quick    # 4 positions at 96x64, 2 folders: a smoke run

Workloads (the same bytes go through every mode):

- ``session``: a 4 x 4 light-field grid (16 positions, three raw exposures each) shot on
  the simulated gantry through the real drivers; its graph is 16 merges, the depth
  range, 4 focal-stack chunks, depth from focus, 19 previews and the report.
- ``brackets``: 32 folders of the Memorial Church photographs (Debevec & Malik 1997,
  ``shared/data/memorial``), windows of 4 to 6 consecutive exposures, times from a list
  file: one merge task per folder (``rig process --brackets``).

Modes (they take turns in each of ``--repeat`` rounds; the median run is shown):

- ``serial``: every task inline in this process (``rig process --workers 0``, the same
  functions as :func:`rig.stages.run_stages`; the compiled kernels split rows over all
  cores, as a user's serial run does), after a warm-up run.
- ``serial-1t``: the same with the kernels on one thread.
- ``cluster``: a LocalCluster of 2 worker processes x 1 thread (one core each), started
  and warmed before the clock starts: the steady-state throughput of a long batch.
- ``cold``: ``rig process``'s own cluster, its start and each worker's first import and
  kernel load included: what one short run pays.

Columns: wall time; ``ratio`` = serial wall / this wall (goal >= 1.7 for the cluster);
``busy`` = sum of task times; ``idle/task`` = (wall x workers - busy) / tasks, the time
a worker core was not in a task (scheduling, result transfer, and mostly waiting at the
graph's narrow points: the light-field chain, the report); peak RSS of each worker
process (sampled every 20 ms; serial: this process); ``same`` = every EXR
byte-identical to the serial run. The overhead line sends 1000 empty tasks through the
same ``client.submit`` path: the scheduler's own cost per task (goal < 5 ms). Two bounds
follow each table: the cores the serial run kept busy (2 workers give at most 2 / that),
and the cluster's critical path (longest chain of task times).

The model at the end scales the measured per-task costs to the 17 x 17 x 5 raw grid
(1,445 raws): ``T(W) = sum(merge) / W + sum(chunks) / min(W, chunks) + chains + transfer(W)
+ tasks x overhead / W``, the costs scaled by pixels from the measured frame size, the
transfer being the bytes each stage reads and writes over the worker's link or the shared
storage, whichever is slower. The merge cost comes from one 5-raw merge timed on a worker
at ``--merge-size`` (3000 x 2000; fixed per-task costs weigh little there). Its
assumptions are printed with it.

This machine is shared: measured under other load, the ratio is not the real figure.
The header prints ``os.getloadavg()``; re-run on a quiet machine for the real one.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rig.process import TaskResult, _local_cluster, process

ROOT = Path(__file__).resolve().parents[1]
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"
MEMORIAL = [ROOT.parent / "shared" / "data" / "memorial", Path("/work/shared/data/memorial")]


def shoot_grid(out: Path, n: int, size: tuple[int, int]) -> Path:
    """An ``n`` x ``n`` grid, three raw exposures per position, on the simulated gantry."""
    from rig.devices import connect
    from rig.session import start

    with connect(
        "sim:", "sim://grbl", GANTRY, time_scale=0.0, scene_hint="lightfield", sim_size=size
    ) as (camera, rig):
        spec = {
            "name": "lightfield",
            "policy": {"times": ["1/250", "1/60", "1/15"]},
            "nx": n,
            "ny": n,
            "spacing_mm": 5.0,
            "centre": [150.0, 150.0],
        }
        start(out, spec, camera, rig)
    return out


def shoot_bracket(out: Path, size: tuple[int, int]) -> Path:
    """One position, five raw exposures at ``size``: the model's merge cost per pixel."""
    from rig.devices import connect
    from rig.session import start

    times = ["1/1000", "1/250", "1/60", "1/15", "1/4"]
    with connect("sim:", time_scale=0.0, scene_hint="bracket", sim_size=size) as (camera, _):
        start(out, {"name": "bracket", "policy": {"times": times}}, camera)
    return out


def bracket_folders(out: Path, count: int) -> list[Path]:
    """``count`` folders of Memorial Church frames (windows of 4, 5, 6 exposures)."""
    from pipeline.io.exposures import read_exposure_list

    src = next((d for d in MEMORIAL if d.is_dir()), None)
    if src is None:
        raise SystemExit(f"the Memorial Church photographs are not in {MEMORIAL}")
    entries = read_exposure_list(next(src.glob("*.hdr_image_list.txt")))
    windows = [(s, n) for n in (4, 5, 6) for s in range(0, len(entries) - n + 1)]
    folders = []
    for k in range(count):
        start, n = windows[k % len(windows)]
        d = out / f"bracket{k:02d}"
        d.mkdir(parents=True)
        lines = []
        for name, t in entries[start : start + n]:
            png = f"{Path(name).stem}.png"
            (d / png).symlink_to(src / png)
            lines.append(f"{png} {t!r}\n")
        (d / "exposures.txt").write_text("".join(lines))
        folders.append(d)
    return folders


def fresh(paths: list[Path], dest: Path, brackets: bool) -> list[Path]:
    dest.mkdir(parents=True)
    out = []
    for p in paths:
        q = dest / p.name
        shutil.copytree(p, q, symlinks=True, ignore=shutil.ignore_patterns("derived"))
        out.append(q)
    return out


def exrs(paths: list[Path]) -> dict[str, bytes]:
    return {
        f"{p.name}/{e.relative_to(p).as_posix()}": e.read_bytes()
        for p in paths
        for e in (p / "derived").rglob("*.exr")
    }


class RssSampler:
    """Peak resident memory of this process's children, sampled every 20 ms."""

    def __init__(self) -> None:
        import psutil

        self.psutil = psutil
        self.peak: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        me = self.psutil.Process()
        while not self._stop.is_set():
            for p in me.children(recursive=True):
                try:
                    if "resource_tracker" in " ".join(p.cmdline()):
                        continue
                    rss = p.memory_info().rss
                except self.psutil.Error:
                    continue
                self.peak[p.pid] = max(self.peak.get(p.pid, 0), rss)
            self._stop.wait(0.02)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def critical_path(results: dict[str, TaskResult], tasks: dict[str, Any]) -> float:
    """Longest chain of task times through the graph (s)."""
    finish: dict[str, float] = {}
    for key, t in tasks.items():  # tasks are in dependency order
        before = max((finish[f"{d}@{key.split('@')[1]}"] for d in t.deps), default=0.0)
        finish[key] = before + results[key].seconds
    return max(finish.values(), default=0.0)


def _noop(i: int) -> int:
    return i


def noop_overhead(client: Any, n: int) -> float:
    """Seconds per empty task through ``client.submit`` (2 workers)."""
    client.gather([client.submit(_noop, i, pure=False) for i in range(50)])  # warm
    t0 = time.perf_counter()
    client.gather([client.submit(_noop, i, pure=False) for i in range(n)])
    return (time.perf_counter() - t0) / n


def warm(grid: Path, folders: list[Path]) -> None:
    """Import and load every kernel both workloads use, here (a throwaway inline run).

    Run on each worker with ``client.run``: a task graph spreads a warm-up run's tasks
    over the workers, so some would meet a kernel for the first time in the timed run.
    """
    with tempfile.TemporaryDirectory(prefix="hdrig-bench-warm-") as tmp:
        process(fresh([grid], Path(tmp) / "g", False), workers=0)
        process(fresh(folders[:2], Path(tmp) / "b", True), brackets=True, workers=0)


def run_modes(
    modes: dict[str, dict[str, Any]], paths: list[Path], brackets: bool, base: Path, repeat: int
) -> list[dict[str, Any]]:
    """Per mode, the run of median wall time among ``repeat`` rounds.

    The modes take turns within each round, so a load that drifts over minutes (other
    users of the machine) weighs on all of them alike.
    """
    import statistics

    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in modes}
    for k in range(repeat):
        for m, kw in modes.items():
            runs[m].append(_run_once(m, paths, brackets, base / f"{m}-{k}", **dict(kw)))
    out = []
    for rs in runs.values():
        med = statistics.median_low(r["wall"] for r in rs)
        out.append(next(r for r in rs if r["wall"] == med))
    return out


def run_mode(name: str, paths: list[Path], brackets: bool, base: Path, **kw: Any) -> dict:
    """One run of one mode."""
    return _run_once(name, paths, brackets, base / name, **kw)


def _run_once(name: str, paths: list[Path], brackets: bool, base: Path, **kw: Any) -> dict:
    from rig.process import bracket_graph, session_graph

    copies = fresh(paths, base, brackets)
    tasks_list = (
        bracket_graph(copies) if brackets else [t for p in copies for t in session_graph(p)]
    )
    tasks = {t.key: t for t in tasks_list}
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss << 10
    threads = kw.pop("kernel_threads", None)
    if threads is not None:
        import numba

        before = numba.get_num_threads()
        numba.set_num_threads(threads)
    try:
        with RssSampler() as rss:
            cpu0 = _cpu()
            t0 = time.perf_counter()
            result = process(copies, brackets=brackets, **kw)
            wall = time.perf_counter() - t0
            cpu = _cpu() - cpu0
    finally:
        if threads is not None:
            numba.set_num_threads(before)
    workers = result.workers or 1
    busy = sum(r.seconds for r in result.results.values())
    peaks = (
        sorted(rss.peak.values(), reverse=True)[: result.workers]
        if result.workers
        else [max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss << 10, rss0)]
    )
    return {
        "name": name,
        "wall": wall,
        "tasks": len(result.results),
        "busy": busy,
        "overhead": (wall * workers - busy) / len(result.results),
        "peaks": peaks,
        "results": result.results,
        "tasks_by_key": tasks,
        "exrs": exrs(copies),
        "critical": critical_path(result.results, tasks),
        "workers": workers,
        "cores_busy": cpu / wall,
        "stages": {
            st: sum(r.seconds for r in result.results.values() if r.stage == st)
            for st in ("merge", "lightfield", "previews", "report")
        },
    }


def _cpu() -> float:
    """CPU seconds of this process and its finished children (serial runs only)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def print_table(title: str, rows: list[dict[str, Any]]) -> None:
    serial = rows[0]
    print(f"\n{title}")
    print(
        f"{'mode':<10}{'workers':>8}{'tasks':>7}{'wall s':>9}{'ratio':>8}{'busy s':>9}"
        f"{'idle/task':>10}{'peak RSS per worker MiB':>26}{'same':>6}"
    )
    for r in rows:
        same = "yes" if r["exrs"] == serial["exrs"] else "NO"
        peaks = ", ".join(f"{p / 2**20:.0f}" for p in r["peaks"])
        print(
            f"{r['name']:<10}{r['workers']:>8}{r['tasks']:>7}{r['wall']:>9.2f}"
            f"{serial['wall'] / r['wall']:>7.2f}x{r['busy']:>9.2f}"
            f"{r['overhead'] * 1e3:>8.1f}ms{peaks:>26}{same:>6}"
        )
    cl = next(r for r in rows if r["name"] == "cluster")
    cp = cl["critical"]
    bound = serial["wall"] / max(cp, cl["busy"] / cl["workers"])
    print(
        f"bounds: the serial run kept {serial['cores_busy']:.2f} cores busy (its kernels "
        f"split rows over threads), so {cl['workers']} workers can give at most "
        f"{cl['workers'] / serial['cores_busy']:.2f}x; the cluster's critical path is "
        f"{cp:.2f} s: with its task times no {cl['workers']}-worker run beats "
        f"{bound:.2f}x"
    )
    stages = [st for st, v in serial["stages"].items() if v > 0]
    if len(stages) > 1:
        print(
            "busy s per stage: "
            + "; ".join(
                f"{st} " + " / ".join(f"{r['stages'][st]:.2f}" for r in rows) for st in stages
            )
            + f"  ({' / '.join(r['name'] for r in rows)})"
        )


def per_task(results: dict[str, TaskResult], prefix: str) -> list[float]:
    return [r.seconds for r in results.values() if r.name.startswith(prefix)]


def model(
    session_rows: list[dict[str, Any]],
    size: tuple[int, int],
    overhead: float,
    args: argparse.Namespace,
) -> None:
    """The 17 x 17 x 5 raw grid, from the measured per-task costs."""
    import statistics

    cl = next(r for r in session_rows if r["name"] == "cluster")
    px_bench = size[0] * size[1]
    px = args.model_mp * 1e6
    scale = px / px_bench
    if args.big_merge is not None:  # one 5-raw merge measured at a realistic size
        merge_s = args.big_merge[0] * px / args.big_merge[1]
        merge_from = f"a 5-raw merge timed on a worker at {args.big_merge[1] / 1e6:.1f} MP"
    else:
        merge_s = statistics.median(per_task(cl["results"], "merge/")) * scale * 5 / 3
        merge_from = "the grid's 3-raw merges"
    chunk_s = statistics.median(per_task(cl["results"], "lightfield/")) * scale * 289 / 16
    chains = sum(per_task(cl["results"], "lightfield-")) * scale * 289 / 16
    previews = sum(per_task(cl["results"], "preview/")) * scale * 292 / 19
    report = sum(per_task(cl["results"], "report")) * 289 / 16
    raw_bytes = px * 1.25 * 1445  # 10-12-bit raw, lossless-compressed: ~1.25 B per pixel
    exr_bytes = px * 16 * 0.6 * 289  # RGBA float32, zip: ~60 %
    chunks = 4
    lf_read = exr_bytes * (chunks + 2)  # every chunk (and the range, the finish) reads all views
    grid_mem = px * 12 * 289  # the views as float32 RGB in one task
    tasks = 289 + 1 + chunks + 1 + 292 + 1
    print(
        f"\nmodel: 17 x 17 grid x 5 raw exposures (1,445 raws) at {args.model_mp:g} MP, "
        f"from the cluster's per-task costs at {size[0]}x{size[1]} scaled by pixels "
        f"(merge: {merge_from})"
    )
    print(
        f"  merge {merge_s:.1f} s per position (x289), focal-stack chunk {chunk_s:.0f} s "
        f"(x{chunks}), range + finish {chains:.0f} s, previews {previews:.0f} s, "
        f"report {report:.0f} s, {overhead * 1e3:.1f} ms per task"
    )
    print(
        f"  transfer: raws {raw_bytes / 1e9:.0f} GB in, merged EXRs {exr_bytes / 1e9:.0f} GB "
        f"out and {lf_read / 1e9:.0f} GB read again by the light-field tasks; "
        f"{args.link_gbps:g} Gbit/s per worker, shared storage "
        f"{args.storage_gbs:g} GB/s"
    )
    print(
        f"{'workers':>8}{'merge s':>10}{'lightfield s':>14}{'transfer s':>12}{'total min':>11}"
        f"{'speed-up':>10}"
    )
    t1 = None
    for w in (1, 2, 4, 8, 16, 32, 64, 128):
        link = min(w * args.link_gbps / 8, args.storage_gbs) * 1e9
        m = 289 * merge_s / w + (raw_bytes + exr_bytes) / link
        lf = (
            chunk_s * -(-chunks // min(w, chunks))
            + chains
            + lf_read / min(min(w, chunks) * args.link_gbps / 8, args.storage_gbs) / 1e9
        )
        rest = previews / w + report + tasks * overhead / w
        total = m + lf + rest
        t1 = t1 or total
        transfer = (raw_bytes + exr_bytes + lf_read) / link
        print(f"{w:>8}{m:>10.0f}{lf:>14.0f}{transfer:>12.0f}{total / 60:>11.1f}{t1 / total:>9.1f}x")
    print(
        f"  bound: a focal-stack chunk holds the whole grid in one task "
        f"({grid_mem / 2**30:.0f} GiB of float32 views at {args.model_mp:g} MP): depth "
        f"chunks stop scaling at {chunks} workers, and past ~"
        f"{args.worker_gib:g} GiB per worker the views must be split in tiles "
        "instead"
    )


def memory_table(grid: Path, folders: list[Path]) -> None:
    """Each task's memory estimate (what the scheduler is told) against its traced peak.

    tracemalloc sees numpy's allocations, not those inside compiled kernels, OpenImageIO
    or LibRaw: the estimates keep a margin over the traced peak for those.
    """
    import tracemalloc

    from rig.process import bracket_graph, execute, session_graph

    print("\nmemory: estimate told to the scheduler against the traced peak (one task inline)")
    print(f"{'task':<34}{'estimate MiB':>14}{'traced MiB':>12}{'traced/est':>12}")
    with tempfile.TemporaryDirectory(prefix="hdrig-bench-mem-") as tmp:
        copies = fresh([grid], Path(tmp) / "g", False) + fresh(folders[:1], Path(tmp) / "b", True)
        shown: set[str] = set()
        for tasks in (session_graph(copies[0]), bracket_graph(copies[1:])):
            done: dict[str, TaskResult] = {}
            for t in tasks:
                tracemalloc.start()
                done[t.name] = execute(t, None, *[done[d] for d in t.deps])
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
                kind = t.kind if t.kind != "preview" else f"preview ({t.label.split('/')[0]})"
                if kind in shown:
                    continue
                shown.add(kind)
                print(f"{t.name:<34}{t.memory / 2**20:>14.1f}{peak / 2**20:>12.1f}"
                      f"{peak / t.memory:>12.2f}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 positions, 2 folders: smoke run")
    ap.add_argument("--size", default="640x480", help="session frame size WxH")
    ap.add_argument("--folders", type=int, default=32)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3, help="runs per mode (median wall)")
    ap.add_argument("--model-mp", type=float, default=24.0, help="sensor megapixels (model)")
    ap.add_argument("--merge-size", default="3000x2000", help="frame of the timed 5-raw merge")
    ap.add_argument("--link-gbps", type=float, default=10.0, help="worker link (model)")
    ap.add_argument("--storage-gbs", type=float, default=2.0, help="shared storage (model)")
    ap.add_argument("--worker-gib", type=float, default=64.0, help="worker memory (model)")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    n, folders = (2, 2) if args.quick else (4, args.folders)
    rep = 1 if args.quick else args.repeat
    if args.quick:
        w, h = 96, 64
    print(
        f"bench/process.py: load average {os.getloadavg()[0]:.2f} (1 min) on "
        f"{os.cpu_count()} cores; shared machines inflate every wall time"
    )
    with tempfile.TemporaryDirectory(prefix="hdrig-bench-process-") as tmp:
        base = Path(tmp)
        t0 = time.perf_counter()
        grid = shoot_grid(base / "src" / "grid", n, (w, h))
        dirs = bracket_folders(base / "src" / "brackets", folders)
        print(
            f"shot a {n}x{n} grid at {w}x{h} (3 raws per position) and made {folders} "
            f"bracket folders in {time.perf_counter() - t0:.1f} s"
        )
        warm(grid, dirs)
        # the cluster `rig process` starts (one thread and one core's share of kernel
        # threads per worker), kept up across the runs
        with _local_cluster(args.workers, None) as client:
            addr = client.scheduler.address
            client.run(warm, grid, dirs)
            overhead = noop_overhead(client, 200 if args.quick else 1000)
            modes = {
                "serial": {"workers": 0},
                "serial-1t": {"workers": 0, "kernel_threads": 1},
                "cluster": {"scheduler": addr},
            }
            rows_s = run_modes(modes, [grid], False, base / "s", rep)
            rows_b = run_modes(modes, dirs, True, base / "b", rep)
            args.big_merge = None
            if not args.quick:
                bw, bh = (int(v) for v in args.merge_size.lower().split("x"))
                big = shoot_bracket(base / "src" / "big", (bw, bh))
                secs = []
                for k in range(2):
                    copy = fresh([big], base / f"big-{k}", False)
                    r = process(copy, scheduler=addr, stages=["merge"])
                    secs += [x.seconds for x in r.results.values() if x.stage == "merge"]
                args.big_merge = (min(secs), bw * bh)
        rows_s.append(run_mode("cold", [grid], False, base / "s", workers=args.workers))
        rows_b.append(run_mode("cold", dirs, True, base / "b", workers=args.workers))
        print_table(f"session: {n}x{n} grid, 3 raws per position, {w}x{h}", rows_s)
        print_table(f"brackets: {folders} Memorial Church folders of 4-6 frames, 512x768", rows_b)
        print(
            f"\nscheduler overhead: {overhead * 1e3:.2f} ms per empty task through "
            f"client.submit ({args.workers} workers; goal < 5 ms)"
        )
        goal = min(rows_s[0]["wall"] / rows_s[2]["wall"], rows_b[0]["wall"] / rows_b[2]["wall"])
        print(
            f"throughput goal (cluster >= 1.7x serial on both workloads): "
            f"{'met' if goal >= 1.7 else 'not met'} ({goal:.2f}x)"
        )
        model(rows_s, (w, h), overhead, args)
        memory_table(grid, dirs)


if __name__ == "__main__":
    main()
